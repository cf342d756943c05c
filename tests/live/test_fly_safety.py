"""Safe on real boats (issue 24), against rehearsal boats that follow ArduPilot's source:
a forger on the network is neither heard nor answered; signing at 20 % loss; the GPS
fix at the start and lost mid-mission; the crew's own go-to in GUIDED; nothing received
lost to ``kill -9``; readings that stop, and a boat that ignores aslap, said."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from aslap.cli import main
from aslap.field.folder import open_session
from aslap.live.link import degrees_e7, mavlink
from aslap.live.signing import wall_stamp
from tests.field.conftest import centre_start

from .conftest import (
    FAST,
    IN_FLIGHT,
    Boats,
    Flying,
    events,
    fly,
    free_ports,
    log_of,
    reported_between,
    targets_to,
    vehicles,
    wait_for,
)
from .test_fly_errors import refused

#: Each test flies: ``aslap boats`` and ``aslap fly`` processes (tests/conftest.py).
pytestmark = pytest.mark.flight

KEEP = ("--fence-policy", "keep")


def forger(tmp_path, port: int, sysid: int, seconds: float, key: bytes | None = None):
    out = tmp_path / f"forger-{port}.json"
    args = [sys.executable, "-m", "tests.live.forger", str(port), str(sysid), str(out)]
    args.append(str(seconds))
    if key is not None:
        args.append(key.hex())
    return subprocess.Popen(args), out


def fly_until(session_dir, port: int, boats: Boats, until, timeout: float = 90) -> Flying:
    """``aslap fly`` (KEEP) against ``boats`` until ``until(flight)`` holds, then both
    stopped; the flight's exit status is checked to be 0."""
    flight = Flying(session_dir, vehicles(port), *KEEP)
    try:
        wait_for(lambda: until(flight), timeout)
    finally:
        code = flight.stop()
        boats.stop()
    assert code == 0, flight.out
    return flight


def past(boats: Boats, seconds: float):
    """Whether the boats' simulated time has passed ``seconds`` (for :func:`fly_until`)."""
    return lambda _flight: any(d.get("sim_time", 0) > seconds for d in boats.lines())


def test_a_forger_with_the_boats_system_ids_is_neither_heard_nor_answered(
    tmp_path, model_dir, model, session_dir
):
    """A third process forges heartbeats (MANUAL), readings, positions, arrivals, a
    target report and acknowledgements from another port and component, for both
    boats: nothing it sends is kept or acted on, and it receives nothing."""
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, start=centre_start(model))
    flight = Flying(session_dir, vehicles(port), *KEEP, "--steps", "4")
    forgers = []
    try:
        flight.wait_said("link UNAUTHENTICATED")
        forgers = [forger(tmp_path, port + r, r + 1, 6.0) for r in (0, 1)]
        assert flight.proc.wait(120) == 0, flight.out
    finally:
        for p, _ in forgers:
            p.wait(30)
        boats.stop()
        flight.stop()
    out = flight.out
    for r, (_, heard) in enumerate(forgers):
        assert json.loads(heard.read_text()) == [], "the forger received aslap's packets"
        assert f"robot {r} (udpin:127.0.0.1:{port + r}): " in out
        assert "also claims this boat" in out
    assert "stopped commanding it" not in out  # the forged MANUAL heartbeats changed nothing
    assert "every boat made 4 decision(s)" in out
    log = log_of(session_dir)
    assert not np.isclose(log["lat"], 1.0).any() and not (log["value"] == 0.5).any()
    sent = {(d["robot"], d["value"]) for d in boats.lines() if d.get("event") == "reading"}
    assert set(zip(log["robot"], log["value"], strict=True)) <= sent


def test_a_forger_already_sending_at_the_start_is_refused_or_dropped(
    tmp_path, model_dir, model, session_dir
):
    """A forger sending before fly starts races the boat for the pin. Heard within the
    start, two sources claiming one autopilot stop the flight in one line; pinned
    first, the forger's place (outside the area) stops it; heard only once the flight
    has begun, it is dropped and warned about, and receives nothing. No outcome takes
    anything from it (only signing proves who speaks: test_signed_boats_…)."""
    port = free_ports(2)
    proc, heard = forger(tmp_path, port, 1, 8.0)
    boats = None
    try:
        wait_for(lambda: Path(f"{heard}.sending").exists(), 30)
        boats = Boats(tmp_path, model_dir, port, start=centre_start(model))
        res = fly(session_dir, vehicles(port), *KEEP, "--steps", "1", timeout=60)
    finally:
        proc.wait(30)
        if boats is not None:
            boats.stop()
    if res.returncode == 2:
        err = res.stderr.strip().splitlines()
        assert len(err) == 1, err
        assert ("also claims this boat" in err[0] and "refusing to fly" in err[0]) or (
            "is outside the session's area" in err[0]
        ), err
    else:
        assert res.returncode == 0, res.stdout + res.stderr
        assert "also claims this boat" in res.stdout
        assert json.loads(heard.read_text()) == []
        assert not (log_of(session_dir)["value"] == 0.5).any()


def test_signed_boats_at_20_percent_loss_take_only_signed_packets(
    tmp_path, model_dir, model, session_dir
):
    key = os.urandom(32)
    keyfile = tmp_path / "fleet.key"
    keyfile.write_bytes(key.hex().encode())
    port = free_ports(2)
    boats = Boats(
        tmp_path,
        model_dir,
        port,
        "--signing-key",
        keyfile,
        "--loss",
        "0.2",
        start=centre_start(model),
    )
    flight = Flying(session_dir, vehicles(port), *KEEP, "--signing-key", keyfile)
    forgers = []
    try:
        flight.wait_said("link signed (MAVLink 2)")
        forgers = [forger(tmp_path, port + r, r + 1, 5.0, key=os.urandom(32)) for r in (0, 1)]
        # The flight runs until the forgers have sent all they send (a flight that ended
        # first, before a forger's start under load, could not refuse them) and both
        # boats made three decisions.
        for p, _ in forgers:
            p.wait(60)
        flight.wait_said("a packet without a valid signature was refused")
        third = [re.compile(rf"robot {r} → .*decision ([3-9]|\d\d+)$") for r in (0, 1)]
        wait_for(lambda: all(any(t.search(ln) for ln in flight.lines) for t in third), 90)
    finally:
        for p, _ in forgers:
            p.wait(30)
        code = flight.stop()
        boats.stop()
    assert code == 0, flight.out
    made = re.search(r"decisions robot 0: (\d+), robot 1: (\d+)", flight.out)
    assert made and min(int(made.group(1)), int(made.group(2))) >= 3, flight.out
    for _, heard in forgers:
        assert json.loads(heard.read_text()) == []
    assert "a packet without a valid signature was refused" in flight.out
    assert (session_dir / "signing.json").exists()
    # Every packet the boats took from fly was signed (a boat drops the rest).
    assert not any(d.get("event") == "refused" for d in boats.lines())
    log = log_of(session_dir)
    assert not (log["value"] == 0.5).any()
    # The timestamp kept in the session folder is ahead of any fly signed.
    stamp = json.loads((session_dir / "signing.json").read_text())["timestamp"]
    assert stamp > wall_stamp()


def test_a_resumed_signed_fly_on_udpin_hears_its_boats_and_restores_after_kill_9(
    tmp_path, model_dir, model, session_dir
):
    """Signed boats: a flight killed with SIGKILL leaves its stamp file reserved minutes
    ahead of the clock; the same command resumed, and --restore-fence after the kill,
    still hear the boats, whose streams follow the wall clock (judged by aslap's own
    stamp, as before issue 34, they were refused: no heartbeat within
    --connect-timeout)."""
    keyfile = tmp_path / "fleet.key"
    keyfile.write_bytes(os.urandom(32).hex().encode())
    signing = ("--signing-key", keyfile)
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, *signing, start=centre_start(model))
    try:
        first = Flying(session_dir, vehicles(port), *signing)
        first.wait_said("GUIDED: commanding it")
        assert first.stop(signal.SIGKILL) == -signal.SIGKILL
        ahead = json.loads((session_dir / "signing.json").read_text())["timestamp"]
        assert ahead > wall_stamp() + 60 * 100_000  # more than a minute ahead of the clock
        restore = fly(session_dir, vehicles(port), *signing, "--restore-fence", timeout=60)
        assert restore.returncode == 0, restore.stdout + restore.stderr
        resumed = fly(session_dir, vehicles(port), *signing, "--steps", "2", timeout=90)
        assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    finally:
        boats.stop()
    assert "every boat made 2 decision(s)" in resumed.stdout
    for r in (0, 1):
        assert f"robot {r} (udpin:127.0.0.1:{port + r}): system {r + 1} component 1" in (
            resumed.stdout
        )


def test_a_boat_that_reboots_mid_flight_from_a_new_port_is_taken_back(
    tmp_path, model_dir, model, session_dir
):
    """Robot 0's autopilot reboots at 60 s (simulated): silent 40 s, then back from a new
    UDP port, its boot time from 0, only its default streams. fly says so in one line,
    pins it anew once the old port was silent for --link-timeout, asks for every stream
    again, and commands it: targets reach it after the reboot, and the readings it sent
    after it are placed (the boats' own record, matched by value and time)."""
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--reboot", "0:60:40", start=centre_start(model))
    flight = Flying(session_dir, vehicles(port), *KEEP, "--link-timeout", "1")
    try:
        wait_for(
            lambda: (
                any(d.get("sim_time", 0) > 100 for d in targets_to(boats, 0))
                and any(d.get("sim_time", 0) > 160 for d in boats.lines())
            ),
            90,
        )
    finally:
        code = flight.stop()
        boats.stop()
    assert code == 0, flight.out
    anew = [ln for ln in flight.lines if "robot 0 " in ln and "pinned to it anew" in ln]
    assert len(anew) == 1, flight.out
    assert any(ln.startswith("robot 0") and "rebooted" in ln for ln in flight.lines)
    back = events(boats, 0, "reboot")[0]["sim_time"]
    asked = [
        d
        for d in boats.lines()
        if d.get("robot") == 0
        and d.get("type") == "COMMAND_LONG"
        and d["fields"]["command"] == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        and d["sim_time"] > back
    ]
    assert {d["fields"]["param1"] for d in asked} >= {33.0, 24.0, 2.0, 87.0}
    assert [d for d in targets_to(boats, 0) if d["sim_time"] > back]
    log = log_of(session_dir)
    times: dict[float, list[float]] = {}
    for r, t, v in log[["robot", "time", "value"]].to_numpy():
        if r == 0:
            times.setdefault(float(v), []).append(float(t))
    after = [d for d in events(boats, 0, "reading") if d["sim_time"] > back + 10 and not d["lost"]]
    placed_after = [
        d for d in after if any(abs(t - d["utc"]) < 0.005 for t in times.get(d["value"], ()))
    ]
    assert len(placed_after) >= 10, (len(after), len(placed_after))


def test_a_boat_without_a_3d_fix_at_the_start_is_an_error(tmp_path, model_dir, model, session_dir):
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--fix-after", "100000", start=centre_start(model))
    try:
        message = refused(
            session_dir,
            [
                "--vehicle",
                vehicles(port)[0],
                "--vehicle",
                vehicles(port)[1],
                "--connect-timeout",
                "3",
                *KEEP,
            ],
        )
    finally:
        boats.stop()
    assert "has no 3-D GPS fix (GPS_RAW_INT fix type 1" in message


def test_a_fix_lost_mid_mission_stops_commands_and_places_no_reading_then_resumes(
    tmp_path, model_dir, model, session_dir
):
    """Robot 0 loses its fix for 10 s (simulated) at 60 s: aslap stops commanding it,
    places none of its readings of that time, says so once, and resumes. (Its EKF
    failsafe is off, FS_EKF_ACTION 0: with Rover's default, 1, the boat goes to HOLD
    and stays there until the crew hands it back, as Rover/ekf_check.cpp does.)"""
    port = free_ports(2)
    boats = Boats(
        tmp_path,
        model_dir,
        port,
        "--gps-loss",
        "0:60:10",
        "--param",
        "FS_EKF_ACTION=0",
        start=centre_start(model),
    )
    flight = fly_until(session_dir, port, boats, past(boats, 110))
    out = flight.out
    lost = [line for line in flight.lines if "robot 0" in line and "GPS fix lost" in line]
    assert len(lost) == 1, out
    after = out[out.index(lost[0]) :]
    assert "robot 0 (udpin" in after and "commanding it from" in after
    log = log_of(session_dir)
    during = {d["value"] for d in events(boats, 0, "reading") if 60.0 <= d["sim_time"] < 70.0}
    assert during and not set(log.loc[log["robot"] == 0, "value"]) & during
    assert (log["lat"] != 0).all()
    # In the boat's own order: once it had told fly of the loss (a GPS_RAW_INT without a
    # fix went out), at most the one target of fly's loop pass under way then reached
    # it, and none after, until it told fly the fix was back.
    lost_at, back_at = reported_between(boats, 0, "GPS_RAW_INT", lambda r: r["fix_type"] < 3)
    assert 60.0 <= lost_at < back_at
    got = [d["sim_time"] for d in targets_to(boats, 0)]
    assert len([t for t in got if lost_at < t < back_at]) <= IN_FLIGHT, (lost_at, back_at, got)
    assert [t for t in got if t > back_at]


def test_the_crews_go_to_in_guided_is_not_overridden(tmp_path, model_dir, model, session_dir):
    glat, glon = model.cell_degrees([0])  # a water cell away from the centre
    goal = f"{glat[0]:.7f},{glon[0]:.7f}"
    port = free_ports(2)
    # Twice, as a crew would: a go-to that a target of aslap's in flight replaces before
    # the boat ever reports it is one aslap cannot see (the boat never says so).
    goto = ("--crew-goto", f"0:40:{goal}", "--crew-goto", f"0:47:{goal}")
    boats = Boats(tmp_path, model_dir, port, *goto, start=centre_start(model))
    flight = fly_until(session_dir, port, boats, past(boats, 100))
    assert "the crew gave it a target of their own" in flight.out
    crew = events(boats, 0, "crew-target")
    assert crew and crew[0]["sim_time"] >= 40
    # In the boat's own order: once it had reported the crew's target, at most the one
    # target of fly's loop pass under way then reached it.
    theirs = (degrees_e7(crew[0]["lat"]), degrees_e7(crew[0]["lon"]))
    told, _ = reported_between(
        boats, 0, "POSITION_TARGET_GLOBAL_INT", lambda r: (r["lat_int"], r["lon_int"]) == theirs
    )
    # No re-send after the boat reported a target back: aslap's own after the crew's
    # report are at most the one in flight, and the crew's point sent back if it landed.
    late = [d for d in targets_to(boats, 0) if d["sim_time"] > told]
    mine = [d["sim_time"] for d in late if placed(d) != theirs]
    assert len(mine) <= IN_FLIGHT, ("aslap overrode the crew's go-to", told, mine)
    assert all(placed(d) == theirs for d in late[len(mine) :])
    if mine:
        assert "the crew's target" in flight.out and "sent back" in flight.out
    assert [
        d
        for d in boats.lines()
        if d.get("robot") == 1
        and d.get("sim_time", 0) > 60
        and d.get("type") == "SET_POSITION_TARGET_GLOBAL_INT"
    ], "boat 1 stopped"
    # The boat went where the crew sent it (its stopping point there: no GPS noise).
    where = [d for d in events(boats, 0, "reading")][-1]
    assert metres(where["lat"], where["lon"], glat[0], glon[0]) < 1.0


def metres(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """The distance between two places a few hundred metres apart (m): a flat Earth of
    radius 6 371 km, accurate to far better than a metre here (not aslap's geometry)."""
    north = math.radians(lat2 - lat1) * 6_371_000.0
    east = math.radians(lon2 - lon1) * 6_371_000.0 * math.cos(math.radians((lat1 + lat2) / 2))
    return math.hypot(north, east)


def placed(d: dict) -> tuple[int, int]:
    """A SET_POSITION_TARGET_GLOBAL_INT's place as the boat recorded it (int32 × 1e7)."""
    return (d["fields"]["lat_int"], d["fields"]["lon_int"])


def test_a_crews_go_to_from_manual_is_theirs_and_the_other_boat_goes_on(
    tmp_path, model_dir, model, session_dir
):
    """Both boats in MANUAL; the crew switches robot 1 to GUIDED (a handover: its first
    reported target is its own holding point) and sends robot 0 a go-to from MANUAL
    (DO_REPOSITION with CHANGE_MODE: GUIDED and the crew's target in one command). aslap
    commands robot 1 and never robot 0: no target at all reaches robot 0, fly says whose
    it is, and robot 0 goes to the crew's point."""
    glat, glon = model.cell_degrees([0])
    port = free_ports(2)
    boats = Boats(
        tmp_path, model_dir, port, "--mode", "MANUAL", "--mode-switch", "1:10:GUIDED",
        "--crew-goto", f"0:20:{glat[0]:.7f},{glon[0]:.7f}", start=centre_start(model),
    )  # fmt: skip
    flight = fly_until(session_dir, port, boats, past(boats, 90))
    assert targets_to(boats, 0) == [], "aslap commanded the crew's boat"
    assert targets_to(boats, 1), "robot 1 was never commanded"
    assert "robot 1 (udpin" in flight.out and "GUIDED: commanding it" in flight.out
    said = [line for line in flight.lines if line.startswith("robot 0") and "crew's" in line]
    assert said and "MAV_CMD_DO_REPOSITION" in said[0], flight.out
    where = events(boats, 0, "reading")[-1]
    assert metres(where["lat"], where["lon"], glat[0], glon[0]) < 1.0


def test_boats_that_stop_off_a_small_cells_target_are_still_aslaps(
    tmp_path, model_dir, model, session_dir
):
    """The acceptance radius of a 2 m cell (--radius 1) and boats whose stopping point on
    arrival lies off the target by their GPS error (1 m sd): the point each reports
    after arriving is its own stopping point, not a crew's target (aslap.live.reports),
    so aslap keeps commanding both boats, decision after decision."""
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--gps-noise", "1.0", start=centre_start(model))
    flight = Flying(session_dir, vehicles(port), *KEEP, "--radius", "1")
    try:

        def sixth(r: int) -> bool:
            return any(f"robot {r} →" in ln and "decision 6" in ln for ln in flight.lines)

        wait_for(lambda: (sixth(0) and sixth(1)) or flight.proc.poll() is not None, 90)
    finally:
        code = flight.stop()
        boats.stop()
    assert code == 0, flight.out
    assert "target of their own" not in flight.out and "stopped commanding" not in flight.out
    stops = [d for r in (0, 1) for d in events(boats, r, "reached")]
    assert len(stops) >= 10
    # the boats did report stopping points off their targets (the case under test)
    off = 0
    for r in (0, 1):
        sent = {placed(d) for d in targets_to(boats, r)}
        told = [
            d for d in events(boats, r, "report") if d["message"] == "POSITION_TARGET_GLOBAL_INT"
        ]
        off += sum((d["lat_int"], d["lon_int"]) not in sent for d in told)
    assert off >= 5


def test_kill_9_while_every_boat_is_in_manual_loses_no_reading(
    tmp_path, model_dir, model, session_dir
):
    """No boat is commanded, so no decision commits anything: the journal holds what
    came in, and both a resumed fly and session recover take it in."""
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--mode", "MANUAL", start=centre_start(model))
    journal = session_dir / "journal.csv"
    try:
        flight = Flying(session_dir, vehicles(port), *KEEP)
        wait_for(lambda: journal.exists() and len(journal.read_text().splitlines()) > 100, 60)
        kill = time.time()
        flight.stop(signal.SIGKILL)
        kept = journal.read_text().splitlines()[1:]
        assert open_session(session_dir)[0].n_readings == 0  # nothing was committed
        assert main(["session", "recover", str(session_dir)]) == 0
    finally:
        boats.stop()
    log = log_of(session_dir)
    rows = {tuple(float(v) for v in line.split(",")) for line in kept}
    logged = {tuple(r) for r in log[["robot", "time", "lat", "lon", "value"]].to_numpy()}
    assert rows <= logged and len(rows) >= 100
    assert journal.read_text().splitlines() == ["robot,time,lat,lon,value"]  # taken in
    assert_sent_are_logged(boats, session_dir, [kill])  # what the boats sent, too


#: How long before a kill a reading the boats sent must be in the session: its way to
#: fly (loopback), the next fix that places it (5 Hz simulated, 10 ms of wall time at
#: ×20) and fly's loop pass, with room for a loaded machine (issue 34).
KILL_MARGIN_S = 0.5
#: The boats' speed-up (tests/live/conftest.py, FAST).
SPEEDUP = float(FAST[FAST.index("--speedup") + 1])


def assert_sent_are_logged(boats: Boats, session_dir, kills: list[float]) -> None:
    """Every reading the boats' record says went out more than :data:`KILL_MARGIN_S`
    before each kill (wall clock), from that flight's first placed reading of the boat
    on (the flight between the kill before and this one), is in the session's log."""
    log = log_of(session_dir)
    times: dict[tuple[int, float], list[float]] = {}
    for r, t, v in log[["robot", "time", "value"]].to_numpy():
        times.setdefault((int(r), float(v)), []).append(float(t))

    def logged(d: dict) -> bool:
        # The boat's value, and its time (the boats' UTC, to the millisecond fly reads):
        # a boat holding still sends one value again and again.
        return any(abs(t - d["utc"]) < 0.005 for t in times.get((d["robot"], d["value"]), ()))

    sent = [d for d in boats.lines() if d.get("event") == "reading" and not d["lost"]]
    starts = [0.0, *kills[:-1]]
    for k, (start, kill) in enumerate(zip(starts, kills, strict=True)):
        for robot in (0, 1):
            mine = [
                d for d in sent if d["robot"] == robot and start < d["wall"] <= kill - KILL_MARGIN_S
            ]
            # A reading older than the boat's first fix fly heard cannot be placed
            # (aslap.live.track): the count starts at the flight's first placed one.
            heard = [d["wall"] for d in mine if logged(d)]
            assert heard, f"flight {k} placed no reading of robot {robot}"
            due = [d for d in mine if d["wall"] >= min(heard)]
            missing = [d for d in due if not logged(d)]
            gaps = [(round(d["wall"] - kill, 3), d["sim_time"]) for d in missing]
            assert len(due) >= 20 and not missing, (k, robot, len(due), len(missing), gaps[:8])


def keeping_up(boats: Boats, journal) -> bool:
    """Whether the journal's newest reading was taken within :data:`KILL_MARGIN_S` (wall
    seconds; × the boats' speed-up on their clock) of the newest the boats sent."""
    sent = [d["utc"] for d in boats.lines() if d.get("event") == "reading" and not d["lost"]]
    text = journal.read_text() if journal.exists() else ""
    rows = text[: text.rfind("\n") + 1].splitlines()[1:]  # whole lines only
    times = [float(r.split(",")[1]) for r in rows]
    return bool(sent and times) and max(times) >= max(sent) - KILL_MARGIN_S * SPEEDUP


def test_kill_9_at_random_moments_loses_no_reading_the_boats_sent(
    tmp_path, model_dir, model, session_dir
):
    """Boats commanded, readings at 100 a second (5 Hz simulated × 20, two boats): fly
    killed with SIGKILL at three random moments (seeded), each followed by ``session
    recover``. Every reading the boats' own record says went out more than
    :data:`KILL_MARGIN_S` before a kill, from that flight's first placed reading of the
    boat on, is in the session's log: judged against what the boats sent, not against
    the journal."""
    rng = np.random.default_rng(3400)
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--rate", "5", start=centre_start(model))
    journal = session_dir / "journal.csv"
    kills = []
    try:
        for _ in range(3):
            rows = len(journal.read_text().splitlines()) if journal.exists() else 0
            flight = Flying(session_dir, vehicles(port), *KEEP)
            wait_for(
                lambda r=rows: journal.exists() and len(journal.read_text().splitlines()) > r + 5,
                60,
            )
            # The claim is for a fly that keeps up with its socket (what the kernel holds
            # unread dies with the process): its journal within KILL_MARGIN_S of the boats.
            wait_for(lambda: keeping_up(boats, journal), 60)
            time.sleep(rng.uniform(1.0, 3.0))
            kills.append(time.time())
            assert flight.stop(signal.SIGKILL) == -signal.SIGKILL
            assert main(["session", "recover", str(session_dir)]) == 0
    finally:
        boats.stop()
    assert_sent_are_logged(boats, session_dir, kills)


def test_a_boat_that_ignores_aslap_and_a_sensor_that_stops_are_said(
    tmp_path, model_dir, model, session_dir
):
    """SYSID_ENFORCE 1: robot 0 takes commands from the GCS (255) only, so it never
    closes on its target; robot 1's sensor stops: each gets a warning line."""
    port = free_ports(2)
    boats = Boats(
        tmp_path,
        model_dir,
        port,
        "--param",
        "SYSID_ENFORCE=1",
        "--sensor-stop",
        "1:30:500",
        start=centre_start(model),
    )
    flight = fly_until(
        session_dir,
        port,
        boats,
        lambda f: f.said("not closing on its target") and f.said("no reading for"),
    )
    closing = [line for line in flight.lines if "not closing" in line]
    assert closing[0].startswith("warning: robot 0") and "SYSID_ENFORCE" in closing[0]
    silent = [line for line in flight.lines if "no reading for" in line]
    assert silent[0].startswith("warning: robot 1")
    assert (session_dir / "fly.log").read_text().count("not closing on its target") >= 1


@pytest.mark.parametrize("how", ["steps", "ctrl-c", "kill-9"])
def test_the_crews_fence_is_put_back(tmp_path, model_dir, model, session_dir, how):
    """The boats' own fence (a circle of the crew's) is downloaded before aslap uploads
    the area, and put back with FENCE_ENABLE at the end of the flight: after --steps,
    after Ctrl-C, and by --restore-fence after kill -9."""
    lat, lon = centre_start(model)
    port = free_ports(2)
    boats = Boats(
        tmp_path,
        model_dir,
        port,
        "--param",
        "FENCE_RADIUS=5000",
        "--crew-fence-circle",
        f"{lat},{lon},900",
        start=(lat, lon),
    )
    try:
        if how == "steps":
            res = fly(session_dir, vehicles(port), "--steps", "2")
            assert res.returncode == 0, res.stdout + res.stderr
            out = res.stdout
        else:
            flight = Flying(session_dir, vehicles(port))
            flight.wait_said("geofence uploaded")
            flight.wait_said("step 1:")
            code = flight.stop(signal.SIGINT if how == "ctrl-c" else signal.SIGKILL)
            out = flight.out
            if how == "kill-9":
                assert (session_dir / "fence-backup" / "robot-0.json").exists()
                res = fly(session_dir, vehicles(port), "--restore-fence")
                assert res.returncode == 0, res.stdout + res.stderr
                out = res.stdout
            else:
                assert code == 0, out
    finally:
        boats.stop()
    for r in (0, 1):
        fences = events(boats, r, "fence")
        assert len(fences) == 2  # the area, then the crew's own again
        assert fences[0]["polygons"] and not fences[0]["circles"]
        crew = [[degrees_e7(lat) / 1e7, degrees_e7(lon) / 1e7, 900.0, True]]
        assert fences[-1]["circles"] == crew and not fences[-1]["polygons"]
        assert f"robot {r} (udpin:127.0.0.1:{port + r}): the crew's fence put back" in out
    assert not (session_dir / "fence-backup").exists()


def test_rovers_default_circle_fence_with_a_small_radius_is_refused(
    tmp_path, model_dir, model, session_dir
):
    """FENCE_TYPE 6 (circle + polygon) with FENCE_RADIUS 30 m round home: enabling it
    would send a boat out of the circle to RTL: refused before anything is uploaded."""
    port = free_ports(2)
    boats = Boats(
        tmp_path, model_dir, port, "--param", "FENCE_RADIUS=30", start=centre_start(model)
    )
    try:
        v = vehicles(port)
        message = refused(session_dir, ["--vehicle", v[0], "--vehicle", v[1]])
    finally:
        boats.stop()
    assert "FENCE_RADIUS 30 m" in message and "RTL" in message
    assert "--fence-policy keep" in message
    assert not [d for d in boats.lines() if d.get("type") == "MISSION_COUNT"]


def test_check_says_whether_a_flight_would_work_and_changes_nothing(
    tmp_path, model_dir, model, session_dir
):
    """--check reads and says, per boat, the link, arming and mode, the fix, home, the
    GCS and fence parameters, the readings and the clock; exit 0 for boats a flight
    would work with, 2 with a problem line per reason (here SYSID_ENFORCE 1 shutting
    aslap out, so that not even its parameters can be read); nothing sent but
    parameter reads and HOME_POSITION requests, nothing written."""
    port = free_ports(2)
    good = Boats(tmp_path, model_dir, port, start=centre_start(model))
    try:
        res = fly(session_dir, vehicles(port), "--check", timeout=60)
    finally:
        good.stop()
    assert res.returncode == 0, res.stdout + res.stderr
    out = res.stdout
    for r in (0, 1):
        label = f"robot {r} (udpin:127.0.0.1:{port + r})"
        assert f"{label}: link 127.0.0.1:" in out and f"system {r + 1} component 1" in out
        assert f"{label}: armed, GUIDED" in out and f"{label}: GPS fix type 3, 12 satellites" in out
        gcs = "GCS parameters (names before ArduPilot 4.7): SYSID_MYGCS 255, SYSID_ENFORCE 0"
        assert f"{label}: {gcs}" in out
        assert f"{label}: FENCE_ENABLE 0, FENCE_TYPE 6, FENCE_ACTION 1, FENCE_RADIUS 1000" in out
        assert f"{label}: readings flowing" in out and "s from this computer's" in out
    assert "check: a flight would work" in out and "problem:" not in out
    sent = {d["type"] for d in good.lines() if "type" in d}
    assert sent <= {"HEARTBEAT", "PARAM_REQUEST_READ", "COMMAND_LONG"}, sent
    commands = {d["fields"]["command"] for d in good.lines() if d.get("type") == "COMMAND_LONG"}
    assert commands <= {mavlink.MAV_CMD_REQUEST_MESSAGE}
    assert not (session_dir / "fly.log").exists() and not (session_dir / "journal.csv").exists()
    port = free_ports(2)
    bad = Boats(tmp_path, model_dir, port, "--param", "SYSID_ENFORCE=1", start=centre_start(model))
    try:
        res = fly(session_dir, vehicles(port), "--check", timeout=60)
    finally:
        bad.stop()
    assert res.returncode == 2
    problems = [line for line in res.stdout.splitlines() if line.startswith("problem:")]
    # The boat ignores system 250 altogether: not even its parameters can be read.
    for r in (0, 1):
        assert any(f"robot {r}" in p and "SYSID_ENFORCE 1" in p for p in problems), res.stdout
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --check: a flight would not work")


def test_check_reads_ardupilot_47s_names_and_warns_when_aslap_counts_as_the_gcs(
    tmp_path, model_dir, model, session_dir
):
    """Boats of ArduPilot 4.7's parameter names: --check says the names the boat has;
    a GCS range MAV_GCS_SYSID..MAV_GCS_SYSID_HI that includes aslap's system 250 is a
    warning (exit 0); MAV_OPTIONS bit 0 with the GCS 255 only shuts aslap out (exit 2)."""
    port = free_ports(2)
    names = ("--param-names", "4.7")
    wide = ("--param", "MAV_GCS_SYSID=200", "--param", "MAV_GCS_SYSID_HI=255")
    boats = Boats(tmp_path, model_dir, port, *names, *wide, start=centre_start(model))
    try:
        res = fly(session_dir, vehicles(port), "--check", timeout=60)
    finally:
        boats.stop()
    assert res.returncode == 0, res.stdout + res.stderr
    for r in (0, 1):
        label = f"robot {r} (udpin:127.0.0.1:{port + r})"
        gcs = "GCS parameters (ArduPilot 4.7+ names): MAV_GCS_SYSID 200, MAV_GCS_SYSID_HI 255"
        assert f"{label}: {gcs}, MAV_OPTIONS 0" in res.stdout, res.stdout
        warning = f"warning: {label}: MAV_GCS_SYSID..MAV_GCS_SYSID_HI 200..255 includes aslap's"
        assert warning in res.stdout
    port = free_ports(2)
    shut = Boats(
        tmp_path, model_dir, port, *names, "--param", "MAV_OPTIONS=1", start=centre_start(model)
    )
    try:
        res = fly(session_dir, vehicles(port), "--check", timeout=60)
    finally:
        shut.stop()
    assert res.returncode == 2, res.stdout + res.stderr
    problems = [line for line in res.stdout.splitlines() if line.startswith("problem:")]
    for r in (0, 1):
        assert any(
            f"robot {r}" in p and "answered none" in p and "MAV_OPTIONS" in p for p in problems
        )
