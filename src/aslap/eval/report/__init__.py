"""``aslap report``: one self-contained HTML file a person opens, offline.

Field laptops and CI have no internet, so nothing may leave the file: the styles are
inline, and plotly.js and every figure (plotly JSON, numpy arrays as base64 typed
arrays) travel gzip-packed inside it (:mod:`.page`). plotly is the library because its
figures zoom, hover and animate (the maps' step slider) without a server, and a figure
is plain JSON that a browser test can read back.

- :mod:`.runs` reads a finished run (summary.json, each map's belief.nc);
- :mod:`.figures` draws the experiment's figures, :mod:`.experiment` assembles its page;
- :mod:`.session` draws and assembles a field session's page.

Two kinds of folder make a report:

- an experiment or sweep (``summary.json``): the MSE median and its 25–75 % band per
  setting and condition with the oracle floor, 95 % coverage over steps, distinct cells
  visited, each setting's map of its representative trial (truth, belief mean and sd,
  the robots' tracks, a step slider), the resolved configuration and the world;
- a field session (``session.json``): the live belief with each robot's track, its
  readings and its next waypoint.

Every figure's traces carry ``meta`` (what the trace is: ``median``, ``band``, ``track``,
``waypoint``…, and its setting, condition or robot), so tests and scripts can find them.
"""

from __future__ import annotations

from pathlib import Path

from aslap.errors import InputError
from aslap.eval.report.experiment import experiment_report
from aslap.eval.report.figures import (
    cells_figure,
    coverage_figure,
    frame_indices,
    map_figure,
    mse_figure,
)
from aslap.eval.report.page import pack, packed_figures, render, unpack
from aslap.eval.report.runs import MapData, Setting, read_map, read_settings
from aslap.eval.report.session import session_figure, session_report
from aslap.io import atomic_write

__all__ = [
    "MapData",
    "Setting",
    "build_report",
    "cells_figure",
    "coverage_figure",
    "experiment_report",
    "frame_indices",
    "map_figure",
    "mse_figure",
    "pack",
    "packed_figures",
    "read_map",
    "read_settings",
    "render",
    "session_figure",
    "session_report",
    "unpack",
    "write_report",
]

MAPS = ("auto", "require", "none")


def build_report(folder: str | Path, maps: str = "auto") -> str:
    """The report of whatever aslap results ``folder`` holds."""
    folder = Path(folder)
    if maps not in MAPS:
        raise InputError(f"--maps {maps!r}: use one of {', '.join(MAPS)}")
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder")
    if (folder / "session.json").is_file():
        if maps == "require" and not (folder / "maps").is_dir():
            raise InputError(f"{folder}: the session has no maps yet (run `aslap session step`)")
        return session_report(folder)
    if (folder / "summary.json").is_file():
        return experiment_report(folder, maps)
    if (folder / "mission.json").is_file():
        raise InputError(
            f"{folder}: a single simulated mission; its figures are mission.png and maps/ "
            "(aslap report takes an experiment, a sweep or a session folder)"
        )
    raise InputError(
        f"{folder}: no aslap results here (no summary.json of an experiment or sweep, no "
        "session.json of a session)"
    )


def write_report(folder: str | Path, out: str | Path | None = None, maps: str = "auto") -> Path:
    """Build the report and write it (``folder/report.html`` by default) atomically:
    on any error nothing is written."""
    folder = Path(folder)
    text = build_report(folder, maps)
    path = Path(out) if out is not None else folder / "report.html"
    if path.is_dir():
        raise InputError(f"--out {path}: is a folder")
    if not path.parent.is_dir():
        raise InputError(f"--out {path}: no folder {path.parent}")
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))
    return path
