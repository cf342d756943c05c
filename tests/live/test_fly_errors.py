"""Bad input and faults at the start of ``aslap fly``: one ``error:`` line, exit 2, the
session byte for byte as it was (issue 17, D); bad readings dropped with a note."""

from __future__ import annotations

import contextlib
import io
import re
import threading
import time
from datetime import UTC, datetime

import pandas as pd
import pytest

from aslap.cli import main
from tests.field.conftest import centre_start

from .conftest import Boats, fly, free_ports, log_of

#: Each test flies: ``aslap boats`` and ``aslap fly`` processes (tests/conftest.py).
pytestmark = pytest.mark.flight


def tree(root):
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def refused(folder, args: list[str]) -> str:
    """Run ``aslap fly FOLDER ARGS`` in this process; check the refusal; its message."""
    before = tree(folder)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["fly", str(folder), *args])
    lines = err.getvalue().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), (code, lines)
    assert tree(folder) == before, "a refused flight changed the session"
    return lines[0]


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--vehicle", "0=udpin:127.0.0.1:{p}", "--vehicle", "5=udpin:127.0.0.1:{q}"],
            "--vehicle for robot 5: the session has no robot 5 (its robots are 0..1)",
        ),
        (
            ["--vehicle", "0=udpin:192.0.2.1:{p}", "--vehicle", "1=udpin:127.0.0.1:{q}"],
            "cannot open udpin:192.0.2.1:{p}",
        ),
        (
            ["--vehicle", "0=udpin:127.0.0.1:{p}", "--vehicle", "1=udpin:127.0.0.1:{p}"],
            "robots 0 and 1 are on one vehicle (udpin:127.0.0.1:{p})",
        ),
        (["--vehicle", "0=udpin:127.0.0.1:{p}"], "robot 1 has no --vehicle"),
        (
            ["--vehicle", "0=/etc/passwd", "--vehicle", "1=udpin:127.0.0.1:{q}"],
            "connection '/etc/passwd' is not a MAVLink link",
        ),
        (
            [
                "--vehicle",
                "0=udpin:127.0.0.1:{p}",
                "--vehicle",
                "1=udpin:127.0.0.1:{q}",
                "--source-system",
                "255",
            ],
            "--source-system must be 1..254",
        ),
        (
            [
                "--vehicle",
                "0=udpin:127.0.0.1:{p}",
                "--vehicle",
                "1=udpin:127.0.0.1:{q}",
                "--connect-timeout",
                "0.3",
            ],
            "no heartbeat from robot 0 (udpin:127.0.0.1:{p}), robot 1 (udpin:127.0.0.1:{q}) "
            "within --connect-timeout 0.3 s",
        ),
    ],
)
def test_bad_fleets_are_refused_untouched(session_dir, args, message):
    p = free_ports(2)
    fill = {"p": p, "q": p + 1}
    line = refused(session_dir, [a.format(**fill) for a in args])
    assert message.format(**fill) in line


def test_a_boat_outside_the_area_at_the_start(tmp_path, model_dir, model, session_dir):
    lat, lon = centre_start(model)
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, start=(lat + 0.05, lon))
    try:
        line = refused(
            session_dir,
            [
                "--vehicle",
                f"0=udpin:127.0.0.1:{port}",
                "--vehicle",
                f"1=udpin:127.0.0.1:{port + 1}",
            ],
        )
    finally:
        boats.stop()
    assert "robot 0 (udpin:127.0.0.1:" in line and "is outside the session's area" in line


def test_a_refused_fence_stops_the_flight_unless_no_fence(tmp_path, model_dir, model, session_dir):
    """The boats' storage takes 10 fence items: the upload is refused, the flight stops
    and the crew's (empty) fence is put back; --no-fence (--fence-policy keep) flies
    without touching it."""
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--fence-capacity", "10", start=centre_start(model))
    vehicles = [
        "--vehicle",
        f"0=udpin:127.0.0.1:{port}",
        "--vehicle",
        f"1=udpin:127.0.0.1:{port + 1}",
    ]
    try:
        line = refused(session_dir, vehicles)
        assert "the geofence upload failed: the boat refused it (MAV_MISSION_NO_SPACE)" in line
        assert "--fence-policy keep" in line
        before = [d for d in boats.lines() if d.get("event") == "fence"]
        assert len(before) == 2 and all(not d["polygons"] and not d["circles"] for d in before)
        res = fly(
            session_dir, [v for v in vehicles if v != "--vehicle"], "--no-fence", "--steps", "1"
        )
    finally:
        boats.stop()
    assert res.returncode == 0, res.stderr + res.stdout
    assert "note: --fence-policy keep: no geofence uploaded" in res.stdout
    assert [d for d in boats.lines() if d.get("event") == "fence"] == before


def test_bad_readings_are_dropped_with_a_note(tmp_path, model_dir, model, session_dir):
    """Robot 1's readings come from a sonde log the test appends to as the boat runs in
    real time: a NaN and a value 10⁹ (beyond ±10 sd of the survey) are noted and dropped,
    the others kept."""
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--speedup", "1", start=centre_start(model))
    sonde = tmp_path / "sonde 1 °C.csv"
    sonde.write_text("time,value\n")
    stop = threading.Event()
    values = iter([0.5, float("nan"), 1e9] + [0.25] * 1000)

    def logger():
        while not stop.is_set():
            now = datetime.now(UTC).isoformat()
            with open(sonde, "a") as fh:
                fh.write(f"{now},{next(values)}\n")
            time.sleep(0.2)

    thread = threading.Thread(target=logger)
    thread.start()
    try:
        res = fly(
            session_dir,
            [f"0=udpin:127.0.0.1:{port}", f"1=udpin:127.0.0.1:{port + 1}"],
            "--readings-log",
            f"1={sonde}",
            "--dry-run",
            "--steps",
            "1",
        )
    finally:
        stop.set()
        thread.join()
        boats.stop()
    assert res.returncode == 0, res.stderr + res.stdout
    assert "note: robot 1: a reading of nan dropped (not a number)" in res.stdout
    assert "note: robot 1: a reading of 1e+09 dropped (outside" in res.stdout
    # (Readings taken before fly had a fixed position are dropped too, "without a GPS fix".)
    assert re.search(r"fly: dropped .*robot 1: 1 not a number, 1 out of range\b", res.stdout)
    log = log_of(session_dir)
    mine = log.loc[log["robot"] == 1, "value"]
    assert len(mine) > 0 and set(mine) <= {0.5, 0.25}
    assert pd.Series(log["value"]).notna().all()
