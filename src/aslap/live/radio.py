"""The traffic of ``aslap fly``: its links, its own heartbeat, and every message heard
handed to the boat (:class:`~.contact.Contact`) it came from, and to no other.

**Who speaks for a boat.** A link is opened once however many boats share it (a radio
mesh, a router). Each message is tied to its *source*: the address it came from (a UDP
datagram's sender; the link itself for serial and TCP, which have one peer), its system
and its component. A boat is pinned to the source of its autopilot's first heartbeat
(a vehicle type, an autopilot other than MAV_AUTOPILOT_INVALID; with ``@SYSID``, that
system only); a boat given no ``@SYSID`` takes the first vehicle heartbeat on its link
that no other boat of the fleet has taken. From then on a message counts for that boat
only if it comes from the pinned source, or, for readings and their clock, from the
companion component named with ``--value-component`` (pinned to its own first address).
Anything else that claims the boat's system id is dropped, counted per source and
warned about once: a second process on the network cannot stop aslap commanding a boat
with a forged HEARTBEAT, place readings, wipe a track or fake an acknowledgement.
Before the flight starts, two sources claiming one boat's autopilot are an error.

**A boat that comes back from a new source** (a reboot, a router restart, a NAT that
rebinds: the same autopilot from another UDP port) is pinned anew, with one line: with
signing, on a validly signed autopilot heartbeat whose signing timestamp is newer than
the last one the boat's pinned source sent (a replay of its genuine packets is older);
without signing, only once the old source has been silent for ``--link-timeout`` (never
while it still speaks: a second sender cannot take a boat that is talking).

**Signing** (:mod:`.signing`, ``--signing-key``): every link's parser checks MAVLink 2
signatures, so an unsigned or badly signed packet never reaches a boat (RADIO_STATUS and
RADIO excepted, as ArduPilot excepts them); the pinning above applies as well.

**Commands go to the pinned source only.** pymavlink's ``udpin`` link writes every
packet to every address it has heard from (``mavutil.py``, ``mavudp.write``), so a
stray sender would receive the fleet's commands. Here each boat has its own sender
(:attr:`Contact.mav`) that writes to its pinned address alone, and a UDP link's own
writer is disabled. Datagrams are read and parsed per sender address (pymavlink's
``recv_msg`` keeps one parse buffer per link, so a packet split over datagrams of two
senders could not be told apart).
"""

from __future__ import annotations

import select
import time
from collections import Counter

from aslap.live.contact import Contact
from aslap.live.link import NOT_VEHICLES, SOURCE_COMPONENT, drain, mavlink, mavutil, open_link

#: A vehicle's side of an upload or a download (:mod:`.protocol`).
MISSION_REPLIES = (
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_ACK",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
)
#: Sender addresses parsed apart on one UDP link at most (a flood of forged addresses
#: beyond it is dropped and counted).
MAX_SOURCES = 64
#: What a companion component may send (its readings and its clock).
COMPANION_KINDS = ("NAMED_VALUE_FLOAT", "SYSTEM_TIME", "HEARTBEAT")


class _NoBroadcast:
    """A UDP link's own writer: refuses, so nothing can reach every address heard."""

    def write(self, buf: bytes) -> None:
        raise RuntimeError("aslap never writes to every address of a udpin link")


class PinnedWriter:
    """Writes to one address of a UDP link (``address``), or to a link with one peer
    (``address`` None: serial, TCP, udpout)."""

    def __init__(self, link, address):
        self.link, self.address = link, address

    def write(self, buf: bytes) -> None:
        try:
            if self.address is None:
                self.link.write(buf)
            else:
                self.link.port.sendto(buf, self.address)
        except OSError:
            pass  # a link that is down: the boat's silence will say so


def _answers_many(link) -> bool:
    """Whether ``link`` hears from several addresses (udpin, udpbcast)."""
    return isinstance(link, mavutil.mavudp) and (link.udp_server or link.broadcast)


class Radio:
    """The fleet's links (``source_system``: aslap's system id); ``note`` prints a line
    (``note(line, once=key)``); ``signing``: a :class:`~.signing.Signing` or None."""

    def __init__(self, source_system: int, note, signing=None, link_timeout: float = 5.0):
        self.source_system, self.note, self.signing = source_system, note, signing
        self.link_timeout = link_timeout  # silence after which a boat may be re-pinned
        self.links: dict[str, object] = {}
        self.contacts: list[Contact] = []
        self.started = False  # the flight is under way (before: a conflict is an error)
        self.conflicts: list[str] = []
        self.overflow = 0  # datagrams from addresses past MAX_SOURCES
        self.refused: Counter = Counter()  # packets refused for their signature, per source
        self._parsers: dict[tuple, object] = {}
        self._peers: dict[str, object] = {}  # senders of links with one peer
        self._beat = -float("inf")

    # ------------------------------------------------------------------ links
    def link_for(self, connection):
        key = connection.device
        if key not in self.links:
            link = open_link(connection, self.source_system, SOURCE_COMPONENT)
            if self.signing is not None:
                self.signing.attach(link.mav)
            if _answers_many(link):
                link.mav.file = _NoBroadcast()
            self.links[key] = link
        return self.links[key]

    def close(self) -> None:
        for link in self.links.values():
            try:
                link.close()
            except OSError:
                pass

    def sender(self, link, address):
        """A MAVLink sender (pymavlink ``MAVLink``) writing to ``address`` on ``link``
        only, signing with the flight's key."""
        mav = mavlink.MAVLink(PinnedWriter(link, address), self.source_system, SOURCE_COMPONENT)
        if self.signing is not None:
            self.signing.attach(mav)
        return mav

    # ------------------------------------------------------------------ sending
    def heartbeat(self, wall: float) -> None:
        """aslap's heartbeat once a second to every pinned boat: an onboard controller,
        never a GCS (see :mod:`.link`). One per address, however many boats share it."""
        if wall - self._beat < 1.0:
            return
        self._beat = wall
        if self.signing is not None:
            self.signing.tick(wall)
        done = set()
        for c in self.contacts:
            if c.mav is None or c.pin[0] in done:
                continue
            done.add(c.pin[0])
            c.mav.heartbeat_send(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        for key, link in self.links.items():  # a link with one peer: heard yet or not
            if _answers_many(link) or any(c.pin and c.pin[0][0] == key for c in self.contacts):
                continue
            if key not in self._peers:
                self._peers[key] = self.sender(link, None)
            self._peers[key].heartbeat_send(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )

    def command(self, c: Contact, command: int, *params: float) -> None:
        if c.mav is None:
            return
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        c.mav.command_long_send(c.sysid, c.compid, command, 0, *p)

    # ------------------------------------------------------------------ hearing
    def poll(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for any link, then hand every message waiting (and
        the new rows of the readings logs) to its boat."""
        fds = [link.fd for link in self.links.values() if getattr(link, "fd", None) is not None]
        try:
            if fds:
                select.select(fds, [], [], timeout)
            else:
                time.sleep(timeout)
        except (OSError, ValueError, InterruptedError):
            pass
        wall = time.time()
        for key, link in self.links.items():
            for address, msg in self._receive(key, link):
                self._route(key, address, msg, wall)
        for c in self.contacts:
            if c.tail is not None:
                rows, notes = c.tail.poll()
                for line in notes:
                    self.note(line)
                for t, v in rows:
                    self._dropped(c, c.take("utc", t, v))

    def _receive(self, key: str, link, limit: int = 1000):
        """(source address, message) for what waits on ``link``; a UDP datagram is parsed
        with its sender's own parser."""
        if not isinstance(link, mavutil.mavudp):
            return [((key, None), m) for m in drain(link, limit)]
        out = []
        for _ in range(limit):
            try:
                data, address = link.port.recvfrom(65535)
            except OSError:  # nothing waiting (BlockingIOError), or the link is down
                break
            parser = self._parser(key, address)
            if parser is None:
                self.overflow += 1
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    if self.signing is not None and "signature" in str(getattr(m, "reason", "")):
                        self._foreign_unsigned(key, address)
                    continue
                out.append(((key, address), m))
        return out

    def _parser(self, key: str, address):
        p = self._parsers.get((key, address))
        if p is None:
            if sum(k[0] == key for k in self._parsers) >= MAX_SOURCES:
                return None
            p = mavlink.MAVLink(None, self.source_system, SOURCE_COMPONENT)
            p.robust_parsing = True
            if self.signing is not None:
                self.signing.attach(p)
            self._parsers[(key, address)] = p
        return p

    def _foreign_unsigned(self, key: str, address) -> None:
        self.refused[(key, address)] += 1
        self.note(
            f"{_where(key, address)}: a packet without a valid signature was refused "
            "(further ones are counted)",
            once=("unsigned", key, address),
        )

    def _route(self, key: str, address, msg, wall: float) -> None:
        src, comp, kind = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type()
        source = (address, src, comp)  # address: (link, sender address or None)
        for c in self.contacts:
            if c.spec.connection.device != key:
                continue
            if c.pin is None:
                if not _autopilot_heartbeat(msg) or (c.sysid is not None and src != c.sysid):
                    continue
                if any(o.pin and o.pin[1] == src for o in self.contacts if o.link is c.link):
                    continue
                self._pin(c, source)
            if src != c.sysid:
                continue
            if source == c.pin:
                if kind == "HEARTBEAT" and _autopilot_heartbeat(msg):
                    c.pin_stamp = max(c.pin_stamp, _stamp(msg))
                self._hear(c, kind, msg, wall)
            elif self.started and _autopilot_heartbeat(msg) and self._comes_back(c, msg, wall):
                self._repin(c, source, msg, wall)
                self._hear(c, kind, msg, wall)
            elif comp == c.spec.value_component and comp != c.pin[2] and kind in COMPANION_KINDS:
                if c.companion is None:
                    c.companion = address
                if address == c.companion:
                    self._dropped(c, c.hear_companion(kind, msg, wall))
                else:
                    self._foreign(c, source, msg)
            else:
                self._foreign(c, source, msg)
            return

    def _pin(self, c: Contact, source: tuple) -> None:
        """Tie ``c`` to ``source`` ((link, address), system, component) for good."""
        (_, address), src, comp = source
        c.pin, c.sysid, c.compid = source, src, comp
        c.mav = self.sender(c.link, address if _answers_many(c.link) else None)
        self._beat = -float("inf")  # a udpin link could not answer it before

    def _comes_back(self, c: Contact, msg, wall: float) -> bool:
        """Whether an autopilot heartbeat of ``c``'s system from another source may pin
        the boat anew (module notes)."""
        if self.signing is not None:
            return msg.get_signed() and _stamp(msg) > c.pin_stamp
        return c.heard is not None and wall - c.heard > self.link_timeout

    def _repin(self, c: Contact, source: tuple, msg, wall: float) -> None:
        (key, before), _, _ = c.pin
        silent = wall - c.heard if c.heard is not None else float("inf")
        self._pin(c, source)
        c.pin_stamp = _stamp(msg)
        c.foreign.pop(source, None)
        how = "signed" if self.signing is not None else "unauthenticated: only signing proves it"
        self.note(
            f"{c.spec.label}: its autopilot now speaks from {_where(*source[0])} (the old "
            f"source, {_where(key, before)}, silent for {silent:.1f} s: a reboot, a "
            f"router restart or a NAT rebinding): pinned to it anew ({how})"
        )

    def _dropped(self, c: Contact, why: tuple[str, str] | None) -> None:
        """A reading ``c`` did not keep (:meth:`Contact.take`'s reason and line): said
        once per boat and reason."""
        if why:
            line = f"{why[1]} (further such readings are dropped without a note)"
            self.note(line, once=why[2] if len(why) > 2 else (why[0], c.robot))

    def _foreign(self, c: Contact, source: tuple, msg) -> None:
        """A message claiming ``c``'s system from another source: dropped, counted, and
        warned about once per source (before the start, another autopilot heartbeat is
        a conflict that stops the flight)."""
        place, src, comp = source
        c.foreign[source] += 1
        if _autopilot_heartbeat(msg):
            line = (
                f"{c.spec.label}: {_where(*place)} system {src} component {comp} also claims "
                f"this boat (its autopilot is {_where(*c.pin[0])} component {c.pin[2]})"
            )
            if not self.started:
                self.conflicts.append(line)
        else:
            line = (
                f"{c.spec.label}: {msg.get_type()} from {_where(*place)} system {src} component "
                f"{comp} is not from the boat's autopilot ({_where(*c.pin[0])} component "
                f"{c.pin[2]}; a companion's readings need --value-component)"
            )
        self.note(
            f"warning: {line}: dropped (further ones are counted)",
            once=("foreign", c.robot, source),
        )

    def _hear(self, c: Contact, kind: str, msg, wall: float) -> None:
        c.last[kind] = wall
        if kind == "HEARTBEAT":
            c.heartbeat(msg, wall)
        elif kind == "GLOBAL_POSITION_INT":
            c.position(msg, wall)
        elif kind == "GPS_RAW_INT":
            c.gps(msg, wall)
        elif kind == "SYSTEM_TIME":
            c.clock.system_time(msg.time_unix_usec, msg.time_boot_ms)
        elif kind == "NAMED_VALUE_FLOAT" and c.spec.value_component is None:
            self._dropped(c, c.named_value(msg, wall, c.clock))
        elif kind == "MISSION_ITEM_REACHED":
            c.reached(msg.seq)
        elif kind == "POSITION_TARGET_GLOBAL_INT":
            c.reported_target(msg, wall)
        elif kind == "COMMAND_ACK":
            if getattr(msg, "target_system", 0) in (0, self.source_system):
                c.acks[int(msg.command)] = int(msg.result)
        elif kind == "PARAM_VALUE":
            c.param_value(msg)
        elif kind == "HOME_POSITION":
            c.home = (msg.latitude / 1e7, msg.longitude / 1e7)
        if c.exchange is not None and kind in MISSION_REPLIES:
            c.exchange.on_message(msg, time.monotonic())


def _stamp(msg) -> int:
    """A signed message's signing timestamp (10 µs since 2015), 0 if unsigned."""
    if not msg.get_signed():
        return 0
    buf = bytes(msg.get_msgbuf())
    return int.from_bytes(buf[-12:-6], "little")


def _autopilot_heartbeat(msg) -> bool:
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.type not in NOT_VEHICLES
        and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
    )


def _where(key: str, address) -> str:
    if address is None:
        return key
    host, port = address[:2]
    return f"{host}:{port}"
