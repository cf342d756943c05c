"""What a Rover in GUIDED reports as its target (POSITION_TARGET_GLOBAL_INT), and so
what aslap may count as its own target, the boat's own holding point, or the crew's.

ArduPilot fills the report from the mode's ``get_desired_location``
(``GCS_Common.cpp``, ``send_position_target_global_int``). In GUIDED
(``Rover/mode_guided.cpp``):

- **on entering** (``ModeGuided::_enter``) a boat loiters (``start_loiter``): Loiter's
  destination is the *stopping point* (``ModeLoiter::_enter`` →
  ``AR_WPNav::get_stopping_location``): the position plus the stopping distance along
  the velocity, 0.5 v² / the deceleration limit (``AR_AttitudeControl::
  get_stopping_distance``: ATC_DECEL_MAX, or ATC_ACCEL_MAX where that is 0);
- **under way** to a target it reports ``AR_WPNav::get_oa_destination``: the target
  itself, or with object avoidance on (OA_TYPE not 0) the next point of the avoiding
  path, which lies between the boat and the target;
- **on arrival** (``ModeGuided::update``: ``reached_destination``, within WP_RADIUS or
  past the point) it loiters again, at the stopping point of that moment: up to
  WP_RADIUS + the stopping distance from the target, not the target.

So a report counts as aslap's target where it lies within :func:`slack` (the
acceptance radius or WP_RADIUS, whichever is larger, plus the stopping distance at the
fastest speed of the last few seconds) of a target aslap sent, or, with avoidance on,
no farther from the boat than the target is (plus WP_RADIUS). A report after a switch
into GUIDED is the boat's own holding point where it lies within the slack of its
position; anything else is a place a person sent it to (QGroundControl's "Go to
location" is ``MAV_CMD_DO_REPOSITION``, which switches to GUIDED *and* sets the target:
``Rover/GCS_MAVLink_Rover.cpp``, ``handle_command_int_do_reposition``).
"""

from __future__ import annotations

from aslap.live.track import distance_m

#: The parameters read at the start, and Rover's defaults where a boat does not answer:
#: WP_RADIUS 2 m (``libraries/AR_WPNav/AR_WPNav.cpp``), ATC_ACCEL_MAX 1 m/s² and
#: ATC_DECEL_MAX 0 (``libraries/APM_Control/AR_AttitudeControl.cpp``,
#: ``AR_ATTCONTROL_THR_ACCEL_MAX``), OA_TYPE 0 (``libraries/AC_Avoidance/AP_OAPathPlanner.cpp``).
NAV_DEFAULTS = {"WP_RADIUS": 2.0, "ATC_ACCEL_MAX": 1.0, "ATC_DECEL_MAX": 0.0, "OA_TYPE": 0.0}


def nav(params: dict) -> dict:
    """:data:`NAV_DEFAULTS` with what the boat answered."""
    return {n: float(params.get(n, d)) for n, d in NAV_DEFAULTS.items()}


def stopping_distance(speed: float, params: dict) -> float:
    """0.5 v² / the deceleration limit (m; 0 where the limit is not positive)."""
    p = nav(params)
    decel = p["ATC_DECEL_MAX"] if p["ATC_DECEL_MAX"] > 0 else p["ATC_ACCEL_MAX"]
    return 0.0 if decel <= 0 else 0.5 * speed * speed / decel


def slack(params: dict, speed: float, radius: float) -> float:
    """How far from a point the boat may report it stopped for it (m): the larger of the
    acceptance ``radius`` and WP_RADIUS, plus the stopping distance at ``speed``."""
    return max(float(radius), nav(params)["WP_RADIUS"]) + stopping_distance(speed, params)


def _metres(a: tuple[float, float], b: tuple[float, float]) -> float:
    return distance_m(a[0], a[1], b[0], b[1])


def holding(
    at: tuple[float, float], position: tuple[float, float], speed: float, params, radius
) -> bool:
    """Whether a reported target ``at`` (lat, lon) can be the boat's own stopping point
    from ``position`` at up to ``speed`` (module notes)."""
    return _metres(at, position) <= slack(params, speed, radius)


def ours(
    at: tuple[float, float],
    sent: list[tuple[float, float]],
    position: tuple[float, float] | None,
    target: tuple[float, float] | None,
    speed: float,
    params: dict,
    radius: float,
) -> bool:
    """Whether a reported target ``at`` can be the boat's report of a target aslap sent
    (``sent``, the latest ``target``) from ``position`` at up to ``speed``."""
    room = slack(params, speed, radius)
    if any(_metres(at, s) <= room for s in sent):
        return True
    if nav(params)["OA_TYPE"] != 0 and target is not None and position is not None:
        return _metres(at, position) <= _metres(target, position) + nav(params)["WP_RADIUS"]
    return False
