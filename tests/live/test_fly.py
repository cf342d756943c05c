"""``aslap fly`` flying two boats of ``aslap boats`` over loopback UDP, each in its own
process (issue 17, C): the readings, the waypoints, the fence, a crew taking over and
handing back, a lost link, 20 % loss each way, Ctrl-C, kill -9 and the resume, a dry
run, and the same mission through MAVProxy."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aslap.field.folder import open_session
from aslap.field.formats import fence_polygons
from aslap.live.link import POSITION_ONLY, degrees_e7, mavlink
from aslap.live.track import distance_m
from tests.field.conftest import centre_start

from .conftest import (
    IN_FLIGHT,
    Boats,
    command,
    fly,
    free_ports,
    interrupt,
    log_of,
    reported_between,
    targets,
    wait_for,
)

#: Each test flies: ``aslap boats`` and ``aslap fly`` processes (tests/conftest.py).
pytestmark = pytest.mark.flight

STEP = re.compile(r"step (\d+): robot (\d) → \(([-\d.]+), ([-\d.]+)\) cell (\d+)")


def decided(out: str) -> dict[int, list[tuple[int, int]]]:
    """Each robot's decided targets, as (lat, lon) in int32 degrees × 1e7, in order."""
    got: dict[int, list] = {0: [], 1: []}
    for m in STEP.finditer(out):
        got[int(m.group(2))].append(int(m.group(5)))
    return got


def distinct(seq: list) -> list:
    return [v for i, v in enumerate(seq) if i == 0 or v != seq[i - 1]]


def is_subsequence(small: list, big: list) -> bool:
    it = iter(big)
    return all(any(x == y for y in it) for x in small)


def check_readings(folder, lines: list[dict], slack_m: float = 2.0, runs: int = 1) -> None:
    """Every reading a boat sent that reached fly (not lost on the way) between the first
    and the last one kept is kept once, at the boat's true place at its time (within
    ``slack_m``), and at its own time (one clock offset per boat): none lost, none
    twice, none misplaced, none made up. Readings are matched by value (float32 draws
    of a continuous field, so distinct). With ``runs`` flights one after another, the
    readings sent while no fly listened (the ``runs - 1`` longest gaps) are not due."""
    log = log_of(folder)
    for r in (0, 1):
        sent = [d for d in lines if d.get("robot") == r and d.get("event") == "reading"]
        by_value = {d["value"]: d for d in sent}
        assert len(by_value) == len(sent)  # the values tell the readings apart
        kept = log[log["robot"] == r]
        assert len(kept) > 0
        matched = [by_value.get(float(np.float32(v))) for v in kept["value"]]
        assert all(m is not None for m in matched), "a kept reading no boat sent"
        times = [m["sim_time"] for m in matched]
        assert len(set(times)) == len(times), "a reading kept twice"
        offsets = kept["time"].to_numpy() - np.array(times)
        assert np.ptp(offsets) < 0.01, "readings kept at the wrong time"
        for m, (_, row) in zip(matched, kept.iterrows(), strict=True):
            d = distance_m(m["lat"], m["lon"], row["lat"], row["lon"])
            assert d <= slack_m, (r, m["sim_time"], d)
        order = np.sort(times)
        cuts = np.sort(np.argsort(np.diff(order))[::-1][: runs - 1])
        spans = np.split(order, cuts + 1)
        arrived = {
            d["sim_time"]
            for d in sent
            if not d["lost"] and any(s[0] <= d["sim_time"] <= s[-1] for s in spans)
        }
        assert arrived == set(times), (r, sorted(arrived - set(times))[:5])


def test_a_flight_under_loss_with_a_crew_takeover_an_outage_and_ctrl_c(
    tmp_path, model_dir, model, session_dir
):
    """20 % loss each way; the crew takes boat 0 at 100 s and hands it back at 140 s
    (simulated, ×20); boat 1's link is silent from 180 s for 80 s; then Ctrl-C. (The
    fence goes up under loss in test_link; here it would only add time.)"""
    port = free_ports(2)
    vehicles = [f"--vehicle=0=udpin:127.0.0.1:{port}", f"--vehicle=1=udpin:127.0.0.1:{port + 1}"]
    flight = subprocess.Popen(
        command(
            "fly",
            session_dir,
            *vehicles,
            "--resend",
            "1",
            "--link-timeout",
            "1",
            "--maps-every",
            "2",
            "--no-fence",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    boats = Boats(
        tmp_path,
        model_dir,
        port,
        "--loss",
        "0.2",
        "--seed",
        "4",
        "--mode-switch",
        "0:100:MANUAL",
        "--mode-switch",
        "0:140:GUIDED",
        "--outage",
        "1:180:80",
        start=centre_start(model),
    )

    def done() -> bool:
        late = [d for d in boats.lines() if d.get("sim_time", 0) > 280]
        return all(
            any(d["robot"] == r and d.get("event") == "target" for d in late) for r in (0, 1)
        )

    code, out, err = interrupt(flight, boats, done)
    assert code == 0, err + out
    assert "stopped:" in out
    lines = boats.lines()

    # The waypoints: what the boats were sent is what the session decided, position only.
    plans = decided(out)
    lat, lon = model.cell_degrees(np.arange(model.world.grid.n_cells))
    for r in (0, 1):
        assert len(plans[r]) >= 3
        sent = targets(lines, r)
        assert all(d["fields"]["type_mask"] == POSITION_ONLY for d in sent)
        assert all(d["fields"]["coordinate_frame"] == mavlink.MAV_FRAME_GLOBAL_INT for d in sent)
        cells = []
        for d in sent:
            at = (d["fields"]["lat_int"], d["fields"]["lon_int"])
            c = [i for i in plans[r] if (degrees_e7(lat[i]), degrees_e7(lon[i])) == at]
            assert c, (r, at)
            cells.append(c[0])
        assert is_subsequence(distinct(cells), plans[r])
        assert len(distinct(cells)) >= len(plans[r]) - 3

    # The crew takes boat 0 over and hands it back.
    modes = [d for d in lines if d.get("robot") == 0 and d.get("event") == "mode"]
    t_manual = next(d["sim_time"] for d in modes if d["mode"] == "MANUAL")
    t_guided = next(
        d["sim_time"] for d in modes if d["mode"] == "GUIDED" and d["sim_time"] > t_manual
    )
    # In the boat's own order: once a heartbeat saying MANUAL went out (not lost), at
    # most the one target of fly's loop pass under way then reached it.
    told, _ = reported_between(boats, 0, "HEARTBEAT", lambda r: r["mode"] == "MANUAL")
    assert t_manual <= told < t_guided
    during = [d["sim_time"] for d in targets(lines, 0) if told < d["sim_time"] < t_guided]
    assert len(during) <= IN_FLIGHT, ("aslap commanded a boat the crew had taken over", during)
    assert any(d["sim_time"] > t_guided for d in targets(lines, 0)), "no resume"
    took = re.search(r"robot 0 \(.*\): MANUAL: aslap stopped commanding it", out)
    assert took, out
    assert re.search(r"robot 0 \(.*\): GUIDED: commanding it from", out[took.end() :])

    # Boat 1's link goes silent; boat 0 goes on meanwhile; boat 1 comes back.
    lost = out.index(f"robot 1 (udpin:127.0.0.1:{port + 1}): link lost")
    back = out.index(f"robot 1 (udpin:127.0.0.1:{port + 1}): link back")
    assert lost < back
    assert re.search(r"step \d+: robot 0 →", out[lost:back]), "boat 0 waited for boat 1"

    # Ctrl-C: everything taken in is committed.
    # At 20 % loss fixes go missing: a reading placed across a gap of g seconds at a
    # waypoint's corner lies up to v·g/2 off the boat's path (5 m/s: 5 m for 2 s).
    check_readings(session_dir, lines, slack_m=5.0)
    session, state = open_session(session_dir)
    kept = re.search(r"stopped: (\d+) readings kept, step (\d+)", out)
    assert (session.n_readings, session.steps) == (int(kept.group(1)), int(kept.group(2)))
    assert (session_dir / "maps" / "phi-mean.tif").exists()


def test_kill_9_then_the_same_command_resumes(tmp_path, model_dir, model, session_dir):
    port = free_ports(2)
    start = centre_start(model)
    boats = Boats(tmp_path, model_dir, port, start=start)
    vehicles = [
        "--vehicle",
        f"0=udpin:127.0.0.1:{port}",
        "--vehicle",
        f"1=udpin:127.0.0.1:{port + 1}",
    ]
    try:
        proc = subprocess.Popen(
            command("fly", session_dir, *vehicles, "--steps", "1000"),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        state = session_dir / "state.json"
        wait_for(lambda: json.loads(state.read_text()).get("step", 0) >= 5, 60)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        first = json.loads(state.read_text())
        committed = (session_dir / "readings.csv").read_bytes()[: first["log_bytes"]]
        res = fly(session_dir, [v for v in vehicles if v != "--vehicle"], "--steps", "2")
    finally:
        boats.stop()
    assert res.returncode == 0, res.stderr + res.stdout
    # The fence: the session's area, vertex for vertex (int32 degrees × 1e7).
    want = [
        [[degrees_e7(a) / 1e7, degrees_e7(b) / 1e7] for a, b in p["polygon"]]
        for p in fence_polygons(model)
    ]
    for r in (0, 1):
        n = sum(len(p) for p in want)
        assert (
            f"robot {r} (udpin:127.0.0.1:{port + r}): geofence uploaded ({n} vertices) and enabled"
            in res.stdout
        )
        assert any(d.get("robot") == r and d.get("event") == "fence-enabled" for d in boats.lines())
        fences = [d for d in boats.lines() if d.get("robot") == r and d.get("event") == "fence"]
        # The area in each run, then (the run that ended) the crew's empty fence again;
        # the killed run's backup was kept, so the crew's fence is what went back. On a
        # loaded machine an acknowledgement can come after fly's timeout, and the mission
        # protocol's retry uploads the same fence again: so at least once each, in order.
        empty = [not f["polygons"] and not f["circles"] for f in fences]
        k = empty.index(True)
        assert k >= 2 and all(empty[k:]) and not any(empty[:k]), (r, empty)
        for area in fences[:k]:
            for g, w in zip(area["polygons"], want, strict=True):
                np.testing.assert_allclose(np.asarray(g), np.asarray(w), atol=1e-9)
    # GLOBAL_POSITION_INT and GPS_RAW_INT asked for at 5 Hz; SYSTEM_TIME,
    # POSITION_TARGET_GLOBAL_INT and MISSION_CURRENT at 1 Hz (intervals in µs)
    asked = {
        (d["fields"]["param1"], d["fields"]["param2"])
        for d in boats.lines()
        if d.get("type") == "COMMAND_LONG"
        and d["fields"]["command"] == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    }
    assert asked == {(33.0, 200_000.0), (24.0, 200_000.0)} | {
        (m, 1_000_000.0) for m in (2.0, 87.0, 42.0)
    }
    after = json.loads(state.read_text())
    assert after["step"] > first["step"]
    assert (session_dir / "readings.csv").read_bytes().startswith(committed)
    log = log_of(session_dir)
    assert not log.duplicated(["robot", "time"]).any()
    assert len(log) == after["log_rows"] > first["log_rows"]
    check_readings(session_dir, boats.lines(), runs=2)


def test_a_dry_run_reads_and_plans_but_sends_nothing(tmp_path, model_dir, model, session_dir):
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, start=centre_start(model))
    try:
        res = fly(
            session_dir,
            [f"0=udpin:127.0.0.1:{port}", f"1=udpin:127.0.0.1:{port + 1}"],
            "--dry-run",
            "--steps",
            "1",
        )
    finally:
        boats.stop()
    assert res.returncode == 0, res.stderr + res.stdout
    assert "dry run: would check the boats' fences and upload one of" in res.stdout
    assert "dry run: would send robot 0" in res.stdout
    heard = {d["type"] for d in boats.lines() if "type" in d}
    assert heard == {"HEARTBEAT"}, heard
    assert all(  # who aslap is on the link: never the crew's GCS (255)
        d["src"] == [250, 191]
        and d["fields"]["type"] == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        and d["fields"]["autopilot"] == mavlink.MAV_AUTOPILOT_INVALID
        for d in boats.lines()
        if d.get("type") == "HEARTBEAT"
    )
    session, _ = open_session(session_dir)
    assert session.steps >= 1 and session.n_readings > 0
    assert (session_dir / "next.geojson").exists()


def mavproxy() -> str:
    """MAVProxy's script beside this interpreter (.ci/run installs it as a router)."""
    path = Path(sys.executable).with_name("mavproxy.py")
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail("mavproxy.py is not installed (.ci/run installs MAVProxy --no-deps)")
        pytest.skip(
            "MAVProxy is not installed (as .ci/run does: pip install pyserial && "
            "pip install --no-deps MAVProxy==1.8.75)"
        )
    return str(path)


def test_the_same_mission_through_mavproxy(tmp_path, model_dir, model, session_dir):
    """A real ground-station router between aslap and the boats (not posing as a GCS:
    its own system id, no heartbeat), both boats on its one output, told apart by
    ``@SYSID``: the fences, the targets and the readings come through as directly."""
    router = mavproxy()
    boat_port, fly_port = free_ports(2), free_ports(1)
    proxy = subprocess.Popen(
        [
            sys.executable,
            router,
            f"--master=udpin:127.0.0.1:{boat_port}",
            f"--master=udpin:127.0.0.1:{boat_port + 1}",
            f"--out=udpout:127.0.0.1:{fly_port}",
            "--source-system=240",
            "--heartbeat-rate=0",
            "--daemon",
            "--non-interactive",
            f"--state-basedir={tmp_path}",
        ],
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    boats = Boats(tmp_path, model_dir, boat_port, start=centre_start(model))
    link = f"udpin:127.0.0.1:{fly_port}"
    try:
        res = fly(session_dir, [f"0={link}@1", f"1={link}@2"], "--steps", "3")
    finally:
        boats.stop()
        proxy.terminate()
        try:
            proxy.wait(10)
        except subprocess.TimeoutExpired:
            proxy.kill()
    assert res.returncode == 0, res.stderr + res.stdout
    want = [
        [[degrees_e7(a) / 1e7, degrees_e7(b) / 1e7] for a, b in p["polygon"]]
        for p in fence_polygons(model)
    ]
    lat, lon = model.cell_degrees(np.arange(model.world.grid.n_cells))
    plans = decided(res.stdout)
    for r in (0, 1):
        lines = [d for d in boats.lines() if d.get("robot") == r]
        fences = [d for d in lines if d.get("event") == "fence"]
        # The area, then the crew's (empty) fence again: on a loaded machine its
        # acknowledgement can come after fly's timeout, and the protocol's retry sends
        # the same empty upload again.
        assert len(fences) >= 2 and fences[0]["polygons"]
        assert all(not f["polygons"] and not f["circles"] for f in fences[1:])
        for g, w in zip(fences[0]["polygons"], want, strict=True):
            np.testing.assert_allclose(np.asarray(g), np.asarray(w), atol=1e-9)
        got = distinct(
            [(d["fields"]["lat_int"], d["fields"]["lon_int"]) for d in targets(lines, r)]
        )
        assert got == [(degrees_e7(lat[c]), degrees_e7(lon[c])) for c in plans[r]]
    # MAVProxy passes a heartbeat (no target) to its first master only
    beats = {tuple(d["src"]) for d in boats.lines() if d.get("type") == "HEARTBEAT"}
    assert beats == {(250, 191)}, "only aslap's heartbeat: MAVProxy does not pose as a GCS"
    check_readings(session_dir, boats.lines())
