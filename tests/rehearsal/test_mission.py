"""The rehearsal boats' missions against ArduPilot's AP_Mission and Rover's mode AUTO, one
test per behaviour as ``Tools/autotest/rover.py`` names them, through the real protocol
with the fake clock of :mod:`tests.rehearsal.test_boats`."""

from __future__ import annotations

import pytest

from aslap.live.link import CUSTOM, mavlink, waypoint_items
from aslap.live.protocol import Upload
from tests.rehearsal.test_boats import TICK, acks, command, fleet_of, kinds, target

R = mavlink
AUTO, HOLD = mavlink.ROVER_MODE_AUTO, mavlink.ROVER_MODE_HOLD
ACTIVE, COMPLETE, NOT_STARTED = (
    R.MISSION_STATE_ACTIVE,
    R.MISSION_STATE_COMPLETE,
    R.MISSION_STATE_NOT_STARTED,
)


def upload(g, boat, t: float, *places, loiter_last: bool = False) -> float:
    """Upload home then ``places`` (local metres) from ``t``; the time it is done."""
    home = boat.to_latlon(0.0, 0.0)
    items = waypoint_items(1, 1, home, *(boat.to_latlon(*p) for p in places))
    if loiter_last:
        items[-1].command = R.MAV_CMD_NAV_LOITER_UNLIM
    up = Upload(g.mav, 1, 1, items, R.MAV_MISSION_TYPE_MISSION)
    up.start(t)
    g.run(t, t + 1.0, up)
    assert up.done and up.error is None
    return t + 1.0


def mode(g, number: int) -> None:
    command(g, R.MAV_CMD_DO_SET_MODE, CUSTOM, number)


def reached(g) -> list[tuple[float, int]]:
    return [(t, m.seq) for t, m in g.heard if m.get_type() == "MISSION_ITEM_REACHED"]


def current(g, t0, t1) -> set[tuple[int, int, int]]:
    return {(m.seq, m.total, m.mission_state) for m in g.of("MISSION_CURRENT", t0, t1)}


def at(boat, x: float, y: float) -> bool:
    return boat.x == pytest.approx(x, abs=0.02) and boat.y == pytest.approx(y, abs=0.02)


def test_mission_done_hold_stays_in_auto_and_set_current_waits_for_auto(model):
    """A finished mission (MIS_DONE_BEHAVE 0) holds in AUTO; set_current_cmd only loads."""
    (boat,), (g,), events = fleet_of(model)
    t = upload(g, boat, 0.0, (20.0, 0.0))
    mode(g, AUTO)
    g.run(t, 30.0)
    assert [s for _, s in reached(g)] == [1]
    assert abs(reached(g)[0][0] - (t + 18.0 / 1.5)) <= 2 * TICK  # at WP_RADIUS, 12 s on
    assert at(boat, 20.0, 0.0) and boat.mode == AUTO
    assert current(g, 15.0, 30.0) == {(1, 1, COMPLETE)}
    t = upload(g, boat, 30.0, (0.0, 20.0))
    command(g, R.MAV_CMD_DO_SET_MISSION_CURRENT, 1, 0)
    g.run(t, 60.0)
    assert acks(g)[-1] == (R.MAV_CMD_DO_SET_MISSION_CURRENT, R.MAV_RESULT_ACCEPTED)
    assert at(boat, 20.0, 0.0) and len(reached(g)) == 1  # not a metre: STOPPED, not RUNNING
    assert current(g, 32.0, 60.0) == {(1, 1, NOT_STARTED)}
    assert {m.custom_mode for m in g.of("HEARTBEAT", 32.0, 60.0)} == {AUTO}
    mode(g, HOLD)
    g.run(60.0, 61.0)
    mode(g, AUTO)  # resume(): STOPPED → RUNNING at the loaded index 1
    g.run(61.0, 100.0)
    assert [s for _, s in reached(g)] == [1, 1] and at(boat, 0.0, 20.0)
    assert kinds(events).count("mission-complete") == 2


def test_set_current_with_reset_resumes_a_finished_mission_at_once(model):
    """DO_SET_MISSION_CURRENT with param2 1: reset, set_current_cmd, resume."""
    (boat,), (g,), _ = fleet_of(model)
    t = upload(g, boat, 0.0, (20.0, 0.0))
    mode(g, AUTO)
    g.run(t, 30.0)
    t = upload(g, boat, 30.0, (0.0, 20.0))
    command(g, R.MAV_CMD_DO_SET_MISSION_CURRENT, 1, 1)
    g.run(t, 60.0)
    (_, first), (when, second) = reached(g)
    assert (first, second) == (1, 1)
    assert abs(when - (t + (800**0.5 - 2.0) / 1.5)) <= 2 * TICK  # 28.3 m less WP_RADIUS
    assert at(boat, 0.0, 20.0) and boat.mode == AUTO


def test_loiter_unlimited_never_completes_and_set_current_flies_a_new_mission(model):
    """NAV_LOITER_UNLIM keeps the mission RUNNING; an upload there restarts nothing."""
    (boat,), (g,), events = fleet_of(model)
    t = upload(g, boat, 0.0, (20.0, 0.0), loiter_last=True)
    mode(g, AUTO)
    g.run(t, 30.0)
    assert not reached(g) and at(boat, 20.0, 0.0)  # verify_loiter_unlimited is never true
    assert current(g, 2.0, 30.0) == {(1, 1, ACTIVE)}
    loiter = g.of("POSITION_TARGET_GLOBAL_INT")[-1]
    item = waypoint_items(1, 1, boat.to_latlon(0, 0), boat.to_latlon(20.0, 0.0))[1]
    assert (loiter.lat_int, loiter.lon_int) == (item.x, item.y)
    t = upload(g, boat, 30.0, (0.0, 20.0), (-20.0, 20.0), loiter_last=True)
    g.run(t, 40.0)
    assert at(boat, 20.0, 0.0)  # loitering: the change detector restarts only in WP
    command(g, R.MAV_CMD_DO_SET_MISSION_CURRENT, 1, 0)  # RUNNING: started at once
    g.run(40.0, 90.0)
    (when, seq), *rest = reached(g)
    assert seq == 1 and not rest
    assert abs(when - (40.0 + (800**0.5 - 2.0) / 1.5)) <= 2 * TICK
    assert at(boat, -20.0, 20.0) and "mission-complete" not in kinds(events)


def test_upload_while_running_restarts_the_current_waypoint(model):
    """A changed mission while RUNNING in WP: restart_current_nav_cmd (mode_auto.cpp)."""
    (boat,), (g,), events = fleet_of(model)
    t = upload(g, boat, 0.0, (100.0, 0.0))
    mode(g, AUTO)
    g.run(t, 11.0)
    t = upload(g, boat, 11.0, (0.0, 100.0))
    x_then = boat.x
    g.run(t, 200.0)
    assert "mission-restarted" in kinds(events)
    assert x_then < 16.0 and at(boat, 0.0, 100.0) and [s for _, s in reached(g)] == [1]


def test_clear_all_is_refused_while_the_mission_runs(model):
    """MISSION_CLEAR_ALL: MAV_MISSION_ERROR while RUNNING (AP_Mission::clear)."""
    (boat,), (g,), events = fleet_of(model)
    t = upload(g, boat, 0.0, (100.0, 0.0))
    mode(g, AUTO)
    g.run(t, 5.0)
    g.mav.mission_clear_all_send(1, 1, R.MAV_MISSION_TYPE_MISSION)
    g.run(5.0, 6.0)
    mode(g, HOLD)  # ModeAuto::_exit stops the mission
    g.run(6.0, 7.0)
    g.mav.mission_clear_all_send(1, 1, R.MAV_MISSION_TYPE_MISSION)
    g.run(7.0, 8.0)
    mode(g, AUTO)
    g.run(8.0, 9.0)
    assert [m.type for m in g.of("MISSION_ACK", 5.0)] == [
        R.MAV_MISSION_ERROR,
        R.MAV_MISSION_ACCEPTED,
    ]
    assert "mission-clear-refused" in kinds(events)
    assert acks(g)[-1] == (R.MAV_CMD_DO_SET_MODE, R.MAV_RESULT_FAILED)  # no mission now


def test_mission_done_manual_switches_to_manual(model):
    """MIS_DONE_BEHAVE 3: ModeAuto::exit_mission sets MANUAL (reason MISSION_END)."""
    (boat,), (g,), events = fleet_of(model, params=(("MIS_DONE_BEHAVE", 3),))
    t = upload(g, boat, 0.0, (20.0, 0.0))
    mode(g, AUTO)
    g.run(t, 30.0)
    assert boat.mode == R.ROVER_MODE_MANUAL
    assert 18.0 <= boat.x <= 18.0 + 1.5 * TICK + 1e-9  # stopped where it was verified
    modes = [(e["mode"], e["reason"]) for e in events if e.get("event") == "mode"]
    assert modes == [("AUTO", "command"), ("MANUAL", "mission-end")]


def test_mission_done_loiter_loiters_at_the_last_waypoint(model):
    """MIS_DONE_BEHAVE 1: start_loiter; the loiter point is the target reported."""
    (boat,), (g,), _ = fleet_of(model, params=(("MIS_DONE_BEHAVE", 1),))
    t = upload(g, boat, 0.0, (20.0, 0.0))
    mode(g, AUTO)
    g.run(t, 30.0)
    item = waypoint_items(1, 1, boat.to_latlon(0, 0), boat.to_latlon(20.0, 0.0))[1]
    targets = {(m.lat_int, m.lon_int) for m in g.of("POSITION_TARGET_GLOBAL_INT", 15.0)}
    assert targets == {(item.x, item.y)} and boat.mode == AUTO and at(boat, 20.0, 0.0)


def test_leaving_auto_stops_the_mission_and_auto_resumes_at_its_index(model):
    """ModeAuto::_exit → stop(); _enter → start_or_resume() → resume() (MIS_RESTART 0)."""
    (boat,), (g,), _ = fleet_of(model)
    t = upload(g, boat, 0.0, (20.0, 0.0), (20.0, 20.0))
    mode(g, AUTO)
    g.run(t, 20.0)
    mode(g, HOLD)
    g.run(20.0, 30.0)
    y_held = boat.y
    assert current(g, 21.0, 30.0) == {(2, 2, NOT_STARTED)}
    mode(g, AUTO)
    g.run(30.0, 60.0)
    assert [s for _, s in reached(g)] == [1, 2] and 0 < y_held < 20.0 and at(boat, 20.0, 20.0)


def test_mission_restart_one_starts_over_on_entering_auto(model):
    """MIS_RESTART 1: start_or_resume() → start(), from the first waypoint."""
    (boat,), (g,), _ = fleet_of(model, params=(("MIS_RESTART", 1),))
    t = upload(g, boat, 0.0, (20.0, 0.0), (20.0, 20.0))
    mode(g, AUTO)
    g.run(t, 20.0)
    mode(g, HOLD)
    g.run(20.0, 21.0)
    mode(g, AUTO)
    g.run(21.0, 80.0)
    assert [s for _, s in reached(g)] == [1, 1, 2] and at(boat, 20.0, 20.0)


def test_position_target_is_the_int32_target_and_nothing_in_hold(model):
    """POSITION_TARGET_GLOBAL_INT: get_desired_location, frame GLOBAL, mask 0xFDF8."""
    (boat,), (g,), _ = fleet_of(model)
    lat, lon = boat.to_latlon(30.0, 40.0)
    g.run(0.0, 2.0)
    start = {(m.lat_int, m.lon_int) for m in g.of("POSITION_TARGET_GLOBAL_INT")}
    assert start == {tuple(round(v * 1e7) for v in boat.spec.start)}  # a boat loiters
    target(g, lat, lon)
    g.run(2.0, 10.0)
    sent = g.of("POSITION_TARGET_GLOBAL_INT", 2.5)
    assert {(m.lat_int, m.lon_int) for m in sent} == {(round(lat * 1e7), round(lon * 1e7))}
    assert {(m.coordinate_frame, m.type_mask) for m in sent} == {(R.MAV_FRAME_GLOBAL, 0xFDF8)}
    assert abs(len(sent) - 7) <= 1  # 1 Hz
    mode(g, HOLD)
    g.run(10.0, 20.0)
    assert not g.of("POSITION_TARGET_GLOBAL_INT", 10.5)
