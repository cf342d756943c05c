"""The start of a flight, before anything is written to the session: every boat heard
(its autopilot pinned, no second source claiming it) with a 3-D GPS fix, asked for its
streams, checked to be in the area, fenced, and handed over (armed in the mode aslap
commands in, or switched to it with ``--take-control``). Each step waits for all boats
at once; a boat that does not answer is named in one error."""

from __future__ import annotations

import time

import numpy as np

from aslap.errors import InputError
from aslap.live.exchange import command_until, read_params, upload_all
from aslap.live.link import (
    AUTO,
    CUSTOM,
    GUIDED,
    MODES,
    loiter_item,
    mavlink,
    waypoint_items,
)
from aslap.live.reports import NAV_DEFAULTS
from aslap.live.streams import POSITION_HZ, ask_all


def connect(radio, config, say, positions: bool = True) -> None:
    """Wait ``--connect-timeout`` for each boat's heartbeat, a 3-D GPS fix and its first
    position, asking for the streams (every second until they flow; not in a dry run).
    Then no second source may claim a boat's autopilot (:mod:`.radio`). Without
    ``positions``, only the heartbeats are waited for (``--restore-fence``)."""
    deadline = time.monotonic() + config.connect_timeout
    asked: dict[int, float] = {}
    while True:
        now = time.monotonic()
        radio.heartbeat(time.time())
        radio.poll(0.05)
        for c in radio.contacts:
            if c.heard is None:
                continue
            if config.dry_run:
                if c.robot not in asked:
                    say(
                        f"dry run: would ask {c.spec.label} for GLOBAL_POSITION_INT at "
                        f"{POSITION_HZ:g} Hz and SYSTEM_TIME at 1 Hz"
                    )
                    asked[c.robot] = now
                continue
            flowing = (
                c.track.latest is not None and c.clock.system is not None and c.fix_type is not None
            )
            if (not flowing or c.robot not in asked) and now - asked.get(c.robot, -np.inf) > 1:
                ask_all(radio, c)
                radio.command(
                    c, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION
                )
                asked[c.robot] = now
        waiting = [c for c in radio.contacts if _waiting(c, positions)]
        if not waiting:
            break
        if now > deadline:
            silent = [c.spec.label for c in waiting if c.heard is None]
            why = f"no heartbeat from {', '.join(silent)}" if silent else _why_waiting(waiting[0])
            raise InputError(f"{why} within --connect-timeout {config.connect_timeout:g} s")
    if radio.conflicts:
        raise InputError(
            f"{radio.conflicts[0]}: refusing to fly a boat two sources speak for (stop the "
            "other sender, or fly with --signing-key)"
        )
    radio.started = True
    link = "signed (MAVLink 2)" if radio.signing is not None else "UNAUTHENTICATED"
    for c in radio.contacts:
        say(
            f"{c.spec.label}: system {c.sysid} component {c.compid}, {c.mode_name}, "
            f"{'armed' if c.armed else 'disarmed'}, GPS fix type {c.fix_type} with "
            f"{c.satellites} satellites; link {link}"
        )
        # In GUIDED at the start: handed over once its first reported target is its own
        # holding point or the session's last waypoint for it (an earlier flight's), not
        # a place the crew sent it (contact.py, module notes).
        ready = c.armed and c.mode == c.wanted
        c.handed, c.handing = ready and c.wanted != GUIDED, None
        if ready and c.wanted == GUIDED:
            c.start_handing()
        if c.mode == c.wanted and not c.armed:
            say(
                f"note: {c.spec.label} is in {c.mode_name} but disarmed: once armed, switch it "
                f"out of {c.mode_name} and back (or fly with --take-control) to hand it to aslap"
            )
    if radio.signing is None:
        say(
            "warning: the link is unauthenticated: each boat is pinned to the source of its "
            "autopilot's first heartbeat, but only MAVLink 2 signing (--signing-key) proves it"
        )


def _waiting(c, positions: bool) -> bool:
    if not positions:
        return c.heard is None
    return c.heard is None or c.track.latest is None or not c.has_fix


def _why_waiting(c) -> str:
    if c.heard is None:
        return f"no heartbeat from {c.spec.label}"
    if c.fix_type is None:
        return f"no GPS_RAW_INT from {c.spec.label} (its GPS fix cannot be checked)"
    if not c.has_fix:
        return (
            f"{c.spec.label} has no 3-D GPS fix (GPS_RAW_INT fix type {c.fix_type}, "
            f"{c.satellites} satellites)"
        )
    return f"no position (GLOBAL_POSITION_INT) from {c.spec.label}"


def check_starts(radio, model) -> None:
    for c in radio.contacts:
        _, lat, lon = c.track.latest
        _, inside = model.cells_of(np.array([lat]), np.array([lon]))
        if not inside[0]:
            raise InputError(
                f"{c.spec.label}: its position ({lat:.7f}, {lon:.7f}) is outside the session's area"
            )


def take_control(radio, config, say) -> None:
    """``--take-control``: switch armed boats to GUIDED (with ``--command mission``: give
    each a mission that holds it where it is, then AUTO), once, now; never arm one."""
    if not config.take_control:
        return
    mission = config.command == "mission"
    wanted = AUTO if mission else GUIDED
    switch = []
    for c in radio.contacts:
        if not c.armed:
            say(f"note: {c.spec.label} is disarmed; aslap never arms a boat")
        elif c.mode != wanted:
            if config.dry_run:
                say(f"dry run: would switch {c.spec.label} from {c.mode_name} to {MODES[wanted]}")
            else:
                switch.append((c, c.mode_name))
    if not switch:
        return
    boats = [c for c, _ in switch]
    if mission:  # ArduPilot refuses AUTO without a mission

        def hold(c):
            _, lat, lon = c.track.latest
            c.remember_sent(lat, lon)  # where the boat will report it is going
            return [
                *waypoint_items(c.sysid, c.compid, (lat, lon)),
                loiter_item(c.sysid, c.compid, 1, lat, lon),
            ]

        errors = upload_all(radio, boats, hold, mavlink.MAV_MISSION_TYPE_MISSION)
        for c in boats:
            if errors[c.robot] is not None:
                say(f"note: {c.spec.label}: its holding mission failed ({errors[c.robot]})")
        boats = [c for c in boats if errors[c.robot] is None]
        current = mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
        command_until(radio, boats, (current, 1), lambda c: current in c.acks)
    command_until(
        radio, boats, (mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, wanted), lambda c: c.mode == wanted
    )
    for c, was in switch:
        if c.mode == wanted:
            c.handed, c.handing = True, None  # aslap switched it: no go-to of the crew's
            say(f"{c.spec.label}: switched from {was} to {MODES[wanted]} (--take-control)")
        else:
            say(f"note: {c.spec.label} stays in {c.mode_name}: it did not take {MODES[wanted]}")


def read_navigation(radio, config, say) -> None:
    """Each boat's WP_RADIUS, ATC_ACCEL_MAX, ATC_DECEL_MAX and OA_TYPE, which say what it
    may report for a target of aslap's (:mod:`.reports`); Rover's defaults stand in for
    those it does not answer, said once. Not with ``--command mission``, nor in a dry
    run."""
    if config.command != "guided" or config.dry_run:
        return  # a dry run sends nothing but heartbeats; Rover's defaults stand in
    missing = read_params(radio, radio.contacts, tuple(NAV_DEFAULTS))
    for c in radio.contacts:
        if missing[c.robot]:
            names = ", ".join(f"{n} {NAV_DEFAULTS[n]:g}" for n in missing[c.robot])
            say(
                f"note: {c.spec.label}: Rover's defaults assumed for what it did not answer "
                f"({names})"
            )
