"""MAVLink 2 signing (aslap.live.signing): the key files, the HMAC-first check, and a
timestamp that never goes back. One test per behaviour."""

from __future__ import annotations

import hashlib
import json
import os
import struct

import pytest

from aslap.errors import InputError
from aslap.live.link import mavlink
from aslap.live.signing import UNITS_PER_S, Signing, read_key, wall_stamp

KEY = bytes(range(32))


class Buffer:
    def __init__(self):
        self.data = bytearray()

    def write(self, buf):
        self.data += buf

    def take(self) -> bytes:
        out = bytes(self.data)
        self.data.clear()
        return out


def signed_packet(key: bytes, stamp: int | None = None, forge: bool = False) -> bytes:
    """A signed HEARTBEAT from system 1 (a far-future ``stamp`` if given, re-signed; with
    ``forge`` the signature is garbage)."""
    buf = Buffer()
    mav = mavlink.MAVLink(buf, srcSystem=1, srcComponent=1)
    Signing(key).attach(mav)
    mav.heartbeat_send(11, 3, 0, 0, 0)
    pkt = bytearray(buf.take())
    if stamp is not None:
        pkt[-12:-6] = struct.pack("<IH", stamp & 0xFFFFFFFF, stamp >> 32)
        pkt[-6:] = hashlib.sha256(key + bytes(pkt[:-6])).digest()[:6]
    if forge:
        pkt[-6:] = b"\x00" * 6
    return bytes(pkt)


def parser(key: bytes, ours: bool):
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    if ours:
        Signing(key).attach(p)
    else:  # pymavlink's own check
        p.signing.secret_key = key
        p.signing.allow_unsigned_callback = lambda mav, msg_id: False
    return p


def test_read_key_takes_raw_bytes_or_hex(tmp_path):
    """32 raw bytes, or 64 hex digits (with a line break)."""
    (tmp_path / "raw").write_bytes(KEY)
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    assert read_key(tmp_path / "raw") == KEY == read_key(tmp_path / "hex")


def test_the_passphrase_key_is_sha256_of_the_passphrase(tmp_path):
    """--signing-passphrase-file: SHA-256 of the passphrase, its final line break left out."""
    (tmp_path / "pass").write_text("correct horse battery staple\n")
    want = hashlib.sha256(b"correct horse battery staple").digest()
    assert read_key(tmp_path / "pass", passphrase=True) == want


@pytest.mark.parametrize(
    "content,passphrase,says",
    [
        (b"short", False, "expected a 32-byte key"),
        (b"zz" * 32, False, "expected a 32-byte key"),
        (b"\n", True, "the passphrase is empty"),
        ("pässword".encode(), True, "not ASCII"),
        (None, False, "no such file"),
    ],
)
def test_read_key_refuses_bad_files_in_one_line(tmp_path, content, passphrase, says):
    """A short key, bad hex, an empty or non-ASCII passphrase, no file: one InputError."""
    path = tmp_path / "key"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=says) as err:
        read_key(path, passphrase=passphrase)
    option = "--signing-passphrase-file" if passphrase else "--signing-key"
    assert str(err.value).startswith(f"{option} {path}") and "\n" not in str(err.value)


def test_a_forged_far_future_packet_does_not_lock_out_the_genuine_stream():
    """HMAC first: a forged packet stamped a day ahead moves nothing, so the genuine
    packet after it is taken; pymavlink's own check would refuse it."""
    future = wall_stamp() + 86_400 * UNITS_PER_S
    forged, genuine = signed_packet(KEY, stamp=future, forge=True), signed_packet(KEY)
    ours, theirs = parser(KEY, ours=True), parser(KEY, ours=False)
    got = {name: [m.get_type() for m in p.parse_buffer(forged + genuine)] for name, p in
           (("ours", ours), ("pymavlink", theirs))}  # fmt: skip
    assert got == {"ours": ["BAD_DATA", "HEARTBEAT"], "pymavlink": ["BAD_DATA", "BAD_DATA"]}


def test_the_timestamp_never_goes_back_across_two_signing_objects(tmp_path):
    """A second Signing on the same stamp file starts past everything the first used."""
    stamp = tmp_path / "signing.json"
    first = Signing(KEY, stamp, start=wall_stamp() + 3_600 * UNITS_PER_S)  # an hour ahead
    buf = Buffer()
    mav = mavlink.MAVLink(buf, srcSystem=250, srcComponent=191)
    first.attach(mav)
    for _ in range(100):
        mav.heartbeat_send(6, 8, 0, 0, 0)
    used = first.state.timestamp
    second = Signing(KEY, stamp)  # the wall clock is an hour behind what the first used
    assert second.state.timestamp > used
    assert json.loads(stamp.read_text())["timestamp"] > second.state.timestamp


def test_the_stamp_file_follows_the_umask(tmp_path):
    """The stamp file's mode is 0o666 less the umask (no wider, no narrower)."""
    old = os.umask(0o027)
    try:
        Signing(KEY, tmp_path / "signing.json")
    finally:
        os.umask(old)
    assert (tmp_path / "signing.json").stat().st_mode & 0o777 == 0o640


def test_a_restarted_signer_hears_boats_on_the_wall_clock(tmp_path):
    """A Signing restarted from its stamp file signs from the reserve, minutes ahead of
    the clock; a boat's new stream stamped by the wall clock is still taken (judged by
    the clock and what was heard, not by aslap's own stamp), and one more than a minute
    behind the clock is still refused."""
    stamp = tmp_path / "signing.json"
    Signing(KEY, stamp)
    restarted = Signing(KEY, stamp)
    assert restarted.state.timestamp > wall_stamp() + 5 * 60 * UNITS_PER_S  # the reserve
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    restarted.attach(p)
    now = signed_packet(KEY, stamp=wall_stamp())
    assert [m.get_type() for m in p.parse_buffer(now)] == ["HEARTBEAT"]
    q = mavlink.MAVLink(None)
    q.robust_parsing = True
    restarted.attach(q)
    old = signed_packet(KEY, stamp=wall_stamp() - 120 * UNITS_PER_S)
    assert [m.get_type() for m in q.parse_buffer(old)] == ["BAD_DATA"]


def test_a_replayer_from_another_source_cannot_make_the_boats_packets_replays():
    """Each source has its own parser and so its own streams: genuine packets re-sent
    first from another address are taken there (and dropped by the pin), and the boat's
    own packets, with the same timestamps, are still taken from the boat's address."""
    signing = Signing(KEY)
    boat, replayer = mavlink.MAVLink(None), mavlink.MAVLink(None)
    for p in (boat, replayer):
        p.robust_parsing = True
        signing.attach(p)
    packets = [signed_packet(KEY, stamp=wall_stamp() + i) for i in range(3)]
    assert [m.get_type() for m in replayer.parse_buffer(b"".join(packets))] == ["HEARTBEAT"] * 3
    assert [m.get_type() for m in boat.parse_buffer(b"".join(packets))] == ["HEARTBEAT"] * 3
    # and on one source a repeat is a replay
    assert [m.get_type() for m in boat.parse_buffer(packets[-1])] == ["BAD_DATA"]
