"""What a rehearsal boat streams, as ArduPilot fills each message (files are ArduPilot's).

- HEARTBEAT (``GCS_Common.cpp`` ``send_heartbeat``; ``Rover/GCS_MAVLink_Rover.cpp``
  ``base_mode``, ``vehicle_system_status``): MAV_TYPE_SURFACE_BOAT,
  MAV_AUTOPILOT_ARDUPILOTMEGA, CUSTOM_MODE_ENABLED (| SAFETY_ARMED), the Rover mode;
  CRITICAL in an EKF failsafe, STANDBY in HOLD, ACTIVE otherwise.
- SYSTEM_TIME: UTC at the start plus the simulated time, and ``time_boot_ms``.
- GLOBAL_POSITION_INT (``send_global_position_int``): the fix (with ``gps_noise``), stale
  without one (:mod:`.gps`); heading unknown (65535) when standing still.
- GPS_RAW_INT (``AP_GPS::send_mavlink_gps_raw``): ``fix_type``, ``satellites_visible``,
  the driver's last location.
- ATTITUDE (``send_attitude``): level, yaw the course over ground (rad).
- MISSION_CURRENT (``GCS_MAVLINK::send_mission_current``): ``seq`` the current nav
  index (``get_current_nav_index``, 0 without one), ``total`` the items less home,
  ``mission_state`` (``GCS_MAVLINK::mission_state``: NO_MISSION without more than home,
  else NOT_STARTED, ACTIVE or COMPLETE for STOPPED, RUNNING, COMPLETE) and
  ``mission_mode`` 1 in AUTO (``current_mode_requires_mission``).
- POSITION_TARGET_GLOBAL_INT (``Rover/GCS_MAVLink_Rover.cpp``
  ``send_position_target_global_int``): only when the mode has a desired location
  (``get_desired_location``), MAV_FRAME_GLOBAL, ``type_mask`` 0xFDF8 (velocity,
  acceleration, yaw and yaw rate ignored, | 0xF000), the target's own int32 lat/lon.
- HOME_POSITION (``send_home_position``): the start, once home is set (nothing before:
  the boat sends it itself when it is, ``AP_AHRS::set_home``), on request; q the
  identity.

What went out that fly must act on (the mode in HEARTBEAT, GPS_RAW_INT's fix type, the
reported target) is recorded as a ``report`` event when it changes (:func:`reported`).

Default intervals (s; None: not streamed until asked) are :data:`STREAMS`'s; HEARTBEAT,
SYSTEM_TIME and GLOBAL_POSITION_INT as before, GPS_RAW_INT, MISSION_CURRENT and
POSITION_TARGET_GLOBAL_INT at 1 Hz (STREAM_EXTENDED_STATUS), ATTITUDE and HOME_POSITION
off. SET_MESSAGE_INTERVAL accepts any of these ids (``set_message_interval``: an id
with an ``ap_message`` is accepted; one without, "No ap_message for mavlink id", is
FAILED, as is 0 — the default — for one in no stream).
"""

from __future__ import annotations

import math

from aslap.live.link import ARMED, CUSTOM, HOLD, MODES, degrees_e7, mavlink
from aslap.rehearsal.mission import MISSION_STATES

HEARTBEAT, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE, GLOBAL_POSITION_INT = 0, 2, 24, 30, 33
MISSION_CURRENT, POSITION_TARGET_GLOBAL_INT, HOME_POSITION = 42, 87, 242
STREAMS: dict[int, float | None] = {
    HEARTBEAT: 1.0,
    SYSTEM_TIME: 1.0,
    GLOBAL_POSITION_INT: 1.0,
    GPS_RAW_INT: 1.0,
    MISSION_CURRENT: 1.0,
    POSITION_TARGET_GLOBAL_INT: 1.0,
    ATTITUDE: None,
    HOME_POSITION: None,
}
#: Rover's POSITION_TARGET_GLOBAL_INT type_mask: VX|VY|VZ|AX|AY|AZ|YAW|YAW_RATE|0xF000.
TARGET_MASK = 0x0038 | 0x01C0 | 0x0400 | 0x0800 | 0xF000


def send(boat, msg_id: int) -> None:
    """Send message ``msg_id`` of :data:`STREAMS` from ``boat`` now."""
    mav, ms = boat.mav, boat.boot_ms()
    if msg_id == HEARTBEAT:
        base = CUSTOM | (ARMED if boat.armed else 0)
        if boat.gps.failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        else:
            status = mavlink.MAV_STATE_STANDBY if boat.mode == HOLD else mavlink.MAV_STATE_ACTIVE
        kind, ardupilot = mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        mav.heartbeat_send(kind, ardupilot, base, boat.mode, status)
        reported(boat, "HEARTBEAT", mode=MODES.get(boat.mode, str(boat.mode)))
    elif msg_id == SYSTEM_TIME:
        mav.system_time_send(int(round((boat.unix_start + boat.now) * 1e6)), ms)
    elif msg_id == GLOBAL_POSITION_INT:
        lat, lon, north, east, hdg = _position(boat)
        mav.global_position_int_send(ms, lat, lon, 0, 0, north, east, 0, hdg)
    elif msg_id == GPS_RAW_INT:
        last = boat.gps.last
        lat, lon = (0, 0) if last is None else map(degrees_e7, boat.to_latlon(*last))
        speed = int(round(math.hypot(boat.vx, boat.vy) * 100)) if boat.gps.fix else 0
        # AP_GPS::send_mavlink_gps_raw: time_usec is the last fix's time since boot
        # (last_fix_time_ms * 1000), which stops while the fix is lost.
        usec = int(round(max(boat.gps.last_time - boat.boot_at, 0.0) * 1e6))
        mav.gps_raw_int_send(
            usec, boat.gps.fix_type, lat, lon, 0, 65535, 65535, speed, 65535, boat.gps.satellites
        )
        reported(boat, "GPS_RAW_INT", fix_type=boat.gps.fix_type)
    elif msg_id == ATTITUDE:
        mav.attitude_send(ms, 0.0, 0.0, boat.yaw, 0.0, 0.0, 0.0)
    elif msg_id == MISSION_CURRENT:
        mission_current(boat, boat.auto.mission.index)
    elif msg_id == POSITION_TARGET_GLOBAL_INT:
        target = boat.desired_e7()
        if target is not None:
            frame = mavlink.MAV_FRAME_GLOBAL
            mav.position_target_global_int_send(
                ms, frame, TARGET_MASK, *target, 0.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
            reported(boat, "POSITION_TARGET_GLOBAL_INT", lat_int=target[0], lon_int=target[1])
    elif msg_id == HOME_POSITION and boat.gps.has_origin:  # home_is_set
        lat, lon = map(degrees_e7, boat.spec.start)
        mav.home_position_send(lat, lon, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, int(boat.now * 1e6))


def reported(boat, message: str, **state) -> None:
    """The boat's own record of what it told the link: an event ``report`` (``message``
    and ``state``) the first time a ``message`` that went out (not lost, not in an
    outage) says something new. Tests order fly's commands against these: fly cannot
    act on what no packet has told it yet."""
    if boat.sent_out and boat.reported.get(message) != state:
        boat.reported[message] = state
        boat._event("report", message=message, **state)


def mission_current(boat, seq: int) -> None:
    """MISSION_CURRENT with ``seq`` (``send_mission_current``)."""
    mission = boat.auto.mission
    total = max(mission.total - 1, 0)
    if not mission.present():
        state = mavlink.MISSION_STATE_NO_MISSION
    else:
        state = MISSION_STATES[mission.state]
    in_auto = int(boat.mode == mavlink.ROVER_MODE_AUTO)
    boat.mav.mission_current_send(seq, total, state, in_auto)


def _position(boat) -> tuple[int, int, int, int, int]:
    """GLOBAL_POSITION_INT's lat, lon (1e7), north, east (cm/s) and heading (cdeg)."""
    if not boat.gps.fix:  # stale: the last fix, or (0, 0) before any; no velocity
        last = boat.gps.last
        lat, lon = (0, 0) if last is None else map(degrees_e7, boat.to_latlon(*last))
        return lat, lon, 0, 0, 65535
    x, y = boat.x, boat.y
    if boat.spec.gps_noise > 0:  # the fix, not the boat
        ex, ey = boat.spec.gps_noise * boat.rng.standard_normal(2)
        x, y = x + float(ex), y + float(ey)
    lat, lon = boat.to_latlon(x, y)
    hdg = 65535  # unknown, when standing still
    if boat.vx or boat.vy:
        hdg = int(math.degrees(math.atan2(boat.vx, boat.vy)) % 360 * 100)
    north, east = int(round(boat.vy * 100)), int(round(boat.vx * 100))
    return degrees_e7(lat), degrees_e7(lon), north, east, hdg
