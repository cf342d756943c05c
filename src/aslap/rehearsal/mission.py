"""ArduPilot's mission library and Rover's mode AUTO, as a rehearsal boat runs them.

Each behaviour follows the ArduPilot function named (files are ArduPilot's):

- :class:`APMission` is ``libraries/AP_Mission/AP_Mission.cpp``: states STOPPED (the
  initial one), RUNNING and COMPLETE; ``start`` (RUNNING, ``reset``, advance to the
  first nav command from index 1, item 0 being home; ``complete`` if none); ``stop``
  (STOPPED, the index kept); ``resume`` (COMPLETE → ``start``; STOPPED → RUNNING, or
  ``start`` without a nav index; the cached command re-read from storage, ``start`` if
  it is gone, and the current nav command restarted through ``set_current_cmd``);
  ``start_or_resume`` (``MIS_RESTART`` 1 → ``start``, else ``resume``);
  ``set_current_cmd`` (false for an index ≥ the total or a total of 1; index 0 means 1;
  not RUNNING: the nav command at or after the index is only loaded and the state set
  to STOPPED; RUNNING: it is started at once, ``complete`` if there is none);
  ``update`` (nothing unless RUNNING; a verified nav command advances, none left →
  ``complete``); ``clear`` (refused while RUNNING); ``restart_current_nav_cmd``;
  ``is_nav_cmd`` (ids up to MAV_CMD_NAV_LAST, 95). An upload (``truncate`` and
  ``replace_cmd`` through ``MissionItemProtocol_Waypoints``) changes the items only,
  never the state, the index or the cached nav command.
- :class:`ChangeDetector` is ``AP_Mission_ChangeDetector::check_for_mission_change``:
  the next three nav commands from the current index, compared with the last look; a
  change counts only if the index itself did not change.
- :class:`Auto` is ``Rover/mode_auto.cpp``: ``_enter`` refuses without a mission
  (``AP_Mission::present``, more than one item) and, for a boat, starts loitering where
  it is (``start_loiter``), the mission started or resumed on the next update once the
  EKF has an origin (``waiting_to_start``); ``_exit`` stops a RUNNING mission;
  ``update`` restarts the current nav command on a mission change if RUNNING in the WP
  submode, then runs ``mission.update``; a boat loiters once a waypoint with no next
  one is reached; ``start_command`` (NAV_WAYPOINT and NAV_LOITER_UNLIM through
  ``do_nav_wp``); ``verify_command`` (NAV_WAYPOINT verified on reaching it, with
  MISSION_ITEM_REACHED of its index from ``verify_command_callback``; NAV_LOITER_UNLIM
  never verified; an unknown command verified at once, "Skipping invalid cmd");
  ``exit_mission`` (``MIS_DONE_BEHAVE``, ``Rover/Parameters.cpp``: 0 HOLD = ``start_stop``
  in AUTO, 1 LOITER = ``start_loiter``, 2 ACRO and 3 MANUAL = ``set_mode`` with reason
  MISSION_END, ``start_stop`` if that fails); ``get_desired_location`` (WP: the
  destination; Loiter: the loiter point; Stop: none).

Approximation: no deceleration is modelled, so a loiter or stopping point is the
destination the boat was driving to when it reached it (``ModeLoiter::_enter`` takes
``AR_WPNav::get_stopping_location``), or where the boat is when it starts.
"""

from __future__ import annotations

from collections.abc import Callable

from aslap.live.link import mavlink

STOPPED, RUNNING, COMPLETE = 0, 1, 2  # AP_Mission::mission_state
NAV_LAST = 95  # MAV_CMD_NAV_LAST
WAYPOINT, LOITER_UNLIM = mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM
#: MAVLink's MISSION_STATE for AP_Mission's states (GCS_MAVLINK::mission_state).
MISSION_STATES = {
    STOPPED: mavlink.MISSION_STATE_NOT_STARTED,
    RUNNING: mavlink.MISSION_STATE_ACTIVE,
    COMPLETE: mavlink.MISSION_STATE_COMPLETE,
}


def is_nav(item) -> bool:
    """``AP_Mission::is_nav_cmd``."""
    return item.command <= NAV_LAST or item.command == mavlink.MAV_CMD_NAV_SET_YAW_SPEED


class APMission:
    """AP_Mission (see the module notes). ``start_fn(item)`` starts a nav command,
    ``verify_fn(item)`` says whether it is done, ``complete_fn()`` is the vehicle's
    mission-complete callback. ``items`` are MISSION_ITEM_INT messages, item 0 home."""

    def __init__(self, start_fn: Callable, verify_fn: Callable, complete_fn: Callable):
        self.start_fn, self.verify_fn, self.complete_fn = start_fn, verify_fn, complete_fn
        self.items: list = []
        self.state = STOPPED
        self.nav = None  # the cached nav command (_nav_cmd), None: AP_MISSION_CMD_INDEX_NONE
        self.loaded = False  # _flags.nav_cmd_loaded
        self.changes = 0  # _last_change_time_ms, as a count

    @property
    def total(self) -> int:
        return len(self.items)

    def present(self) -> bool:
        return self.total > 1

    @property
    def index(self) -> int:
        """``get_current_nav_index``: 0 without a nav command."""
        return 0 if self.nav is None else self.nav.seq

    def replace(self, items: list) -> None:
        """An upload: ``truncate`` then ``replace_cmd``/``add_cmd`` for each item."""
        self.items = list(items)
        self.changes += 1

    def next_nav(self, start: int):
        """``get_next_nav_cmd``: the first nav command at or after ``start``, or None."""
        return next((it for it in self.items[max(start, 0) :] if is_nav(it)), None)

    def reset(self) -> None:
        self.loaded, self.nav = False, None

    def start(self) -> None:
        self.state = RUNNING
        self.reset()
        if not self.advance():
            self.complete()

    def stop(self) -> None:
        self.state = STOPPED

    def resume(self) -> None:
        if self.state == COMPLETE:
            self.start()
            return
        if self.state == STOPPED:
            self.state = RUNNING
            if self.nav is None:
                self.start()
                return
        if self.nav is None or self.nav.seq >= self.total:  # read_cmd_from_storage fails
            self.start()
            return
        self.nav = self.items[self.nav.seq]  # cache coherence
        if self.loaded:
            self.set_current_cmd(self.nav.seq)

    def start_or_resume(self, restart: bool) -> None:
        if restart:
            self.start()
        else:
            self.resume()

    def set_current_cmd(self, index: int) -> bool:
        if index >= self.total or self.total == 1:
            return False
        self.loaded = False
        index = max(index, 1)
        if self.state != RUNNING:
            cmd = self.next_nav(index)
            if cmd is None:
                self.nav = None
                return False
            self.nav, self.loaded, self.state = cmd, True, STOPPED
            return True
        if not self.advance(index):
            self.complete()
            return False
        return True

    def advance(self, starting: int = 0) -> bool:
        """``advance_current_nav_cmd``: start the next nav command (from ``starting`` if
        given, else after the current one); False at the end of the mission."""
        if self.state != RUNNING:
            return False
        start = starting if starting > 0 else (1 if self.nav is None else self.nav.seq + 1)
        cmd = self.next_nav(start)
        if cmd is None:
            return False
        self.nav, self.loaded = cmd, True
        self.start_fn(cmd)
        return True

    def complete(self) -> None:
        self.state = COMPLETE
        self.complete_fn()

    def update(self) -> None:
        if self.state != RUNNING or self.total == 0:
            return
        if not self.loaded or self.nav is None:
            if not self.advance():
                self.complete()
        elif self.verify_fn(self.nav):
            self.loaded = False
            if not self.advance():
                self.complete()

    def clear(self) -> bool:
        if self.state == RUNNING:
            return False
        self.replace([])
        self.reset()
        return True

    def restart_current_nav_cmd(self) -> bool:
        if self.state != RUNNING or self.index == 0 or self.index >= self.total:
            return False
        return self.set_current_cmd(self.nav.seq)


def _key(item) -> tuple:
    return (item.seq, item.command, item.x, item.y, item.param1, item.param3)


class ChangeDetector:
    """``AP_Mission_ChangeDetector`` (see the module notes)."""

    def __init__(self):
        self.changes, self.index, self.cmds = -1, -1, []

    def check(self, mission: APMission) -> bool:
        index = mission.index
        if mission.changes == self.changes and index == self.index:
            return False
        cmds, start = [], index
        while len(cmds) < 3 and (cmd := mission.next_nav(start)) is not None:
            cmds.append(_key(cmd))
            start = cmd.seq + 1
        changed = cmds != self.cmds
        moved = index != self.index
        self.changes, self.index, self.cmds = mission.changes, index, cmds
        return changed and not moved


class Auto:
    """Rover's ModeAuto for one boat (see the module notes). ``reached(point)`` says
    whether the boat is within WP_RADIUS of a point (local metres), ``to_xy`` turns
    (lat, lon) into them; ``here()`` is the boat's position; ``on_reached(seq)``,
    ``set_mode(mode, reason) -> bool`` and ``event(kind, **fields)`` are the boat's."""

    def __init__(self, boat):
        self.boat = boat
        self.mission = APMission(self._start_command, self._verify, self._exit_mission)
        self.detector = ChangeDetector()
        self.submode = "stop"
        self.point: tuple[float, float] | None = None  # destination or loiter point (m)
        self.point_e7: tuple[int, int] | None = None  # the same as ArduPilot holds it
        self.waiting = False

    # ---------------------------------------------------------------- the mode
    def enter(self) -> bool:
        if not self.mission.present():
            return False
        self.start_loiter(None)
        self.waiting = True
        return True

    def exit(self) -> None:
        if self.mission.state == RUNNING:
            self.mission.stop()

    def update(self, has_origin: bool) -> None:
        """One pass of ``ModeAuto::update`` while in AUTO."""
        if self.waiting:
            if has_origin:
                self.mission.start_or_resume(self.boat.params["MIS_RESTART"] == 1)
                self.waiting = False
                self.detector.check(self.mission)
        else:
            if self.detector.check(self.mission) and self.mission.state == RUNNING:
                if self.submode == "wp" and self.mission.restart_current_nav_cmd():
                    self.boat._event("mission-restarted", seq=self.mission.index)
            self.mission.update()
        if self.submode == "wp" and self.boat.reached(self.point) and not self._fast():
            self.start_loiter(self.point_e7)

    def _fast(self) -> bool:
        """A waypoint with a next nav command (``do_nav_wp`` gives it a next one)."""
        nav = self.mission.nav
        return (
            nav is not None
            and nav.command == WAYPOINT
            and self.mission.next_nav(nav.seq + 1) is not None
        )

    def start_loiter(self, at_e7: tuple[int, int] | None) -> None:
        """Loiter at ``at_e7`` (lat, lon × 1e7: the point it drove to), or where the
        boat is."""
        if at_e7 is None:
            self.point, at_e7 = (self.boat.x, self.boat.y), self.boat.position_e7()
        self.submode, self.point_e7 = "loiter", at_e7

    def start_stop(self) -> None:
        self.submode = "stop"  # the boat stops where it is driving to (see the notes)

    def desired_e7(self) -> tuple[int, int] | None:
        """``ModeAuto::get_desired_location``: (lat, lon) × 1e7, or None."""
        return None if self.submode == "stop" else self.point_e7

    # ---------------------------------------------------------------- callbacks
    def _start_command(self, cmd) -> None:
        if cmd.command in (WAYPOINT, LOITER_UNLIM):
            self.submode, self.point_e7 = "wp", (int(cmd.x), int(cmd.y))
            self.point = self.boat.to_xy(cmd.x / 1e7, cmd.y / 1e7)

    def _verify(self, cmd) -> bool:
        if cmd.command == LOITER_UNLIM:
            return False
        if cmd.command == WAYPOINT:
            done = self.submode != "wp" or self.boat.reached(self.point)
        else:
            done = True  # "Skipping invalid cmd"
        if done:
            self.boat.on_reached(cmd.seq)
        return done

    def _exit_mission(self) -> None:
        self.boat._event("mission-complete", seq=self.mission.index)
        behaviour = int(self.boat.params["MIS_DONE_BEHAVE"])
        if behaviour == 1:
            self.start_loiter(self.point_e7)
            return
        mode = {2: mavlink.ROVER_MODE_ACRO, 3: mavlink.ROVER_MODE_MANUAL}.get(behaviour)
        if mode is not None and self.boat.set_mode(mode, "mission-end"):
            return
        self.start_stop()
