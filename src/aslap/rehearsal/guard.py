"""What a rehearsal boat refuses to hear: packets from systems SYSID_ENFORCE shuts out,
and, with a signing key, packets that are not genuinely signed. The files named are
ArduPilot's.

**SYSID_ENFORCE** (``libraries/GCS_MAVLink/GCS_Common.cpp``,
``GCS_MAVLINK::accept_packet``; before it ``Rover/GCS_Mavlink.cpp``,
``GCS_MAVLINK_Rover::accept_packet``): with SYSID_ENFORCE 1 a packet is handled only
if it comes from the vehicle's own system, from SYSID_MYGCS (default 255), or is RADIO
or RADIO_STATUS (which radios inject); anything else is dropped without a word. Under
ArduPilot 4.7's names the switch is bit 0 of MAV_OPTIONS and the GCS is the range
MAV_GCS_SYSID..MAV_GCS_SYSID_HI (:mod:`.params`).

**Signing** (``libraries/GCS_MAVLink/GCS_Signing.cpp``): with a key, a packet is taken
only if its signature is genuine and its timestamp new for its stream, or, unsigned,
if it is RADIO_STATUS or RADIO (``accept_unsigned_callback``; the USB channel 0, also
trusted there, is not a rehearsal boat's); what the boat sends is signed. The check is
:mod:`aslap.live.signing`'s (the HMAC first, as ``mavlink_signature_check``), on every
``MAVLink`` object the boat parses with. Its timestamp starts at the wall clock and
keeps up with it (ArduPilot's follows GPS time, ``update_signing_timestamp``). A
refused packet is counted by reason (``unsigned``, ``bad signature``, ``replayed`` —
an old or repeated timestamp) and logged as a ``refused`` event once per sender.
"""

from __future__ import annotations

import hashlib
import hmac
from collections import Counter
from collections.abc import Callable

from aslap.live.link import mavlink
from aslap.live.signing import Signing

UNSIGNED_OK = {"RADIO", "RADIO_STATUS"}
SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


class Guard:
    """A boat's gate for what it hears: ``params`` its parameter store, ``sysid`` its
    system id, ``key`` its signing key (None: no signing), ``log(kind, **fields)``
    its events."""

    def __init__(self, params, sysid: int, key: bytes | None, log: Callable[..., None]):
        self.params, self.sysid, self.log = params, sysid, log
        self.signing = Signing(key) if key is not None else None
        self.refused: Counter = Counter()  # reason → packets refused
        self._told: set = set()  # senders already logged

    def attach(self, mav) -> None:
        """Check what ``mav`` parses and sign what it sends (with a key)."""
        if self.signing is not None and mav is not None:
            self.signing.attach(mav)

    def tick(self) -> None:
        if self.signing is not None:
            self.signing.tick()

    def accepts(self, msg) -> bool:
        """Whether the boat handles ``msg`` (a refused signed packet arrives as BAD_DATA
        and is counted here)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" in str(getattr(msg, "reason", "")):
                self._refuse(bytes(msg.data))
            return False
        if not self.params.gcs_enforced() or kind in UNSIGNED_OK:
            return True
        src = msg.get_srcSystem()
        return src == self.sysid or src in self.params.gcs_ids()

    def _refuse(self, packet: bytes) -> None:
        if len(packet) < 12:
            return
        sender = (packet[5], packet[6])  # MAVLink 2 header: system, component
        if not packet[2] & SIGNED:
            reason = "unsigned"
        else:
            key = self.signing.key
            digest = hashlib.sha256(key + packet[:-6]).digest()[:6]
            good = hmac.compare_digest(digest, packet[-6:])
            reason = "replayed" if good else "bad signature"
        self.refused[reason] += 1
        if sender not in self._told:
            self._told.add(sender)
            self.log("refused", src=list(sender), reason=reason)
