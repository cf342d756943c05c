"""Stalls say so: what keeps a boat from being decided for, found each pass of the
loop and said at most once a minute per boat and kind while it lasts.

- **No readings**: none heard from a boat for :data:`SILENT_S` seconds (its sensor or
  logger stopped, or ``--value-name`` / ``--value-component`` name the wrong sender).
- **Not closing on its target**: a commanded boat that got no closer than
  :data:`CLOSER_M` in :data:`CLOSING_S` seconds: it may not take aslap's commands
  (``SYSID_ENFORCE`` 1 with ``SYSID_MYGCS`` not aslap's ``--source-system``, on
  ArduPilot 4.7+ MAV_OPTIONS bit 0 and MAV_GCS_SYSID: ``GCS_Common.cpp``,
  ``accept_packet``), or something holds it (a fence edge, a
  shore, the crew's RC).
- **Readings waiting on a later fix**: the oldest reading waiting is more than
  :data:`AHEAD_S` seconds newer than the latest fix: the fix is lost, or (a sonde log,
  ``--readings-log``) the logger's clock runs that far ahead of the boat's GPS time, and
  its readings would wait for ever.
"""

from __future__ import annotations

import math

SILENT_S = 10.0
CLOSING_S = 20.0
CLOSER_M = 1.0
AHEAD_S = 5.0
#: A stall is said again after this many seconds while it lasts.
REPEAT_S = 60.0


class Health:
    """Watches the boats; :meth:`check` returns the lines due now."""

    def __init__(self):
        self._said: dict[tuple, float] = {}
        self._closing: dict[int, tuple] = {}  # robot → (target, best distance, since)

    def _due(self, key: tuple, wall: float) -> bool:
        if wall - self._said.get(key, -math.inf) < REPEAT_S:
            return False
        self._said[key] = wall
        return True

    def check(self, contacts, wall: float) -> list[str]:
        out = []
        for c in contacts:
            for kind, line in self._stalls(c, wall):
                if self._due((c.robot, kind), wall):
                    out.append(f"warning: {c.spec.label}: {line}")
        return out

    def _stalls(self, c, wall: float):
        if c.heard is None or c.lost:
            return
        last = c.last_reading
        if c.tail is None and (last is None or wall - last > SILENT_S):
            since = "yet" if last is None else f"for {wall - last:.0f} s"
            yield (
                "silent",
                (
                    f"no reading {since} (NAMED_VALUE_FLOAT {c.spec.value_name!r}"
                    + (
                        f" from component {c.spec.value_component}"
                        if c.spec.value_component is not None
                        else ""
                    )
                    + ")"
                ),
            )
        ahead = c.waiting_s()
        if ahead > AHEAD_S:
            why = (
                "its logger's clock runs ahead of the boat's GPS time"
                if c.tail is not None and c.has_fix
                else "its GPS fix is lost"
                if not c.has_fix
                else "their clock runs ahead of the boat's"
            )
            yield (
                "waiting",
                (
                    f"readings wait for a fix {ahead:.1f} s after the latest one ({why}; they are "
                    "placed once a fix covers their time)"
                ),
            )
        yield from self._not_closing(c, wall)

    def _not_closing(self, c, wall: float):
        d = c.distance()
        if not c.commanding or c.target is None or c.arrived_at is not None or d is None:
            self._closing.pop(c.robot, None)
            return
        target, best, since = self._closing.get(c.robot, (None, math.inf, wall))
        if target != c.target or d < best - CLOSER_M:
            self._closing[c.robot] = (c.target, d, wall)
            return
        if wall - since > CLOSING_S:
            yield (
                "closing",
                (
                    f"not closing on its target ({d:.0f} m away, no closer in "
                    f"{wall - since:.0f} s): does it take commands from aslap's system id? "
                    "(SYSID_ENFORCE, SYSID_MYGCS; on ArduPilot 4.7+ MAV_OPTIONS, MAV_GCS_SYSID), "
                    "or is something holding it?"
                ),
            )
