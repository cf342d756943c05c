"""One boat as ``aslap fly`` sees it: its pinned source, mode and arming, GPS fix,
clock and track, the readings it sent that wait to be placed or told, and the target
aslap gave it.

**Who is in charge.** aslap commands a boat only once it has been handed over: it was
armed in GUIDED (AUTO with ``--command mission``) when fly started, ``--take-control``
switched it, or the crew switched it into that mode during the flight. It stops at once
when the boat leaves that mode, is disarmed, loses its link (no heartbeat for
``--link-timeout`` s) or its 3-D fix, or when the crew gives it a target of their own:
the boat reports where it is going (POSITION_TARGET_GLOBAL_INT, ``GCS_Common.cpp``
``send_position_target_global_int``, from the mode's ``get_desired_location``), and a
target aslap did not send means a person sent it. A crew target holds until the boat
leaves the mode and is handed over again. A switch into GUIDED during the flight is a
handover only if the boat's first reported target after it is its own holding point
(near where it is): QGroundControl's "Go to location" (``MAV_CMD_DO_REPOSITION``)
switches a boat into GUIDED *and* sets the crew's target in one command
(``Rover/GCS_MAVLink_Rover.cpp``, ``handle_command_int_do_reposition``), and that boat
is the crew's. What the boat may report for a target of aslap's (the target, its
stopping point on arrival, an avoidance point) is :mod:`.reports`'. A target the boat
has reported back is not sent again: Rover's position targets do not time out
(``Rover/mode_guided.cpp``), and a re-send could land on a crew's go-to that the next
report would only then show.

**GPS** (``AP_GPS::send_mavlink_gps_raw``; ``GCS_Common.cpp``
``send_global_position_int``, which sends its last location whether or not the EKF has
one, "we send stale data"): a position is taken only while GPS_RAW_INT says 3-D fix
(``fix_type`` ≥ 3) and never at (0, 0). When the fix is lost the track is cut back to
the last fix time GPS_RAW_INT gives (``time_usec``, boot time) and broken there, so no
reading is placed on a frozen position nor across the gap.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque

import numpy as np

from aslap.live import reports
from aslap.live.fleet import Vehicle
from aslap.live.link import ARMED, AUTO, GUIDED, MODES, NOT_VEHICLES, mavlink
from aslap.live.streams import POSITION_STREAMS, Watch
from aslap.live.track import Clock, Track, distance_m, place_pending

#: Readings remembered for dropping repeats of a packet (a few minutes at 10 Hz).
REMEMBER = 4096
#: GPS_RAW_INT fix_type of a 3-D fix (GPS_FIX_TYPE_3D_FIX; AP_GPS GPS_OK_FIX_3D).
FIX_3D = 3
#: The stream's distance counts moves of at least this (m): GPS jitter is not charged.
JITTER_M = 3.0
#: A GPS_RAW_INT ``time_usec`` below this (s) is a boot time (ArduPilot's), not UTC.
BOOT_TIME_MAX = 1e8
#: Targets aslap sent in one handover remembered (a report may lag a new target).
SENT_KEPT = 64
#: How long a switch into GUIDED waits for the boat's first reported target before fly
#: says so (s of the boat's clock: five periods of the 1 Hz POSITION_TARGET_GLOBAL_INT
#: asked for); it goes on waiting, since under loss a report can be late.
HANDOVER_WAIT_S = 5.0
#: A report this close to a target aslap sent is its echo (m: int32 × 1e7 rounding is
#: about a centimetre).
ECHO_M = 0.5
#: The speeds of the last this many seconds count for a stopping point (:mod:`.reports`):
#: a boat reports the stopping point of its arrival up to a report period later.
SPEED_KEPT_S = 5.0


def reached_within(radius: float, cell: tuple[float, float]) -> float:
    """How near its target a boat may be for its MISSION_ITEM_REACHED to count as
    arrival (m): the acceptance ``radius``, or half the smaller side of a ``cell`` (m)
    if that is more (a boat may stop outside a small ``--radius``, within its own
    WP_RADIUS). Never near a whole cell: a move is to a neighbouring cell, so the boat
    that sent the REACHED of the target before stands about a cell from the new one, and
    that REACHED can still wait in the socket when the new target is set (a decision
    that took long); it must not count for the new one."""
    return max(float(radius), 0.5 * float(min(cell)))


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
        # The source pinned at the autopilot's first heartbeat: ((link, address), sysid,
        # compid), the sender that writes to it alone, what else claimed the boat, and
        # the address of the companion component (--value-component).
        self.pin: tuple | None = None
        self.pin_stamp = 0  # the newest signing timestamp its pinned autopilot sent
        self.mav = None
        self.foreign: Counter = Counter()
        self.companion = None
        self.companion_clock = Clock()
        self.bounds = bounds  # the sensor's range check (physical units)
        self.heard: float | None = None  # wall time of the latest heartbeat
        self.mode: int | None = None
        self.armed = False
        self.lost = False
        self.fix_type: int | None = None  # the latest GPS_RAW_INT's
        self.satellites: int | None = None
        self.fix_until = -math.inf  # boot time (s) up to which a fix is reported
        self.moved_m = 0.0  # the position stream's distance this flight (jitter filtered)
        self._anchor: tuple[float, float] | None = None  # the last fix counted
        self.home: tuple[float, float] | None = None  # HOME_POSITION (lat, lon)
        self.params: dict[str, float] = {}  # PARAM_VALUE answers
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
        # Handed over (see the module notes); the crew's own target seen; the targets
        # aslap sent since the handover (int32 degrees × 1e7).
        self.handed = False
        self.crew_target: tuple[int, int] | None = None
        self.sent_targets: deque = deque(maxlen=SENT_KEPT)
        self.confirmed = False  # the boat reported one of aslap's targets since the handover
        # A switch into GUIDED waiting for the boat's first reported target (the boat's
        # boot time at the switch, -inf before its first fix; module notes); the target
        # aslap sent now reported back (no resend).
        self.handing: float | None = None
        self.handing_said = False  # the wait was said (once per switch)
        self.known: list[tuple[float, float]] = []  # aslap's targets of earlier flights
        self.target_reported = False
        # aslap's targets when the crew's was seen: one reported after it landed after
        # the crew's go-to, which then is sent back (fly's crew_restore).
        self.before_crew: list[tuple[int, int]] = []
        self.restore_crew = False
        self.speeds: deque = deque()  # (boot s, ground speed m/s) of the last SPEED_KEPT_S
        self.news: list[str] = []  # lines for fly to say
        self.last: dict[str, float] = {}  # message name → wall time it was last heard
        self.watch = Watch()  # its streams (:mod:`.streams`)
        self.rebooted = False  # its boot time went back: ask for every stream again
        self.commanding = False
        self.decisions = 0
        self.readings = 0
        self.last_value: float | None = None
        self.last_reading: float | None = None  # wall time of the latest reading heard
        self.dropped = {"nan": 0, "range": 0, "old": 0, "nofix": 0}
        self.positions_dropped = {"zero": 0, "nofix": 0}
        self.exchange = None  # a mission or fence upload or download under way
        self.downloaded: list = []  # the items of the last download
        self.fence_changed = False  # aslap changed its fence: put the crew's back at exit
        self.tail = None
        self.latent = None  # its latent readings' intake (:class:`~.latent.LatentIntake`)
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
    def wanted(self) -> int:
        """The mode aslap commands the boat in."""
        return AUTO if self.mission else GUIDED

    @property
    def has_fix(self) -> bool:
        return self.fix_type is not None and self.fix_type >= FIX_3D

    @property
    def commandable(self) -> bool:
        return (
            self.handed
            and self.crew_target is None
            and not self.lost
            and self.armed
            and self.mode == self.wanted
            and self.has_fix
            and self.watch.positions_fresh
            and self.track.latest is not None
        )

    def why_not(self) -> str:
        """Why a boat that was commanded no longer is (for the line that says so)."""
        if self.lost:
            return "link lost"
        if not self.watch.positions_fresh:
            stopped = " and ".join(sorted(n for n in self.watch.stale if n in POSITION_STREAMS))
            return f"its {stopped} stopped coming"
        if not self.has_fix:
            return f"GPS fix lost (fix type {self.fix_type}, {self.satellites} satellites)"
        if self.crew_target is not None:
            lat, lon = self.crew_target[0] / 1e7, self.crew_target[1] / 1e7
            return (
                f"the crew gave it a target of their own ({lat:.7f}, {lon:.7f}); it stays "
                f"theirs until it leaves {self.mode_name} and is handed over again"
            )
        return self.mode_name + ("" if self.armed else ", disarmed")

    def heartbeat(self, msg, wall: float) -> None:
        if msg.type in NOT_VEHICLES or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return  # a companion computer or a ground station on the same system
        was = self.mode
        self.heard = wall
        self.mode = int(msg.custom_mode)
        self.armed = bool(msg.base_mode & ARMED)
        if self.mode != self.wanted:
            self.handed, self.crew_target, self.handing = False, None, None
            self.before_crew, self.restore_crew = [], False
        elif was is not None and was != self.wanted:
            # The crew switched it into the mode aslap commands in: in GUIDED, a handover
            # once its first reported target is its own holding point (module notes).
            if self.wanted == GUIDED:
                self.start_handing()
            else:
                self.handed = True

    def gps(self, msg, wall: float) -> None:
        """GPS_RAW_INT: the fix; losing it cuts and breaks the track (module notes).
        ``time_usec`` is the boot time of the last fix (AP_GPS::send_mavlink_gps_raw):
        readings are placed only up to the latest one reported with a fix, so none sits
        on a position that turns out to have been stale."""
        had = self.has_fix
        self.fix_type, self.satellites = int(msg.fix_type), int(msg.satellites_visible)
        last = msg.time_usec / 1e6
        boot_time = 0 < last < BOOT_TIME_MAX  # else a UTC time: no gate on it
        if self.has_fix:
            self.fix_until = max(self.fix_until, last) if boot_time else math.inf
        elif had:
            latest = self.track.latest
            if latest is not None:
                self.track.cut(min(last, latest[0]) if boot_time else latest[0])

    def start_handing(self) -> None:
        """Wait for the first reported target after a switch into GUIDED (module notes)."""
        self.handing = self.track.latest[0] if self.track.latest is not None else -math.inf
        self.handing_said = False

    def handing_overdue(self) -> bool:
        """True once per switch, when :data:`HANDOVER_WAIT_S` of the boat's own clock (its
        fixes) passed since it with no reported target: on the boat's clock, so neither
        the speed of a rehearsal nor a backlog in fly's sockets moves it."""
        latest = self.track.latest
        if self.handing is None or latest is None or self.handing_said:
            return False
        if self.handing == -math.inf:
            self.handing = latest[0]
        if latest[0] - self.handing > HANDOVER_WAIT_S:
            self.handing_said = True
        return self.handing_said

    def fix_stale(self) -> None:
        """GPS_RAW_INT stopped coming (:mod:`.streams`): the fix counts as lost until it
        is back, and the track is cut at the last fix it confirmed, so no reading is
        placed on what GLOBAL_POSITION_INT sent meanwhile (it may be a frozen place)."""
        latest = self.track.latest
        if latest is not None and self.has_fix:
            self.track.cut(min(self.fix_until, latest[0]))
        self.fix_type = None

    def position(self, msg, wall: float) -> None:
        if msg.lat == 0 and msg.lon == 0:
            self.positions_dropped["zero"] += 1  # sent before any fix
            return
        if not self.has_fix:
            self.positions_dropped["nofix"] += 1  # stale: the last location, resent
            return
        self.clock.heard(msg.time_boot_ms, wall)
        lat, lon = msg.lat / 1e7, msg.lon / 1e7
        boot = msg.time_boot_ms / 1e3  # the speeds kept by the boat's own clock
        if self.speeds and boot < self.speeds[-1][0] - 1.0:
            self.speeds.clear()  # a reboot
        self.speeds.append((boot, math.hypot(msg.vx, msg.vy) / 100.0))
        while self.speeds and self.speeds[0][0] < boot - SPEED_KEPT_S:
            self.speeds.popleft()
        if not self.track.add(msg.time_boot_ms / 1e3, lat, lon):
            self.clock.reset()  # a reboot: its clock starts again
            self.clock.heard(msg.time_boot_ms, wall)
            self.rebooted = True  # its intervals are forgotten (:mod:`.streams`)
            self.fix_until = -math.inf  # its fixes' boot times start again too
        self._move(lat, lon)
        if self.target is not None and self.arrived_at is None:
            d = self.distance()
            if d is not None and d <= self.radius:
                self.arrived_at = time.perf_counter()

    def _move(self, lat: float, lon: float) -> None:
        """Charge the stream's distance, GPS jitter filtered: a fix counts once it is
        :data:`JITTER_M` or more from the last one counted (a boat standing still, its
        fixes scattered by a metre or so, is charged nothing)."""
        if self._anchor is None:
            self._anchor = (lat, lon)
            return
        d = distance_m(self._anchor[0], self._anchor[1], lat, lon)
        if d >= JITTER_M:
            self.moved_m += d
            self._anchor = (lat, lon)

    def reached(self, seq: int | None = None) -> None:
        """MISSION_ITEM_REACHED: an arrival if the boat is near its target (a late one
        for the target before is not)."""
        d = self.distance()
        if self.arrived_at is None and d is not None and d <= self.reach:
            self.arrived_at = time.perf_counter()

    def remember_sent(self, lat: float, lon: float) -> None:
        """A target aslap sent (so that the boat's report of it is not the crew's)."""
        self.sent_targets.append((_e7(lat), _e7(lon)))

    @property
    def speed(self) -> float:
        """The fastest ground speed of the last :data:`SPEED_KEPT_S` seconds of the boat's
        clock (m/s)."""
        return max((v for _, v in self.speeds), default=0.0)

    def reported_target(self, msg, wall: float) -> None:
        """POSITION_TARGET_GLOBAL_INT: where the boat is going. The first after a switch
        into GUIDED hands the boat over if it is its holding point, else it is the
        crew's go-to; while aslap commands, a target that cannot be the boat's report of
        one aslap sent (:func:`.reports.ours`) is the crew's once the boat has reported
        one of aslap's (before that it may still report where it was going or holding:
        ``ModeGuided::_enter`` loiters where it is, and a resumed flight's boat still
        reports the killed flight's target). A target of aslap's reported after the
        crew's landed after their go-to: fly sends theirs back (module notes)."""
        at = (int(msg.lat_int), int(msg.lon_int))
        place = (at[0] / 1e7, at[1] / 1e7)
        latest = self.track.latest
        here = None if latest is None else (latest[1], latest[2])
        if self.handing is not None:
            self.handing = None
            if here is not None and (
                reports.holding(place, here, self.speed, self.params, self.radius)
                or reports.ours(place, self.known, here, None, self.speed, self.params, self.radius)
            ):
                self.handed = True
            else:
                self.crew_target = at
                self.news.append(
                    f"{self.spec.label}: switched to {self.mode_name} with a target of the "
                    f"crew's ({place[0]:.7f}, {place[1]:.7f}; a go-to, MAV_CMD_DO_REPOSITION): "
                    f"aslap leaves it to them until it leaves {self.mode_name} and is handed "
                    "over again"
                )
            return
        if self.crew_target is not None and self.before_crew:
            if any(_near(at, s, ECHO_M) for s in self.before_crew) and self.mode == GUIDED:
                self.restore_crew, self.before_crew = True, []
            return
        if not self.commanding or not self.sent_targets:
            return
        # The boat echoes a target it took to the int32 (while it drives there); only an
        # echo confirms a target and stops its re-sends. The other reports of aslap's
        # targets (a stopping point, an avoidance point) keep it aslap's.
        if any(_near(at, s, ECHO_M) for s in self.sent_targets):
            self.confirmed = True
            current = self.target
            if current is not None and _near(at, (_e7(current[0]), _e7(current[1])), ECHO_M):
                self.target_reported = True
            return
        sent = [(a / 1e7, b / 1e7) for a, b in self.sent_targets]
        target = None if self.target is None else self.target[:2]
        if reports.ours(place, sent, here, target, self.speed, self.params, self.radius):
            return
        if self.confirmed:
            self.crew_target = at
            self.before_crew = list(self.sent_targets)

    def param_value(self, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        self.params[name.rstrip("\x00")] = float(msg.param_value)

    def hear_companion(self, kind: str, msg, wall: float) -> tuple[str, str] | None:
        """A message of the companion component (``--value-component``): its readings,
        on its own clock."""
        if kind == "SYSTEM_TIME":
            self.companion_clock.system_time(msg.time_unix_usec, msg.time_boot_ms)
        elif kind == "NAMED_VALUE_FLOAT":
            return self.named_value(msg, wall, self.companion_clock)
        return None

    def named_value(self, msg, wall: float, clock: Clock | None = None):
        """A NAMED_VALUE_FLOAT from the component the boat's readings come from, on
        ``clock`` (the autopilot's by default): the latent's (:attr:`latent`) or the
        sensor's (:meth:`value`, unless a ``--readings-log`` gives them); kept, or why
        not."""
        name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
        if self.latent is None or name.rstrip("\x00") != self.latent.name:
            return self.value(msg, wall, clock) if self.tail is None else None
        clock = self.clock if clock is None else clock
        clock.heard(msg.time_boot_ms, wall)
        ms, v = int(msg.time_boot_ms), float(msg.value)
        if clock is self.clock:
            return self.latent.take(self.robot, "boot", ms / 1e3, ms, v)
        return self.latent.take(self.robot, "utc", clock.utc(ms), ms, v)

    def value(self, msg, wall: float, clock: Clock | None = None) -> tuple[str, str] | None:
        """A NAMED_VALUE_FLOAT of this boat's sensor on ``clock`` (the autopilot's by
        default): kept to be placed, or why not, as :meth:`take` says (None: kept, or a
        repeat, or another name)."""
        name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
        if name.rstrip("\x00") != self.spec.value_name:
            return None
        clock = self.clock if clock is None else clock
        clock.heard(msg.time_boot_ms, wall)
        self.last_reading = wall
        key = (int(msg.time_boot_ms), float(msg.value))
        if key in self._recent_set:
            return None
        if len(self._recent) == self._recent.maxlen:
            self._recent_set.discard(self._recent[0])
        self._recent.append(key)
        self._recent_set.add(key)
        if clock is self.clock:
            return self.take("boot", msg.time_boot_ms / 1e3, float(msg.value))
        return self.take("utc", clock.utc(msg.time_boot_ms), float(msg.value))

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
        self.pending, placed, dropped = place_pending(
            self.pending, offset, self.track, self.fix_until
        )
        for reason, n in dropped.items():
            self.dropped[reason] += n
        if placed:
            self.ready += with_cells(self.robot, placed, cells_of)
            self.readings += len(placed)
            self.last_value = placed[-1][3]

    def waiting_s(self) -> float:
        """How far the oldest reading waiting for a later fix is ahead of the latest fix
        (s; 0 when none waits)."""
        latest, offset = self.track.latest, self.clock.offset
        if latest is None or offset is None or not self.pending:
            return 0.0
        boot = [t if k == "boot" else t - offset for k, t, _ in self.pending]
        return max(0.0, min(boot) - latest[0])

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
        self.target_reported = False

    def read_since(self, boot: float, cell: int | None = None) -> bool:
        """Whether a reading ready to be told was taken at or after ``boot`` (and, with
        ``cell``, in that cell)."""
        return any(r[5] >= boot and (cell is None or r[6] == cell) for r in reversed(self.ready))


def with_cells(robot: int, placed: list, cells_of=None) -> list[tuple]:
    """Readings placed by :func:`~.track.place_pending` as ``robot``'s rows (robot, UTC
    s, lat, lon, value, boot s, cell); ``cells_of(lat, lon)``: their cells (-1 outside;
    None: all -1)."""
    if cells_of is None:
        cells = [-1] * len(placed)
    else:
        cells = cells_of(np.array([p[1] for p in placed]), np.array([p[2] for p in placed]))
    return [(robot, *p, int(c)) for p, c in zip(placed, cells, strict=True)]


def _e7(value: float) -> int:
    return int(round(float(value) * 1e7))


def _near(a: tuple[int, int], b: tuple[int, int], metres: float) -> bool:
    """Whether two int32 × 1e7 (lat, lon) places are within ``metres``."""
    return distance_m(a[0] / 1e7, a[1] / 1e7, b[0] / 1e7, b[1] / 1e7) <= metres
