"""The messages aslap sends, decoded by pymavlink's own parser and checked field by
field against the MAVLink definitions; the mission protocol both ways over loopback UDP,
with loss; the clock and the track."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from aslap.errors import InputError
from aslap.live.fleet import build_fleet, parse_vehicle, read_fleet
from aslap.live.link import (
    POSITION_ONLY,
    fence_items,
    mavlink,
    open_link,
    parse_connection,
    position_target,
    waypoint_items,
)
from aslap.live.protocol import Receive, Upload
from aslap.live.track import Clock, Track, distance_m
from tests.live.conftest import free_ports


class Wire:
    """A file a MAVLink encoder writes into."""

    def __init__(self):
        self.data = bytearray()

    def write(self, buf):
        self.data += buf


def sent(send) -> list:
    """What ``send(link)`` writes, decoded by a fresh pymavlink parser."""
    wire = Wire()

    class Link:
        mav = mavlink.MAVLink(wire, srcSystem=250, srcComponent=191)

    send(Link)
    parser = mavlink.MAVLink(None)
    msgs = parser.parse_buffer(bytes(wire.data)) or []
    assert all(m.get_srcSystem() == 250 and m.get_srcComponent() == 191 for m in msgs)
    return msgs, bytes(wire.data)


def test_mavlink2_is_set_in_one_place_and_holds_in_a_fresh_interpreter():
    code = (
        "import os; os.environ.pop('MAVLINK20', None)\n"
        "from pymavlink import mavutil\n"
        "assert mavutil.mavlink.WIRE_PROTOCOL_VERSION == '1.0'\n"
        "import aslap.live.link as l\n"
        "print(l.mavlink.WIRE_PROTOCOL_VERSION, mavutil.mavlink.WIRE_PROTOCOL_VERSION)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2.0", "2.0"]


def test_a_position_target_is_position_only_in_the_global_int_frame():
    msgs, raw = sent(lambda link: position_target(link.mav, 3, 1, 45.5012345, -73.5678901, 1234))
    assert raw[0] == 0xFD  # the MAVLink 2 magic
    (m,) = msgs
    assert m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
    assert (m.target_system, m.target_component) == (3, 1)
    assert m.coordinate_frame == mavlink.MAV_FRAME_GLOBAL_INT == 5
    assert m.type_mask == POSITION_ONLY == 0x0DFC
    ignore = mavlink.enums["POSITION_TARGET_TYPEMASK"]
    bits = {e.name for k, e in ignore.items() if k & m.type_mask and e.name.endswith("IGNORE")}
    assert bits == {  # x and y used: a boat's position, nothing else
        f"POSITION_TARGET_TYPEMASK_{n}_IGNORE"
        for n in ("Z", "VX", "VY", "VZ", "AX", "AY", "AZ", "YAW", "YAW_RATE")
    }
    assert not m.type_mask & mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
    assert (m.lat_int, m.lon_int) == (455012345, -735678901)
    assert m.time_boot_ms == 1234


def test_fence_items_are_polygon_vertices_with_their_count():
    fence = [
        {"inclusion": True, "polygon": [[45.0, -73.0], [45.001, -73.0], [45.001, -73.001]]},
        {
            "inclusion": False,
            "polygon": [
                [45.0004, -73.0004],
                [45.0006, -73.0004],
                [45.0006, -73.0006],
                [45.0004, -73.0006],
            ],
        },
    ]

    def send(link):
        for item in fence_items(7, 1, fence):
            link.mav.send(item)

    msgs, _ = sent(send)
    assert [m.seq for m in msgs] == list(range(7))
    assert all(m.mission_type == mavlink.MAV_MISSION_TYPE_FENCE == 1 for m in msgs)
    assert [m.command for m in msgs] == [5001] * 3 + [5002] * 4
    assert [m.param1 for m in msgs] == [3.0] * 3 + [4.0] * 4
    assert (msgs[1].x, msgs[1].y) == (450010000, -730000000)
    assert all((m.target_system, m.target_component) == (7, 1) for m in msgs)


def test_a_one_waypoint_mission_has_home_then_the_waypoint():
    items = waypoint_items(2, 1, (45.0, -73.0), (45.0001, -73.0002))
    assert [i.seq for i in items] == [0, 1]
    assert all(i.command == mavlink.MAV_CMD_NAV_WAYPOINT for i in items)
    assert all(i.mission_type == mavlink.MAV_MISSION_TYPE_MISSION for i in items)
    assert (items[1].x, items[1].y) == (450001000, -730002000)


@pytest.mark.parametrize(
    "text",
    [
        "foo",
        "/etc/passwd",
        "log.tlog",
        "csv:x.csv:a=b",
        "udpin:1.2.3.4",
        "udp:0:0:1",
        "ws:host:1",
        "udpin:0.0.0.0:99999",
        "/dev/../etc/passwd",
    ],
)
def test_what_is_not_a_link_is_refused(text):
    with pytest.raises(InputError, match="not a MAVLink link|port|not 1..65535"):
        parse_connection(text)


def test_links_and_serial_ports_are_taken():
    assert parse_connection("udpin:0.0.0.0:14551").device == "udpin:0.0.0.0:14551"
    c = parse_connection("/dev/ttyUSB0,921600")
    assert (c.device, c.baud) == ("/dev/ttyUSB0", 921600)
    assert parse_vehicle("1=tcp:127.0.0.1:5760@3")[2] == 3


def test_a_port_in_use_is_one_error():
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    s.listen()
    port = s.getsockname()[1]
    try:
        with pytest.raises(InputError, match="cannot open tcpin:127.0.0.1"):
            open_link(parse_connection(f"tcpin:127.0.0.1:{port}"), 250, 191)
    finally:
        s.close()


class Lossy:
    """A link whose writes are dropped with probability p."""

    def __init__(self, link, rng, p):
        self.link, self.rng, self.p = link, rng, p
        self.mav = mavlink.MAVLink(
            self, srcSystem=link.mav.srcSystem, srcComponent=link.mav.srcComponent
        )

    def write(self, buf):
        if self.rng.random() >= self.p:
            self.link.write(buf)


def upload_over_loopback(items, accept, loss: float = 0.0, seed: int = 3) -> Upload:
    """Upload ``items`` from a ground link (udpin) to a vehicle link (udpout) on
    loopback, each side losing its messages with probability ``loss``; ``accept`` is the
    vehicle's verdict (:class:`Receive`). Returns the finished upload."""
    rng = np.random.default_rng(seed)
    port = free_ports(1)
    ground = open_link(parse_connection(f"udpin:127.0.0.1:{port}"), 250, 191)
    boat = open_link(parse_connection(f"udpout:127.0.0.1:{port}"), 1, 1)
    try:
        boat.mav.heartbeat_send(11, 3, 0, 0, 0)  # so the udpin side knows where the boat is
        time.sleep(0.05)
        up = Upload(Lossy(ground, rng, loss).mav, 1, 1, items, mavlink.MAV_MISSION_TYPE_FENCE)
        rx = Receive(Lossy(boat, rng, loss), accept)
        up.start(time.monotonic())
        deadline = time.monotonic() + 60
        while not up.done and time.monotonic() < deadline:
            now = time.monotonic()
            while (m := boat.recv_msg()) is not None:
                rx.on_message(m, now)
            while (m := ground.recv_msg()) is not None:
                up.on_message(m, now)
            rx.tick(now)
            up.tick(now)
            time.sleep(0.002)
    finally:
        ground.close()
        boat.close()
    assert up.done
    return up


@pytest.mark.parametrize("loss", [0.0, 0.2])
def test_an_upload_arrives_whole_over_loopback_with_loss(loss):
    got = []

    def accept(items, kind):
        got.append((kind, [(i.seq, i.command, i.x, i.y) for i in items]))
        return mavlink.MAV_MISSION_ACCEPTED

    polygon = [[45 + i * 1e-4, -73 - (i % 3) * 1e-4] for i in range(12)]
    items = fence_items(1, 1, [{"inclusion": True, "polygon": polygon}])
    # Under loss the vehicle may cancel (an item asked for 6 times in a row, lost each
    # time: about 0.2 % per item at 20 %); fly then uploads again, three times in all.
    for attempt in range(3):
        up = upload_over_loopback(items, accept, loss, seed=3 + attempt)
        if up.error is None:
            break
        assert loss > 0 and up.error == "refused it (MAV_MISSION_OPERATION_CANCELLED)"
    assert up.error is None, up.error
    assert got[-1] == (1, [(i.seq, i.command, i.x, i.y) for i in items])


def test_a_refused_upload_says_why():
    items = fence_items(1, 1, [{"inclusion": True, "polygon": [[45, -73]] * 3}])
    up = upload_over_loopback(items, lambda items, kind: mavlink.MAV_MISSION_NO_SPACE)
    assert up.error == "refused it (MAV_MISSION_NO_SPACE)"


def test_an_upload_nobody_answers_gives_up_after_five_retries():
    class Dead:
        mav = mavlink.MAVLink(Wire(), srcSystem=250, srcComponent=191)

    up = Upload(Dead.mav, 1, 1, [], mavlink.MAV_MISSION_TYPE_FENCE)
    up.start(0.0)
    t = 0.0
    while not up.done:
        t += 0.01
        up.tick(t)
    assert up.error.startswith("did not answer")
    assert math.isclose(t, 6 * 1.5, abs_tol=0.1)  # the count, then 5 retries, 1.5 s each


def test_the_clock_maps_boot_time_to_utc_through_system_time():
    c = Clock()
    c.heard(10_000, 1_700_000_010.3)  # received 0.3 s late
    c.heard(11_000, 1_700_000_011.1)  # 0.1 s late: the least delayed sets the estimate
    assert math.isclose(c.utc(12_000), 1_700_000_012.1)
    c.system_time(1_700_000_011_000_000, 11_000)
    assert math.isclose(c.utc(12_500), 1_700_000_012.5)
    c.system_time(0, 11_000)  # no GPS time yet: ignored
    assert math.isclose(c.utc(12_500), 1_700_000_012.5)


def test_a_reading_is_placed_between_the_fixes_around_it():
    tr = Track()
    tr.add(1.0, 45.0, -73.0)
    assert tr.at(1.5) == "wait"
    tr.add(2.0, 45.0002, -73.0004)
    lat, lon = tr.at(1.25)
    assert math.isclose(lat, 45.00005) and math.isclose(lon, -73.0001)
    assert tr.at(0.5) == "old"
    tr.add(1.5, 45.0001, -73.0001)  # a late packet goes in its place
    assert tr.at(1.5) == (45.0001, -73.0001)
    assert not tr.add(0.2, 46.0, -74.0)  # a reboot: the track starts again
    assert tr.latest == (0.2, 46.0, -74.0)


def test_haversine_distance():
    assert math.isclose(distance_m(0, 0, 0, 1), 6_371_008.8 * math.pi / 180, rel_tol=1e-12)


def test_fleet_checks(tmp_path):
    a = {"robot": 0, "connection": parse_connection("udpin:0.0.0.0:1"), "sysid": None}
    b = {"robot": 1, "connection": parse_connection("udpin:0.0.0.0:1"), "sysid": None}
    with pytest.raises(InputError, match="robots 0 and 1 are on one vehicle"):
        build_fleet([a, b], ["temp_c", "ph"], None, {}, {})
    with pytest.raises(InputError, match="the session has no robot 5"):
        build_fleet([a, {**b, "robot": 5}], ["temp_c", "ph"], None, {}, {})
    with pytest.raises(InputError, match="robot 1 has no --vehicle"):
        build_fleet([a], ["temp_c", "ph"], None, {}, {})
    fleet = build_fleet(
        [{**a, "sysid": 1}, {**b, "sysid": 2}], ["temperature_c", "ph"], None, {1: "PH"}, {}
    )
    assert [v.value_name for v in fleet] == ["temperatur", "PH"]
    assert [v.robot for v in build_fleet([{**b, "sysid": 2}], ["t", "p"], [1], {}, {})] == [1]
    with pytest.raises(InputError, match="--vehicle for robot 0, which --robots leaves out"):
        build_fleet([{**a, "sysid": 1}, {**b, "sysid": 2}], ["t", "p"], [1], {}, {})
    fleet = build_fleet(
        [{**a, "sysid": 1}, {**b, "sysid": 2}], ["Temp °C", "conductivité µS"], None, {}, {}
    )
    assert [v.value_name for v in fleet] == ["Temp °C", "conductivi"]  # 8 and 10 bytes
    assert len("Temp °C".encode()) == 8
    with pytest.raises(InputError, match="robots 0 and 1 are on one vehicle"):
        build_fleet([{**a, "sysid": 2}, {**b, "sysid": 2}], ["t", "p"], None, {}, {})
    (tmp_path / "f.toml").write_text(
        '[[vehicle]]\nrobot = 0\nconnection = "udpin:0.0.0.0:14551"\n'
        'readings_log = "../outside.csv"\n'
    )
    with pytest.raises(InputError, match="points outside"):
        read_fleet(tmp_path / "f.toml")
