"""A boat as fly sees it: repeated packets never count twice, bad values are dropped,
readings are placed on the track at their time; a sonde log followed as it grows; the
terminal view."""

from __future__ import annotations

import io
import math
from types import SimpleNamespace

from aslap.live.contact import Contact
from aslap.live.fleet import Vehicle
from aslap.live.link import GUIDED, mavlink, parse_connection
from aslap.live.tail import ReadingsTail
from aslap.live.view import Table


def contact(**kw) -> Contact:
    spec = Vehicle(0, parse_connection("udpin:127.0.0.1:14551"), 1, "temp_c")
    return Contact(spec, None, False, (-10.0, 40.0), 5.0, 40.0, **kw)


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
    assert c.dropped == {"nan": 1, "range": 1, "old": 0} and len(c.pending) == 1


def test_arrival_within_the_radius_and_a_late_reached_for_the_target_before():
    c = contact()
    c.position(fix(0, 45.0, -73.0), 0.0)
    c.set_target(45.001, -73.0, 7)  # 111 m north
    c.reached()  # a MISSION_ITEM_REACHED for the target before: too far to count
    assert c.arrived_at is None
    c.position(fix(100, 45.00096, -73.0), 0.0)  # 4.4 m short: within 5 m
    assert c.arrived_at is not None


def test_the_crew_in_charge_follows_the_heartbeat():
    c = contact()
    c.position(fix(0, 45.0, -73.0), 0.0)
    beat = mavlink.MAVLink_heartbeat_message
    c.heartbeat(beat(11, 3, mavlink.MAV_MODE_FLAG_SAFETY_ARMED | 1, GUIDED, 4, 3), 0.0)
    assert c.commandable
    c.heartbeat(beat(11, 3, 1, GUIDED, 4, 3), 1.0)  # disarmed
    assert not c.commandable
    c.heartbeat(beat(11, 3, 129, mavlink.ROVER_MODE_MANUAL, 4, 3), 2.0)
    assert not c.commandable
    c.heartbeat(beat(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4, 3), 3.0)  # a companion
    assert c.mode == mavlink.ROVER_MODE_MANUAL and c.heard == 2.0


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
    table(SimpleNamespace(contacts=[c], session=session))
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
    table(SimpleNamespace(contacts=[c], session=session))
    text = out.getvalue()
    assert "budget left" in text.splitlines()[0] and "212 of 800 m" in text
    assert "180 m (heading home)" in text
