"""A boat as fly sees it: repeated packets never count twice, bad values are dropped,
readings are placed on the track at their time; a sonde log followed as it grows; the
terminal view."""

from __future__ import annotations

import io
import math
from types import SimpleNamespace

import numpy as np

from aslap.live.contact import Contact, reached_within
from aslap.live.fleet import Vehicle
from aslap.live.hold import Holds
from aslap.live.link import ARMED, GUIDED, mavlink, parse_connection
from aslap.live.tail import ReadingsTail
from aslap.live.view import Table


def contact(fix_type: int = 3, last_fix_ms: int = 10**6, **kw) -> Contact:
    """A boat with a GPS fix of ``fix_type`` (3: 3-D), its last at ``last_fix_ms``."""
    spec = Vehicle(0, parse_connection("udpin:127.0.0.1:14551"), 1, "temp_c")
    c = Contact(spec, None, False, (-10.0, 40.0), 5.0, 40.0, **kw)
    c.gps(gps_raw(last_fix_ms, fix_type), 0.0)
    return c


def gps_raw(last_fix_ms, fix_type, satellites=10):
    """GPS_RAW_INT as ArduPilot sends it: ``time_usec`` is the boot time of the last fix
    (AP_GPS::send_mavlink_gps_raw)."""
    return mavlink.MAVLink_gps_raw_int_message(
        last_fix_ms * 1000, fix_type, 0, 0, 0, 65535, 65535, 0, 65535, satellites
    )


def fix(boot_ms, lat, lon):
    return mavlink.MAVLink_global_position_int_message(
        boot_ms, int(lat * 1e7), int(lon * 1e7), 0, 0, 0, 0, 0, 0
    )


def value(boot_ms, v, name=b"temp_c"):
    return mavlink.MAVLink_named_value_float_message(boot_ms, name, v)


def test_a_repeated_packet_is_one_reading_and_readings_sit_on_the_track():
    c = contact()
    c.clock.system_time(1_700_000_000_000_000, 0)
    c.position(fix(1000, 45.0, -73.0), 0.0)
    for msg in (value(1500, 20.0), value(1500, 20.0), value(1750, 21.0), value(1500, 20.0)):
        assert c.value(msg, 0.0) is None
    assert c.value(value(1600, 5.0, b"ph"), 0.0) is None  # another sensor's name
    c.place()
    assert c.ready == [] and len(c.pending) == 2  # after the latest fix: they wait
    c.position(fix(2000, 45.0002, -73.0004), 0.0)
    c.place()
    assert [(r[1], r[4]) for r in c.ready] == [(1_700_000_001.5, 20.0), (1_700_000_001.75, 21.0)]
    assert math.isclose(c.ready[0][2], 45.0001) and math.isclose(c.ready[0][3], -73.0002)
    assert math.isclose(c.ready[1][2], 45.00015) and math.isclose(c.ready[1][3], -73.0003)
    assert c.readings == 2


def test_nan_and_out_of_range_values_are_dropped_and_counted():
    c = contact()
    assert c.value(value(1, float("nan")), 0.0)[0] == "nan"
    assert c.value(value(2, 1e9), 0.0)[0] == "range"
    assert c.value(value(3, 39.0), 0.0) is None
    assert c.dropped == {"nan": 1, "range": 1, "old": 0, "nofix": 0} and len(c.pending) == 1


def test_arrival_within_the_radius_and_a_late_reached_for_the_target_before():
    c = contact()
    c.position(fix(0, 45.0, -73.0), 0.0)
    c.set_target(45.001, -73.0, 7)  # 111 m north
    c.reached()  # a MISSION_ITEM_REACHED for the target before: too far to count
    assert c.arrived_at is None
    c.position(fix(100, 45.00096, -73.0), 0.0)  # 4.4 m short: within 5 m
    assert c.arrived_at is not None


def test_a_late_reached_for_the_neighbouring_target_before_is_no_arrival():
    """Every move is to a neighbouring cell (41 m here): the boat stopped where it
    reached the target before (1.5 m short of it, within WP_RADIUS, on the side of the
    next one), and its MISSION_ITEM_REACHED is handled only after the next target is set
    (a decision that took long): no arrival, 39.5 m away. (With a reach of a whole cell
    it was one: fly sent the next target while the boat had not yet been sent this one;
    seen by scripts/flake_check.py, issue 33.) Near the new target, a REACHED counts."""
    cell, north = (41.0, 41.0), 1 / 111_195.0  # degrees of latitude per metre
    spec = Vehicle(0, parse_connection("udpin:127.0.0.1:14551"), 1, "temp_c")
    c = Contact(spec, None, False, (-10.0, 40.0), 20.5, reached_within(20.5, cell))
    c.gps(gps_raw(10**6, 3), 0.0)
    c.position(fix(0, 45.0 + 1.5 * north, -73.0), 0.0)
    c.set_target(45.0 + 41 * north, -73.0, 8)
    c.reached()
    assert c.arrived_at is None
    c.position(fix(8000, 45.0 + 39 * north, -73.0), 0.0)
    c.arrived_at = None  # as if the fix had not come: the REACHED alone
    c.reached()
    assert c.arrived_at is not None
    assert reached_within(1.0, (3.0, 4.0)) == 1.5 and reached_within(30.0, cell) == 30.0


def beat(mode, armed=True, kind=11, autopilot=3):
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (ARMED if armed else 0)
    return mavlink.MAVLink_heartbeat_message(kind, autopilot, flags, mode, 4, 3)


def target_report(lat_e7, lon_e7):
    """POSITION_TARGET_GLOBAL_INT as Rover reports its destination (frame GLOBAL)."""
    return mavlink.MAVLink_position_target_global_int_message(
        0, mavlink.MAV_FRAME_GLOBAL, 0xFDF8, lat_e7, lon_e7, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )


def test_the_crew_in_charge_follows_the_heartbeat():
    """Handed over only as fly starts in GUIDED (fly sets ``handed``) or when the crew
    switches the boat into GUIDED; leaving GUIDED or disarming ends it."""
    c = contact()
    c.position(fix(0, 45.0, -73.0), 0.0)
    c.heartbeat(beat(GUIDED), 0.0)
    assert not c.commandable  # in GUIDED, but not handed over: fly decides at its start
    c.handed = True
    assert c.commandable
    c.heartbeat(beat(GUIDED, armed=False), 1.0)
    assert not c.commandable
    c.heartbeat(beat(GUIDED), 1.5)
    assert c.commandable  # armed again in GUIDED: still handed over
    c.heartbeat(beat(mavlink.ROVER_MODE_MANUAL), 2.0)
    assert not c.commandable and not c.handed
    c.heartbeat(beat(0, kind=mavlink.MAV_TYPE_ONBOARD_CONTROLLER, autopilot=8), 3.0)
    assert c.mode == mavlink.ROVER_MODE_MANUAL and c.heard == 2.0  # a companion's: ignored
    c.heartbeat(beat(GUIDED), 4.0)
    assert not c.handed  # the crew switched it into GUIDED: a go-to, or a plain switch?
    c.reported_target(target_report(450000000, -730000000), 4.5)  # its own holding point
    assert c.handed and c.commandable  # a plain switch: handed over


def test_a_switch_into_guided_with_the_crews_target_is_theirs():
    """DO_REPOSITION from MANUAL: GUIDED and the crew's target at once; the first report
    after the switch is 22 m away, not the boat's holding point: never handed over."""
    c = contact()
    c.position(fix(0, 45.0, -73.0), 0.0)
    c.heartbeat(beat(mavlink.ROVER_MODE_MANUAL), 0.0)
    c.heartbeat(beat(GUIDED), 1.0)
    c.reported_target(target_report(450002000, -730000000), 1.2)
    assert not c.handed and not c.commandable and c.crew_target == (450002000, -730000000)
    assert "MAV_CMD_DO_REPOSITION" in c.news[0]
    c.reported_target(target_report(450000000, -730000000), 2.0)  # later reports: theirs
    assert not c.handed


def test_a_stopping_point_off_a_small_cells_target_is_aslaps():
    """Acceptance radius 1 m (a 2 m cell): a report 1.8 m off aslap's target is within
    WP_RADIUS (2 m) of it, aslap's; 12 m off it is aslap's only after the boat went
    5 m/s (stopping distance 0.5 × 25 / 1 = 12.5 m), else the crew's."""
    spec = Vehicle(0, parse_connection("udpin:127.0.0.1:14551"), 1, "temp_c")
    for speed, off_m, crews in [(0.0, 1.8, False), (0.0, 12.0, True), (5.0, 12.0, False)]:
        c = Contact(spec, None, False, (-10.0, 40.0), 1.0, 40.0)
        c.gps(gps_raw(10**6, 3), 0.0)
        c.heartbeat(beat(GUIDED), 0.0)
        north_cms = int(speed * 100)
        c.position(mavlink.MAVLink_global_position_int_message(
            0, 450000000, -730000000, 0, 0, north_cms, 0, 0, 0), 0.0)  # fmt: skip
        c.handed, c.commanding = True, True
        c.set_target(45.001, -73.0, 7)
        c.remember_sent(45.001, -73.0)
        c.reported_target(target_report(450010000, -730000000), 0.5)  # the target itself
        assert c.confirmed and c.target_reported
        dlat = off_m / 111_195.0  # metres of latitude at Earth radius 6 371 km
        c.reported_target(target_report(round((45.001 + dlat) * 1e7), -730000000), 1.0)
        assert (c.crew_target is not None) == crews, (speed, off_m)


def test_a_target_the_crew_gave_ends_aslaps_command_until_guided_again():
    c = contact()
    c.position(fix(0, 45.0, -73.0), 0.0)
    c.heartbeat(beat(GUIDED), 0.0)
    c.handed, c.commanding = True, True
    c.remember_sent(45.0001, -73.0)
    c.reported_target(target_report(450001000, -730000000), 1.0)  # aslap's own
    assert c.crew_target is None and c.commandable
    c.reported_target(target_report(450003000, -730002000), 2.0)  # a go-to of the crew's
    assert c.crew_target == (450003000, -730002000) and not c.commandable
    c.heartbeat(beat(GUIDED), 3.0)
    assert not c.commandable  # still theirs while it stays in GUIDED
    c.heartbeat(beat(mavlink.ROVER_MODE_HOLD), 4.0)
    c.heartbeat(beat(GUIDED), 5.0)
    c.reported_target(target_report(450000000, -730000000), 5.5)  # its holding point
    assert c.crew_target is None and c.commandable  # handed over again


def test_no_position_is_taken_without_a_3d_fix_nor_at_zero_zero():
    c = contact(fix_type=1)
    c.position(fix(0, 45.0, -73.0), 0.0)  # no fix: a stale position
    c.gps(gps_raw(0, 3), 0.0)
    c.position(fix(100, 0.0, 0.0), 0.0)  # before any fix, ArduPilot sends (0, 0)
    assert c.track.latest is None
    assert c.positions_dropped == {"zero": 1, "nofix": 1}
    c.position(fix(200, 45.0, -73.0), 0.0)
    assert c.track.latest == (0.2, 45.0, -73.0) and not c.commandable  # not handed over


def test_a_lost_fix_cuts_the_stale_track_and_no_reading_is_placed_across_the_gap():
    c = contact()
    c.clock.system_time(1_700_000_000_000_000, 0)
    for ms in range(0, 3001, 200):  # 5 Hz, northwards
        c.position(fix(ms, 45.0 + ms * 1e-8, -73.0), 0.0)
    c.gps(gps_raw(2000, 1), 0.0)  # the fix was lost after 2.0 s: 2.2..3.0 were stale
    assert c.track.latest[0] == 2.0 and not c.has_fix
    for ms in (1500, 2500, 9000, 10_500):
        assert c.value(value(ms, 20.0 + ms / 1e4), 0.0) is None
    c.place()
    assert [r[1] for r in c.ready] == [1_700_000_001.5]  # before the loss: placed
    c.gps(gps_raw(10_000, 3), 0.0)
    c.position(fix(10_000, 45.001, -73.0), 0.0)
    c.position(fix(11_000, 45.0011, -73.0), 0.0)
    c.place()
    # 2.5 s and 9.0 s were taken during the loss (where the boat was is unknown);
    # 10.5 s lies between two fixes after it.
    assert [r[1] for r in c.ready] == [1_700_000_001.5, 1_700_000_010.5]
    assert c.dropped["nofix"] == 2
    assert math.isclose(c.ready[1][2], 45.00105)


def test_a_companions_readings_are_placed_on_its_own_clock():
    """The companion booted 7.5 s after the autopilot: its time_boot_ms is 7500 ms
    behind, and its SYSTEM_TIME maps it to UTC."""
    spec = Vehicle(0, parse_connection("udpin:127.0.0.1:14551"), 1, "temp_c", None, 191)
    c = Contact(spec, None, False, (-10.0, 40.0), 5.0, 40.0)
    c.gps(gps_raw(0, 3), 0.0)
    utc0 = 1_700_000_000_000_000
    c.clock.system_time(utc0, 0)
    c.companion_clock.system_time(utc0 + 7_500_000, 0)
    c.position(fix(8000, 45.0, -73.0), 0.0)
    c.position(fix(9000, 45.001, -73.0), 0.0)
    c.hear_companion("NAMED_VALUE_FLOAT", value(1000, 20.0), 0.0)  # at the autopilot's 8.5 s
    c.place()
    assert [(r[1], r[4]) for r in c.ready] == [(1_700_000_008.5, 20.0)]
    assert math.isclose(c.ready[0][2], 45.0005)


def test_a_sonde_log_is_followed_line_by_line(tmp_path):
    path = tmp_path / "sonde °C.csv"
    path.write_bytes(b"Time,Value\n2026-12-16T10:00:00Z,1.5\n2026-12-16T10:00:01Z,2")
    tail = ReadingsTail(path, None)
    rows, notes = tail.poll()
    assert rows == [(1_797_415_200.0, 1.5)] and notes == []  # the cut line waits
    with open(path, "ab") as fh:
        fh.write(b".5\nnot a time,3\n2026-12-16T10:00:02Z,x\n10:00:03,4\n")
    rows, notes = tail.poll()
    assert rows == [(1_797_415_201.0, 2.5)]
    assert len(notes) == 3 and all("skipped" in n for n in notes)
    path.write_bytes(b"time,value\n2026-12-16T10:00:05Z,7\n")  # a new log
    assert tail.poll()[0] == [(1_797_415_205.0, 7.0)]


def test_the_terminal_view_draws_a_row_per_boat():
    c = contact()
    c.position(fix(0, 45.0, -73.0), 0.0)
    c.heartbeat(mavlink.MAVLink_heartbeat_message(11, 3, 129, GUIDED, 4, 3), 0.0)
    c.set_target(45.0001, -73.0, 3)
    c.last_value, c.readings, c.decisions = 21.25, 12, 3
    session = SimpleNamespace(
        steps=4, n_readings=30, robot_sensor=lambda r: "temp_c", budget_status=lambda: None
    )
    out = io.StringIO()
    table = Table(out)
    table.say("step 4: robot 0 → …")
    table(SimpleNamespace(contacts=[c], session=session, holds=Holds(0, 1.0)))
    text = out.getvalue()
    assert text.startswith("\x1b[H\x1b[J")
    row = text.splitlines()[2].split()
    assert row[:3] == ["0", "ok", "GUIDED"] and "12" in row and "21.25" in row
    assert "11.1 m" in text and "step 4, 30 readings kept" in text and "step 4: robot 0" in text
    assert "budget left" not in text
    # With a budget: the boat's budget left and its way home, with its state.
    b = {"budget_m": 800.0, "budget_left_m": 212.4, "home_m": 180.0, "reserve_m": 80.0}
    session.budget_status = lambda: [b | {"heading_home": True, "home_for_good": False}]
    out.seek(0)
    out.truncate()
    table(SimpleNamespace(contacts=[c], session=session, holds=Holds(0, 1.0)))
    text = out.getvalue()
    assert "budget left" in text.splitlines()[0] and "212 of 800 m" in text
    assert "180 m (heading home)" in text


def test_a_reading_waits_for_gps_raw_int_to_confirm_a_fix_at_its_time():
    """Positions come at 5 Hz, GPS_RAW_INT says up to when the fix was good: a reading
    after that waits; when the next GPS_RAW_INT says the fix was lost after 1.0 s, the
    positions after it were stale, and the reading at 1.5 s is never placed on them."""
    c = contact(last_fix_ms=1000)  # a fix, the last at 1.0 s of boot time
    c.clock.system_time(1_700_000_000_000_000, 0)
    for ms in (0, 500, 1000, 1500, 2000):
        c.position(fix(ms, 45.0 + ms * 1e-8, -73.0), 0.0)
    c.value(value(800, 20.0), 0.0)
    c.value(value(1500, 21.0), 0.0)
    c.place()
    assert [r[4] for r in c.ready] == [20.0] and len(c.pending) == 1  # 1.5 s waits
    c.gps(gps_raw(1000, 1), 0.0)  # lost after 1.0 s: 1.5 and 2.0 were stale
    assert c.track.latest[0] == 1.0
    c.gps(gps_raw(4000, 3), 0.0)
    c.position(fix(4000, 45.001, -73.0), 0.0)
    c.place()
    assert [r[4] for r in c.ready] == [20.0] and c.dropped["nofix"] == 1


def test_the_stream_is_charged_its_distance_and_gps_jitter_is_not():
    """A boat standing still for 200 s at 5 Hz, its fixes scattered by 0.5 m (sd, each
    axis), is charged nothing; one driving 400 m north, with the same jitter, is
    charged its 400 m, a few per cent over (the jitter across each counted step adds to
    it: the safe side for a budget), and without jitter to the centimetre."""
    rng = np.random.default_rng(7)
    m_per_deg = 111_195.0  # along a meridian (the haversine's mean radius)
    still = contact()
    for i in range(1000):
        e = 0.5 * rng.standard_normal(2) / m_per_deg
        still.position(fix(200 * i, 45.0 + e[0], -73.0 + e[1] / math.cos(math.radians(45))), 0.0)
    assert still.moved_m == 0.0
    moving = contact()
    for i in range(1001):  # 400 m at 2 m/s
        e = 0.5 * rng.standard_normal(2) / m_per_deg
        lat = 45.0 + 0.4 * i / m_per_deg + e[0]
        moving.position(fix(200 * i, lat, -73.0 + e[1] / math.cos(math.radians(45))), 0.0)
    assert 400.0 <= moving.moved_m <= 416.0
    clean = contact()
    for i in range(1001):
        clean.position(fix(200 * i, 45.0 + 0.4 * i / m_per_deg, -73.0), 0.0)
    assert abs(clean.moved_m - 400.0) < 0.05


def test_a_stream_that_stops_is_asked_again_said_once_and_blocks_commands():
    """GPS_RAW_INT silent past 5 periods (2 s at 5 Hz) while heartbeats come: one line,
    asked for again at once and every 2 s, the fix taken as lost (the track cut at the
    last confirmed fix: a reading after it is never placed on the frozen positions),
    not commandable; back: one line, commandable again."""
    c = contact(last_fix_ms=1000)
    c.clock.system_time(1_700_000_000_000_000, 0)
    c.heartbeat(beat(GUIDED), 0.0)
    c.handed = True
    c.last["GPS_RAW_INT"] = 0.0
    c.position(fix(1000, 45.0, -73.0), 0.0)
    assert c.commandable
    asked = []

    def ask(contact, msg_id, hz):
        asked.append((msg_id, hz))

    assert c.watch.check(c, 1.9, ask) == [] and not asked
    for wall in (2.5, 3.0, 4.0):
        c.heartbeat(beat(GUIDED), wall)
        c.position(fix(int(wall * 1000), 45.0, -73.0), wall)  # frozen, while it moves
    c.heartbeat(beat(GUIDED), 2.5)
    lines = c.watch.check(c, 2.5, ask)
    assert len(lines) == 1 and "no GPS_RAW_INT for 2.5 s" in lines[0]
    assert asked == [(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 5.0)] and not c.commandable
    c.value(value(2200, 20.0), 2.5)  # after the last confirmed fix (1 s)
    c.heartbeat(beat(GUIDED), 3.0)
    assert c.watch.check(c, 3.0, ask) == [] and len(asked) == 1  # said once
    c.heartbeat(beat(GUIDED), 4.6)
    assert c.watch.check(c, 4.6, ask) == [] and len(asked) == 2  # asked again after 2 s
    c.gps(gps_raw(5000, 3), 5.0)
    c.last["GPS_RAW_INT"] = 5.0
    c.position(fix(5000, 45.001, -73.0), 5.0)
    c.heartbeat(beat(GUIDED), 5.0)
    assert c.watch.check(c, 5.0, ask) == [f"{c.spec.label}: GPS_RAW_INT flowing again"]
    assert c.commandable
    c.place()
    assert c.ready == []  # the reading at 2.2 s sat on the frozen stretch: never placed


def test_a_holding_report_before_the_first_target_lands_neither_confirms_nor_stops_resends():
    """Under loss aslap's first target after a handover can be lost: the boat goes on
    reporting its holding point, 30 m from the target, for as long as that takes. That
    report confirms nothing (only an echo of a target aslap sent does), so the target is
    still re-sent and the report is never the crew's, however slow the boat gets. (With
    half a 41 m cell for acceptance radius and 5 m/s just before, the holding point lies
    within the stopping slack of the target: judged by the slack, it confirmed the
    target, which was then never re-sent.)"""
    spec = Vehicle(0, parse_connection("udpin:127.0.0.1:14551"), 1, "temp_c")
    c = Contact(spec, None, False, (-10.0, 40.0), 20.6, 40.0)
    c.gps(gps_raw(10**6, 3), 0.0)
    c.heartbeat(beat(GUIDED), 0.0)
    c.position(mavlink.MAVLink_global_position_int_message(
        0, 450000000, -730000000, 0, 0, 500, 0, 0, 0), 0.0)  # fmt: skip
    c.handed, c.commanding = True, True
    c.set_target(45.00027, -73.0, 5)  # 30 m north
    c.remember_sent(45.00027, -73.0)
    for boot_ms in (1000, 4000, 9000, 20000):  # its speed long gone: a small slack
        c.position(fix(boot_ms, 45.0, -73.0), 0.0)
        c.reported_target(target_report(450000000, -730000000), 0.0)
    assert not c.confirmed and not c.target_reported and c.crew_target is None
    c.reported_target(target_report(450002700, -730000000), 0.0)  # the echo
    assert c.confirmed and c.target_reported
