"""The traffic of ``aslap fly``: its links, its own heartbeat, and every message heard
handed to the boat (:class:`~.contact.Contact`) it came from.

A link is opened once however many boats share it (a radio mesh, a router). A message
goes to the boat whose system id sent it; a boat given no ``@SYSID`` locks onto the
first vehicle heartbeat on its link that no other boat of the fleet has taken
(heartbeats of ground stations and companion computers are not vehicles).
"""

from __future__ import annotations

import select
import time

from aslap.live.contact import Contact
from aslap.live.link import NOT_VEHICLES, SOURCE_COMPONENT, drain, mavlink, open_link

MISSION_REPLIES = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")


class Radio:
    """The fleet's links (``source_system``: aslap's system id); ``note`` prints a
    note."""

    def __init__(self, source_system: int, note):
        self.source_system, self.note = source_system, note
        self.links: dict[str, object] = {}
        self.contacts: list[Contact] = []
        self._beat = -float("inf")

    def link_for(self, connection):
        key = connection.device
        if key not in self.links:
            self.links[key] = open_link(connection, self.source_system, SOURCE_COMPONENT)
        return self.links[key]

    def close(self) -> None:
        for link in self.links.values():
            try:
                link.close()
            except OSError:
                pass

    def heartbeat(self, wall: float) -> None:
        """aslap's heartbeat on every link, once a second: an onboard controller, never
        a GCS (see :mod:`.link`)."""
        if wall - self._beat < 1.0:
            return
        self._beat = wall
        for link in self.links.values():
            link.mav.heartbeat_send(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )

    def command(self, c: Contact, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        c.link.mav.command_long_send(c.sysid, c.compid, command, 0, *p)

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
            for msg in drain(link):
                self._route(key, msg, wall)
        for c in self.contacts:
            if c.tail is not None:
                rows, notes = c.tail.poll()
                for line in notes:
                    self.note(line)
                for t, v in rows:
                    why = c.take("utc", t, v)
                    if why:
                        self.note(why[1], once=(why[0], c.robot))

    def _route(self, key: str, msg, wall: float) -> None:
        src = msg.get_srcSystem()
        kind = msg.get_type()
        for c in self.contacts:
            if c.spec.connection.device != key:
                continue
            if c.sysid is None:
                if kind != "HEARTBEAT" or msg.type in NOT_VEHICLES:
                    continue
                if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                    continue
                if any(o.sysid == src for o in self.contacts if o is not c and o.link is c.link):
                    continue
                c.sysid = src
            if src != c.sysid:
                continue
            self._hear(c, kind, msg, wall)
            return

    def _hear(self, c: Contact, kind: str, msg, wall: float) -> None:
        if kind == "HEARTBEAT":
            first = c.heard is None
            c.heartbeat(msg, wall)
            if first and c.heard is not None:
                self._beat = -float("inf")  # a udpin link could not answer it before
        elif kind == "GLOBAL_POSITION_INT":
            c.position(msg, wall)
        elif kind == "SYSTEM_TIME":
            c.clock.system_time(msg.time_unix_usec, msg.time_boot_ms)
        elif kind == "NAMED_VALUE_FLOAT" and c.tail is None:
            why = c.value(msg, wall)
            if why:
                self.note(why[1], once=(why[0], c.robot))
        elif kind == "MISSION_ITEM_REACHED":
            c.reached()
        elif kind == "COMMAND_ACK":
            c.acks[int(msg.command)] = int(msg.result)
        if c.upload is not None and kind in MISSION_REPLIES:
            c.upload.on_message(msg, time.monotonic())
