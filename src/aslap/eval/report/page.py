"""The report's page: one HTML file with plotly.js and every figure packed inside it,
and the few lines of JavaScript that unpack and draw them (no request leaves the file)."""

from __future__ import annotations

import base64
import gzip
import html
import json
import re
from dataclasses import dataclass, field
from typing import Any

from plotly.offline import get_plotlyjs


@dataclass
class Section:
    """One part of the page: its heading, its anchor in the page's navigation, and its
    HTML pieces (paragraphs, tables, figures) in order."""

    title: str
    anchor: str
    parts: list[str] = field(default_factory=list)


PLOT_CONFIG = {"displaylogo": False, "responsive": True}


FIGURE_TYPE = "application/x-aslap-figure"  # a packed figure's <script> type


def pack(text: str) -> str:
    """gzip (no timestamp: the same run gives the same file) then base64."""
    return base64.b64encode(gzip.compress(text.encode("utf-8"), 9, mtime=0)).decode("ascii")


def unpack(blob: str) -> str:
    return gzip.decompress(base64.b64decode(blob)).decode("utf-8")


def figure_html(fig, div_id: str) -> str:
    """A figure's place and its packed JSON (data, layout, frames; numpy arrays as
    plotly's base64 typed arrays), drawn by the page's loader."""
    return (
        f"<div id='{div_id}' class='figure'></div>"
        f"<script type='{FIGURE_TYPE}' data-target='{div_id}'>{pack(fig.to_json())}</script>"
    )


def packed_figures(page: str) -> dict[str, dict]:
    """The figures of a report, by div id, as plotly JSON (for tests and scripts)."""
    found = re.findall(
        rf"<script type='{FIGURE_TYPE}' data-target='([^']+)'>([A-Za-z0-9+/=]+)</script>", page
    )
    return {target: json.loads(unpack(blob)) for target, blob in found}


# The page's loader. Packed, plotly.js and the figures' data take a third of the bytes
# (the report is mailed); browsers unpack gzip natively (DecompressionStream: Chrome 80,
# Firefox 113, Safari 16.4), so the loader is a few lines and makes no request.
LOADER = """
(async () => {
  const unpack = async (b64) => {
    const bin = atob(b64.trim());
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return await new Response(stream).text();
  };
  const status = document.getElementById("aslap-status");
  try {
    if (typeof DecompressionStream === "undefined") {
      throw new Error("this browser cannot unpack the report (it needs Chrome 80, " +
                      "Firefox 113, Safari 16.4 or later)");
    }
    const lib = document.createElement("script");
    lib.textContent = await unpack(document.getElementById("plotly-js").textContent);
    document.head.appendChild(lib);
    const config = CONFIG;
    for (const el of document.querySelectorAll("script[type='FIGURE_TYPE']")) {
      const fig = JSON.parse(await unpack(el.textContent));
      const div = document.getElementById(el.dataset.target);
      await Plotly.newPlot(div, fig.data, fig.layout, config);
      if (fig.frames) await Plotly.addFrames(div, fig.frames);
    }
    status.remove();
    document.body.dataset.ready = "yes";
  } catch (err) {
    status.textContent = "The figures could not be drawn: " + err.message;
    document.body.dataset.ready = "failed";
    console.error("aslap report: " + err.message);
  }
})();
"""


def kv_table(rows: list[tuple[str, Any]]) -> str:
    body = "".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows
    )
    return f"<table class='kv'>{body}</table>"


def grid_table(head: list[str], rows: list[list[Any]]) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
    b = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows
    )
    return f"<table class='grid'><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"


def pre_json(doc: Any) -> str:
    return f"<pre>{html.escape(json.dumps(doc, indent=2, sort_keys=True))}</pre>"


CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#222}
header{background:#123a5a;color:#fff;padding:14px 24px}
header h1{margin:0;font-size:20px} header p{margin:4px 0 0;font-size:13px;opacity:.85}
nav{padding:8px 24px;border-bottom:1px solid #ddd;font-size:14px}
nav a{margin-right:16px;color:#123a5a}
main{padding:0 24px 40px;max-width:1400px}
h2{border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:32px}
h3{margin-bottom:4px}
table{border-collapse:collapse;font-size:13px;margin:8px 0}
td,th{border:1px solid #ddd;padding:3px 8px;text-align:left}
table.grid td{text-align:right} table.grid td:first-child{text-align:left}
pre{background:#f6f8fa;padding:8px;font-size:12px;overflow:auto;max-height:420px}
.note{color:#555;font-size:13px}
"""


def render(title: str, subtitle: str, sections: list[Section]) -> str:
    """The page: plotly.js packed once, each section, and the loader that draws."""
    nav = "".join(f"<a href='#{s.anchor}'>{html.escape(s.title)}</a>" for s in sections)
    body = "".join(
        f"<section id='{s.anchor}'><h2>{html.escape(s.title)}</h2>{''.join(s.parts)}</section>"
        for s in sections
    )
    loader = LOADER.replace("CONFIG", json.dumps(PLOT_CONFIG)).replace("FIGURE_TYPE", FIGURE_TYPE)
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>"
        f"<header><h1>{html.escape(title)}</h1><p>{html.escape(subtitle)}</p></header>"
        f"<nav>{nav}</nav><p id='aslap-status' class='note'>Drawing the figures…</p>"
        "<noscript><p class='note'>The figures need JavaScript; the tables below do "
        "not.</p></noscript>"
        f"<main>{body}</main>"
        f"<script type='application/x-gzip-base64' id='plotly-js'>{pack(get_plotlyjs())}</script>"
        f"<script>{loader}</script></body></html>\n"
    )
