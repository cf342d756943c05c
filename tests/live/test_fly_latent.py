"""Latent samples in a flight (issue 26), ``aslap fly`` against rehearsal boats that send
a latent reading once they have stood still ``--latent-after`` simulated seconds: the
boat the session names is held (sent nothing) while the other flies, its latent
reading is told and it flies on; the dwell running out; a session without δ ignoring
latent readings with one note; a repeated latent reading told once; a latent reading
journaled but not told kept through ``kill -9``."""

from __future__ import annotations

import math
import os
import re
import signal
import time

import numpy as np
import pandas as pd
import pytest

from aslap.field.folder import open_session
from aslap.field.latent import LATENT_JOURNAL
from aslap.field.store import new_session
from tests.field.conftest import centre_start

from .conftest import Boats, Flying, fly, free_ports, targets, vehicles, wait_for

HOLD = re.compile(
    r"latent: hold boat (\d) at ([-\d.]+),([-\d.]+) for a latent sample \((\d+) left\)"
)

#: Each test flies: ``aslap boats`` and ``aslap fly`` processes (tests/conftest.py).
pytestmark = pytest.mark.flight
#: The boats at ×10: a latent reading 60 simulated seconds (6 s) after a boat stops, well
#: after fly's first decision, which comes once the boats are heard.
SLOW = ["--speedup", "10"]


def latent_events(boats: Boats, robot: int | None = None) -> list[dict]:
    return [
        d
        for d in boats.lines()
        if d.get("event") == "latent-reading" and robot in (None, d["robot"])
    ]


def flight(folder, port, *extra):
    """fly first, then the boats (their latent clocks start with them)."""
    return Flying(folder, vehicles(port), "--no-fence", "--resend", "1", *extra)


def fly_two_steps(session_dir, port, fly_args, tmp_path, model_dir, boat_args, start):
    """fly with one latent sample for two decisions, then the boats; both stopped once
    fly ends: (what fly said, the boats)."""
    fl = flight(session_dir, port, "--latent-samples", "1", *fly_args, "--steps", "2")
    boats = Boats(tmp_path, model_dir, port, *SLOW, *boat_args, start=start)
    try:
        assert fl.proc.wait(60) == 0, fl.out
    finally:
        fl.stop()
        boats.stop()
    return fl.out, boats


def test_the_named_boat_is_held_for_its_latent_sample_and_flies_on(
    tmp_path, model_dir, model, session_dir
):
    """Both boats start in the centre cell: at the first decision latent_sample names
    boat 0's cell (the first of equals), so boat 0 is held and sent nothing while boat 1
    flies; boat 0's latent reading (40 s after it stopped) is told, at that cell, and
    boat 0 is decided for again."""
    start = centre_start(model)
    cell = int(model.world.grid.center_cell())
    port = free_ports(2)
    out, boats = fly_two_steps(
        session_dir,
        port,
        ["--latent-dwell", "30"],
        tmp_path,
        model_dir,
        ["--latent-after", "60"],
        start,
    )
    (hold,) = HOLD.findall(out)
    assert hold[0] == "0" and hold[3] == "1"
    lat, lon = model.cell_degrees([cell])
    assert math.isclose(float(hold[1]), lat[0], abs_tol=1e-7)
    assert math.isclose(float(hold[2]), lon[0], abs_tol=1e-7)
    assert "latent: boat 0's latent reading at" in out and "released (0 left)" in out
    # Held: nothing sent to boat 0 before its sample; boat 1 flew meanwhile.
    (sample,) = latent_events(boats, 0)
    lines = boats.lines()
    t0 = [d["sim_time"] for d in targets(lines, 0)]
    t1 = [d["sim_time"] for d in targets(lines, 1)]
    assert t0 and min(t0) > sample["sim_time"]  # then decided for again
    assert sum(t < sample["sim_time"] for t in t1) >= 2
    assert re.search(r"step \d+: robot 0 → ", out[out.index("released") :])
    # Told: the session holds it, at boat 0's cell, with the value the boat sent.
    sess, _ = open_session(session_dir)
    assert sess.n_latent == 1
    logged = pd.read_csv(session_dir / "latent.csv")
    assert len(logged) == 1
    row = logged.iloc[0]
    assert row["robot"] == 0 and row["cell"] == cell and row["value"] == sample["value"]
    w = model.world
    z = w.scalers[w.latent].transform(np.array([row["value"]]))[0]
    assert abs(z - w.latent_truth[cell]) < 5 * math.sqrt(w.latent_spatial.noise)
    assert "fly: 1 latent reading(s) told in this run, 1 in the session" in out


def test_without_a_latent_reading_the_dwell_releases_the_boat(
    tmp_path, model_dir, model, session_dir
):
    """No latent reading comes: after --latent-dwell 3 s boat 0 is released, the sample
    counted as not taken, and it flies on about 3 s (30 simulated s) after boat 1.

    The dwell runs from the hold, decided before boat 1's plan, its commit and its
    target; boat 0's first target comes after its release, a reading and a decision of
    its own. So the gap is the dwell give or take a decision's latency (tenths of a
    second on a loaded machine): it is checked within half the dwell below and 4 s
    above, margins of 3× and more."""
    dwell = 3.0
    port = free_ports(2)
    out, boats = fly_two_steps(
        session_dir,
        port,
        ["--latent-dwell", f"{dwell:g}"],
        tmp_path,
        model_dir,
        [],
        centre_start(model),
    )
    assert len(HOLD.findall(out)) == 1
    assert "latent: no latent reading from boat 0" in out and "in --latent-dwell 3 s" in out
    lines = boats.lines()
    first0 = min(d["sim_time"] for d in targets(lines, 0))
    first1 = min(d["sim_time"] for d in targets(lines, 1))
    speedup = float(SLOW[1])
    assert 0.5 * dwell * speedup <= first0 - first1 <= (dwell + 4.0) * speedup, (first0, first1)
    assert open_session(session_dir)[0].n_latent == 0


def test_a_session_without_delta_ignores_latent_readings_with_one_note(tmp_path, model_dir, model):
    """Both boats hold (not commanded) and each sends a latent reading; a latent log is
    given too: one note for all, nothing taken, no latent journal. --latent-samples on
    such a session is an error."""
    start = centre_start(model)
    folder = tmp_path / "s"
    new_session(folder, model_dir, team="z1:1,z2:1", starts=[start, start], discrepancy="off")
    log = tmp_path / "lab.csv"
    log.write_text(f"robot,time,lat,lon,value\n0,2026-12-16T10:00:00Z,{start[0]},{start[1]},1\n")
    port = free_ports(2)
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    res = fly(folder, vehicles(port), "--latent-samples", "1")
    assert res.returncode == 2 and res.stderr.count("error:") == 1, res.stderr
    assert "--latent-samples 1: this session does not model g's error" in res.stderr
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before
    fl = flight(folder, port, "--latent-log", log)
    boats = Boats(
        tmp_path, model_dir, port, *SLOW, "--mode", "HOLD", "--latent-after", "20", start=start
    )
    try:
        wait_for(lambda: len(latent_events(boats)) == 2 or fl.proc.poll() is not None, 30)
        fl.wait_said("latent readings (phi) are ignored")
        time.sleep(1.0)  # the other boat's, sent in the same tick, reaches fly too
    finally:
        assert fl.stop() == 0, fl.out
        boats.stop()
    assert all(not d["lost"] for d in latent_events(boats)) and len(latent_events(boats)) == 2
    notes = [line for line in fl.lines if "latent readings (phi) are ignored" in line]
    assert len(notes) == 1 and notes[0].startswith("note: "), fl.out
    assert open_session(folder)[0].n_latent == 0
    assert not (folder / LATENT_JOURNAL).exists()


def test_a_repeated_latent_reading_is_told_once(tmp_path, model_dir, model, session_dir):
    """The crew's log has one reading three times (the third with another fix: a reading
    is the boat's robot, time and value); a second flight reads it again: one taken."""
    start = centre_start(model)
    log = tmp_path / "lab.csv"
    row = f"1,2026-12-16T10:00:00Z,{start[0]},{start[1]},0.75"
    moved = f"1,2026-12-16T10:00:00Z,{start[0] + 1e-4},{start[1]},0.75"
    log.write_text(f"robot,time,lat,lon,value\n{row}\n{row}\n{moved}\n")
    port = free_ports(2)
    for run in range(2):
        fl = flight(session_dir, port, "--latent-log", log, "--steps", "1")
        boats = Boats(tmp_path, model_dir, port, start=start)
        try:
            assert fl.proc.wait(60) == 0, fl.out
        finally:
            fl.stop()
            boats.stop()
        sess, _ = open_session(session_dir)
        assert sess.n_latent == 1, (run, fl.out)
        assert ("1 latent reading(s) told in this run" in fl.out) == (run == 0)
    logged = pd.read_csv(session_dir / "latent.csv")
    assert logged[["robot", "value"]].to_records(index=False).tolist() == [(1, 0.75)]
    assert logged["time"].tolist() == [1_797_415_200.0]


def test_a_latent_reading_journaled_but_not_told_survives_kill_9(
    tmp_path, model_dir, model, session_dir
):
    """Boats in HOLD (no decision, so nothing told) send a latent reading each; fly is
    killed with -9 once both are in its latent journal; the next fly takes them in."""
    start = centre_start(model)
    port = free_ports(2)
    journal = session_dir / LATENT_JOURNAL / "journal.csv"

    def journaled() -> int:
        return max(0, len(journal.read_text().splitlines()) - 1) if journal.exists() else 0

    boats = Boats(
        tmp_path, model_dir, port, *SLOW, "--mode", "HOLD", "--latent-after", "20", start=start
    )
    try:
        fl = flight(session_dir, port)
        try:
            wait_for(lambda: journaled() == 2 or fl.proc.poll() is not None, 30)
        finally:
            os.kill(fl.proc.pid, signal.SIGKILL)
            fl.stop()
        assert open_session(session_dir)[0].n_latent == 0  # received, not told
        fl = flight(session_dir, port)
        try:
            fl.wait_said("took in 2 latent reading(s) an earlier flight had received")
        finally:
            assert fl.stop() == 0, fl.out
    finally:
        boats.stop()
    sent = sorted((d["robot"], d["value"]) for d in latent_events(boats))
    assert len(sent) == 2
    logged = pd.read_csv(session_dir / "latent.csv")
    assert sorted(zip(logged["robot"], logged["value"], strict=True)) == sent
    assert (logged["cell"] == int(model.world.grid.center_cell())).all()
    assert journaled() == 0  # started afresh once taken in
    assert open_session(session_dir)[0].n_latent == 2


@pytest.mark.parametrize("name", ["--latent-dwell", "--latent-samples"])
def test_bad_latent_options_are_one_error(session_dir, name):
    res = fly(session_dir, ["0=udpin:127.0.0.1:1", "1=udpin:127.0.0.1:2"], name, "-1")
    assert res.returncode == 2 and res.stderr.count("error:") == 1 and name in res.stderr
