"""What ``aslap fly`` sends a boat it commands: a position target in GUIDED, or a
mission in AUTO (``--command mission``), and how it keeps sending until the boat has it.

**GUIDED.** SET_POSITION_TARGET_GLOBAL_INT (position only), re-sent every ``--resend``
seconds until the boat reports it back in POSITION_TARGET_GLOBAL_INT (a lost packet has
no answer: ``Rover/GCS_MAVLink_Rover.cpp``, ``handle_set_position_target_global_int``),
and never after: a target never times out on Rover, and a re-send could replace a
crew's go-to that the boat's next report would only then show.

**AUTO: a mission that never completes.** On ArduPilot a mission that has run to its
end is COMPLETE, and ``AP_Mission::set_current_cmd`` on a mission that is not RUNNING
only moves the index and sets STOPPED ("so that if the user resumes the mission it will
begin at the specified index", ``libraries/AP_Mission/AP_Mission.cpp``); ``update()``
does nothing unless RUNNING, and with ``MIS_DONE_BEHAV`` 0 Rover stays in AUTO, stopped
(``Rover/mode_auto.cpp``, ``ModeAuto::exit_mission``). A one-waypoint mission would
therefore leave the boat standing still after its first waypoint until someone entered
AUTO again. So every mission aslap uploads is ``[home, waypoint(s)…, LOITER_UNLIM at
the last]``: ``MAV_CMD_NAV_LOITER_UNLIM`` is never verified, so the mission stays
RUNNING, the boat holds at its waypoint, and the next decision's upload followed by
``MAV_CMD_DO_SET_MISSION_CURRENT`` 1 starts the new waypoint at once
(``set_current_cmd`` on a RUNNING mission; while the boat is still on a waypoint,
Rover's mission-change check restarts the current command from the new upload:
``ModeAuto::update``). The holding mission of ``--take-control`` is ``[home,
LOITER_UNLIM here]``.
"""

from __future__ import annotations

import time

from aslap.live.contact import Contact
from aslap.live.link import loiter_item, mavlink, position_target, waypoint_items
from aslap.live.protocol import Upload


def mission_items(c: Contact, home: tuple, *places: tuple) -> list:
    """``[home, waypoints at places…, LOITER_UNLIM at the last place]`` (module notes)."""
    items = waypoint_items(c.sysid, c.compid, home, *places)
    items.append(loiter_item(c.sysid, c.compid, len(items), *places[-1]))
    return items


def send(flight, c: Contact) -> None:
    """Send ``c`` its target: a position target, or (``--command mission``) the upload
    of its mission, then making its first waypoint current."""
    lat, lon, _ = c.target
    now = time.monotonic()
    c.sent = now
    config = flight.config
    if config.dry_run:
        if c.announced != c.target:
            c.announced = c.target
            kind = "mission item" if config.command == "mission" else "position target"
            flight.say(f"dry run: would send {c.spec.label} a {kind} ({lat:.7f}, {lon:.7f})")
        return
    if config.command == "guided":
        c.remember_sent(lat, lon)
        boot = int(c.track.latest[0] * 1e3) if c.track.latest else 0
        position_target(c.mav, c.sysid, c.compid, lat, lon, boot)
    else:
        _, hlat, hlon = c.track.latest
        route = c.route if c.route else [(lat, lon)]
        for place in route:
            c.remember_sent(*place)
        items = mission_items(c, (hlat, hlon), *route)
        c.exchange = Upload(c.mav, c.sysid, c.compid, items, mavlink.MAV_MISSION_TYPE_MISSION)
        c.exchange.start(now)
        c.mission_state = "uploading"
    flight.stats.commands += 1


def keep_sending(flight, c: Contact, now: float) -> None:
    """Until arrival: re-send a position target every ``--resend`` s; a mission whose
    upload failed is uploaded again after as long, and the making current is re-sent
    every half second until its COMMAND_ACK."""
    config = flight.config
    if config.command == "guided" or config.dry_run:
        # Until the boat reports it back: a re-send after that could land on a crew's
        # go-to the next report would only then show (Rover's targets never time out).
        if not c.target_reported and now - c.sent >= config.resend:
            send(flight, c)
        return
    state = c.mission_state
    if state == "failed" and now - c.sent >= config.resend:
        send(flight, c)
    elif state == "current" and now - c.sent >= 0.5:
        if mavlink.MAV_CMD_DO_SET_MISSION_CURRENT in c.acks:
            c.mission_state = "flying"
        else:
            c.sent = now
            flight.radio.command(c, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 1)


def uploaded(flight, c: Contact) -> None:
    """A mission upload ended: make its first waypoint current, or retry later."""
    error, c.exchange = c.exchange.error, None
    if error is not None:
        flight.note(f"{c.spec.label}: mission upload failed (the boat {error}); retrying")
        c.mission_state = "failed"
        return
    c.acks.pop(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, None)
    flight.radio.command(c, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 1)
    c.mission_state, c.sent = "current", time.monotonic()


def busy(c: Contact) -> bool:
    """Whether a mission is still on its way to ``c``."""
    return c.exchange is not None or (
        c.mission_state == "current" and mavlink.MAV_CMD_DO_SET_MISSION_CURRENT not in c.acks
    )


def set_targets(flight, deciding: list, lat, lon, budgets) -> list:
    """Give each boat decided for its new waypoint (``lat``, ``lon``: every robot's, in
    degrees), or with a budget its way home (one mission of every cell with
    ``--command mission``); a boat home for good is no longer commanded. Returns the
    boats to send to."""
    session, out = flight.session, []
    for c in deciding:
        r = c.robot
        if budgets is not None and budgets[r]["home_for_good"]:
            c.finished = True
            flight.say(f"{c.spec.label}: home for good; aslap no longer commands it")
            continue
        c.set_target(float(lat[r]), float(lon[r]), int(session.waypoints[r]))
        c.route = None
        if (
            budgets is not None
            and budgets[r]["heading_home"]
            and flight.config.command == "mission"
        ):
            cells = session.way_home(r)  # the whole way home, as one mission
            if cells:
                wlat, wlon = session.model.cell_degrees(cells)
                c.route = list(zip(wlat.tolist(), wlon.tolist(), strict=True))
                c.set_target(c.route[-1][0], c.route[-1][1], int(cells[-1]))
        out.append(c)
    return out


def deliver(flight, seconds: float = 10.0) -> None:
    """Before a planned stop: finish the mission uploads under way (no new decision)
    for up to ``seconds``, so the last decision reaches its boat."""
    deadline = time.monotonic() + seconds
    while not flight.stop and time.monotonic() < deadline:
        pending = [c for c in flight.contacts if busy(c)]
        if not pending:
            return
        flight.radio.heartbeat(time.time())
        flight.radio.poll(0.02)
        now = time.monotonic()
        for c in pending:
            if c.exchange is not None:
                c.exchange.tick(now)
                if c.exchange.done:
                    uploaded(flight, c)
            else:
                keep_sending(flight, c, now)
