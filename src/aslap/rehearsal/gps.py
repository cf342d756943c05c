"""A rehearsal boat's GPS and what ArduPilot makes of losing it (files are ArduPilot's).

- **The fix** (``libraries/AP_GPS/AP_GPS.h``, ``GPS_Status``; ``AP_GPS::send_mavlink_gps_raw``
  fills GPS_RAW_INT's ``fix_type`` with it): 1 NO_FIX until ``fix_after`` simulated
  seconds and in each ``gps_losses`` window, 3 (3D) otherwise; ``satellites_visible``
  12 with a fix and 3 without; lat/lon the driver's last location (0, 0 before any).
- **The position sent** (``GCS_Common.cpp``, ``send_global_position_int``: "return
  value ignored; we send stale data"): GLOBAL_POSITION_INT goes out with or without a
  position, at (0, 0) before the first fix and frozen at the last one without a fix.
- **The EKF origin** is set by the first fix; before it, AUTO waits
  (``ModeAuto::update``, ``waiting_to_start``) and the EKF check does nothing.
- **The EKF failsafe** (``Rover/ekf_check.cpp``): ``ekf_check`` at 10 Hz, armed only;
  ``EKF_CHECK_ITERATIONS_MAX`` (10) bad checks in a row (1 s) without a position
  (``ekf_position_ok``) → ``failsafe_ekf_event``: ``failsafe.ekf`` set (the heartbeat
  says MAV_STATE_CRITICAL, ``GCS_MAVLINK_Rover::vehicle_system_status``) and, if the
  mode needs a position (``Mode::requires_position``), HOLD under ``FS_EKF_ACTION`` 1
  (the default, ``Rover/Parameters.cpp``) or any value but 0 (FS_EKF_DISABLE: nothing)
  and 2 (FS_EKF_REPORT_ONLY: the mode kept). Good checks count back down and clear the
  failsafe at 0 (``failsafe_ekf_off_event``); the mode stays HOLD. Disarmed, the check
  resets.
- **Navigation without a position**: ``Mode::enter`` refuses a mode that needs a
  position while armed without one (``ekf_position_ok() && !failsafe.ekf``), and a boat
  without a position estimate does not drive (it cannot navigate; the simplest
  faithful choice, taken here until the failsafe puts it in HOLD).

Simplification: the EKF is taken to lose its position the moment the fix goes (a real
EKF dead-reckons for a few seconds first).
"""

from __future__ import annotations

from aslap.live.link import mavlink

NO_FIX, FIX_3D = 1, 3  # AP_GPS::GPS_Status, GPS_FIX_TYPE
SATS_FIX, SATS_NO_FIX = 12, 3
CHECK_S = 0.1  # ekf_check runs at 10 Hz
CHECKS_MAX = 10  # EKF_CHECK_ITERATIONS_MAX
FS_EKF_DISABLE, FS_EKF_REPORT_ONLY = 0, 2  # Rover/defines.h, enum fs_ekf_action
#: Rover modes whose ``requires_position`` is true (Rover/mode.h).
NEEDS_POSITION = {
    mavlink.ROVER_MODE_AUTO,
    mavlink.ROVER_MODE_GUIDED,
    mavlink.ROVER_MODE_RTL,
    mavlink.ROVER_MODE_SMART_RTL,
    mavlink.ROVER_MODE_LOITER,
    mavlink.ROVER_MODE_FOLLOW,
    mavlink.ROVER_MODE_SIMPLE,
}


def ekf_failsafe_holds(params) -> bool:
    """Whether ``failsafe_ekf_event`` sets HOLD under FS_EKF_ACTION (``switch`` on
    ``fs_ekf_action``: DISABLE returns, REPORT_ONLY breaks, HOLD and ``default`` hold)."""
    return int(params["FS_EKF_ACTION"]) not in (FS_EKF_DISABLE, FS_EKF_REPORT_ONLY)


class GPS:
    """The fix and the EKF check of one boat (see the module notes); times are
    simulated seconds."""

    def __init__(self, fix_after: float, losses: tuple[tuple[float, float], ...]):
        self.fix_after, self.losses = float(fix_after), tuple(losses)
        self.fix = self.has_fix(0.0)
        self.last: tuple[float, float] | None = None  # last fix, local metres
        self.last_time = 0.0  # when it was taken (s): GPS_RAW_INT's time_usec
        self.failsafe = False
        self._fails, self._checks = 0, 0  # ekf_check's fail_count, checks run

    def has_fix(self, t: float) -> bool:
        return t >= self.fix_after and not any(a <= t < b for a, b in self.losses)

    @property
    def has_origin(self) -> bool:
        return self.last is not None

    @property
    def fix_type(self) -> int:
        return FIX_3D if self.fix else NO_FIX

    @property
    def satellites(self) -> int:
        return SATS_FIX if self.fix else SATS_NO_FIX

    def update(self, t: float, armed: bool) -> list[str]:
        """Step to ``t`` (the fix, then the EKF checks due); the events that happened.
        The boat records each fix's position in :attr:`last` after moving."""
        events = []
        fix = self.has_fix(t)
        if fix != self.fix:
            events.append("gps-fix" if fix else "gps-lost")
            self.fix = fix
        while t + 1e-9 >= self._checks * CHECK_S:
            self._checks += 1
            events += self._ekf_check(armed)
        return events

    def _ekf_check(self, armed: bool) -> list[str]:
        if not self.has_origin:
            return []
        if not armed:
            self._fails = 0
            return self._clear()
        if not self.fix:
            if not self.failsafe:
                self._fails += 1
                if self._fails >= CHECKS_MAX:
                    self._fails, self.failsafe = CHECKS_MAX, True
                    return ["ekf-failsafe"]
        elif self._fails > 0:
            self._fails -= 1
            if self.failsafe and self._fails == 0:
                return self._clear()
        return []

    def _clear(self) -> list[str]:
        if not self.failsafe:
            return []
        self.failsafe = False
        return ["ekf-failsafe-cleared"]

    def position_ok(self) -> bool:
        """``ekf_position_ok() && !failsafe.ekf`` as ``Mode::enter`` checks it."""
        return self.fix and self.has_origin and not self.failsafe
