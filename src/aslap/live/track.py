"""Where and when a boat took a reading: its clock and its track.

**Time.** A reading's time is the vehicle's clock mapped to UTC. MAVLink messages carry
``time_boot_ms`` (ms since the autopilot booted); SYSTEM_TIME pairs it with
``time_unix_usec`` (UTC from GPS), so UTC = ``time_boot_ms``/1000 + (unix − boot) of the
latest SYSTEM_TIME. Until a SYSTEM_TIME with a valid UTC (non-zero) has arrived, the
offset is estimated from the receive times: the smallest (receive wall time −
``time_boot_ms``/1000) seen, that is the least delayed message, which is at most one
link latency late. A ``time_boot_ms`` that jumps back by more than a second is a reboot:
the track starts afresh.

**Place.** Each reading is placed at the boat's position at its time, interpolated
linearly in latitude and longitude between the two GLOBAL_POSITION_INT fixes around it
(over a few metres between fixes at ≥ 5 Hz the straight line is the boat's path to
well under a GPS error). A reading newer than the latest fix waits for the next fix; one
older than the earliest fix kept (:data:`KEEP` seconds of track) cannot be placed and
is dropped. Where the GPS fix was lost the track is *broken* (:meth:`Track.cut`): a
reading between the last fix before the loss and the first after it is not placed
(where the boat went meanwhile is unknown).
"""

from __future__ import annotations

import bisect
import math
from collections import Counter

#: Seconds of track kept for placing readings.
KEEP = 600.0


class Clock:
    """A vehicle's ``time_boot_ms`` → UTC seconds (see the module notes)."""

    def __init__(self) -> None:
        self.system: float | None = None  # UTC − boot time, from SYSTEM_TIME
        self.received: float | None = None  # the same, from receive times

    def heard(self, boot_ms: int, wall: float) -> None:
        offset = wall - boot_ms / 1e3
        if self.received is None or offset < self.received:
            self.received = offset

    def system_time(self, time_unix_usec: int, boot_ms: int) -> None:
        if time_unix_usec > 0:
            self.system = time_unix_usec / 1e6 - boot_ms / 1e3

    @property
    def offset(self) -> float | None:
        return self.system if self.system is not None else self.received

    def utc(self, boot_ms: float) -> float | None:
        off = self.offset
        return None if off is None else boot_ms / 1e3 + off

    def reset(self) -> None:
        self.system = self.received = None


class Track:
    """Fixes (boot time s, lat, lon) in time order, :data:`KEEP` seconds of them."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.lat: list[float] = []
        self.lon: list[float] = []
        self.breaks: list[float] = []  # boot times after which a fix was lost
        self.first = float("inf")  # the first fix since boot (before it: no place known)

    def cut(self, boot_s: float) -> None:
        """The fix was lost after ``boot_s``: drop the fixes after it (stale positions)
        and break the track there."""
        i = bisect.bisect_right(self.t, boot_s)
        del self.t[i:], self.lat[i:], self.lon[i:]
        if self.t and (not self.breaks or self.breaks[-1] < self.t[-1]):
            self.breaks.append(self.t[-1])

    def add(self, boot_s: float, lat: float, lon: float) -> bool:
        """Add a fix; False if it is a reboot (time went back a second or more), after
        which the track holds only this fix."""
        reboot = bool(self.t) and boot_s < self.t[-1] - 1.0
        if reboot:
            self.t, self.lat, self.lon, self.breaks = [], [], [], []
            self.first = float("inf")
        self.first = min(self.first, boot_s)
        if self.t and boot_s <= self.t[-1]:
            if boot_s == self.t[-1] or boot_s < self.t[0]:
                return not reboot
            i = bisect.bisect_left(self.t, boot_s)  # a late packet: keep the order
            self.t.insert(i, boot_s)
            self.lat.insert(i, lat)
            self.lon.insert(i, lon)
            return True
        self.t.append(boot_s)
        self.lat.append(lat)
        self.lon.append(lon)
        if self.t[-1] - self.t[0] > 2 * KEEP:
            cut = bisect.bisect_left(self.t, self.t[-1] - KEEP)
            del self.t[:cut], self.lat[:cut], self.lon[:cut]
            self.breaks = [b for b in self.breaks if b >= self.t[0]]
        return not reboot

    @property
    def latest(self) -> tuple[float, float, float] | None:
        return (self.t[-1], self.lat[-1], self.lon[-1]) if self.t else None

    def at(self, boot_s: float) -> tuple[float, float] | str:
        """The position at ``boot_s``, or ``"wait"`` (no fix after it yet), ``"old"``
        (before the track kept) or ``"gap"`` (where the fix was lost)."""
        if not self.t or boot_s > self.t[-1]:
            return "wait"
        if boot_s < self.t[0]:
            return "old"
        i = bisect.bisect_left(self.t, boot_s)
        if self.t[i] == boot_s:
            return self.lat[i], self.lon[i]
        t0, t1 = self.t[i - 1], self.t[i]
        if any(t0 <= b < t1 for b in self.breaks):
            return "gap"
        w = (boot_s - t0) / (t1 - t0)
        return (
            self.lat[i - 1] + w * (self.lat[i] - self.lat[i - 1]),
            self.lon[i - 1] + w * (self.lon[i] - self.lon[i - 1]),
        )


def place_pending(
    pending: list[tuple[str, float, float]], offset: float, track: Track, fix_until: float
) -> tuple[list, list, Counter]:
    """Place readings ``pending`` as (``"boot"`` | ``"utc"``, time s, value) on ``track``
    (see the module notes); ``offset``: the clock's UTC − boot time; ``fix_until``: the
    boot time up to which a fix is confirmed (a reading after it waits). Returns those
    still waiting (as given), those placed as (UTC s, lat, lon, value, boot s), and the
    count of those dropped by reason: ``"nofix"`` (before the first fix, or where the
    fix was lost) or ``"old"`` (before the track kept)."""
    keep, placed, dropped = [], [], Counter()
    for kind, t, value in pending:
        boot = t if kind == "boot" else t - offset
        where = track.at(boot) if boot <= fix_until else "wait"
        if where == "wait":
            keep.append((kind, t, value))
        elif where == "old":
            dropped["nofix" if boot < track.first else "old"] += 1
        elif where == "gap":
            dropped["nofix"] += 1
        else:
            placed.append((boot + offset, where[0], where[1], value, boot))
    return keep, placed, dropped


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Great-circle distance in metres (haversine, mean Earth radius)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * 6_371_008.8 * math.asin(min(1.0, math.sqrt(a)))
