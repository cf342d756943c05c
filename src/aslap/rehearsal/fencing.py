"""A rehearsal boat's geofence as ArduPilot Rover keeps, checks and enforces it: which
fence types are on, the breach check, the breach action, and the fence avoidance that
stops a navigating boat short of the edge. The files named are ArduPilot's.

**Types** (``libraries/AC_Fence/AC_Fence.h``): ALT_MAX 1, CIRCLE 2, POLYGON 4, ALT_MIN 8
(a boat has no altitude fences). FENCE_TYPE says which are configured (Rover: 6, the
circle round home and the stored polygons and circles). *Present*
(``AC_Fence::present``): the circle whenever configured, the polygon type only with a
stored fence. *Enabled* (``_enabled_fences``): at boot, and whenever FENCE_ENABLE
changes (``AC_Fence::update``), every configured type but ALT_MIN if FENCE_ENABLE is 1,
none if 0. MAV_CMD_DO_FENCE_ENABLE (``GCS_Fence.cpp``,
``handle_command_do_fence_enable``) changes the enabled types without touching
FENCE_ENABLE (ArduPilot 4.6 and later; 4.5 set FENCE_ENABLE and ignored param2):
param2 the types (0: all); param1 0 disables them, 1 enables those configured
(MAV_RESULT_FAILED if none of them is present), 2 disables ALT_MIN only, anything else
FAILED. Disabling a type clears its breach (``AC_Fence::enable``).

**The check** (``AC_Fence::check``, run at 10 Hz by ``Rover::fence_checks_async``, armed
or not): nothing while no type is enabled. The circle is breached at a distance from
home (the start) of FENCE_RADIUS or more, and breached *again* at a backup radius 20 m
beyond where it was last breached (``check_fence_circle``); it clears inside the radius.
The polygon type is breached outside the stored inclusion areas (all of them, or any
with FENCE_OPTIONS bit 1) or inside an exclusion area (``AC_PolyFence_loader::breached``)
and clears back inside. Only *new* breaches are returned, and none at all within 10 s
of a mode change made while breached (``manual_recovery_start``, called by
``Rover::set_mode`` on every change of mode, the fence's own included): a breach in that
window is recorded, so it is not new afterwards.

**The action** (``Rover/fence.cpp``, ``Rover::fence_check``): only an armed boat acts,
on new breaches, in any mode (MANUAL too), unless FENCE_ACTION is 0 (report only): 1 RTL
(HOLD if refused), 2 HOLD, 3 SmartRTL, else RTL, else HOLD, 4 SmartRTL, else HOLD, 5
disarm, 6 LOITER, else HOLD; more than 100 m outside the fence (``get_breach_distance``,
``AC_FENCE_GIVE_UP_DISTANCE``) always HOLD. Nothing returns the boat to its old mode when
the breach clears. The boat logs ``fence-breach`` with the types, FENCE_ACTION and the
mode it is left in.

**Avoidance** (``libraries/AC_Avoidance/AC_Avoid.cpp``, applied to GUIDED, AUTO and RTL
by ``AR_PosControl::update`` through ``AR_WPNav``; MANUAL and HOLD do not navigate):
with AVOID_ENABLE bit 0 (Rover's default 3 has it) and AVOID_BEHAVE Stop (Rover's
default), a move is cut where it would come within FENCE_MARGIN of an enabled fence's
edge — the circle unless it is breached, the polygons unless the boat is already
outside them; a boat already within the margin may only move away from the edge. The
stopping distance is not modelled (the boat stops on the line), nor the backing away
(AVOID_BACKUP_SPD) from inside the margin.

Geometry in the boat's local frame (metres east and north of home); circles are 256-gons.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import shapely

from aslap.live.fence import Fence, Region
from aslap.live.link import AUTO, GUIDED, HOLD, MODES, degrees_e7, mavlink
from aslap.live.protocol import result_name

ALT_MAX, CIRCLE, POLYGON, ALT_MIN = 1, 2, 4, 8
ALL = ALT_MAX | CIRCLE | POLYGON | ALT_MIN
ARMING = ALT_MAX | CIRCLE | POLYGON  # AC_FENCE_MANUAL_RECOVERY_FENCES on Rover
TYPE_NAMES = {ALT_MAX: "alt-max", CIRCLE: "circle", POLYGON: "polygon", ALT_MIN: "alt-min"}
CHECK_S = 0.1  # Rover::fence_checks_async: 10 Hz
BACKUP_M = 20.0  # AC_FENCE_CIRCLE_RADIUS_BACKUP_DISTANCE (all but Plane)
RECOVERY_S = 10.0  # AC_FENCE_MANUAL_RECOVERY_TIME_MIN
GIVE_UP_M = 100.0  # AC_FENCE_GIVE_UP_DISTANCE
RTL, SMART_RTL = mavlink.ROVER_MODE_RTL, mavlink.ROVER_MODE_SMART_RTL
LOITER = mavlink.ROVER_MODE_LOITER
#: FENCE_ACTION → the modes tried in turn (Rover/fence.cpp); 5 disarms.
ACTIONS = {1: (RTL, HOLD), 2: (HOLD,), 3: (SMART_RTL, RTL, HOLD), 4: (SMART_RTL, HOLD),
           6: (LOITER, HOLD)}  # fmt: skip
ACTION_NAMES = {0: "report", 1: "RTL", 2: "HOLD", 3: "SmartRTL", 4: "SmartRTL-HOLD",
                5: "terminate", 6: "LOITER"}  # fmt: skip
NAVIGATING = {GUIDED, AUTO, RTL}


def type_names(mask: int) -> list[str]:
    return [name for bit, name in TYPE_NAMES.items() if mask & bit]


def circle_items(circles) -> list:
    """Inclusion circles (lat, lon, radius m) as stored fence items (5003, param1 the
    radius), as a crew's ground station would have uploaded them."""
    return [
        mavlink.MAVLink_mission_item_int_message(
            0,
            0,
            seq,
            mavlink.MAV_FRAME_GLOBAL,
            mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            0,
            1,
            float(r),
            0,
            0,
            0,
            degrees_e7(lat),
            degrees_e7(lon),
            0,
            mavlink.MAV_MISSION_TYPE_FENCE,
        )  # fmt: skip
        for seq, (lat, lon, r) in enumerate(circles)
    ]


class Fencing:
    """A boat's fence (see the module notes): ``params`` its parameter store, ``to_xy``
    (lat, lon) → local metres, ``items`` the fence stored at boot (MISSION_ITEM_INT),
    ``log(kind, **fields)`` the boat's events."""

    def __init__(self, params, to_xy: Callable, items: list, log: Callable[..., None]):
        self.params, self.to_xy, self.log = params, to_xy, log
        self.items: list = []
        self.fence: Fence | None = None
        self._regions: dict = {}  # cached shapes, by what they depend on
        self._blocked: tuple | None = None  # (position, goal) where avoidance holds it
        self.load(items, quiet=True)
        self._on = int(params["FENCE_ENABLE"])
        self.enabled = self.configured & ~ALT_MIN if self._on else 0  # AC_Fence::AC_Fence
        self.breached = 0
        self.distance = {CIRCLE: -math.inf, POLYGON: -math.inf}  # m outside (< 0: inside)
        self._backup = 0.0  # m: the circle's backup radius, 0 if none
        self._recovery: float | None = None  # when the manual recovery window opened, s
        self._next_check = 0.0

    # ------------------------------------------------------------------ storage
    def load(self, items: list, quiet: bool = False) -> int:
        """Keep an uploaded fence (all of it replaces what was stored); the
        MAV_MISSION_RESULT (see :mod:`aslap.live.fence` for what is refused)."""
        fence = Fence.from_items(items)
        if isinstance(fence, int):
            self.log("fence-refused", result=result_name(fence), items=len(items))
            return fence
        self.items, self.fence = list(items), fence if items else None
        self._regions.clear()
        self._blocked = None
        if not quiet:
            self.log("fence", **fence.as_record())
        return mavlink.MAV_MISSION_ACCEPTED

    # ------------------------------------------------------------------ types
    @property
    def configured(self) -> int:
        return int(self.params["FENCE_TYPE"]) & 0xFF

    def present(self) -> int:
        mask = CIRCLE | ALT_MIN | ALT_MAX
        if self.fence is not None and (self.fence.polygons or self.fence.circles):
            mask |= POLYGON
        return self.configured & mask

    def active(self) -> int:
        """The enabled types (``get_enabled_fences``)."""
        return self.enabled & self.present()

    def enable(self, value: bool, types: int) -> int:
        fences = self.configured & types
        now = self.enabled | fences if value else self.enabled & ~fences
        changed, self.enabled = self.enabled ^ now, now
        if not value:
            self.breached &= ~changed
        return changed

    def command(self, p1: float, p2: float) -> int:
        """MAV_CMD_DO_FENCE_ENABLE: the MAV_RESULT (see the module notes)."""
        types = int(p2) & 0xFF or ALL
        action = int(p1) if math.isfinite(p1) else -1
        if action == 0:
            self.enable(False, types)
        elif action == 1:
            if not self.present() & types:
                return mavlink.MAV_RESULT_FAILED
            self.enable(True, types)
        elif action == 2:
            self.enable(False, ALT_MIN)
        else:
            return mavlink.MAV_RESULT_FAILED
        self.log("fence-enabled" if self.active() else "fence-disabled", types=type_names(
            self.active()))  # fmt: skip
        return mavlink.MAV_RESULT_ACCEPTED

    def _update(self) -> None:
        """AC_Fence::update: a change of FENCE_ENABLE enables or disables every type."""
        on = int(self.params["FENCE_ENABLE"])
        if on != self._on:
            self._on = on
            self.enabled = self.configured & ~ALT_MIN if on else 0

    # ------------------------------------------------------------------ the check
    def _region(self) -> Region | None:
        """The stored fence's allowed area (FENCE_OPTIONS bit 1: the union)."""
        if self.fence is None:
            return None
        union = bool(int(self.params["FENCE_OPTIONS"]) & 2)
        key = ("fence", union)
        if key not in self._regions:
            self._regions[key] = self.fence.region(self.to_xy, union)
        return self._regions[key]

    def check(self, x: float, y: float, now: float) -> int:
        """The new breaches at (x, y) local metres, simulated time ``now`` (s)."""
        self._update()
        self.breached &= self.configured
        if not self.enabled or not self.configured:
            return 0
        new, active = 0, self.active()
        if active & CIRCLE:
            d, radius = math.hypot(x, y), float(self.params["FENCE_RADIUS"])
            self.distance[CIRCLE] = d - radius
            if d >= radius:
                if not self.breached & CIRCLE or (self._backup and d >= self._backup):
                    self.breached |= CIRCLE
                    self._backup, new = d + BACKUP_M, new | CIRCLE
            elif self.breached & CIRCLE:
                self.breached &= ~CIRCLE
                self._backup = 0.0
        if not active & POLYGON:
            self.breached &= ~POLYGON
        else:
            region = self._region()
            self.distance[POLYGON] = _outside(region, x, y)
            if not region.allows(x, y):
                if not self.breached & POLYGON:
                    self.breached |= POLYGON
                    new |= POLYGON
            else:
                self.breached &= ~POLYGON
        if self._recovery is not None:
            if now - self._recovery < RECOVERY_S:
                return 0
            self._recovery = None
        return new

    def recovery_start(self, now: float) -> None:
        """A mode change: breaches are ignored for 10 s, if any is recorded."""
        if self.breached & ARMING:
            self._recovery = now

    def step(self, boat, now: float) -> None:
        """Rover::fence_check at 10 Hz: the breach check and, armed, the action."""
        if now < self._next_check:
            return
        self._next_check = max(self._next_check + CHECK_S, now)
        new = self.check(boat.x, boat.y, now)
        if not new or not boat.armed:
            return
        action = int(self.params["FENCE_ACTION"])
        distance = max(self.distance[t] for t in (CIRCLE, POLYGON) if new & t)
        if action == 5 and distance <= GIVE_UP_M:
            boat.armed = False
            self.log("disarmed", reason="fence")
        elif action != 0:
            modes = ACTIONS.get(action, ()) if distance <= GIVE_UP_M else (HOLD,)
            for mode in modes:
                if boat.set_mode(mode, "fence"):
                    break
        self.log(
            "fence-breach", types=type_names(new), action=ACTION_NAMES.get(action, str(action)),
            distance=round(distance, 2), mode=MODES.get(boat.mode, str(boat.mode)),
        )  # fmt: skip

    # ------------------------------------------------------------------ avoidance
    def clip(self, here: tuple, end: tuple, goal, mode: int) -> tuple[float, float]:
        """The end of the move ``here`` → ``end`` (local metres) that fence avoidance
        allows a boat in ``mode`` driving to ``goal`` (see the module notes)."""
        if mode not in NAVIGATING or not int(self.params["AVOID_ENABLE"]) & 1:
            return end
        allowed = self._allowed(here)
        if allowed is None:
            return end
        if self._blocked == (here, goal):  # held at the edge: the same cut again
            return here
        if not allowed.allows(*here):  # within the margin: only away from the edge
            cut = end if _outside(allowed, *end) <= _outside(allowed, *here) else here
        else:
            cut = allowed.clip(here, end)
        self._blocked = (cut, goal) if cut != end else None
        return cut

    def _allowed(self, here: tuple) -> Region | None:
        active, margin = self.active(), max(float(self.params["FENCE_MARGIN"]), 0.0)
        radius = float(self.params["FENCE_RADIUS"])
        circle = (
            active & CIRCLE and not self.breached & CIRCLE and margin <= radius
            and math.hypot(*here) <= radius
        )  # fmt: skip
        region = self._region() if active & POLYGON else None
        polygon = region is not None and region.allows(*here)
        if not circle and not polygon:
            return None
        key = ("avoid", circle, polygon, radius, margin, id(region))
        if key not in self._regions:
            inside, outside = None, None
            if circle:
                inside = shapely.Point(0.0, 0.0).buffer(radius - margin, quad_segs=64)
            if polygon and region.inside is not None:
                shrunk = region.inside.buffer(-margin)
                inside = shrunk if inside is None else shapely.intersection(inside, shrunk)
            if polygon and region.outside is not None:
                outside = region.outside.buffer(margin)
            self._regions[key] = Region(inside, outside)
        return self._regions[key]


def _outside(region: Region, x: float, y: float) -> float:
    """How far (x, y) is outside ``region`` (m; 0 inside, as far as the give-up rule and
    avoidance need)."""
    p, d = shapely.Point(x, y), 0.0
    if region.inside is not None and not shapely.contains_xy(region.inside, x, y):
        d = max(d, shapely.distance(region.inside, p))
    if region.outside is not None and shapely.intersects_xy(region.outside, x, y):
        d = max(d, shapely.distance(region.outside.boundary, p))
    return float(d)
