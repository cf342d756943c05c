"""The streams ``aslap fly`` asks each boat for, and the watch on them: a stream that
stops is asked for again and said once, and a boat whose fix or position stream
stopped is neither commanded nor given readings until both flow again.

**Why they stop.** A reboot forgets every ``SET_MESSAGE_INTERVAL`` (the intervals live
in RAM: ``GCS_MAVLINK::set_message_interval``, ``libraries/GCS_MAVLink/GCS_Common.cpp``),
and another ground station's ``REQUEST_DATA_STREAM`` can change them
(``GCS_MAVLINK::handle_request_data_stream``). Nothing in MAVLink says a stream
stopped: GPS_RAW_INT just no longer comes, and ``fix_type`` would keep its last value,
so a GPS driver failure with frozen positions (``send_global_position_int`` sends its
last location whether or not it is current, "we send stale data") would go unseen.

**The watch** (:class:`Watch`, each pass of fly's loop): a stream is *stale* once
nothing of it has come for :func:`timeout` (five of its periods, at least 2 s) while
the boat's heartbeats still come (a silent link is the link timeout's; after a lost
link comes back its streams are timed from then). A stale stream is asked for again
every :data:`REASK_S` seconds, said once when it goes stale and once when it is back.
POSITION_TARGET_GLOBAL_INT is watched only in the mode aslap commands in (Rover sends
it only where the mode has a target). When GPS_RAW_INT goes stale the fix is taken as
lost (:meth:`~.contact.Contact.fix_stale`): the track is cut at the last fix it
confirmed, so no reading is placed on what it sent meanwhile. After a reboot (the boot
time goes back, :mod:`.track`) every stream is asked for again.
"""

from __future__ import annotations

from aslap.live.link import mavlink

#: GLOBAL_POSITION_INT's and GPS_RAW_INT's rate asked for (Hz).
POSITION_HZ = 5.0
#: Every stream asked for: message id → (name, Hz). GPS_RAW_INT at POSITION_HZ, since a
#: reading is placed only once a fix at its time is confirmed (:mod:`.contact`);
#: SYSTEM_TIME (the clock), POSITION_TARGET_GLOBAL_INT (where the boat is going) and
#: MISSION_CURRENT at 1 Hz.
ASKED = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: ("GLOBAL_POSITION_INT", POSITION_HZ),
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: ("GPS_RAW_INT", POSITION_HZ),
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: ("SYSTEM_TIME", 1.0),
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: ("POSITION_TARGET_GLOBAL_INT", 1.0),
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: ("MISSION_CURRENT", 1.0),
}
#: A stream is stale after this many of its periods without a message, and never
#: sooner than MIN_STALE_S (a loaded link delays a message by a fraction of a second).
STALE_PERIODS = 5
MIN_STALE_S = 2.0
#: A stale stream is asked for again this often (s).
REASK_S = 2.0
#: The streams without which a boat is neither commanded nor given readings.
POSITION_STREAMS = ("GLOBAL_POSITION_INT", "GPS_RAW_INT")


def timeout(hz: float) -> float:
    """How long a stream at ``hz`` may be silent before it is stale (s)."""
    return max(STALE_PERIODS / hz, MIN_STALE_S)


def ask_all(radio, c) -> None:
    """Ask ``c`` for every stream of :data:`ASKED` (SET_MESSAGE_INTERVAL, µs)."""
    for msg_id, (_, hz) in ASKED.items():
        radio.command(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)


class Watch:
    """One boat's streams: which are stale, and when each was last asked for again."""

    def __init__(self) -> None:
        self.stale: dict[str, float] = {}  # name → wall time it was last asked for
        self.since = -float("inf")  # the link came back then: streams timed from there

    @property
    def positions_fresh(self) -> bool:
        return not any(n in self.stale for n in POSITION_STREAMS)

    def check(self, c, wall: float, ask) -> list[str]:
        """The lines due for ``c`` now; ``ask(c, msg_id, hz)`` asks for a stream again."""
        if c.heard is None or c.lost or wall - c.heard > MIN_STALE_S:
            return []  # a silent link is not a stopped stream
        out = []
        for msg_id, (name, hz) in ASKED.items():
            last = c.last.get(name)
            if last is None or (name == "POSITION_TARGET_GLOBAL_INT" and c.mode != c.wanted):
                continue
            last = max(last, self.since)
            if wall - last > timeout(hz):
                if name not in self.stale:
                    out.append(
                        f"warning: {c.spec.label}: no {name} for {wall - last:.1f} s (a reboot "
                        "or another ground station can stop a stream): asked for it again"
                        + (
                            "; not commanded and no reading placed until it flows"
                            if name in POSITION_STREAMS
                            else ""
                        )
                    )
                    if name == "GPS_RAW_INT":
                        c.fix_stale()
                    self.stale[name] = wall
                    ask(c, msg_id, hz)
                elif wall - self.stale[name] >= REASK_S:
                    self.stale[name] = wall
                    ask(c, msg_id, hz)
            elif name in self.stale:
                del self.stale[name]
                out.append(f"{c.spec.label}: {name} flowing again")
        return out
