"""MAVLink 2 signing for ``aslap fly`` and the rehearsal boats: the key, the check of
every packet heard, and a timestamp that never goes back.

**The key** (``--signing-key FILE``): 32 bytes, as raw bytes or 64 hexadecimal digits.
``--signing-passphrase-file FILE``: the key as ground stations derive it from a
passphrase, SHA-256 of its ASCII bytes (MAVProxy's ``signing setup``,
``MAVProxy/modules/mavproxy_signing.py``, ``passphrase_to_key``); the file's final line
break is not part of the passphrase.

**The check.** pymavlink's ``MAVLink.check_signature`` records a stream's timestamp
*before* it checks the HMAC, so one forged packet with a far-future timestamp makes every
genuine packet of that stream fail afterwards. ArduPilot's C library
(``mavlink_helpers.h``, ``mavlink_signature_check``) checks the HMAC first, and only a
packet that passes it moves the stream's timestamp. :func:`check_signature` does the
same and replaces the method on each ``MAVLink`` object it is attached to (the one
place aslap reaches into pymavlink): the signature over the packet (SHA-256 of the key
and the packet, first 6 bytes), then a known stream's timestamp must grow, and a new
stream's may be at most one minute behind the wall clock, which a vehicle's timestamp
follows (GPS time). Not behind the timestamp aslap signs with: that one restarts ahead
of the clock (the reserve below) and a boat learns it only from aslap's packets, so
judging boats by it turned a resumed flight deaf for minutes; nor behind the highest
timestamp heard, since a boat aslap has spoken to echoes aslap's own (a vehicle's
timestamp rises to what it accepts), and a second boat, not yet spoken to, would then
look minutes behind. The streams are kept per
parser, that is per source (fly parses each UDP sender with its own parser; a serial
or TCP link has one peer): whoever re-sends a boat's genuine packets from another
address only advances its own streams, never the boat's, and the pin
(:mod:`.radio`) then drops what it sends. Unsigned packets are taken only where
ArduPilot takes them unsigned (``libraries/GCS_MAVLink/GCS_Signing.cpp``,
``accept_unsigned_callback``: RADIO_STATUS and RADIO, which radios inject).

**The timestamp** counts 10 µs since 2015-01-01 UTC. pymavlink adds one per packet
sent and never follows the clock; :meth:`Signing.tick` keeps it at least at the wall
clock (as MAVProxy does every 10 s), since a vehicle refuses a new stream more than a
minute behind its own timestamp, which follows GPS time. It must never go back, also
over a restart: with a ``stamp_file`` (the session folder's ``signing.json``) the
timestamp in use is always below the one written there, written (synced) before any
packet is signed with a larger one; a restart starts from it.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import struct
import time
from pathlib import Path

from aslap.errors import InputError
from aslap.io import write_json
from aslap.live.link import mavlink

KEY_BYTES = 32
EPOCH_2015 = 1420070400  # 2015-01-01T00:00:00Z
UNITS_PER_S = 100_000  # 10 µs
#: A new stream may be this much behind our timestamp (mavlink_helpers.h: 6000 * 1000).
NEW_STREAM_SLACK = 6_000_000
#: How far ahead of the timestamp in use the stamp file is kept (10 minutes).
RESERVE = 600 * UNITS_PER_S
#: Taken unsigned, as ArduPilot takes them (GCS_Signing.cpp, accept_unsigned_callback).
UNSIGNED_OK = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
_STAMP = struct.Struct("<IH")


def read_key(path: str | Path, passphrase: bool = False) -> bytes:
    """The 32-byte key in ``path`` (see the module notes); an InputError names the file
    and what it should hold."""
    option = "--signing-passphrase-file" if passphrase else "--signing-key"
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{option} {path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{option} {path}: cannot read it ({exc.strerror})") from None
    if passphrase:
        text = data.decode("utf-8", errors="replace").removesuffix("\n").removesuffix("\r")
        if not text:
            raise InputError(f"{option} {path}: the passphrase is empty")
        if not text.isascii():
            raise InputError(
                f"{option} {path}: the passphrase is not ASCII (ground stations derive the key "
                "from its ASCII bytes)"
            )
        return hashlib.sha256(text.encode("ascii")).digest()
    if len(data) == KEY_BYTES:
        return data
    text = data.decode("ascii", errors="replace").strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise InputError(
        f"{option} {path}: expected a {KEY_BYTES}-byte key ({KEY_BYTES} raw bytes or "
        f"{2 * KEY_BYTES} hexadecimal digits), got {len(data)} bytes"
    )


def key_of(key_file: str | Path | None, passphrase_file: str | Path | None) -> bytes | None:
    """The key of ``--signing-key`` or ``--signing-passphrase-file`` (None: neither);
    both at once is an InputError."""
    if key_file is not None and passphrase_file is not None:
        raise InputError("give --signing-key or --signing-passphrase-file, not both")
    if key_file is not None:
        return read_key(key_file)
    if passphrase_file is not None:
        return read_key(passphrase_file, passphrase=True)
    return None


def wall_stamp(wall: float | None = None) -> int:
    """The signing timestamp of wall-clock time ``wall`` (default now)."""
    now = time.time() if wall is None else wall
    return int((max(now, EPOCH_2015) - EPOCH_2015) * UNITS_PER_S)


def check_signature(mav, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """Whether a signed packet is genuine and new (the HMAC first; see the module
    notes). Bound to ``mav`` by :meth:`Signing.attach`."""
    state = mav.signing
    digest = hashlib.sha256(state.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    low, high = _STAMP.unpack(bytes(msgbuf[-12:-6]))
    stamp = low + (high << 32)
    stream = (msgbuf[-13], src_system, src_component)
    streams = mav.aslap_streams  # this parser's, i.e. this source's (module notes)
    last = streams.get(stream)
    if last is not None and stamp <= last:
        return False  # a replay, or an older packet
    if last is None and stamp + NEW_STREAM_SLACK < wall_stamp():
        return False  # a new stream more than a minute behind the clock
    streams[stream] = stamp
    state.timestamp = max(state.timestamp, stamp)  # ours stays ahead of all it heard
    return True


class Signing:
    """One key for all of a program's links (``key``: 32 bytes), its timestamp kept in
    ``stamp_file`` (None: in memory only, as a rehearsal boat keeps it). ``start``: the
    first timestamp (default the wall clock, or the stamp file's if later)."""

    def __init__(self, key: bytes, stamp_file: str | Path | None = None, start: int | None = None):
        if len(key) != KEY_BYTES:
            raise ValueError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
        self.key = bytes(key)
        self.stamp_file = Path(stamp_file) if stamp_file is not None else None
        self.state = mavlink.MAVLinkSigning()
        self.state.secret_key = self.key
        self.state.sign_outgoing = True
        self.state.allow_unsigned_callback = lambda mav, msg_id: msg_id in UNSIGNED_OK
        self.state.timestamp = max(wall_stamp() if start is None else start, self._stored())
        self._reserved = -1
        self._reserve()

    def _stored(self) -> int:
        if self.stamp_file is None or not self.stamp_file.exists():
            return 0
        try:
            value = json.loads(self.stamp_file.read_text(encoding="utf-8"))["timestamp"]
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(value)
        except (OSError, ValueError, KeyError, TypeError):
            raise InputError(
                f"{self.stamp_file}: damaged; it holds the last MAVLink signing timestamp, "
                "which must never be reused: restore it, or remove it only if no packet was "
                "signed with this key at a later wall-clock time"
            ) from None
        return value

    def _reserve(self) -> None:
        """Write a timestamp ahead of the one in use, before the one in use reaches it."""
        if self.stamp_file is None or self.state.timestamp < self._reserved - RESERVE // 2:
            return
        self._reserved = self.state.timestamp + RESERVE
        # atomic and synced (file, then folder): on disk before anything is signed past it
        write_json(self.stamp_file, {"timestamp": self._reserved, "units": "10 µs since 2015"})

    def attach(self, mav) -> None:
        """Sign what ``mav`` (a pymavlink ``MAVLink``) sends and check what it parses."""
        mav.signing = self.state
        mav.aslap_streams = {}  # (link id, system, component) → the last timestamp taken
        mav.check_signature = lambda msgbuf, s, c: check_signature(mav, msgbuf, s, c)

    def tick(self, wall: float | None = None) -> None:
        """Keep the timestamp at least at the wall clock, and the stamp file ahead."""
        self.state.timestamp = max(self.state.timestamp, wall_stamp(wall))
        self._reserve()

    @property
    def counts(self) -> dict[str, int]:
        """Packets signed and good, badly signed, unsigned and refused, unsigned and taken."""
        s = self.state
        return {
            "good": s.goodsig_count,
            "bad": s.badsig_count,
            "refused": s.reject_count,
            "unsigned": s.unsigned_count,
        }
