"""The rehearsal boats (``aslap boats``) against numbers worked out by hand: arrival after
d/v simulated seconds, the streams' rates, the readings' mean and sd, the fence held its
margin inside the edge; stepped by a fake clock through a byte buffer, and once over
loopback UDP."""

from __future__ import annotations

import contextlib
import io
import json
import math
import time
from collections import Counter

import numpy as np
import pytest

from aslap.cli import main
from aslap.errors import InputError
from aslap.live.link import (
    ARMED,
    CUSTOM,
    POSITION_ONLY,
    drain,
    fence_items,
    mavlink,
    open_link,
    parse_connection,
    position_target,
    waypoint_items,
)
from aslap.live.protocol import Upload
from aslap.rehearsal.boats import (
    BoatsConfig,
    build_boats,
    open_fleet,
    parse_mode_switch,
    parse_outage,
    parse_reboot,
)
from aslap.rehearsal.streams import STREAMS
from tests.field.conftest import centre_start
from tests.live.conftest import free_ports

TICK = 0.01  # simulated seconds per step


class Wire:
    """Bytes a MAVLink encoder writes; :meth:`take` decodes what came since last time."""

    def __init__(self):
        self.data = bytearray()
        self.parser = mavlink.MAVLink(None)

    def write(self, buf):
        self.data += buf

    def take(self) -> list:
        msgs = self.parser.parse_buffer(bytes(self.data)) or []
        self.data.clear()
        return msgs


class Ground:
    """The ground side in process: encodes as system 250 and decodes what the boat sent."""

    def __init__(self, boat, wire: Wire):
        self.boat, self.wire, self.out = boat, wire, Wire()
        self.mav = mavlink.MAVLink(self.out, srcSystem=250, srcComponent=191)
        self.heard: list = []  # (sim time, message) from the boat

    def deliver(self, now: float) -> None:
        """Everything the ground wrote, to the boat; everything the boat wrote, heard."""
        for msg in self.out.take():
            self.boat.handle(msg, now)
        self.heard += [(now, m) for m in self.wire.take()]

    def run(self, t0: float, t1: float, upload=None) -> float:
        """Step the boat from t0 to t1 (simulated seconds), feeding ``upload`` as it goes."""
        n = int(round((t1 - t0) / TICK))
        for i in range(n + 1):
            now = round(t0 + i * TICK, 9)
            seen = len(self.heard)
            self.deliver(now)
            self.boat.step(now)
            self.deliver(now)
            if upload is not None:
                for _, m in self.heard[seen:]:
                    upload.on_message(m, now)
                upload.tick(now)
        return t1

    def of(self, kind: str, t0=-math.inf, t1=math.inf) -> list:
        return [m for t, m in self.heard if m.get_type() == kind and t0 <= t < t1]


def fleet_of(model, team="z1:1", starts=None, truth=None, **config):
    """Boats on byte buffers, each with its in-process ground, and the log they keep."""
    events: list = []
    starts = starts or [centre_start(model)]
    n = sum(int(p.split(":")[1]) for p in team.split(","))
    wires = [Wire() for _ in range(n)]
    boats = build_boats(
        model, team, starts, BoatsConfig(**config), wires, truth=truth, unix_start=1.7e9,
        log=events.append,
    )  # fmt: skip
    return boats, [Ground(b, w) for b, w in zip(boats, wires, strict=True)], events


def target(ground: Ground, lat, lon, mask=POSITION_ONLY, frame=None, system=1):
    ground.mav.set_position_target_global_int_send(
        0, system, 1, frame or mavlink.MAV_FRAME_GLOBAL_INT, mask,
        round(lat * 1e7), round(lon * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def command(ground: Ground, cmd: int, *params: float) -> None:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    ground.mav.command_long_send(1, 1, cmd, 0, *p)


def acks(ground: Ground) -> list[tuple[int, int]]:
    return [(m.command, m.result) for m in ground.of("COMMAND_ACK")]


#: Events that come with every message of a kind, left out by :func:`kinds`.
ROUTINE = ("reading", "report")


def kinds(events: list[dict]) -> list[str]:
    """The events logged, readings and the reports of what went out left out."""
    return [e["event"] for e in events if e.get("event", "reading") not in ROUTINE]


# ---------------------------------------------------------------------- motion
@pytest.mark.parametrize("speed,radius,d", [(1.5, 2.0, 60.0), (3.0, 0.5, 45.0)])
def test_a_boat_reaches_a_target_d_metres_away_after_d_over_v(model, speed, radius, d):
    """At ``speed`` v until it can just stop at the target (ATC_ACCEL_MAX a = 1 m/s²:
    from d_s = v² / 2a out), then no faster than √(2 a x) at x metres: so within
    WP_RADIUS r after (d − max(d_s, r)) / v + (v − √(2 a r)) / a where d_s > r.
    MISSION_ITEM_REACHED once, then the boat loiters at its stopping point, 0.5 u² / a
    on from where it was at its speed u then, and reports that point as its target
    (ModeGuided::update → start_loiter → ModeLoiter::_enter)."""
    a = 1.0
    (boat,), (g,), events = fleet_of(model, speed=speed, wp_radius=radius)
    lat, lon = boat.to_latlon(0.0, d)  # d metres north
    target(g, lat, lon)
    t, y_reached = 0.0, None
    while t < 2 * d / speed:
        g.run(t, t)
        t = round(t + TICK, 9)
        if y_reached is None and g.of("MISSION_ITEM_REACHED"):
            y_reached = boat.y
    reached = g.of("MISSION_ITEM_REACHED")
    assert [m.seq for m in reached] == [0]  # once, seq 0
    when = [t for t, m in g.heard if m.get_type() == "MISSION_ITEM_REACHED"][0]
    d_s = speed**2 / (2 * a)
    due = (d - max(d_s, radius)) / speed + max(speed - math.sqrt(2 * a * radius), 0.0) / a
    assert abs(when - due) <= 3 * TICK
    assert d - radius - 1e-9 <= y_reached <= d - radius + speed * TICK
    u = min(speed, math.sqrt(2 * a * (d - y_reached)))
    stop_lat, stop_lon = boat.to_latlon(0.0, y_reached + 0.5 * u**2 / a)
    fix = g.of("GLOBAL_POSITION_INT")[-1]
    assert abs(fix.lat - round(stop_lat * 1e7)) <= 1 and abs(fix.lon - round(stop_lon * 1e7)) <= 1
    told = g.of("POSITION_TARGET_GLOBAL_INT")[-1]
    assert abs(told.lat_int - round(stop_lat * 1e7)) <= 1 and told.lon_int == round(stop_lon * 1e7)
    assert kinds(events) == ["target", "reached"]


@pytest.mark.parametrize(
    "case",
    ["hold", "acceleration", "position ignored", "local frame", "other boat", "disarmed"],
)
def test_a_target_is_dropped_silently_unless_guided_global_and_position_only(model, case):
    mode = "HOLD" if case == "hold" else "GUIDED"
    (boat,), (g,), _ = fleet_of(model, mode=mode, armed=case != "disarmed")
    lat, lon = boat.to_latlon(30.0, 0.0)
    mask = {"acceleration": POSITION_ONLY & ~0x1C0, "position ignored": POSITION_ONLY | 0b11}
    frame = mavlink.MAV_FRAME_LOCAL_NED if case == "local frame" else None
    target(g, lat, lon, mask.get(case, POSITION_ONLY), frame, 2 if case == "other boat" else 1)
    g.run(0.0, 30.0)
    assert (boat.x, boat.y) == (0.0, 0.0)
    assert not g.of("MISSION_ITEM_REACHED") and not g.of("COMMAND_ACK")
    assert (boat.target is not None) == (case == "disarmed")  # taken, but it does not move


def test_the_crew_taking_over_stops_the_boat_and_guided_again_waits_for_a_new_target(model):
    switches = (parse_mode_switch("0:5:MANUAL"), parse_mode_switch("0:10:guided"))
    (boat,), (g,), events = fleet_of(model, mode_switches=switches)
    target(g, *boat.to_latlon(0.0, 100.0))
    g.run(0.0, 20.0)
    assert boat.y == pytest.approx(5 * 1.5, abs=2 * 1.5 * TICK)  # moved 0..5 s only
    modes = [(e["mode"], e["reason"]) for e in events if e.get("event") == "mode"]
    assert modes == [("MANUAL", "switch"), ("GUIDED", "switch")]
    beats = {m.custom_mode for m in g.of("HEARTBEAT", 6, 9)}
    assert beats == {mavlink.ROVER_MODE_MANUAL}


def test_auto_flies_the_uploaded_mission_and_reports_its_seq(model):
    (boat,), (g,), _ = fleet_of(model)
    home, wp = boat.position, boat.to_latlon(20.0, 0.0)
    up = Upload(g.mav, 1, 1, waypoint_items(1, 1, home, wp), mavlink.MAV_MISSION_TYPE_MISSION)
    up.start(0.0)
    g.run(0.0, 1.0, up)
    assert up.done and up.error is None
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mavlink.ROVER_MODE_AUTO)
    g.run(1.0, 30.0)
    assert [m.seq for m in g.of("MISSION_ITEM_REACHED")] == [1]
    assert boat.x == pytest.approx(20.0, abs=0.02)


# ---------------------------------------------------------------------- commands, streams
def test_commands_are_answered_as_ardupilot_answers_them(model):
    (boat,), (g,), _ = fleet_of(model)
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mavlink.ROVER_MODE_HOLD)
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 99)  # no such Rover mode
    command(g, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    command(g, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 100_000)  # ATTITUDE: it can send it
    command(g, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 147, 100_000)  # BATTERY_STATUS: it cannot
    command(g, mavlink.MAV_CMD_NAV_TAKEOFF)
    command(g, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 3)  # no mission: not a valid index
    g.mav.set_mode_send(1, CUSTOM, mavlink.ROVER_MODE_MANUAL)
    g.run(0.0, 2.0)
    R = mavlink
    assert acks(g) == [
        (R.MAV_CMD_DO_SET_MODE, R.MAV_RESULT_ACCEPTED),
        (R.MAV_CMD_DO_SET_MODE, R.MAV_RESULT_FAILED),
        (R.MAV_CMD_COMPONENT_ARM_DISARM, R.MAV_RESULT_ACCEPTED),
        (R.MAV_CMD_SET_MESSAGE_INTERVAL, R.MAV_RESULT_ACCEPTED),
        (R.MAV_CMD_SET_MESSAGE_INTERVAL, R.MAV_RESULT_FAILED),
        (R.MAV_CMD_NAV_TAKEOFF, R.MAV_RESULT_UNSUPPORTED),
        (R.MAV_CMD_DO_SET_MISSION_CURRENT, R.MAV_RESULT_DENIED),
        (R.MAVLINK_MSG_ID_SET_MODE, R.MAV_RESULT_ACCEPTED),
    ]
    assert all(m.target_system == 250 and m.target_component == 191 for m in g.of("COMMAND_ACK"))
    beat = g.of("HEARTBEAT", 1.0)[-1]
    assert beat.custom_mode == mavlink.ROVER_MODE_MANUAL and not beat.base_mode & ARMED
    assert beat.type == mavlink.MAV_TYPE_SURFACE_BOAT and beat.base_mode & CUSTOM
    assert beat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert abs(len(g.of("ATTITUDE", 0.5, 1.5)) - 10) <= 1  # 10 Hz once asked for


def test_set_message_interval_sets_the_position_rate_asked_for(model):
    (boat,), (g,), _ = fleet_of(model)
    command(g, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 200_000)  # 5 Hz
    g.run(0.0, 20.0)
    command(g, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, -1)  # off
    g.run(20.0, 30.0)
    command(g, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 0)  # the default, 1 Hz
    g.run(30.0, 50.0)
    assert abs(len(g.of("GLOBAL_POSITION_INT", 0.5, 19.5)) - 19 * 5) <= 1
    assert len(g.of("GLOBAL_POSITION_INT", 20.5, 30.0)) == 0
    assert abs(len(g.of("GLOBAL_POSITION_INT", 30.5, 49.5)) - 19) <= 1
    assert abs(len(g.of("SYSTEM_TIME", 0.5, 49.5)) - 49) <= 1  # 1 Hz throughout
    assert all(r == mavlink.MAV_RESULT_ACCEPTED for _, r in acks(g))
    st = g.of("SYSTEM_TIME")[-1]
    assert st.time_boot_ms == 50_000
    assert abs(st.time_unix_usec - (1.7e15 + st.time_boot_ms * 1e3)) < 1e3


def test_loss_and_outages_silence_the_boat(model):
    outage = (parse_outage("0:10:5"),)
    (boat,), (g,), events = fleet_of(model, loss=0.5, outages=outage, seed=3)
    g.run(0.0, 400.0)
    beats = g.of("HEARTBEAT")
    assert 0.4 * 395 < len(beats) < 0.6 * 395  # about half of one a second, less 5 s
    assert not g.of("HEARTBEAT", 10.0, 15.0) and not g.of("NAMED_VALUE_FLOAT", 10.0, 15.0)
    readings = [e for e in events if e.get("event") == "reading"]
    assert len(readings) == 401  # one a second, whatever the radio does
    went = [(e["sim_time"], e["value"]) for e in readings if not e["lost"]]
    assert went == [(t, m.value) for t, m in g.heard if m.get_type() == "NAMED_VALUE_FLOAT"]


# ---------------------------------------------------------------------- readings
def test_readings_have_the_truths_mean_and_the_sensors_sd(model):
    w = model.world
    shifted = w.truth + 0.05
    for truth, k, team in [(None, 0, "z1:1"), (shifted, 1, "z2:1")]:
        _, (g,), _ = fleet_of(model, team=team, truth=truth, rate=10.0)
        g.run(0.0, 40.0)
        values = np.array([m.value for m in g.of("NAMED_VALUE_FLOAT")])
        assert {m.name for m in g.of("NAMED_VALUE_FLOAT")} == {w.observables[k]}
        cell = model.cells_of(*[[v] for v in centre_start(model)])[0][0]
        z = (w.truth if truth is None else truth)[cell, k]
        scaler = w.scalers[w.observables[k]]
        sd = math.sqrt(w.spatial[k].noise) * scaler.span
        assert len(values) >= 400
        assert abs(values.mean() - scaler.inverse(z)) < 4 * sd / math.sqrt(len(values))
        assert 0.85 < values.std(ddof=1) / sd < 1.15


def test_no_reading_outside_the_area(model):
    lat, lon = centre_start(model)
    (boat,), (g,), _ = fleet_of(model, starts=[(lat + 0.1, lon)])
    g.run(0.0, 10.0)
    assert not g.of("NAMED_VALUE_FLOAT") and len(g.of("GLOBAL_POSITION_INT")) >= 10


# ---------------------------------------------------------------------- fences
def square(boat, half: float) -> list[dict]:
    corners = [(-half, -half), (half, -half), (half, half), (-half, half)]
    return [{"inclusion": True, "polygon": [list(boat.to_latlon(x, y)) for x, y in corners]}]


def test_a_fence_too_big_for_the_storage_is_refused_and_a_bad_one_too(model):
    (boat,), (g,), events = fleet_of(model, fence_capacity=4)
    fence = square(boat, 50.0)
    five = fence_items(1, 1, [{"inclusion": True, "polygon": fence[0]["polygon"] + [[0, 0]]}])
    bad = fence_items(1, 1, fence)
    bad[0].param1 = bad[1].param1 = bad[2].param1 = bad[3].param1 = 2.0
    results = []
    for t, items in enumerate((five, bad, fence_items(1, 1, fence))):
        up = Upload(g.mav, 1, 1, items, mavlink.MAV_MISSION_TYPE_FENCE)
        up.start(2.0 * t)
        g.run(2.0 * t, 2.0 * t + 2.0, up)
        results.append(up.error)
    assert results == [
        "refused it (MAV_MISSION_NO_SPACE)",
        "refused it (MAV_MISSION_INVALID_PARAM1)",
        None,
    ]
    assert kinds(events) == ["fence-refused"] * 2 + ["fence"]


def test_a_fence_uploaded_over_udp_arrives_intact_and_holds_the_boat_its_margin_inside(model):
    port = free_ports(1)
    ground = open_link(parse_connection(f"udpin:127.0.0.1:{port}"), 250, 191)
    events: list = []
    fleet = open_fleet(
        model, "z1:1", [centre_start(model)], BoatsConfig(port=port, speedup=20), log=events.append
    )
    boat = fleet.boats[0]
    fence = square(boat, 50.0)
    up = Upload(ground.mav, 1, 1, fence_items(1, 1, fence), mavlink.MAV_MISSION_TYPE_FENCE)
    try:
        deadline, started = time.monotonic() + 10, False
        while not up.done and time.monotonic() < deadline:
            fleet.tick()
            for msg in drain(ground):
                if msg.get_type() == "HEARTBEAT" and not started:
                    up.start(time.monotonic())  # a udpin link answers whom it has heard
                    started = True
                up.on_message(msg, time.monotonic())
            up.tick(time.monotonic())
            time.sleep(0.002)
        assert up.done and up.error is None
        got = boat.fencing.fence.polygons
        assert [inc for inc, _ in got] == [True]
        assert np.allclose(got[0][1], fence[0]["polygon"], atol=1.5e-7)
        ground.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_FENCE_ENABLE, 0, 1, 0, 0, 0, 0, 0, 0)
        position_target(ground.mav, 1, 1, *boat.to_latlon(200.0, 0.0), 0)  # 200 m east: outside
        t_end = fleet.sim_time() + 60.0  # 50 m at 1.5 m/s is 33 s
        while fleet.sim_time() < t_end:
            fleet.tick()
            drain(ground)
            time.sleep(0.002)
    finally:
        fleet.close()
        ground.close()
    # AC_Avoid stops it FENCE_MARGIN (2 m) short of the edge (fencing.py)
    assert boat.x == pytest.approx(48.0, abs=0.05) and boat.y == pytest.approx(0.0, abs=0.05)
    assert boat.fencing.fence.region(boat.to_xy, union=False).allows(boat.x, boat.y)
    assert kinds(events) == ["fence", "fence-enabled", "target"]  # and never reached
    fence_event = [e for e in events if e.get("event") == "fence"][0]
    assert np.allclose(fence_event["polygons"][0], fence[0]["polygon"], atol=1.5e-7)
    kept = Counter(e["type"] for e in events if "type" in e)
    assert kept["MISSION_COUNT"] >= 1 and kept["MISSION_ITEM_INT"] >= 4
    json.dumps(events)  # the record is JSON


# ---------------------------------------------------------------------- the command
def run(args: list[str]) -> tuple[int, list[str], list[str]]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(args)
    return code, out.getvalue().splitlines(), err.getvalue().splitlines()


@pytest.mark.parametrize(
    "extra,named",
    [
        (["--outage", "2:0:10"], "--outage"),
        (["--mode-switch", "0:5:FLY"], "--mode-switch"),
        (["--loss", "1"], "--loss"),
        (["--start", "45.6"], "--start"),
        (["--mode", "TAKEOFF"], "--mode"),
        (["--speedup", "0"], "--speedup"),
        (["--gps-loss", "2:0:10"], "--gps-loss"),
        (["--gps-loss", "0:10"], "--gps-loss"),
        (["--fix-after", "-1"], "--fix-after"),
        (["--sensor-stop", "0:soon:5"], "--sensor-stop"),
        (["--value-component", "1"], "--value-component"),
        (["--crew-goto", "0:5:95,6"], "--crew-goto"),
        (["--crew-goto", "0:5:45.5"], "--crew-goto"),
        (["--crew-goto", "3:5:45.5,6.5"], "--crew-goto"),
        (["--param", "NO_SUCH=1"], "--param"),
        (["--crew-fence-circle", "45.5,-73.6"], "--crew-fence-circle"),
        (["--crew-fence-circle", "45.5,-73.6,0"], "--crew-fence-circle"),
        (["--signing-key", "/no/such/key"], "--signing-key"),
        (["--signing-passphrase-file", "/no/such/file"], "--signing-passphrase-file"),
    ],
)
def test_bad_input_is_one_error_line_and_exit_2(model_dir, model, extra, named):
    lat, lon = centre_start(model)
    base = ["boats", "--model", str(model_dir), "--team", "z1:1,z2:1"]
    starts = [] if "--start" in extra else ["--start", f"{lat},{lon}"]
    code, _, err = run([*base, *starts, *extra, "--duration", "0"])
    assert code == 2 and len(err) == 1 and err[0].startswith("error:") and named in err[0], err


def test_the_command_runs_for_its_duration_and_records(model_dir, model, tmp_path):
    lat, lon = centre_start(model)
    record = tmp_path / "boats.jsonl"
    args = ["boats", "--model", str(model_dir), "--team", "z1:1,z2:1", "--start", f"{lat},{lon}"]
    args += ["--port", str(free_ports(1)), "--speedup", "20", "--duration", "3", "--record"]
    args += [str(record), "--mode-switch", "1:1:HOLD"]
    started = time.time()
    code, out, err = run(args)
    assert code == 0, err
    assert out[0].startswith("boats: robot 0 (z1) sysid 1 → udpout:127.0.0.1:")
    assert out[1].startswith("boats: robot 1 (z2) sysid 2 → ")
    assert any("robot 1: mode HOLD" in line for line in out)
    lines = [json.loads(t) for t in record.read_text().splitlines()]
    (mode,) = [d for d in lines if d.get("event", "reading") not in ROUTINE]
    assert mode == {"wall": mode["wall"], "robot": 1, "sim_time": mode["sim_time"],
                    "event": "mode", "mode": "HOLD", "reason": "switch"}  # fmt: skip
    # the wall clock at the record: inside the run, in order
    walls = [d["wall"] for d in lines]
    assert walls == sorted(walls) and started <= walls[0] and walls[-1] <= time.time()
    assert 1.0 <= mode["sim_time"] < 2.0  # stepped every 10 ms wall at most: 0.2 s
    assert {d["robot"] for d in lines if d.get("event") == "reading"} == {0, 1}


def test_options_are_checked_where_they_are_parsed():
    with pytest.raises(InputError, match="--outage"):
        parse_outage("0:10")
    with pytest.raises(InputError, match="--loss"):
        BoatsConfig(loss=-0.1)
    assert parse_mode_switch("1:20:manual").mode == "MANUAL"


def test_a_reboot_is_silence_then_a_new_boot_with_the_default_streams(model):
    """--reboot 0:5:2: nothing heard from 5 s to 7 s; then time_boot_ms counts from the
    reboot, every interval set before is forgotten (the defaults again), the boat is in
    its spec's mode, and what it stored (its parameters) stays."""
    (boat,), (g,), events = fleet_of(
        model, reboots=(parse_reboot("0:5:2"),), params=(("FENCE_RADIUS", 77.0),)
    )
    command(g, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 200_000)
    g.run(0.0, 4.0)
    assert boat.intervals[33] == 0.2
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mavlink.ROVER_MODE_HOLD)
    g.run(4.0, 9.0)
    heard = [t for t, _ in g.heard]
    assert not [t for t in heard if 5.0 <= t < 7.0] and [t for t in heard if t >= 7.0]
    fixes = [(t, m) for t, m in g.heard if m.get_type() == "GLOBAL_POSITION_INT" and t >= 7.0]
    assert all(abs(m.time_boot_ms - (t - 7.0) * 1000) <= 1 for t, m in fixes)
    assert boat.intervals == dict(STREAMS) and boat.mode == mavlink.ROVER_MODE_GUIDED
    assert boat.params["FENCE_RADIUS"] == 77.0 and "reboot" in kinds(events)
