"""The start of a flight, before anything is written to the session: every boat heard
and placed, asked for its position stream, checked to be in the area, fenced, and (with
``--take-control``) switched to GUIDED. Each step waits for all boats at once; a boat
that does not answer is named in one error."""

from __future__ import annotations

import time

import numpy as np

from aslap.errors import InputError
from aslap.field.formats import fence_polygons
from aslap.live.link import AUTO, CUSTOM, GUIDED, MODES, fence_items, mavlink, waypoint_items
from aslap.live.protocol import Upload

#: GLOBAL_POSITION_INT's rate asked for (Hz); SYSTEM_TIME's is 1 Hz.
POSITION_HZ = 5.0
#: Whole uploads tried per boat when one is cancelled or not answered.
UPLOAD_TRIES = 3


def connect(radio, config, say) -> None:
    """Wait ``--connect-timeout`` for each boat's heartbeat and first fix, asking for
    the streams (every second until both flow; not in a dry run)."""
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
            flowing = c.track.latest is not None and c.clock.system is not None
            if (not flowing or c.robot not in asked) and now - asked.get(c.robot, -np.inf) > 1:
                radio.command(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 1e6 / POSITION_HZ)
                radio.command(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 2, 1e6)
                asked[c.robot] = now
        waiting = [c for c in radio.contacts if c.heard is None or c.track.latest is None]
        if not waiting:
            break
        if now > deadline:
            silent = [c.spec.label for c in waiting if c.heard is None]
            fixless = [c.spec.label for c in waiting if c.heard is not None]
            what = (
                f"no heartbeat from {', '.join(silent)}"
                if silent
                else f"no position (GLOBAL_POSITION_INT) from {', '.join(fixless)}"
            )
            raise InputError(f"{what} within --connect-timeout {config.connect_timeout:g} s")
    for c in radio.contacts:
        say(
            f"{c.spec.label}: system {c.sysid}, {c.mode_name}, {'armed' if c.armed else 'disarmed'}"
        )


def check_starts(radio, model) -> None:
    for c in radio.contacts:
        _, lat, lon = c.track.latest
        _, inside = model.cells_of(np.array([lat]), np.array([lon]))
        if not inside[0]:
            raise InputError(
                f"{c.spec.label}: its position ({lat:.7f}, {lon:.7f}) is outside the session's area"
            )


def upload_fences(radio, model, config, say) -> None:
    """The session's area as every boat's geofence, all boats at once; a refusal is an
    error naming ``--no-fence`` (a cancelled or unanswered upload is tried again)."""
    if not config.fence:
        say("note: --no-fence: no geofence uploaded; the boats' own fences stand")
        return
    fence = fence_polygons(model)
    n = sum(len(p["polygon"]) for p in fence)
    parts = sum(p["inclusion"] for p in fence)
    if parts > 1:
        say(
            f"note: the area has {parts} parts; ArduPilot keeps a boat inside every inclusion "
            "polygon unless its FENCE_OPTIONS union bit is set (AC_PolyFence_loader)"
        )
    if config.dry_run:
        say(f"dry run: would upload a geofence of {n} vertices to every boat")
        return
    errors = upload_all(
        radio,
        radio.contacts,
        lambda c: fence_items(c.sysid, c.compid, fence),
        mavlink.MAV_MISSION_TYPE_FENCE,
    )
    for c in radio.contacts:
        if errors[c.robot] is not None:
            raise InputError(
                f"{c.spec.label}: the geofence upload failed: the boat {errors[c.robot]}; fly "
                "with --no-fence to go on without one"
            )
    # FENCE_ENABLE defaults to 0 on Rover: a fence uploaded is kept, not enforced.
    on = mavlink.MAV_CMD_DO_FENCE_ENABLE
    command_until(radio, radio.contacts, (on, 1), lambda c: on in c.acks)
    for c in radio.contacts:
        if c.acks.get(on) == mavlink.MAV_RESULT_ACCEPTED:
            say(f"{c.spec.label}: geofence uploaded ({n} vertices) and enabled")
        else:
            why = "did not answer" if on not in c.acks else f"answered {c.acks[on]}"
            say(f"note: {c.spec.label}: geofence uploaded ({n} vertices), but enabling it {why}")


def upload_all(radio, contacts, items_of, mission_type: int) -> dict[int, str | None]:
    """Upload ``items_of(c)`` to every boat in ``contacts`` at once (:mod:`.protocol`);
    an upload that is cancelled or not answered is tried again, :data:`UPLOAD_TRIES` in
    all. Returns each robot's error (None: accepted)."""
    tries, errors = {}, {}

    def begin(c) -> None:
        tries[c.robot] = tries.get(c.robot, 0) + 1
        c.upload = Upload(c.link.mav, c.sysid, c.compid, items_of(c), mission_type)
        c.upload.start(time.monotonic())

    for c in contacts:
        begin(c)
    while any(c.upload is not None for c in contacts):
        radio.heartbeat(time.time())
        radio.poll(0.01)
        now = time.monotonic()
        for c in contacts:
            if c.upload is None:
                continue
            c.upload.tick(now)
            if not c.upload.done:
                continue
            error, c.upload = c.upload.error, None
            retry = error is not None and ("CANCELLED" in error or error.startswith("did not"))
            if retry and tries[c.robot] < UPLOAD_TRIES:
                begin(c)
            else:
                errors[c.robot] = error
    return errors


def command_until(radio, contacts, command: tuple, done, seconds: float = 3.0) -> None:
    """Send COMMAND_LONG ``command`` (id, params…) to each boat in ``contacts`` every
    half second until ``done(c)`` (its ACK, its heartbeat) or ``seconds`` have passed."""
    pending = list(contacts)
    deadline, sent = time.monotonic() + seconds, -np.inf
    while pending and time.monotonic() < deadline:
        if time.monotonic() - sent > 0.5:
            for c in pending:
                c.acks.pop(command[0], None)
                radio.command(c, *command)
            sent = time.monotonic()
        radio.heartbeat(time.time())
        radio.poll(0.02)
        pending = [c for c in pending if not done(c)]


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
            return waypoint_items(c.sysid, c.compid, (lat, lon), (lat, lon))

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
            say(f"{c.spec.label}: switched from {was} to {MODES[wanted]} (--take-control)")
        else:
            say(f"note: {c.spec.label} stays in {c.mode_name}: it did not take {MODES[wanted]}")
