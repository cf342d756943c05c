"""aslap report on hostile input (issue 16): names that are HTML stay text in the page,
and a summary.json changed in any way (types, keys, huge numbers, NaN, paths that climb
out) gives a report or one ``error:`` line with exit 2, never a traceback, and nothing
written outside the run's folder."""

import json
import re
import shutil
import tempfile
from pathlib import Path
from unittest import mock

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from aslap.cli import main
from aslap.eval.report import packed_figures
from aslap.report import write_report


def test_names_that_are_html_are_escaped_in_the_page_and_the_figures(hostile_run, tmp_path):
    world = json.loads((hostile_run / "summary.json").read_text(encoding="utf-8"))["world"]
    names = [*world["observables"], world["latent"]]
    text = write_report(hostile_run, tmp_path / "r.html").read_text(encoding="utf-8")
    # The page's own HTML (tables, notes) holds each name only escaped; the figures are
    # base64 inside it, so no raw name can hide there either.
    for name in names:
        assert name not in text
    assert "&lt;img src=x onerror=window.__pwned=1&gt;" in text
    assert not re.search(r"<(a|img)\b", text.split("<main>", 1)[1])
    # In the figures, names go as plotly's entities (&lt; &gt; &amp; &#37;); meta keeps
    # them as they are.
    fig = packed_figures(text)["fig-map-0"]
    tracks = [t for t in fig["data"] if t["meta"]["kind"] == "track" and t["meta"]["panel"] == 1]
    assert [t["name"] for t in tracks] == [
        'robot 0 (&lt;a href="http://x"&gt;bad&lt;/a&gt;)',
        "robot 1 (&lt;img src=x onerror=window.__pwned=1&gt;)",
    ]
    heat = fig["data"][0]["hovertemplate"]
    assert "phi &amp; &lt;b&gt;bold&lt;/b&gt; 100&#37; &#37;{x} truth" in heat
    assert heat.count("%{") == 3  # x, y and z: the name's %{x} is no field


# --- maps.folder: a name inside the run, checked ---------------------------------------


def _copy(run: Path, to: Path) -> Path:
    shutil.copytree(run, to, ignore=shutil.ignore_patterns("units", "report.html"))
    return to


def _report(args, capsys):
    rc = main(args)
    err = capsys.readouterr().err
    return rc, err.strip().splitlines(), err


@pytest.mark.parametrize(
    "folder, message",
    [
        ("../../etc", "points outside"),
        ("maps/../../sibling", "points outside"),
        ("ABS_OUTSIDE", "points outside"),
        ("/etc", "points outside"),
        (["maps"], "expected a file name"),
        ("", "expected a file name"),
    ],
)
def test_a_maps_folder_outside_the_run_is_one_error(
    experiment_run, tmp_path, capsys, folder, message
):
    run = _copy(experiment_run, tmp_path / "run")
    (tmp_path / "sibling" / "correlation").mkdir(parents=True)
    shutil.copy(run / "maps" / "correlation" / "belief.nc", tmp_path / "sibling" / "correlation")
    doc = json.loads((run / "summary.json").read_text())
    doc["maps"]["folder"] = str(tmp_path / "sibling") if folder == "ABS_OUTSIDE" else folder
    (run / "summary.json").write_text(json.dumps(doc))
    rc, err, _ = _report(["report", str(run)], capsys)
    assert rc == 2 and len(err) == 1 and err[0].startswith("error:") and message in err[0]
    assert "maps folder" in err[0] and "summary.json" in err[0]
    assert not (run / "report.html").exists()


def test_a_maps_condition_that_climbs_out_is_one_error(experiment_run, tmp_path, capsys):
    run = _copy(experiment_run, tmp_path / "run")
    doc = json.loads((run / "summary.json").read_text())
    doc["maps"]["conditions"] = ["../../correlation"]
    (run / "summary.json").write_text(json.dumps(doc))
    rc, err, _ = _report(["report", str(run)], capsys)
    assert rc == 2 and len(err) == 1 and "points outside" in err[0] and "condition" in err[0]


def test_an_older_summary_with_an_absolute_maps_folder_inside_the_run_is_read(
    experiment_run, tmp_path
):
    run = _copy(experiment_run, tmp_path / "run")
    doc = json.loads((run / "summary.json").read_text())
    assert doc["maps"]["folder"] == "maps"  # what aslap records now
    doc["maps"]["folder"] = str(run.resolve() / "maps")
    (run / "summary.json").write_text(json.dumps(doc))
    assert main(["report", str(run)]) == 0
    assert "fig-map-1" in packed_figures((run / "report.html").read_text())


# --- any change to summary.json ---------------------------------------------------------

OUTSIDE, INSIDE = "ABS_OUTSIDE", "ABS_INSIDE"  # absolute paths, filled in per example
HOSTILE = [
    "../",
    "../../etc",
    "..",
    "/",
    "/etc/passwd",
    "maps/../..",
    "",
    "\x00",
    "<img src=x>",
    OUTSIDE,
    INSIDE,
]
VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([0, -1, 10**400]),
    st.floats(allow_nan=True, allow_infinity=True),  # NaN and Infinity as JSON's raw text
    st.sampled_from(HOSTILE),
    st.text(max_size=12),
    st.lists(st.integers(min_value=-3, max_value=3), max_size=3),
    st.dictionaries(
        st.sampled_from(["median", "folder", "latent", "x"]), st.integers(), max_size=2
    ),
)


def _paths(doc, at=()):
    """Every place in a JSON document, as the keys and indices that lead there."""
    yield at
    items = (
        doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else []
    )
    for k, v in items:
        yield from _paths(v, (*at, k))


def _fill(value, base: Path):
    if value == OUTSIDE:
        return str(base / "sibling")
    if value == INSIDE:
        return str((base / "run" / "maps").resolve())
    return value


def _mutate(doc, at, how, value):
    if not at:
        return doc if how == "delete" else value
    parent = doc
    for k in at[:-1]:
        parent = parent[k]
    if how == "delete":
        del parent[at[-1]]
    else:
        parent[at[-1]] = value
    return doc


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def summary_text(experiment_run):
    return (experiment_run / "summary.json").read_text(encoding="utf-8")


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_a_damaged_summary_gives_a_report_or_one_error_line(
    data, experiment_run, summary_text, capsys
):
    doc = json.loads(summary_text)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        run = _copy(experiment_run, base / "run")
        (base / "sibling").mkdir()
        (base / "sibling" / "keep.txt").write_text("keep")
        for _ in range(data.draw(st.integers(1, 3), label="changes")):
            places = list(_paths(doc))
            at = data.draw(st.sampled_from(places), label="at")
            how = data.draw(st.sampled_from(["delete", "replace"]), label="how")
            value = _fill(data.draw(VALUES, label="value"), base)
            doc = _mutate(doc, at, how, value)
        text = json.dumps(doc)  # NaN, Infinity as raw text
        if data.draw(st.booleans(), label="raw number"):
            token = data.draw(st.sampled_from(["NaN", "-Infinity", "1e999", "9" * 5000]))
            text = re.sub(r"(?<=: )-?\d+(\.\d+)?(e-?\d+)?", token, text, count=1)
        (run / "summary.json").write_text(text, encoding="utf-8")
        (run / "report.html").write_text("earlier report")
        before, outside = _listing(run), _listing(base)
        # plotly.js itself is 4.8 MB to pack; the loader's checks do not depend on it.
        with mock.patch("aslap.eval.report.page.get_plotlyjs", return_value="/* plotly */"):
            rc, err, raw = _report(["report", str(run)], capsys)
        event(f"exit {rc}" + (f": {err[0].split('(')[0][-40:]}" if rc and err else ""))
        assert "Traceback" not in raw
        assert _listing(base) == outside and _listing(run) == before  # nothing else written
        assert (base / "sibling" / "keep.txt").read_text() == "keep"
        if rc == 0:
            assert (run / "report.html").read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
        else:
            assert rc == 2, raw
            assert len(err) == 1 and err[0].startswith("error:"), raw
            assert (run / "report.html").read_text() == "earlier report"
