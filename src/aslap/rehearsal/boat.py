"""One simulated ArduPilot Rover boat: its motion, its geofence (:mod:`.fencing`), its
parameters (:mod:`.params`), what it refuses to hear (:mod:`.guard`) and the vehicle
side of the MAVLink link, driven by a clock so that tests can step it without sockets.

What it follows in ArduPilot (the files named are ArduPilot's; the details are in the
modules that do each part):

- **Streams** (:mod:`.streams`): HEARTBEAT, SYSTEM_TIME, GLOBAL_POSITION_INT, GPS_RAW_INT,
  MISSION_CURRENT and POSITION_TARGET_GLOBAL_INT, ATTITUDE and HOME_POSITION on request.
- **Commands** (:mod:`.commands`): arming, modes, message intervals, REQUEST_MESSAGE,
  DO_SET_MISSION_CURRENT, DO_FENCE_ENABLE (:mod:`.fencing`'s).
- **Home** (``AP_AHRS::set_home``, which sends HOME_POSITION to every link): the start,
  set with the first fix (the boat cannot move before it); HOME_POSITION goes out then,
  once, and on request after (:mod:`.streams`: nothing while home is not set).
- **Modes** (``Rover/mode.cpp``, ``mode_guided.cpp``, ``mode_auto.cpp``,
  ``mode_loiter.cpp``, ``mode_rtl.cpp``): setting the mode already in force changes
  nothing; armed, a mode that needs a position is refused without one (``Mode::enter``);
  a boat entering GUIDED (or LOITER) loiters where it is (``ModeGuided::_enter``,
  ``start_loiter``), an old target dropped; AUTO is :mod:`.mission`'s; RTL drives home,
  here the start; HOLD, MANUAL, ACRO and the rest stand still (no pilot here); a
  disarmed boat never moves. SET_MODE is answered with a COMMAND_ACK for command 11.
- **Position targets** and the crew's go-tos: :mod:`.guided`.
- **Missions and fences** (``GCS_MAVLink/MissionItemProtocol.cpp``): uploads go through
  :class:`~aslap.live.protocol.Receive`, downloads through :class:`~aslap.live.protocol.Send`
  (the mission, item 0 home; the fence as stored: the crew's circles until an upload
  replaces them); a fence count beyond the storage (``fence_capacity``) is refused at
  MISSION_COUNT with MAV_MISSION_NO_SPACE. What a fence may hold is
  :mod:`aslap.live.fence`'s; which types are on, the breach check and action (RTL by
  default, in any mode) and the stop FENCE_MARGIN short of the edge (AC_Avoid) are
  :mod:`.fencing`'s. MISSION_CLEAR_ALL is refused (MAV_MISSION_ERROR) during an upload
  or while the mission is RUNNING (``MissionItemProtocol::handle_mission_clear_all``,
  ``AP_Mission::clear``); MISSION_SET_CURRENT (``handle_mission_set_current``) is
  ``set_current_cmd`` and, if that succeeds, MISSION_CURRENT with the seq asked for.
- **Parameters** (``GCS_Param.cpp``): PARAM_REQUEST_READ, PARAM_REQUEST_LIST and
  PARAM_SET on :attr:`Boat.params` (:mod:`.params`: Rover's defaults, then the spec's
  system id, WP_RADIUS and union option, then ``BoatSpec.params``). **SYSID_ENFORCE**
  and **signing** (``accept_packet``, ``GCS_Signing.cpp``): :mod:`.guard`, before
  anything is handled.
- **GPS** (:mod:`.gps`), **readings** (:mod:`.readings`).
- **Geometry**: a local metric frame around the start, equirectangular on a sphere of
  the WGS 84 equatorial radius, as ArduPilot measures distances
  (``Location::get_distance_NE``, ``libraries/AP_Common/Location.cpp``): within 0.5 % of
  true distances at lake scale, which is all a rehearsal needs.

Faults: ``loss`` drops each message out and in with that probability; in an outage the
boat sends and hears nothing; ``mode_switches`` are the crew taking over, and
``crew_gotos`` the crew's ground station (system 255) sending the boat somewhere in
GUIDED (switching it to GUIDED first if need be). All times are simulated seconds; the
mission protocol's own timeouts run on the wall clock (``sim_now / speedup``), as they
are the link's.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from aslap.live.link import AUTO, GUIDED, HOLD, MODES, degrees_e7, mavlink, mission_item
from aslap.live.protocol import Receive, Send
from aslap.rehearsal import streams
from aslap.rehearsal.commands import command, set_mode_common
from aslap.rehearsal.fencing import Fencing, circle_items
from aslap.rehearsal.gps import GPS, NEEDS_POSITION, ekf_failsafe_holds
from aslap.rehearsal.guard import Guard
from aslap.rehearsal.guided import crew_goto, decel_limit, position_target, stopping_point
from aslap.rehearsal.mission import Auto
from aslap.rehearsal.params import Params
from aslap.rehearsal.readings import Readings, _next_due

EARTH_RADIUS_M = 6378137.0  # AP_Common/Location.cpp, LOCATION_SCALING_FACTOR
RTL, LOITER = mavlink.ROVER_MODE_RTL, mavlink.ROVER_MODE_LOITER
PARAM_MESSAGES = {"PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_SET"}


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
    inclusion circles (lat, lon, radius m), the MAVLink 2 signing key (32 bytes, None:
    no signing), the first fix (s), GPS losses and sensor stops as (start, end) (s), the
    readings' component id (None: the autopilot's), the companion's boot (s after the
    autopilot's), the crew's go-tos as (time, lat, lon) (s, degrees), the stop (s)
    after which it sends a latent reading (None: never; :mod:`.readings`), the
    firmware generation whose parameter names it answers to (:mod:`.params`) and its
    reboots as (start, end) (s; :meth:`Boat.reboot`)."""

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
    fix_after: float = 0.0
    gps_losses: tuple[tuple[float, float], ...] = ()
    sensor_stops: tuple[tuple[float, float], ...] = ()
    value_component: int | None = None
    companion_boot_offset: float = 7.3
    crew_gotos: tuple[tuple[float, float, float], ...] = ()
    latent_after: float | None = None
    param_names: str = "4.6"
    reboots: tuple[tuple[float, float], ...] = ()


def new_port(link) -> None:
    """Give a UDP link a new socket, so a new source port (a reboot)."""
    if not hasattr(link, "port"):
        return
    link.port.close()
    link.port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    link.port.setblocking(False)
    link.fd = link.port.fileno()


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
    simulated time; ``probe`` gives the sensor readings, ``rng`` all randomness but the
    latent samples', ``unix_start`` the UTC seconds at simulated time 0, ``log`` (if
    given) gets a dict for every message kept and every event, and ``latent`` (probe,
    generator) gives the latent samples (``spec.latent_after``)."""

    def __init__(
        self,
        spec: BoatSpec,
        link,
        probe: Probe,
        rng: np.random.Generator,
        unix_start: float = 0.0,
        log: Callable[[dict], None] | None = None,
        latent: tuple[Probe, np.random.Generator] | None = None,
    ):
        self.spec, self.probe, self.rng = spec, probe, rng
        self.latent_probe, self.latent_rng = latent if latent is not None else (None, None)
        north = EARTH_RADIUS_M * math.pi / 180  # metres per degree of latitude
        self._m_per_deg = (north, north * math.cos(math.radians(spec.start[0])))
        self.unix_start, self.log = unix_start, log
        boot = [("SYSID_THISMAV", spec.sysid), ("WP_RADIUS", spec.wp_radius)]
        boot.append(("FENCE_OPTIONS", 2 if spec.fence_union else 0))
        self.params = Params(*boot, *spec.params, names=spec.param_names)
        self._gate = _Gate(self, link)
        self.mav = mavlink.MAVLink(self._gate, spec.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.now, self._last = 0.0, 0.0
        self.x = self.y = self.vx = self.vy = self.yaw = 0.0  # m east, north; m/s; rad
        self.mode, self.armed = spec.mode, spec.armed
        self.gps = GPS(spec.fix_after, spec.gps_losses)
        if self.gps.fix:
            self.gps.last = (0.0, 0.0)
        self.target: tuple[float, float] | None = None  # GUIDED, local metres
        self._target_e7: tuple[int, int] | None = None  # as sent
        self._loiter = (0.0, 0.0) if self.gps.fix else None  # GUIDED, LOITER: local m
        self._notify = False  # MISSION_ITEM_REACHED still owed for the goal
        self.auto = Auto(self)
        self.fencing = Fencing(self.params, self.to_xy, circle_items(spec.crew_fence), self._event)
        self.intervals: dict[int, float | None] = dict(streams.STREAMS)
        self._due = dict.fromkeys(streams.STREAMS, 0.0)
        self.readings = Readings(self)
        self._switches = sorted(spec.mode_switches)
        self._gotos = sorted(spec.crew_gotos)
        self._receive = Receive(self, self._accept)
        self._send = Send(self, self._items_of, lambda: self._receive.active)
        self.guard = Guard(self.params, spec.sysid, spec.signing_key, self._event)
        for mav in (self.mav, self.readings.companion, getattr(link, "mav", None)):
            self.guard.attach(mav)  # what it sends, what it parses
        self._homed = False  # HOME_POSITION sent once home is set
        self.boot_at = 0.0  # the simulated time it last booted (reboot)
        self._reboots = sorted(spec.reboots)
        self.reported: dict[str, dict] = {}  # what went out last, per message (streams)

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

    def position_e7(self) -> tuple[int, int]:
        lat, lon = self.position
        return degrees_e7(lat), degrees_e7(lon)

    @property
    def sent_out(self) -> bool:
        """Whether the last message the boat sent went out (not lost, not in an outage)."""
        return self._gate.passed

    def hears_and_speaks(self, sim_now: float) -> bool:
        """False in an outage or a reboot, and with probability ``loss`` otherwise (one
        draw)."""
        if any(a <= sim_now < b for a, b in (*self.spec.outages, *self.spec.reboots)):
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
        mission = self.auto.mission
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self.mav.command_ack_send(msg.command, command(self, msg), 0, 0, *peer)
        elif kind == "SET_MODE":
            result = set_mode_common(self, msg.base_mode, msg.custom_mode)
            self.mav.command_ack_send(mavlink.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, *peer)
        elif kind == "MISSION_SET_CURRENT":
            if mission.set_current_cmd(msg.seq):
                streams.mission_current(self, msg.seq)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            position_target(self, msg)
        elif kind == "MISSION_CLEAR_ALL" and msg.mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            ok = not self._receive.active and mission.clear()
            result = mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_ERROR
            self.mav.mission_ack_send(*peer, result, msg.mission_type)
            self._event("mission" if ok else "mission-clear-refused", items=mission.total)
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

    def set_mode(self, mode: int, reason: str) -> bool:
        """Enter Rover mode ``mode`` (see the module notes); False if refused."""
        if mode == self.mode and mode in MODES:
            return True
        no_position = self.armed and mode in NEEDS_POSITION and not self.gps.position_ok()
        if mode not in MODES or no_position or (mode == AUTO and not self.auto.enter()):
            self._event("mode-refused", mode=MODES.get(mode, str(mode)), reason=reason)
            return False
        if self.mode == AUTO:
            self.auto.exit()
        self.mode = mode
        self.fencing.recovery_start(self.now)  # Rover::set_mode
        if mode in (GUIDED, LOITER):  # ModeGuided::_enter, ModeLoiter::_enter
            self.target, self._notify = None, False
            self._loiter = stopping_point(self) if self.gps.position_ok() else None
        elif mode == RTL:
            self._notify = True
        self._event("mode", mode=MODES[mode], reason=reason)
        return True

    def _accept(self, items: list, mission_type: int) -> int:
        if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            self.auto.mission.replace(items)  # state and index stay (AP_Mission::truncate)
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
        return (self.auto.mission.items or [home]) if mission_type == 0 else None

    # ------------------------------------------------------------------ the clock
    def step(self, sim_now: float) -> None:
        """Advance to simulated time ``sim_now`` (s): mode switches and the crew, the GPS,
        motion, the fence, AUTO, the upload's timeouts, and whatever streams are due."""
        self.now = sim_now
        dt, self._last = max(sim_now - self._last, 0.0), sim_now
        while self._reboots and self._reboots[0][1] <= sim_now:
            self.reboot(self._reboots.pop(0)[1])
        while self._switches and self._switches[0][0] <= sim_now:
            self.set_mode(self._switches.pop(0)[1], "switch")
        while self._gotos and self._gotos[0][0] <= sim_now:
            crew_goto(self, *self._gotos.pop(0)[1:])
        for kind in self.gps.update(sim_now, self.armed):
            self._event(kind)
            failsafe = kind == "ekf-failsafe" and ekf_failsafe_holds(self.params)
            if failsafe and self.mode in NEEDS_POSITION:
                self.set_mode(HOLD, "ekf-failsafe")
        self._move(dt)
        if self.gps.fix:
            self.gps.last, self.gps.last_time = (self.x, self.y), sim_now
        self.fencing.step(self, sim_now)
        self.guard.tick()
        if not self._homed and self.gps.has_origin:  # AP_AHRS::set_home
            self._homed = True
            streams.send(self, streams.HOME_POSITION)
        if self.mode == AUTO:
            self.auto.update(self.gps.has_origin)
        self._receive.tick(sim_now / self.spec.speedup)
        for msg_id, interval in self.intervals.items():
            if interval is not None and sim_now >= self._due[msg_id]:
                streams.send(self, msg_id)
                self._due[msg_id] = _next_due(self._due[msg_id], interval, sim_now)
        self.readings.step()

    def goal(self) -> tuple[float, float] | None:
        """Where the boat is driving to (local metres), or None."""
        if not self.armed or not (self.gps.fix and self.gps.has_origin):
            return None  # it cannot navigate without a position
        if self.mode in (GUIDED, LOITER):
            if self.target is not None and self.mode == GUIDED:
                return self.target
            return self._loiter
        if self.mode == AUTO:
            return self.auto.point
        if self.mode == RTL:
            return (0.0, 0.0)
        return None

    def desired_e7(self) -> tuple[int, int] | None:
        """``get_desired_location`` of the mode (lat, lon × 1e7), or None."""
        if self.mode == GUIDED and self.target is not None:
            return self._target_e7
        if self.mode in (GUIDED, LOITER) and self._loiter is not None:
            return tuple(map(degrees_e7, self.to_latlon(*self._loiter)))
        if self.mode == AUTO:
            return self.auto.desired_e7()
        if self.mode == RTL:
            return tuple(map(degrees_e7, self.spec.start))
        return None

    def reached(self, point: tuple[float, float] | None) -> bool:
        """Whether the boat is within WP_RADIUS of ``point`` (local metres)."""
        radius = self.params["WP_RADIUS"]
        return point is not None and math.hypot(point[0] - self.x, point[1] - self.y) <= radius

    def on_reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED ``seq`` (``send_mission_item_reached_message``)."""
        self.mav.mission_item_reached_send(seq)
        lat, lon = self.position
        self._event("reached", seq=seq, mode=MODES[self.mode], lat=lat, lon=lon)

    def _move(self, dt: float) -> None:
        goal = self.goal()
        self.vx = self.vy = 0.0
        if goal is None or dt <= 0:
            return
        dx, dy = goal[0] - self.x, goal[1] - self.y
        d = math.hypot(dx, dy)
        if d > 0:
            f = min(self._speed_to(d) * dt / d, 1.0)
            here, end = (self.x, self.y), (self.x + f * dx, self.y + f * dy)
            x, y = self.fencing.clip(here, end, goal, self.mode)
            moved = math.hypot(x - self.x, y - self.y)
            if moved > 0:
                # The speed at the new place (what GLOBAL_POSITION_INT reports, and what
                # a stopping point starts from), slowing for a goal it stops at.
                left = math.hypot(goal[0] - x, goal[1] - y)
                v = min(moved / dt, self._speed_to(left))
                self.vx, self.vy = (x - self.x) / moved * v, (y - self.y) / moved * v
                self.yaw = math.atan2(x - self.x, y - self.y)
            self.x, self.y = x, y
        if self._notify and self.mode in (GUIDED, RTL) and self.reached(goal):
            self._notify = False
            if self.mode == GUIDED:
                self.on_reached(0)
                # reached_destination → start_loiter: at the stopping point (guided.py)
                self.target, self._loiter = None, stopping_point(self)
            else:
                lat, lon = self.position
                self._event("reached", seq=0, mode=MODES[self.mode], lat=lat, lon=lon)

    def _speed_to(self, d: float) -> float:
        """The speed towards a goal ``d`` m away: ``speed``, and where the boat stops at
        the goal (GUIDED, LOITER, RTL) no more than it can stop from in ``d`` at the
        deceleration limit, √(2 a d) (the position controller's approach,
        ``AR_WPNav``/``AR_PosControl``; AUTO drives through its waypoints here)."""
        if self.mode not in (GUIDED, LOITER, RTL):
            return self.spec.speed
        decel = decel_limit(self.params)
        return self.spec.speed if decel <= 0 else min(self.spec.speed, math.sqrt(2 * decel * d))

    def reboot(self, at: float) -> None:
        """Boot again at simulated time ``at`` (silent since the reboot's start, as in an
        outage): ``time_boot_ms`` starts from 0; every SET_MESSAGE_INTERVAL is forgotten
        (``GCS_MAVLINK::set_message_interval`` keeps them in RAM) and only the default
        streams flow; its link speaks from a new UDP port (a new socket, as a rebooted
        companion or router would); parameters, the mission and the fence stay (they
        are stored). It comes back in its spec's mode and arming (a real Rover boots in
        INITIAL_MODE, disarmed: as if the crew set both again at once), holding where
        it is; the GPS keeps its fix."""
        self.boot_at = at
        self.intervals = dict(streams.STREAMS)
        self._due = dict.fromkeys(streams.STREAMS, at)
        if self.mode == AUTO:
            self.auto.exit()
        self.vx = self.vy = 0.0
        self.mode, self.armed = self.spec.mode, self.spec.armed
        self.target, self._notify = None, False
        self._loiter = (self.x, self.y) if self.gps.position_ok() else None
        new_port(self._gate.link)  # before it sends anything of its new boot
        self._event("reboot")

    def boot_ms(self) -> int:
        """The autopilot's ``time_boot_ms``: since its last boot."""
        return int((self.now - self.boot_at) * 1000) & 0xFFFFFFFF
