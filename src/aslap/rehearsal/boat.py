"""One simulated ArduPilot Rover boat: its motion, its geofence (:mod:`.fencing`), its
parameters (:mod:`.params`), what it refuses to hear (:mod:`.guard`) and the vehicle
side of the MAVLink link, driven by a clock so that tests can step it without sockets.

What it follows in ArduPilot (the files named are ArduPilot's):

- **Heartbeat** (``GCS_Common.cpp`` ``send_heartbeat``, ``Rover/GCS_MAVLink_Rover.cpp``
  ``frame_type``/``base_mode``): MAV_TYPE_SURFACE_BOAT, MAV_AUTOPILOT_ARDUPILOTMEGA,
  base_mode CUSTOM_MODE_ENABLED (| SAFETY_ARMED), custom_mode the Rover mode number
  (``Rover/mode.h``), system status STANDBY in HOLD and ACTIVE otherwise.
- **Modes** (``Rover/mode.cpp``, ``mode_guided.cpp``, ``mode_auto.cpp``,
  ``mode_rtl.cpp``): setting the mode already in force changes nothing; entering GUIDED
  drops any old target (it starts in loiter/stop); AUTO refuses without a mission beyond
  home (``AP_Mission::present``) and resumes from its current item, item 0 being home
  (``libraries/AP_Mission``); RTL drives home, here the start; HOLD, MANUAL and the
  rest stand still (no pilot here); a disarmed boat never moves. SET_MODE and
  MAV_CMD_DO_SET_MODE need the CUSTOM_MODE flag, and a mode Rover refuses gives
  MAV_RESULT_FAILED (``GCS_Common.cpp`` ``_set_mode_common``); SET_MODE is answered
  with a COMMAND_ACK for command 11, as ArduPilot does.
- **Position targets** (``Rover/GCS_Mavlink.cpp``, now ``GCS_MAVLink_Rover.cpp``,
  ``handle_set_position_target_global_int``): dropped without an answer unless in
  GUIDED, in a global frame (GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_TERRAIN_ALT and their
  _INT forms), with the position used (type_mask bits 0 and 1 clear), acceleration
  ignored (bit 6 or 7 set) and a valid lat/lon; Rover's masks (``Rover/defines.h``) cover
  x and y only, so 0x0DFC (z ignored) is a position target. Each accepted target
  re-arms the arrival notice (``AR_WPNav`` clears ``_reached_destination``;
  ``mode_guided.cpp`` sets ``send_notification``): MISSION_ITEM_REACHED seq 0 once, on
  coming within WP_RADIUS. A target never times out. The boat drives straight at
  ``speed`` and stops on the point (no turning or acceleration is modelled).
- **Commands** (``GCS_Common.cpp``): COMPONENT_ARM_DISARM, DO_SET_MODE,
  SET_MESSAGE_INTERVAL (0 → the default interval, −1 → off, under 1 ms → 1 ms, over
  60 s → 60 s; a message it does not stream → FAILED), REQUEST_MESSAGE (the streams and
  HOME_POSITION, which also goes out once at the start: ``send_home``),
  DO_SET_MISSION_CURRENT (FAILED for a seq beyond the mission), DO_FENCE_ENABLE
  (:mod:`.fencing`); the rest UNSUPPORTED. COMMAND_INT carries the same commands.
- **Missions and fences** (``GCS_MAVLink/MissionItemProtocol.cpp``): uploads go through
  :class:`~aslap.live.protocol.Receive`, downloads through
  :class:`~aslap.live.protocol.Send` (the mission, item 0 home; the fence as stored:
  the crew's circles until an upload replaces them); a fence count beyond the storage
  (``fence_capacity``) is refused at MISSION_COUNT with MAV_MISSION_NO_SPACE. What a
  fence may hold is :mod:`aslap.live.fence`'s; which types are on, the breach check
  and action (RTL by default, in any mode) and the stop FENCE_MARGIN short of the edge
  (AC_Avoid) are :mod:`.fencing`'s.
- **Parameters** (``GCS_Param.cpp``): PARAM_REQUEST_READ, PARAM_REQUEST_LIST and
  PARAM_SET on :attr:`Boat.params` (:mod:`.params`). **SYSID_ENFORCE** and **signing**
  (``accept_packet``, ``GCS_Signing.cpp``): :mod:`.guard`, before anything is handled.
- **Geometry**: a local metric frame around the start, equirectangular on a sphere of
  the WGS 84 equatorial radius, as ArduPilot measures distances
  (``Location::get_distance_NE``, ``libraries/AP_Common/Location.cpp``): within 0.5 % of
  true distances at lake scale, which is all a rehearsal needs.

Faults: ``loss`` drops each message out and in with that probability; in an outage the
boat sends and hears nothing; ``mode_switches`` are the crew taking over. All times are
simulated seconds; the mission protocol's own timeouts run on the wall clock
(``sim_now / speedup``), as they are the link's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from aslap.live.link import (
    ARMED,
    AUTO,
    CUSTOM,
    GUIDED,
    HOLD,
    MODES,
    degrees_e7,
    mavlink,
    mission_item,
    value_name,
)
from aslap.live.protocol import Receive, Send
from aslap.rehearsal.fencing import Fencing, circle_items
from aslap.rehearsal.guard import Guard
from aslap.rehearsal.params import Params

EARTH_RADIUS_M = 6378137.0  # AP_Common/Location.cpp, LOCATION_SCALING_FACTOR
GLOBAL_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}
# Rover/defines.h: Rover tests only x, y (bits 0, 1) and their accelerations (bits 6, 7),
# each "ignored" when any of its bits is set.
POS_IGNORE = 0b11
ACC_IGNORE = 0b11 << 6
HEARTBEAT, SYSTEM_TIME, GLOBAL_POSITION_INT, HOME_POSITION = 0, 2, 33, 242
#: The streams SET_MESSAGE_INTERVAL can change, and their default intervals (s).
STREAMS = {HEARTBEAT: 1.0, SYSTEM_TIME: 1.0, GLOBAL_POSITION_INT: 1.0}
REQUESTABLE = {*STREAMS, HOME_POSITION}  # MAV_CMD_REQUEST_MESSAGE
PARAM_MESSAGES = {"PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_SET"}
RTL = mavlink.ROVER_MODE_RTL


class Probe(Protocol):
    """A boat's sensor: ``read`` gives the value at (lat, lon), or None outside the area."""

    name: str

    def read(self, lat: float, lon: float, rng: np.random.Generator) -> float | None: ...


@dataclass(frozen=True)
class BoatSpec:
    """One boat's settings: robot index, system id, start (lat, lon in degrees), speed
    (m/s), arrival radius (m), reading rate (Hz), GPS noise sd (m), message loss
    probability, outages as (start, end) and mode switches as (time, mode number) in
    simulated seconds, initial mode and arming, fence storage (items, None: no limit),
    union of inclusion areas, how much faster than the wall clock it runs, parameters
    set at boot as (name, value) (:mod:`.params`), the crew's fence already stored as
    inclusion circles (lat, lon, radius m), and the MAVLink 2 signing key (32 bytes,
    None: no signing)."""

    robot: int
    sysid: int
    start: tuple[float, float]
    speed: float = 1.5
    wp_radius: float = 2.0
    rate: float = 1.0
    gps_noise: float = 0.0
    loss: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()
    mode_switches: tuple[tuple[float, int], ...] = ()
    mode: int = GUIDED
    armed: bool = True
    fence_capacity: int | None = None
    fence_union: bool = False
    speedup: float = 1.0
    params: tuple[tuple[str, float], ...] = ()
    crew_fence: tuple[tuple[float, float, float], ...] = ()
    signing_key: bytes | None = None


class _Gate:
    """The boat's radio: what the boat sends goes to ``link`` unless lost or silenced."""

    def __init__(self, boat: Boat, link):
        self.boat, self.link = boat, link
        self.passed = True  # whether the last message went out

    def write(self, buf: bytes) -> None:
        self.passed = self.boat.hears_and_speaks(self.boat.now)
        if self.passed:
            self.link.write(buf)


class Boat:
    """One simulated boat (see the module notes).

    ``link``: anything with ``write(bytes)`` (a pymavlink connection, or a buffer in
    tests). Feed :meth:`handle` every message received and call :meth:`step` with the
    simulated time; ``probe`` gives the sensor readings, ``rng`` all randomness,
    ``unix_start`` the UTC seconds at simulated time 0, and ``log`` (if given) gets a
    dict for every message kept and every event."""

    def __init__(
        self,
        spec: BoatSpec,
        link,
        probe: Probe,
        rng: np.random.Generator,
        unix_start: float = 0.0,
        log: Callable[[dict], None] | None = None,
    ):
        self.spec, self.probe, self.rng = spec, probe, rng
        self.unix_start, self.log = unix_start, log
        self._gate = _Gate(self, link)
        self.mav = mavlink.MAVLink(self._gate, spec.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.now, self._last = 0.0, 0.0
        self.x = self.y = self.vx = self.vy = 0.0  # local metres east, north; m/s
        self.mode, self.armed = spec.mode, spec.armed
        self.target: tuple[float, float] | None = None  # GUIDED, local metres
        self._target_e7: tuple[int, int] | None = None  # as sent
        self._notify = False  # MISSION_ITEM_REACHED still owed for the goal
        self.mission: list = []  # MISSION_ITEM_INT of the last accepted mission
        self.current = 0
        self.intervals: dict[int, float | None] = dict(STREAMS)
        self._due = dict.fromkeys(STREAMS, 0.0)
        self._next_reading = 0.0
        self._switches = sorted(spec.mode_switches)
        self._receive = Receive(self, self._accept)
        north = EARTH_RADIUS_M * math.pi / 180  # metres per degree of latitude
        self._m_per_deg = (north, north * math.cos(math.radians(spec.start[0])))
        boot = [("SYSID_THISMAV", spec.sysid), ("WP_RADIUS", spec.wp_radius)]
        boot.append(("FENCE_OPTIONS", 2 if spec.fence_union else 0))
        self.params = Params(*boot, *spec.params)
        self.fencing = Fencing(self.params, self.to_xy, circle_items(spec.crew_fence), self._event)
        self.guard = Guard(self.params, spec.sysid, spec.signing_key, self._event)
        for mav in (self.mav, getattr(link, "mav", None)):  # what it sends, what it parses
            self.guard.attach(mav)
        self._send = Send(self, self._items_of, lambda: self._receive.active)
        self._homed = False  # HOME_POSITION sent once at the start

    # ------------------------------------------------------------------ frame, faults
    def to_xy(self, lat: float, lon: float) -> tuple[float, float]:
        """Degrees to local metres (east, north) from the start."""
        return (
            (lon - self.spec.start[1]) * self._m_per_deg[1],
            (lat - self.spec.start[0]) * self._m_per_deg[0],
        )

    def to_latlon(self, x: float, y: float) -> tuple[float, float]:
        lat0, lon0 = self.spec.start
        return lat0 + y / self._m_per_deg[0], lon0 + x / self._m_per_deg[1]

    @property
    def position(self) -> tuple[float, float]:
        """The true (lat, lon)."""
        return self.to_latlon(self.x, self.y)

    def hears_and_speaks(self, sim_now: float) -> bool:
        """False in an outage, and with probability ``loss`` otherwise (one draw)."""
        if any(a <= sim_now < b for a, b in self.spec.outages):
            return False
        return not (self.spec.loss > 0 and self.rng.random() < self.spec.loss)

    def _log(self, **fields) -> None:
        if self.log is not None:
            self.log({"robot": self.spec.robot, "sim_time": round(self.now, 3)} | fields)

    def _event(self, kind: str, **fields) -> None:
        self._log(event=kind, **fields)

    # ------------------------------------------------------------------ receiving
    def handle(self, msg, sim_now: float) -> None:
        """One message from the link (loss and outages apply here)."""
        self.now = sim_now
        if not self.hears_and_speaks(sim_now) or not self.guard.accepts(msg):
            return
        if self.log is not None:
            src = [msg.get_srcSystem(), msg.get_srcComponent()]
            self._log(type=msg.get_type(), src=src, fields=msg.to_dict())
        if getattr(msg, "target_system", None) not in (0, self.spec.sysid):
            return
        kind, peer = msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent())
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            result = self._command(msg)
            self.mav.command_ack_send(msg.command, result, 0, 0, *peer)
        elif kind == "SET_MODE":
            result = self._set_mode_common(msg.base_mode, msg.custom_mode)
            self.mav.command_ack_send(mavlink.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, *peer)
        elif kind == "MISSION_SET_CURRENT":
            if self._set_current(msg.seq):
                self.mav.mission_current_send(self.current, len(self.mission))
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._position_target(msg)
        elif kind == "MISSION_CLEAR_ALL":
            self._accept([], msg.mission_type)
            self.mav.mission_ack_send(*peer, mavlink.MAV_MISSION_ACCEPTED, msg.mission_type)
        elif kind == "MISSION_COUNT" and self._too_big(msg):  # MissionItemProtocol.cpp
            self.mav.mission_ack_send(*peer, mavlink.MAV_MISSION_NO_SPACE, msg.mission_type)
            self._event("fence-refused", result="MAV_MISSION_NO_SPACE", items=msg.count)
        elif kind in ("MISSION_COUNT", "MISSION_ITEM_INT"):
            self._receive.on_message(msg, sim_now / self.spec.speedup)
        elif kind in ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT"):
            self._send.on_message(msg)
        elif kind in PARAM_MESSAGES:
            self.params.handle(msg, self.mav)

    def _too_big(self, msg) -> bool:
        cap, fence = self.spec.fence_capacity, mavlink.MAV_MISSION_TYPE_FENCE
        return msg.mission_type == fence and cap is not None and msg.count > cap

    def _command(self, msg) -> int:
        c, p1, p2 = msg.command, msg.param1, msg.param2
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p1 not in (0.0, 1.0):
                return mavlink.MAV_RESULT_UNSUPPORTED
            if self.armed != bool(p1):
                self.armed = bool(p1)
                self._event("armed" if self.armed else "disarmed")
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode_common(int(p1), int(p2))
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(p1), int(p2))
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if int(p1) in REQUESTABLE:
                self._send_stream(int(p1))
            return _result(int(p1) in REQUESTABLE)
        if c == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            return _result(self._set_current(int(p1)))
        if c == mavlink.MAV_CMD_DO_FENCE_ENABLE:
            return self.fencing.command(p1, p2)
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _set_mode_common(self, base_mode: int, custom_mode: int) -> int:
        if not int(base_mode) & CUSTOM:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return _result(self.set_mode(custom_mode, "command"))

    def set_mode(self, mode: int, reason: str) -> bool:
        """Enter Rover mode ``mode`` (see the module notes); False if refused."""
        if mode not in MODES or (mode == AUTO and len(self.mission) < 2):
            self._event("mode-refused", mode=MODES.get(mode, str(mode)), reason=reason)
            return False
        if mode == self.mode:
            return True
        self.mode = mode
        self.fencing.recovery_start(self.now)  # Rover::set_mode
        if mode == GUIDED:
            self.target, self._notify = None, False
        elif mode == AUTO:
            self.current = max(self.current, 1)
            self._notify = True
        elif mode == RTL:
            self._notify = True
        self._event("mode", mode=MODES[mode], reason=reason)
        return True

    def _set_interval(self, msg_id: int, interval_us: int) -> int:
        if msg_id not in STREAMS:
            return mavlink.MAV_RESULT_FAILED
        if interval_us == 0:
            interval = STREAMS[msg_id]
        elif interval_us == -1:
            interval = None
        else:
            interval = min(max(interval_us, 1000), 60_000_000) / 1e6
        self.intervals[msg_id] = interval
        self._due[msg_id] = self.now + (interval or 0.0)
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.mission):
            return False
        self.current, self._notify = seq, True
        return True

    def _position_target(self, msg) -> None:
        if self.mode != GUIDED or msg.coordinate_frame not in GLOBAL_FRAMES:
            return
        if msg.type_mask & POS_IGNORE or not msg.type_mask & ACC_IGNORE:
            return
        if abs(msg.lat_int) > 90e7 or abs(msg.lon_int) > 180e7:
            return
        lat, lon = msg.lat_int / 1e7, msg.lon_int / 1e7
        repeat = self.target is not None and self._target_e7 == (msg.lat_int, msg.lon_int)
        self.target, self._notify = self.to_xy(lat, lon), True
        self._target_e7 = (msg.lat_int, msg.lon_int)
        self._event("target", lat=lat, lon=lon, repeat=repeat)

    def _accept(self, items: list, mission_type: int) -> int:
        if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            self.mission, self.current = list(items), 1 if len(items) > 1 else 0
            self._notify = True
            self._event("mission", items=len(items))
            return mavlink.MAV_MISSION_ACCEPTED
        if mission_type != mavlink.MAV_MISSION_TYPE_FENCE:
            return mavlink.MAV_MISSION_UNSUPPORTED
        return self.fencing.load(items)

    def _items_of(self, mission_type: int) -> list | None:
        """A download's items: the mission (home alone if none: AP_Mission), the fence."""
        if mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
            return self.fencing.items
        home = mission_item(0, 0, 0, mavlink.MAV_CMD_NAV_WAYPOINT, *self.spec.start, 0, 0)
        return (self.mission or [home]) if mission_type == 0 else None

    # ------------------------------------------------------------------ the clock
    def step(self, sim_now: float) -> None:
        """Advance to simulated time ``sim_now`` (s): mode switches, motion, the upload's
        timeouts, and whatever streams are due."""
        self.now = sim_now
        dt, self._last = max(sim_now - self._last, 0.0), sim_now
        while self._switches and self._switches[0][0] <= sim_now:
            self.set_mode(self._switches.pop(0)[1], "switch")
        self._move(dt)
        self.fencing.step(self, sim_now)
        self.guard.tick()
        if not self._homed:
            self._homed = True
            self._send_stream(HOME_POSITION)
        self._receive.tick(sim_now / self.spec.speedup)
        for msg_id, interval in self.intervals.items():
            if interval is not None and sim_now >= self._due[msg_id]:
                self._send_stream(msg_id)
                self._due[msg_id] = _next_due(self._due[msg_id], interval, sim_now)
        if sim_now >= self._next_reading:
            self._next_reading = _next_due(self._next_reading, 1 / self.spec.rate, sim_now)
            lat, lon = self.position
            value = self.probe.read(lat, lon, self.rng)
            if value is not None:
                value = float(np.float32(value))  # as it goes on the wire
                self.mav.named_value_float_send(
                    self._boot_ms(), value_name(self.probe.name).encode(), value
                )
                self._event("reading", value=value, lat=lat, lon=lon, lost=not self._gate.passed)

    def goal(self) -> tuple[float, float] | None:
        """Where the boat is driving to (local metres), or None."""
        if not self.armed:
            return None
        if self.mode == GUIDED:
            return self.target
        if self.mode == AUTO and 0 < self.current < len(self.mission):
            it = self.mission[self.current]
            return self.to_xy(it.x / 1e7, it.y / 1e7)
        if self.mode == RTL:
            return (0.0, 0.0)
        return None

    def _move(self, dt: float) -> None:
        goal = self.goal()
        self.vx = self.vy = 0.0
        if goal is None or dt <= 0:
            return
        dx, dy = goal[0] - self.x, goal[1] - self.y
        d = math.hypot(dx, dy)
        if d > 0:
            f = min(self.spec.speed * dt / d, 1.0)
            here, end = (self.x, self.y), (self.x + f * dx, self.y + f * dy)
            x, y = self.fencing.clip(here, end, goal, self.mode)
            self.vx, self.vy = (x - self.x) / dt, (y - self.y) / dt
            self.x, self.y = x, y
        radius = self.params["WP_RADIUS"]
        if self._notify and math.hypot(goal[0] - self.x, goal[1] - self.y) <= radius:
            self._arrive()

    def _arrive(self) -> None:
        self._notify = False
        seq = self.current if self.mode == AUTO else 0
        if self.mode != RTL:
            self.mav.mission_item_reached_send(seq)
        lat, lon = self.position
        self._event("reached", seq=seq, mode=MODES[self.mode], lat=lat, lon=lon)
        if self.mode == AUTO:  # on to the next waypoint, if any (AP_Mission)
            wp = mavlink.MAV_CMD_NAV_WAYPOINT
            later = [it.seq for it in self.mission[self.current + 1 :] if it.command == wp]
            if later:
                self.current, self._notify = later[0], True
                self.mav.mission_current_send(self.current, len(self.mission))

    # ------------------------------------------------------------------ sending
    def _boot_ms(self) -> int:
        return int(self.now * 1000) & 0xFFFFFFFF

    def _send_stream(self, msg_id: int) -> None:
        if msg_id == HEARTBEAT:
            base = CUSTOM | (ARMED if self.armed else 0)
            status = mavlink.MAV_STATE_STANDBY if self.mode == HOLD else mavlink.MAV_STATE_ACTIVE
            boat, ardupilot = mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            self.mav.heartbeat_send(boat, ardupilot, base, self.mode, status)
        elif msg_id == SYSTEM_TIME:
            usec = int(round((self.unix_start + self.now) * 1e6))
            self.mav.system_time_send(usec, self._boot_ms())
        elif msg_id == GLOBAL_POSITION_INT:
            x, y = self.x, self.y
            if self.spec.gps_noise > 0:  # the fix, not the boat
                ex, ey = self.spec.gps_noise * self.rng.standard_normal(2)
                x, y = x + float(ex), y + float(ey)
            lat, lon = self.to_latlon(x, y)
            hdg = 65535  # unknown, when standing still
            if self.vx or self.vy:
                hdg = int(math.degrees(math.atan2(self.vx, self.vy)) % 360 * 100)
            north, east = int(round(self.vy * 100)), int(round(self.vx * 100))  # cm/s
            lat, lon = degrees_e7(lat), degrees_e7(lon)
            self.mav.global_position_int_send(self._boot_ms(), lat, lon, 0, 0, north, east, 0, hdg)
        elif msg_id == HOME_POSITION:  # the start; q the identity (GCS_Common.cpp send_home)
            lat, lon = (degrees_e7(v) for v in self.spec.start)
            self.mav.home_position_send(lat, lon, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)


def _result(ok: bool) -> int:
    return mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED


def _next_due(due: float, interval: float, now: float) -> float:
    """The next time a stream is due: one interval on, or one interval from now if it
    fell behind (a stream never bursts to catch up, as ArduPilot's scheduler)."""
    due += interval
    return due if due > now else now + interval
