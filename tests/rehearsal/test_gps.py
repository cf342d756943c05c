"""The rehearsal boats' GPS faults, sensor stops, companion computer and crew go-tos,
against ArduPilot's behaviour (AP_GPS, GCS_Common.cpp, Rover/ekf_check.cpp), one test
per behaviour, through the real protocol with the fake clock of
:mod:`tests.rehearsal.test_boats`."""

from __future__ import annotations

import pytest

from aslap.live.link import CUSTOM, mavlink
from aslap.rehearsal.boats import parse_crew_goto, parse_gps_loss, parse_sensor_stop
from tests.rehearsal.test_boats import ROUTINE, TICK, acks, command, fleet_of, kinds, target

R = mavlink


def e7(value: float) -> int:
    return round(value * 1e7)


def test_gps_raw_int_reports_no_fix_then_a_3d_fix(model):
    """GPS_RAW_INT fix_type 1 and 3 satellites before the first fix, then 3 and 12."""
    (boat,), (g,), events = fleet_of(model, fix_after=10.0)
    g.run(0.0, 20.0)
    before = {(m.fix_type, m.satellites_visible, m.lat, m.lon) for m in g.of("GPS_RAW_INT", 0, 10)}
    after = {(m.fix_type, m.satellites_visible, m.lat, m.lon) for m in g.of("GPS_RAW_INT", 10)}
    lat, lon = map(e7, boat.spec.start)
    assert before == {(1, 3, 0, 0)} and after == {(3, 12, lat, lon)}
    assert abs(len(g.of("GPS_RAW_INT")) - 20) <= 1  # 1 Hz
    assert kinds(events) == ["gps-fix"]


def test_global_position_is_zero_before_the_first_fix(model):
    """GLOBAL_POSITION_INT is sent without a position, at (0, 0) ("we send stale data")."""
    (boat,), (g,), _ = fleet_of(model, fix_after=10.0)
    target(g, *boat.to_latlon(0.0, 30.0))
    g.run(0.0, 20.0)
    assert {(m.lat, m.lon) for m in g.of("GLOBAL_POSITION_INT", 0, 10)} == {(0, 0)}
    assert len(g.of("GLOBAL_POSITION_INT", 0, 10)) == 10
    assert boat.y == pytest.approx(1.5 * (20.0 - 10.0), abs=1e-6)  # from 10.01 s to 20 s


def test_a_gps_loss_freezes_the_position_and_the_ekf_failsafe_holds(model):
    """No fix: the last fix, frozen; 10 bad ekf_checks (1 s) → EKF failsafe → HOLD."""
    losses = (parse_gps_loss("0:10:20"),)
    (boat,), (g,), events = fleet_of(model, gps_losses=losses)
    target(g, *boat.to_latlon(0.0, 100.0))
    g.run(0.0, 40.0)
    frozen = {(m.lat, m.lon) for m in g.of("GLOBAL_POSITION_INT", 10.0, 30.0)}
    lat, lon = boat.to_latlon(0.0, 1.5 * (10.0 - TICK))  # the last fix, at 9.99 s
    assert frozen == {(e7(lat), e7(lon))}
    assert boat.y == pytest.approx(1.5 * (10.0 - TICK), abs=1e-6) and boat.mode == R.ROVER_MODE_HOLD
    when = {e["event"]: e["sim_time"] for e in events if e.get("event", "reading") not in ROUTINE}
    assert when == {
        "target": 0.0,
        "gps-lost": 10.0,
        "ekf-failsafe": 10.9,
        "mode": 10.9,
        "gps-fix": 30.0,
        "ekf-failsafe-cleared": 30.9,
    }
    states = {m.system_status for m in g.of("HEARTBEAT", 11.0, 30.5)}
    assert states == {R.MAV_STATE_CRITICAL}
    assert {m.fix_type for m in g.of("GPS_RAW_INT", 10.0, 30.0)} == {1}


def test_guided_is_refused_without_a_position(model):
    """Mode::enter: armed, a mode that needs a position is refused without one."""
    (boat,), (g,), _ = fleet_of(model, mode="HOLD", fix_after=10.0)
    command(g, R.MAV_CMD_DO_SET_MODE, CUSTOM, R.ROVER_MODE_GUIDED)
    g.run(0.0, 11.0)
    command(g, R.MAV_CMD_DO_SET_MODE, CUSTOM, R.ROVER_MODE_GUIDED)
    g.run(11.0, 12.0)
    assert acks(g) == [
        (R.MAV_CMD_DO_SET_MODE, R.MAV_RESULT_FAILED),
        (R.MAV_CMD_DO_SET_MODE, R.MAV_RESULT_ACCEPTED),
    ]


def test_a_sensor_stop_sends_no_reading(model):
    """--sensor-stop: no NAMED_VALUE_FLOAT in the window, 1 Hz around it."""
    stops = (parse_sensor_stop("0:10:5"),)
    (boat,), (g,), events = fleet_of(model, sensor_stops=stops)
    g.run(0.0, 20.0)
    times = [t for t, m in g.heard if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert times == [float(t) for t in range(21) if not 10 <= t < 15]
    assert kinds(events) == ["sensor-stop", "sensor-resume"]


def test_a_companion_sends_the_readings_on_its_own_component_and_clock(model):
    """value_component: readings and a heartbeat from a second sender, its own boot."""
    (boat,), (g,), _ = fleet_of(model, value_component=191, companion_boot_offset=7.3)
    g.run(0.0, 12.0)
    values = [(t, m) for t, m in g.heard if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert [t for t, _ in values] == [8.0, 9.0, 10.0, 11.0, 12.0]  # none before it boots
    assert [m.time_boot_ms for _, m in values] == [700, 1700, 2700, 3700, 4700]
    assert {(m.get_srcSystem(), m.get_srcComponent()) for _, m in values} == {(1, 191)}
    beats = [m for m in g.of("HEARTBEAT") if m.get_srcComponent() == 191]
    assert len(beats) == 5 and {(m.type, m.autopilot) for m in beats} == {
        (R.MAV_TYPE_ONBOARD_CONTROLLER, R.MAV_AUTOPILOT_INVALID)
    }
    autopilot = [m for m in g.of("HEARTBEAT") if m.get_srcComponent() == 1]
    assert len(autopilot) == 13


def test_the_crew_goto_switches_to_guided_and_drives_there(model):
    """--crew-goto: GUIDED (if not), the crew's target as from system 255 (a
    DO_REPOSITION). The boat reports the crew's point until it is within WP_RADIUS
    (2 m, at 1.5 m/s), then its stopping point 0.5 × 1.5² / 1 m on, where it stays."""
    (boat,), _, _ = fleet_of(model, mode="HOLD")
    lat, lon = boat.to_latlon(0.0, 20.0)
    gotos = (parse_crew_goto(f"0:5:{lat!r},{lon!r}"),)
    (boat,), (g,), events = fleet_of(model, mode="HOLD", crew_gotos=gotos)
    g.run(0.0, 30.0)
    modes = [(e["mode"], e["reason"]) for e in events if e.get("event") == "mode"]
    assert modes == [("GUIDED", "crew")] and "crew-target" in kinds(events)
    (when,) = [t for t, m in g.heard if m.get_type() == "MISSION_ITEM_REACHED"]
    assert abs(when - (5.0 + 18.0 / 1.5)) <= 2 * TICK
    stop = 18.0 + 0.5 * 1.5**2
    assert boat.y == pytest.approx(stop, abs=1.5 * TICK + 0.01)
    told = [
        (t, (m.lat_int, m.lon_int))
        for t, m in g.heard
        if m.get_type() == "POSITION_TARGET_GLOBAL_INT"
    ]
    assert {p for t, p in told if 6.0 <= t < when} == {(e7(lat), e7(lon))}
    after = {p for t, p in told if t > when}
    assert after == {tuple(e7(v) for v in boat.to_latlon(boat.x, boat.y))}


def test_fs_ekf_action_report_only_keeps_the_mode(model):
    """FS_EKF_ACTION 2 (FS_EKF_REPORT_ONLY): the failsafe is raised, the mode kept;
    0 (FS_EKF_DISABLE) the same; 1 (the default, params.py) holds."""
    losses = (parse_gps_loss("0:10:20"),)
    for action, mode in (
        (2, R.ROVER_MODE_GUIDED),
        (0, R.ROVER_MODE_GUIDED),
        (1, R.ROVER_MODE_HOLD),
    ):
        (boat,), (g,), events = fleet_of(
            model, gps_losses=losses, params=(("FS_EKF_ACTION", action),)
        )
        target(g, *boat.to_latlon(0.0, 100.0))
        g.run(0.0, 15.0)
        assert boat.mode == mode and boat.gps.failsafe
        assert {m.system_status for m in g.of("HEARTBEAT", 11.0)} == {R.MAV_STATE_CRITICAL}
        assert "ekf-failsafe" in kinds(events)


def test_home_position_waits_for_the_first_fix(model):
    """AP_AHRS::set_home sends HOME_POSITION when home is set (the first fix);
    send_home_position sends nothing before: REQUEST_MESSAGE 242 is ACCEPTED, unanswered."""
    (boat,), (g,), _ = fleet_of(model, fix_after=10.0)
    command(g, R.MAV_CMD_REQUEST_MESSAGE, 242)
    g.run(0.0, 12.0)
    homes = [t for t, m in g.heard if m.get_type() == "HOME_POSITION"]
    assert homes == [10.0]
    assert (R.MAV_CMD_REQUEST_MESSAGE, R.MAV_RESULT_ACCEPTED) in acks(g)
