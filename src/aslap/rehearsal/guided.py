"""GUIDED's targets on a rehearsal boat (files are ArduPilot's).

**Position targets** (``Rover/GCS_MAVLink_Rover.cpp``,
``handle_set_position_target_global_int``): dropped without an answer unless in
GUIDED, in a global frame (GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_TERRAIN_ALT and their
_INT forms), with the position used (type_mask bits 0 and 1 clear), acceleration
ignored (bit 6 or 7 set) and a valid lat/lon; Rover's masks (``Rover/defines.h``) cover
x and y only, so 0x0DFC (z ignored) is a position target. Each accepted target
re-arms the arrival notice (``ModeGuided::set_desired_location`` sets
``send_notification``): MISSION_ITEM_REACHED seq 0 once, on coming within
WP_RADIUS (``ModeGuided::update``). A target never times out. The boat drives
straight at ``speed`` (no turning or acceleration is modelled).

**The stopping point.** On arrival a boat does not stay on the target: it loiters
(``ModeGuided::update``, ``reached_destination`` → ``start_loiter``) at its stopping
point (``ModeLoiter::_enter`` → ``AR_WPNav::get_stopping_location``): where it is plus
0.5 v² / ATC_DECEL_MAX (ATC_ACCEL_MAX where that is 0) along its velocity
(``AR_AttitudeControl::get_stopping_distance``), and it reports that point as its
target from then on (``ModeGuided::get_desired_location`` → Loiter's). Entering GUIDED
(``ModeGuided::_enter``) or LOITER loiters at the stopping point likewise. The boat
slows on its approach to a point it stops at (no faster than √(2 a d) at d metres), so
without GPS noise its stopping point on arrival is the target itself; the position
it starts from is the boat's estimate (its true place plus its GPS noise, as
``AP::ahrs().get_location`` is an estimate), so with ``--gps-noise`` the point it
reports lies that far off the target.

**DO_REPOSITION** (COMMAND_INT; ``Rover/GCS_MAVLink_Rover.cpp``,
``handle_command_int_do_reposition``), QGroundControl's "Go to location": outside GUIDED
it needs the CHANGE_MODE flag in param2 (else DENIED); a lat/lon out of range or (0, 0)
is DENIED; outside GUIDED the boat is switched to GUIDED (FAILED if refused), then the
point is its target as above. param1 (a speed) is ignored: a rehearsal boat has one
speed.

**The crew's go-to** (``crew_gotos``): at its time the crew's ground station (system
255) sends the boat DO_REPOSITION with CHANGE_MODE, handled as above.
"""

from __future__ import annotations

from aslap.live.link import GUIDED, degrees_e7, mavlink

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


def position_target(boat, msg) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT ``msg`` to ``boat``: taken or dropped silently."""
    if boat.mode != GUIDED or msg.coordinate_frame not in GLOBAL_FRAMES:
        return
    if msg.type_mask & POS_IGNORE or not msg.type_mask & ACC_IGNORE:
        return
    if abs(msg.lat_int) > 90e7 or abs(msg.lon_int) > 180e7:
        return
    repeat = take_target(boat, msg.lat_int, msg.lon_int)
    boat._event("target", lat=msg.lat_int / 1e7, lon=msg.lon_int / 1e7, repeat=repeat)


def take_target(boat, lat_e7: int, lon_e7: int) -> bool:
    """GUIDED's new target; True if it is the one it had."""
    repeat = boat.target is not None and boat._target_e7 == (lat_e7, lon_e7)
    boat.target, boat._notify = boat.to_xy(lat_e7 / 1e7, lon_e7 / 1e7), True
    boat._target_e7 = (lat_e7, lon_e7)
    return repeat


def reposition(boat, lat_e7: int, lon_e7: int, flags: int, reason: str) -> int:
    """DO_REPOSITION to (``lat_e7``, ``lon_e7``) with ``flags`` (param2): the MAV_RESULT
    (module notes)."""
    change = int(flags) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    if boat.mode != GUIDED and not change:
        return mavlink.MAV_RESULT_DENIED
    if abs(lat_e7) > 90e7 or abs(lon_e7) > 180e7 or (lat_e7 == 0 and lon_e7 == 0):
        return mavlink.MAV_RESULT_DENIED
    if boat.mode != GUIDED and not boat.set_mode(GUIDED, reason):
        return mavlink.MAV_RESULT_FAILED
    take_target(boat, int(lat_e7), int(lon_e7))
    return mavlink.MAV_RESULT_ACCEPTED


def crew_goto(boat, lat: float, lon: float) -> None:
    """The crew's ground station (system 255) sends the boat to (lat, lon): DO_REPOSITION
    with CHANGE_MODE."""
    change = mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    if reposition(boat, degrees_e7(lat), degrees_e7(lon), change, "crew") == 0:
        boat._event("crew-target", lat=lat, lon=lon, src=[255, 190])


def decel_limit(params) -> float:
    """ATC_DECEL_MAX, or ATC_ACCEL_MAX where that is 0 (m/s²;
    ``AR_AttitudeControl::get_decel_max``)."""
    decel = params["ATC_DECEL_MAX"]
    return decel if decel > 0 else params["ATC_ACCEL_MAX"]


def stopping_point(boat) -> tuple[float, float]:
    """The boat's estimate of where it is (the true place plus one draw of its GPS noise,
    as its fixes have) plus its stopping distance along its velocity (local metres;
    module notes)."""
    x, y = boat.x, boat.y
    if boat.spec.gps_noise > 0:
        ex, ey = boat.spec.gps_noise * boat.rng.standard_normal(2)
        x, y = x + ex, y + ey
    speed = (boat.vx * boat.vx + boat.vy * boat.vy) ** 0.5
    decel = decel_limit(boat.params)
    if speed <= 0 or decel <= 0:
        return (x, y)
    d = 0.5 * speed * speed / decel
    return (x + boat.vx / speed * d, y + boat.vy / speed * d)
