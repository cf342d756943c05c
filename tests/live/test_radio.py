"""Who speaks for a boat (issue 24, 1): a boat is pinned to the source of its
autopilot's first heartbeat; a second sender on the network claiming the boat's system
id is dropped, counted and warned about once, and receives nothing aslap sends; with a
signing key nothing unsigned or badly signed is taken. Real UDP sockets on loopback: the
boat and the forger are two sockets, fly's side a :class:`Radio` on a udpin link."""

from __future__ import annotations

import os
import socket
import time

import pytest

from aslap.live.contact import Contact
from aslap.live.fleet import Vehicle
from aslap.live.link import ARMED, CUSTOM, GUIDED, mavlink, parse_connection
from aslap.live.radio import Radio
from aslap.live.signing import Signing
from tests.live.conftest import free_ports


class Sender:
    """A UDP socket speaking MAVLink as (``system``, ``component``) to ``port``."""

    def __init__(self, port: int, system: int = 1, component: int = 1, key=None, start=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.to = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(self, system, component)
        self.mav.robust_parsing = True
        if key is not None:
            Signing(key, start=start).attach(self.mav)

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.to)

    def heartbeat(self, mode=GUIDED, armed=True) -> None:
        flags = CUSTOM | (ARMED if armed else 0)
        self.mav.heartbeat_send(
            mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, flags, mode, 4
        )

    def heard(self) -> list:
        """Every message that reached this socket."""
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                return out
            out += [m for m in self.mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def close(self) -> None:
        self.sock.close()


def radio_with_a_boat(port: int, signing=None) -> tuple[Radio, Contact, list[str]]:
    said: list[str] = []
    keys: set = set()

    def note(line: str, once=None) -> None:  # as Flight.note: a line once per key
        if once is None or once not in keys:
            keys.add(once)
            said.append(line)

    radio = Radio(250, note, signing)
    spec = Vehicle(0, parse_connection(f"udpin:127.0.0.1:{port}"), None, "temp_c")
    link = radio.link_for(spec.connection)
    c = Contact(spec, link, False, (-100.0, 100.0), 5.0, 40.0)
    radio.contacts.append(c)
    return radio, c, said


def settle(radio: Radio, seconds: float = 0.3) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        radio.poll(0.02)


@pytest.fixture
def port():
    return free_ports(1)


def test_a_second_sender_with_the_boats_system_id_is_dropped_and_hears_nothing(port):
    radio, c, said = radio_with_a_boat(port)
    boat, forger = Sender(port), Sender(port)
    companion_forger = Sender(port, component=191)
    try:
        boat.heartbeat()
        settle(radio)
        assert c.pin is not None and c.pin[1:] == (1, 1) and c.mode == GUIDED
        radio.started = True
        boat.mav.gps_raw_int_send(0, 3, 0, 0, 0, 0, 0, 0, 0, 10)
        boat.mav.global_position_int_send(5000, 450000000, -730000000, 0, 0, 0, 0, 0, 0)
        settle(radio)
        assert c.track.latest == (5.0, 45.0, -73.0)
        # The forger, from another port (and the boat's address with another component):
        forger.heartbeat(mode=mavlink.ROVER_MODE_MANUAL)
        forger.mav.gps_raw_int_send(0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
        forger.mav.named_value_float_send(5100, b"temp_c", 21.0)
        forger.mav.global_position_int_send(100, 460000000, -740000000, 0, 0, 0, 0, 0, 0)
        forger.mav.command_ack_send(mavlink.MAV_CMD_DO_FENCE_ENABLE, 0, 0, 0, 250, 191)
        forger.mav.mission_item_reached_send(0)
        companion_forger.mav.named_value_float_send(5100, b"temp_c", 22.0)
        settle(radio)
        assert c.mode == GUIDED and c.has_fix
        assert c.track.latest == (5.0, 45.0, -73.0) and c.pending == []
        assert c.acks == {} and sum(c.foreign.values()) == 7
        warnings = [s for s in said if s.startswith("warning:")]
        assert len(warnings) == 2  # once per source
        assert "also claims this boat" in warnings[0]
        assert "NAMED_VALUE_FLOAT" in warnings[1] and "--value-component" in warnings[1]
        # Commands and heartbeats go to the boat's address only.
        radio.command(c, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED)
        radio._beat = -1e9
        radio.heartbeat(time.time())
        time.sleep(0.1)
        got = {m.get_type() for m in boat.heard()}
        assert got == {"COMMAND_LONG", "HEARTBEAT"}
        assert forger.heard() == [] and companion_forger.heard() == []
    finally:
        for s in (boat, forger, companion_forger):
            s.close()
        radio.close()


def test_two_autopilots_claiming_one_boat_before_the_start_are_a_conflict(port):
    radio, c, _ = radio_with_a_boat(port)
    boat, forger = Sender(port), Sender(port)
    try:
        boat.heartbeat()
        settle(radio)
        forger.heartbeat()
        settle(radio)
        assert len(radio.conflicts) == 1 and "also claims this boat" in radio.conflicts[0]
    finally:
        boat.close()
        forger.close()
        radio.close()


def test_with_a_key_nothing_unsigned_or_wrongly_signed_is_taken(port, tmp_path):
    key = os.urandom(32)
    radio, c, said = radio_with_a_boat(port, Signing(key, tmp_path / "signing.json"))
    boat = Sender(port, key=key)
    unsigned = Sender(port)
    wrong = Sender(port, key=os.urandom(32), start=2**47)  # and far in the future
    try:
        unsigned.heartbeat()
        wrong.heartbeat()
        settle(radio)
        assert c.pin is None  # neither is taken for the boat
        boat.heartbeat()
        unsigned.mav.radio_status_send(200, 190, 100, 0, 0, 0, 0)  # radios inject these
        settle(radio)
        assert c.pin is not None and c.pin[0][1] == boat.sock.getsockname()
        assert radio.signing.counts["good"] == 1 and radio.signing.counts["unsigned"] == 1
        # The forged far-future packet did not poison the boat's stream (pymavlink's own
        # check records the timestamp before the HMAC): the boat's next packet counts.
        boat.mav.gps_raw_int_send(0, 3, 0, 0, 0, 0, 0, 0, 0, 12)
        settle(radio)
        assert c.has_fix and c.satellites == 12
        assert radio.signing.counts["good"] == 2
        # aslap signs what it sends: the boat's parser, with the key, takes it.
        radio.command(c, mavlink.MAV_CMD_REQUEST_MESSAGE, 242)
        time.sleep(0.1)
        heard = boat.heard()
        assert [m.get_type() for m in heard] == ["COMMAND_LONG"] and heard[0].get_signed()
        assert any("without a valid signature" in s for s in said)
    finally:
        for s in (boat, unsigned, wrong):
            s.close()
        radio.close()


def test_a_boat_back_from_a_new_port_is_pinned_anew_only_after_the_old_one_fell_silent(port):
    """Unsigned: the same autopilot from another port (a reboot, a NAT rebinding) is
    dropped while the old source still speaks, and pinned anew, with one line, once the
    old one has been silent for the link timeout; commands then go to the new port."""
    radio, c, said = radio_with_a_boat(port)
    radio.link_timeout = 0.4
    boat, rebooted = Sender(port), Sender(port)
    try:
        boat.heartbeat()
        settle(radio)
        radio.started = True
        rebooted.heartbeat()  # the old source spoke 0.3 s ago: not taken
        settle(radio)
        assert c.pin[0][1] == boat.sock.getsockname() and sum(c.foreign.values()) == 1
        time.sleep(0.5)  # the old source silent past the link timeout
        rebooted.heartbeat(mode=mavlink.ROVER_MODE_MANUAL)
        settle(radio)
        assert c.pin[0][1] == rebooted.sock.getsockname() and c.mode == mavlink.ROVER_MODE_MANUAL
        anew = [s for s in said if "pinned to it anew" in s]
        assert len(anew) == 1 and "unauthenticated" in anew[0]
        radio.command(c, mavlink.MAV_CMD_REQUEST_MESSAGE, 242)
        time.sleep(0.1)
        assert [m.get_type() for m in rebooted.heard()] == ["COMMAND_LONG"]
        assert boat.heard() == []
    finally:
        for s in (boat, rebooted):
            s.close()
        radio.close()


def test_with_a_key_a_newer_signed_heartbeat_repins_and_a_replayed_one_does_not(port, tmp_path):
    """Signed: a genuine heartbeat of the boat re-sent from another address (its
    timestamp no newer than what the pinned source sent) is dropped; the rebooted boat's
    own, newer, heartbeat from a new port pins the boat anew at once."""
    key = os.urandom(32)
    radio, c, said = radio_with_a_boat(port, Signing(key, tmp_path / "signing.json"))
    boat = Sender(port, key=key)
    replayer = Sender(port)
    try:
        boat.heartbeat()
        settle(radio)
        radio.started = True
        captured = bytearray()
        boat.mav.file = type("Tap", (), {"write": lambda self, b: captured.extend(b)})()
        boat.heartbeat()  # captured, never sent by the boat itself
        boat.mav.file = boat
        boat.heartbeat()  # a newer one from the boat's own port
        settle(radio)
        replayer.sock.sendto(bytes(captured), ("127.0.0.1", port))
        settle(radio)
        assert c.pin[0][1] == boat.sock.getsockname()
        rebooted = Sender(port, key=key)
        rebooted.heartbeat()
        settle(radio)
        assert c.pin[0][1] == rebooted.sock.getsockname()
        assert any("pinned to it anew (signed)" in s for s in said)
        rebooted.close()
    finally:
        for s in (boat, replayer):
            s.close()
        radio.close()
