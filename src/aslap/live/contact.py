"""One boat as ``aslap fly`` sees it: its link, mode and arming, clock and track, the
readings it sent that wait to be placed or told, and the target aslap gave it.

Who is in charge follows from the boat's own heartbeat: aslap commands a boat only while
it is armed and in GUIDED (Rover custom mode 15), or AUTO with ``--command mission``. Any
other mode means the crew has taken over; a boat whose heartbeats stop for
``--link-timeout`` seconds is lost. Both stop the commands to that boat only.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from aslap.live.fleet import Vehicle
from aslap.live.link import ARMED, AUTO, GUIDED, MODES, NOT_VEHICLES, mavlink
from aslap.live.track import Clock, Track, distance_m

#: Readings remembered for dropping repeats of a packet (a few minutes at 10 Hz).
REMEMBER = 4096


class Contact:
    """A boat of the fleet (:class:`~aslap.live.fleet.Vehicle`) on its ``link``."""

    def __init__(
        self,
        spec: Vehicle,
        link,
        mission: bool,
        bounds: tuple[float, float],
        radius: float,
        reach: float,
    ):
        self.spec, self.link, self.mission = spec, link, mission
        self.radius = radius  # arrival: a fix this close to the target (m)
        self.reach = reach  # MISSION_ITEM_REACHED counts this close to it (m)
        self.robot = spec.robot
        self.sysid: int | None = spec.sysid
        self.compid = 1
        self.bounds = bounds  # the sensor's range check (physical units)
        self.heard: float | None = None  # wall time of the latest heartbeat
        self.mode: int | None = None
        self.armed = False
        self.lost = False
        self.clock, self.track = Clock(), Track()
        self.pending: list[tuple[str, float, float]] = []  # ("boot" | "utc", t, value)
        self.ready: list[tuple] = []  # (robot, utc, lat, lon, value, boot_s, cell)
        self._recent: deque = deque(maxlen=REMEMBER)
        self._recent_set: set = set()
        self.target: tuple[float, float, int] | None = None  # lat, lon, cell
        self.target_boot = -math.inf  # the boat's time when the target was set
        self.sent = -math.inf  # wall time the target was last sent
        self.arrived_at: float | None = None  # perf time of arrival
        self.need_boot: float | None = None  # needs a decision on readings since this
        self.commanding = False
        self.decisions = 0
        self.readings = 0
        self.last_value: float | None = None
        self.dropped = {"nan": 0, "range": 0, "old": 0}
        self.upload = None
        self.tail = None
        self.acks: dict[int, int] = {}  # command → the latest COMMAND_ACK's result
        # --command mission: "uploading", "failed", "current" (made current, not yet
        # acknowledged) or "flying"; a dry run's last target announced
        self.mission_state: str | None = None
        self.announced: tuple | None = None
        # With a budget: the cells of the way home to upload as one mission (--command
        # mission), and whether the boat is home for good (aslap no longer commands it).
        self.route: list[tuple[float, float]] | None = None
        self.finished = False

    # ------------------------------------------------------------------ hearing it
    @property
    def mode_name(self) -> str:
        if self.mode is None:
            return "?"
        return MODES.get(self.mode, f"mode {self.mode}")

    @property
    def commandable(self) -> bool:
        wanted = AUTO if self.mission else GUIDED
        return (
            not self.lost and self.armed and self.mode == wanted and self.track.latest is not None
        )

    def heartbeat(self, msg, wall: float) -> None:
        if msg.type in NOT_VEHICLES or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return  # a companion computer or a ground station on the same system
        self.compid = msg.get_srcComponent()
        self.heard = wall
        self.mode = int(msg.custom_mode)
        self.armed = bool(msg.base_mode & ARMED)

    def position(self, msg, wall: float) -> None:
        self.clock.heard(msg.time_boot_ms, wall)
        if not self.track.add(msg.time_boot_ms / 1e3, msg.lat / 1e7, msg.lon / 1e7):
            self.clock.reset()  # a reboot: its clock starts again
            self.clock.heard(msg.time_boot_ms, wall)
        if self.target is not None and self.arrived_at is None:
            d = self.distance()
            if d is not None and d <= self.radius:
                self.arrived_at = time.perf_counter()

    def reached(self) -> None:
        """MISSION_ITEM_REACHED: an arrival if the boat is near its target (a late one
        for the target before is not)."""
        d = self.distance()
        if self.arrived_at is None and d is not None and d <= self.reach:
            self.arrived_at = time.perf_counter()

    def value(self, msg, wall: float) -> tuple[str, str] | None:
        """A NAMED_VALUE_FLOAT of this boat's sensor: kept to be placed, or why not, as
        :meth:`take` says (None: kept, or a repeat, or another name)."""
        name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
        if name.rstrip("\x00") != self.spec.value_name:
            return None
        self.clock.heard(msg.time_boot_ms, wall)
        key = (int(msg.time_boot_ms), float(msg.value))
        if key in self._recent_set:
            return None
        if len(self._recent) == self._recent.maxlen:
            self._recent_set.discard(self._recent[0])
        self._recent.append(key)
        self._recent_set.add(key)
        return self.take("boot", msg.time_boot_ms / 1e3, float(msg.value))

    def take(self, kind: str, t: float, value: float) -> tuple[str, str] | None:
        """Keep a reading (``kind`` "boot": ``t`` on the boat's clock; "utc") to be
        placed, or say why not: (the reason, a line)."""
        if not math.isfinite(value):
            self.dropped["nan"] += 1
            return "nan", f"robot {self.robot}: a reading of {value} dropped (not a number)"
        lo, hi = self.bounds
        if not lo <= value <= hi:
            self.dropped["range"] += 1
            return "range", (
                f"robot {self.robot}: a reading of {value:g} dropped (outside {lo:g}..{hi:g}, "
                "±10 sd of the survey)"
            )
        self.pending.append((kind, t, value))
        return None

    def place(self, cells_of=None) -> None:
        """Place the pending readings that the track now covers (:mod:`.track`);
        ``cells_of(lat, lon)``: their cells (arrays; -1 outside), kept with them."""
        offset = self.clock.offset
        if offset is None or not self.pending:
            return
        keep, placed = [], []
        for kind, t, value in self.pending:
            boot = t if kind == "boot" else t - offset
            where = self.track.at(boot)
            if where == "wait":
                keep.append((kind, t, value))
            elif where == "old":
                self.dropped["old"] += 1
            else:
                placed.append((self.robot, boot + offset, where[0], where[1], value, boot))
        self.pending = keep
        if placed:
            if cells_of is None:
                cells = [-1] * len(placed)
            else:
                cells = cells_of(np.array([p[2] for p in placed]), np.array([p[3] for p in placed]))
            self.ready += [(*p, int(c)) for p, c in zip(placed, cells, strict=True)]
            self.readings += len(placed)
            self.last_value = placed[-1][4]

    # ------------------------------------------------------------------ commanding it
    def distance(self) -> float | None:
        if self.target is None or self.track.latest is None:
            return None
        _, lat, lon = self.track.latest
        return distance_m(lat, lon, self.target[0], self.target[1])

    def set_target(self, lat: float, lon: float, cell: int) -> None:
        self.target = (lat, lon, cell)
        self.target_boot = self.track.latest[0] if self.track.latest else -math.inf
        self.arrived_at = None
        self.need_boot = None
        self.sent = -math.inf

    def needs_decision(self) -> bool:
        return self.need_boot is not None or self.arrived_at is not None

    def read_since(self, boot: float, cell: int | None = None) -> bool:
        """Whether a reading ready to be told was taken at or after ``boot`` (and, with
        ``cell``, in that cell)."""
        return any(r[5] >= boot and (cell is None or r[6] == cell) for r in reversed(self.ready))
