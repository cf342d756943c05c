"""GUIDED's targets on a rehearsal boat (files are ArduPilot's).

**Position targets** (``Rover/GCS_MAVLink_Rover.cpp``,
``handle_set_position_target_global_int``): dropped without an answer unless in
GUIDED, in a global frame (GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_TERRAIN_ALT and their
_INT forms), with the position used (type_mask bits 0 and 1 clear), acceleration
ignored (bit 6 or 7 set) and a valid lat/lon; Rover's masks (``Rover/defines.h``) cover
x and y only, so 0x0DFC (z ignored) is a position target. Each accepted target
re-arms the arrival notice (``ModeGuided::set_desired_location`` sets
``send_notification``): MISSION_ITEM_REACHED seq 0 once, on coming within
WP_RADIUS (``ModeGuided::update``), then the boat loiters there. A target never
times out. The boat drives straight at ``speed`` and stops on the point (no turning
or acceleration is modelled).

**The crew's go-to** (``crew_gotos``): at its time the crew's ground station (system
255) switches the boat to GUIDED if it is not (a mode change like any other, refused
without a position) and sends it SET_POSITION_TARGET_GLOBAL_INT, taken as above.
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


def crew_goto(boat, lat: float, lon: float) -> None:
    """The crew's ground station (system 255) sends the boat to (lat, lon)."""
    if boat.mode != GUIDED and not boat.set_mode(GUIDED, "crew"):
        return
    take_target(boat, degrees_e7(lat), degrees_e7(lon))
    boat._event("crew-target", lat=lat, lon=lon, src=[255, 190])
