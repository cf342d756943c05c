"""``aslap report``: the page a results folder makes, whatever kind it is.

An experiment or a sweep (``summary.json``) makes :func:`aslap.eval.report.
experiment_report`'s page; a field session (``session.json``) makes :func:`aslap.field.
report.session_report`'s. This module sits above both (docs/decisions.md,
"Architecture"), so neither imports the other.
"""

from __future__ import annotations

from pathlib import Path

from aslap.errors import InputError
from aslap.eval.report import experiment_report
from aslap.field.report import session_report
from aslap.io import atomic_write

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
