"""The MAVLink mission protocol (mavlink.io, "Mission Protocol"), both sides, as state
machines that never block: each is fed the messages of its peer and ticked with the
clock, so one boat's slow upload never holds up another boat.

Upload (:class:`Upload`, the ground side): MISSION_COUNT → the vehicle asks for each
item with MISSION_REQUEST_INT (or the deprecated MISSION_REQUEST) → MISSION_ITEM_INT →
… → MISSION_ACK. The uploader re-sends MISSION_COUNT if no request comes within the
default timeout (1.5 s), re-sends the item asked for if nothing follows it within 1.5 s,
and gives up after 5 retries in a row.

Receive (:class:`Receive`, the vehicle side, for rehearsal boats): on MISSION_COUNT it
asks for items in order, asking again for an item that does not come within the item
timeout (250 ms), and cancels after 5 retries in a row (MISSION_ACK
MAV_MISSION_OPERATION_CANCELLED), as ArduPilot's GCS_MAVLINK mission handling does.
Download (:class:`Download`, the ground side): MISSION_REQUEST_LIST → the vehicle
answers MISSION_COUNT → the downloader asks for each item in turn with
MISSION_REQUEST_INT → MISSION_ITEM_INT → … → the downloader ends it with MISSION_ACK
(MAV_MISSION_ACCEPTED). Timeouts and retries are the upload's: 1.5 s for an answer,
5 retries in a row, and then it gives up.

Send (:class:`Send`, the vehicle side of a download, for rehearsal boats), as
ArduPilot's ``libraries/GCS_MAVLink/MissionItemProtocol.cpp`` does it
(``handle_mission_request_list``, ``handle_mission_request_int``): it keeps no state
of its own; MISSION_REQUEST_LIST is answered with MISSION_COUNT, each
MISSION_REQUEST_INT with that item (addressed to whoever asked), a seq beyond the list
with MISSION_ACK MAV_MISSION_INVALID_SEQUENCE, and either of them with MISSION_ACK
MAV_MISSION_DENIED while an upload is being received. The downloader's closing
MISSION_ACK needs no answer.

``mission_type`` (MISSION or FENCE) travels in every message (MAVLink 2).
"""

from __future__ import annotations

from collections.abc import Callable

from aslap.live.link import mavlink

TIMEOUT = 1.5
ITEM_TIMEOUT = 0.25
RETRIES = 5


def result_name(code: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(int(code))
    return entry.name if entry is not None else f"result {code}"


def _for(msg, mav) -> bool:
    """Whether ``msg`` is addressed to ``mav``'s system (or carries no target)."""
    return getattr(msg, "target_system", mav.srcSystem) == mav.srcSystem


class _Ground:
    """The ground side's timing, shared by :class:`Upload` and :class:`Download`: what
    was sent last is sent again if nothing answers it within :data:`TIMEOUT`, and the
    exchange gives up after :data:`RETRIES` retries in a row."""

    done: bool
    error: str | None
    _last: tuple | None
    _deadline: float
    _retries: int

    def _again(self, now: float) -> None:
        raise NotImplementedError

    def tick(self, now: float) -> None:
        if self.done or self._last is None or now < self._deadline:
            return
        if self._retries >= RETRIES:
            self.done = True
            self.error = f"did not answer (no reply after {RETRIES} retries)"
            return
        self._retries += 1
        self._again(now)


class Upload(_Ground):
    """Upload ``items`` (MISSION_ITEM_INT messages of one ``mission_type``) to
    (``system``, ``component``) through ``mav`` (a pymavlink ``MAVLink``: anything with
    the ``*_send`` methods, ``send(msg)`` and ``srcSystem``).

    Call :meth:`start`, then :meth:`on_message` with every message from that vehicle and
    :meth:`tick` regularly; :attr:`done` turns True, with :attr:`error` None on
    MAV_MISSION_ACCEPTED or a line saying why not."""

    def __init__(self, mav, system: int, component: int, items: list, mission_type: int):
        self.mav, self.system, self.component = mav, system, component
        self.items, self.mission_type = items, mission_type
        self.done, self.error = False, None
        self._last = None  # what was sent last: ("count",) or ("item", seq)
        self._deadline = 0.0
        self._retries = 0

    def start(self, now: float) -> None:
        self._send_count(now)

    def _send_count(self, now: float) -> None:
        self.mav.mission_count_send(self.system, self.component, len(self.items), self.mission_type)
        self._last, self._deadline = ("count",), now + TIMEOUT

    def _send_item(self, seq: int, now: float) -> None:
        self.mav.send(self.items[seq])
        self._last, self._deadline = ("item", seq), now + TIMEOUT

    def on_message(self, msg, now: float) -> None:
        if self.done or getattr(msg, "mission_type", 0) != self.mission_type:
            return
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not _for(msg, self.mav):
                return
            if 0 <= msg.seq < len(self.items):
                if self._last != ("item", msg.seq):
                    self._retries = 0
                self._send_item(msg.seq, now)
        elif kind == "MISSION_ACK":
            if not _for(msg, self.mav):
                return
            if self._last is None:
                return
            self.done = True
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                self.error = f"refused it ({result_name(msg.type)})"

    def _again(self, now: float) -> None:
        if self._last == ("count",):
            self._send_count(now)
        else:
            self._send_item(self._last[1], now)


class Download(_Ground):
    """Download the items of one ``mission_type`` from (``system``, ``component``)
    through ``mav`` (as :class:`Upload`'s).

    Call :meth:`start`, then :meth:`on_message` with every message from that vehicle and
    :meth:`tick` regularly; :attr:`done` turns True, with :attr:`error` None and
    :attr:`items` the MISSION_ITEM_INT messages in seq order, or :attr:`error` a line
    saying why not (and :attr:`items` what came before it)."""

    def __init__(self, mav, system: int, component: int, mission_type: int):
        self.mav, self.system, self.component = mav, system, component
        self.mission_type = mission_type
        self.done, self.error = False, None
        self.items: list = []
        self._count: int | None = None  # from MISSION_COUNT
        self._last = None  # what was sent last: ("list",) or ("request", seq)
        self._deadline = 0.0
        self._retries = 0

    def start(self, now: float) -> None:
        self._send_list(now)

    def _send_list(self, now: float) -> None:
        self.mav.mission_request_list_send(self.system, self.component, self.mission_type)
        self._last, self._deadline = ("list",), now + TIMEOUT

    def _request(self, now: float) -> None:
        seq = len(self.items)
        self.mav.mission_request_int_send(self.system, self.component, seq, self.mission_type)
        self._last, self._deadline = ("request", seq), now + TIMEOUT

    def _finish(self) -> None:
        self.mav.mission_ack_send(
            self.system, self.component, mavlink.MAV_MISSION_ACCEPTED, self.mission_type
        )
        self.done = True

    def on_message(self, msg, now: float) -> None:
        if self.done or self._last is None or not _for(msg, self.mav):
            return
        if getattr(msg, "mission_type", 0) != self.mission_type:
            return
        kind = msg.get_type()
        if kind == "MISSION_COUNT" and self._count is None:
            self._count, self._retries = int(msg.count), 0
            if self._count == 0:
                self._finish()
            else:
                self._request(now)
        elif kind == "MISSION_ITEM_INT" and self._count is not None:
            if msg.seq != len(self.items):
                return  # a repeat, or out of order: the request stands
            self.items.append(msg)
            self._retries = 0
            if len(self.items) == self._count:
                self._finish()
            else:
                self._request(now)
        elif kind == "MISSION_ACK":
            self.done = True
            self.error = f"refused it ({result_name(msg.type)})"

    def _again(self, now: float) -> None:
        if self._last == ("list",):
            self._send_list(now)
        else:
            self._request(now)


class Receive:
    """The vehicle side of an upload: ``accept(items, mission_type)`` is called with the
    complete item list and returns the MISSION_ACK result (MAV_MISSION_ACCEPTED keeps
    it). Feed :meth:`on_message` every message to this vehicle; :meth:`tick` regularly."""

    def __init__(self, link, accept: Callable[[list, int], int]):
        self.link, self.accept = link, accept
        self._peer: tuple[int, int] | None = None
        self._count = 0
        self._items: list = []
        self._type = 0
        self._deadline = 0.0
        self._retries = 0
        self._acked: tuple | None = None  # the last upload's (peer, type, count, result)

    @property
    def active(self) -> bool:
        return self._peer is not None

    def on_message(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            self._peer = (msg.get_srcSystem(), msg.get_srcComponent())
            self._count, self._items, self._type = int(msg.count), [], int(msg.mission_type)
            self._retries = 0
            if self._count == 0:
                self._finish(self.accept([], self._type))
            else:
                self._request(now)
        elif kind == "MISSION_ITEM_INT" and self._peer is None and self._acked is not None:
            peer, kind_, count, result = self._acked  # its last item again: the ACK was lost
            if (msg.get_srcSystem(), msg.get_srcComponent()) == peer and msg.seq == count - 1:
                if msg.mission_type == kind_:
                    self.link.mav.mission_ack_send(*peer, result, kind_)
        elif kind == "MISSION_ITEM_INT" and self._peer is not None:
            if msg.mission_type != self._type or msg.seq != len(self._items):
                return  # a repeat of an item already taken, or out of order: ask again
            self._items.append(msg)
            self._retries = 0
            if len(self._items) == self._count:
                self._finish(self.accept(self._items, self._type))
            else:
                self._request(now)

    def _request(self, now: float) -> None:
        system, component = self._peer
        self.link.mav.mission_request_int_send(system, component, len(self._items), self._type)
        self._deadline = now + ITEM_TIMEOUT

    def _finish(self, result: int) -> None:
        system, component = self._peer
        self.link.mav.mission_ack_send(system, component, result, self._type)
        self._acked = (self._peer, self._type, self._count, result)
        self._peer = None

    def tick(self, now: float) -> None:
        if self._peer is None or now < self._deadline:
            return
        if self._retries >= RETRIES:
            self._finish(mavlink.MAV_MISSION_OPERATION_CANCELLED)
            return
        self._retries += 1
        self._request(now)


class Send:
    """The vehicle side of a download (see the module notes): ``items_of(mission_type)``
    gives the stored MISSION_ITEM_INT items of that type (None: a type it does not
    keep), ``receiving()`` whether an upload is under way. Feed :meth:`on_message` the
    MISSION_REQUEST_LIST, MISSION_REQUEST_INT and MISSION_ACK messages to this vehicle."""

    def __init__(self, link, items_of: Callable[[int], list | None], receiving: Callable[[], bool]):
        self.link, self.items_of, self.receiving = link, items_of, receiving

    def on_message(self, msg, now: float | None = None) -> None:
        kind = msg.get_type()
        if kind not in ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT"):
            return  # the downloader's closing MISSION_ACK needs no answer
        peer, mission_type = (msg.get_srcSystem(), msg.get_srcComponent()), msg.mission_type
        mav = self.link.mav
        if self.receiving():
            mav.mission_ack_send(*peer, mavlink.MAV_MISSION_DENIED, mission_type)
            return
        items = self.items_of(mission_type)
        if items is None:
            mav.mission_ack_send(*peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
        elif kind == "MISSION_REQUEST_LIST":
            mav.mission_count_send(*peer, len(items), mission_type)
        elif not 0 <= msg.seq < len(items):
            mav.mission_ack_send(*peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
        else:
            it = items[msg.seq]
            mav.mission_item_int_send(
                *peer, msg.seq, it.frame, it.command, 0, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type,
            )  # fmt: skip
