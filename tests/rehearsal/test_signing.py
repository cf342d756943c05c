"""A signed rehearsal boat (rehearsal/guard.py): what it refuses (unsigned, wrongly
signed, replayed), what it takes unsigned (RADIO_STATUS), and what it sends (signed
with its key). The ground's bytes are parsed as ``aslap boats`` parses them, by a
MAVLink object the boat's signing is attached to. One test per behaviour."""

from __future__ import annotations

import hashlib

from aslap.live.link import CUSTOM, mavlink
from aslap.live.signing import Signing
from tests.rehearsal.test_boats import Ground, command, fleet_of

KEY = hashlib.sha256(b"rehearsal boats").digest()
OTHER = hashlib.sha256(b"someone else").digest()
HOLD = mavlink.ROVER_MODE_HOLD


class SignedGround(Ground):
    """The ground side, signing with ``key`` (None: unsigned); the boat parses its bytes
    through its own signing check."""

    def __init__(self, boat, wire, key: bytes | None):
        super().__init__(boat, wire)
        if key is not None:
            Signing(key).attach(self.mav)
        self.inbox = mavlink.MAVLink(None)  # the boat's parser, as a link's mav
        self.inbox.robust_parsing = True
        boat.guard.attach(self.inbox)
        self.sent: list[bytes] = []

    def deliver(self, now: float) -> None:
        data = bytes(self.out.data)
        self.out.data.clear()
        if data:
            self.sent.append(data)
        for msg in self.inbox.parse_buffer(data) or []:
            self.boat.handle(msg, now)
        self.heard += [(now, m) for m in self.wire.take()]

    def replay(self, data: bytes, now: float) -> None:
        self.out.data += data
        self.deliver(now)


def signed_boat(model, key: bytes | None = KEY):
    (boat,), (g,), events = fleet_of(model, signing_key=KEY)
    return boat, SignedGround(boat, g.wire, key), events


def refusals(events) -> list[dict]:
    return [e for e in events if e.get("event") == "refused"]


def test_an_unsigned_command_is_ignored(model):
    """Unsigned COMMAND_LONG to a signed boat: dropped, counted, logged once."""
    boat, g, events = signed_boat(model, key=None)
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, HOLD)
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, HOLD)
    g.run(0.0, 0.5)
    assert boat.mode != HOLD and not g.of("COMMAND_ACK")
    assert boat.guard.refused == {"unsigned": 2}
    assert [(e["src"], e["reason"]) for e in refusals(events)] == [([250, 191], "unsigned")]


def test_a_wrongly_signed_command_is_ignored(model):
    """Signed with another key: dropped as a bad signature."""
    boat, g, events = signed_boat(model, key=OTHER)
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, HOLD)
    g.run(0.0, 0.5)
    assert boat.mode != HOLD and not g.of("COMMAND_ACK")
    assert boat.guard.refused == {"bad signature": 1}


def test_a_correctly_signed_command_is_obeyed(model):
    """Signed with the boat's key: obeyed and acknowledged."""
    boat, g, events = signed_boat(model)
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, HOLD)
    g.run(0.0, 0.5)
    assert boat.mode == HOLD and [m.result for m in g.of("COMMAND_ACK")] == [0]
    assert not boat.guard.refused and not refusals(events)


def test_a_replayed_signed_packet_is_ignored(model):
    """The same signed packet again (its timestamp not new): dropped as replayed."""
    boat, g, events = signed_boat(model)
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, HOLD)
    g.run(0.0, 0.1)
    (packet,) = g.sent
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mavlink.ROVER_MODE_GUIDED)
    g.run(0.1, 0.2)
    assert boat.mode == mavlink.ROVER_MODE_GUIDED
    g.replay(packet, 0.3)  # HOLD once more, recorded earlier
    g.run(0.3, 0.5)
    assert boat.mode == mavlink.ROVER_MODE_GUIDED and len(g.of("COMMAND_ACK")) == 2
    assert boat.guard.refused == {"replayed": 1}


def test_radio_status_is_taken_unsigned(model):
    """RADIO_STATUS unsigned: taken (GCS_Signing.cpp accept_unsigned_callback)."""
    boat, g, events = signed_boat(model, key=None)
    g.mav.radio_status_send(200, 190, 100, 0, 0, 0, 0)
    g.run(0.0, 0.1)
    kept = [e for e in events if e.get("type") == "RADIO_STATUS"]
    assert len(kept) == 1 and not boat.guard.refused
    assert boat.guard.signing.counts["unsigned"] == 1


def test_the_boats_own_packets_verify_with_the_key(model):
    """Everything the boat sends is signed, and verifies with its key only."""
    boat, g, _ = signed_boat(model)
    raw = bytearray()
    g.wire.write = raw.extend  # keep the bytes as they go out
    g.run(0.0, 3.0)
    assert raw
    good, bad = mavlink.MAVLink(None), mavlink.MAVLink(None)
    for parser, key in ((good, KEY), (bad, OTHER)):
        parser.robust_parsing = True
        Signing(key).attach(parser)
    ok = good.parse_buffer(bytes(raw))
    assert ok and all(m.get_type() != "BAD_DATA" for m in ok)
    assert all(m.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED for m in ok)
    assert {m.get_type() for m in ok} >= {"HEARTBEAT", "HOME_POSITION", "GLOBAL_POSITION_INT"}
    assert all(m.get_type() == "BAD_DATA" for m in bad.parse_buffer(bytes(raw)))


def test_a_companions_readings_are_signed_too(model):
    """value_component: the companion's NAMED_VALUE_FLOAT and HEARTBEAT carry the
    boat's signature, so a ground that signs takes them."""
    (boat,), (g,), _ = fleet_of(model, signing_key=KEY, value_component=191)
    raw = bytearray()
    g.wire.write = raw.extend
    g.run(0.0, 10.0)
    good = mavlink.MAVLink(None)
    good.robust_parsing = True
    Signing(KEY).attach(good)
    ok = [m for m in good.parse_buffer(bytes(raw)) if m.get_srcComponent() == 191]
    assert {m.get_type() for m in ok} == {"HEARTBEAT", "NAMED_VALUE_FLOAT"}
    assert all(m.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED for m in ok)
