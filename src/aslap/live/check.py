"""``aslap fly --check``: will a flight work? Connects, listens, reads, and changes
nothing on any boat: it asks for parameters (PARAM_REQUEST_READ) and the home position
(MAV_CMD_REQUEST_MESSAGE), and sends no other command, no stream rate, no fence, no
target. For each boat it prints the link's source and signing, arming and mode, the GPS
fix and satellites, home, the GCS parameters, the fence parameters (and whether
``--fence-policy check`` would enable the area), whether readings flow, and the boat's
clock against this computer's. Every reason a flight would not work is a ``problem:``
line; the command then exits 2.

**The GCS parameters, under both names.** Before ArduPilot 4.7 they are SYSID_MYGCS
(the GCS's system id) and SYSID_ENFORCE (1: take packets only from it and the vehicle
itself: ``GCS_Common.cpp``, ``accept_packet``); 4.7 renamed them MAV_GCS_SYSID and
bit 0 of MAV_OPTIONS, and added MAV_GCS_SYSID_HI, which makes the GCS the range
MAV_GCS_SYSID..MAV_GCS_SYSID_HI where it is not below MAV_GCS_SYSID
(``libraries/GCS_MAVLink/GCS.cpp``, ``var_info``). Both sets are read; a boat answers
the set its firmware has, and the line says which. Enforcement that shuts out aslap's
``--source-system`` is a problem; a GCS id or range that *includes* it is a warning:
the boat then takes aslap's heartbeat for its ground station's, and a crew station
that falls silent would not trigger the GCS failsafe while aslap runs.
"""

from __future__ import annotations

import time

from aslap.field.formats import fence_polygons
from aslap.live.exchange import command_until, read_params
from aslap.live.fencing import PARAMS as FENCE_PARAMS
from aslap.live.fencing import hazards
from aslap.live.link import mavlink

#: Seconds to listen for the streams once every boat is heard.
LISTEN_S = 3.0
#: The GCS parameters before ArduPilot 4.7, and under 4.7's names (module notes).
GCS_OLD = ("SYSID_MYGCS", "SYSID_ENFORCE")
GCS_NEW = ("MAV_GCS_SYSID", "MAV_GCS_SYSID_HI", "MAV_OPTIONS")
GCS_PARAMS = (*GCS_OLD, *GCS_NEW)


def check_fleet(radio, model, config, say) -> list[str]:
    """Say each boat's state; return the problems (empty: a flight would work)."""
    deadline = time.monotonic() + config.connect_timeout
    while time.monotonic() < deadline and any(c.heard is None for c in radio.contacts):
        radio.poll(0.05)
    end = time.monotonic() + LISTEN_S
    while time.monotonic() < end:
        radio.poll(0.05)
    heard = [c for c in radio.contacts if c.mav is not None]

    # A boat has one generation's GCS names: once the other set is all that is left
    # unanswered, it is not waited for (the set it has answers at once).
    def enough(unanswered) -> bool:
        return set(unanswered) <= set(GCS_OLD) or set(unanswered) <= set(GCS_NEW)

    read = read_params(radio, heard, (*GCS_PARAMS, *FENCE_PARAMS), enough=enough) if heard else {}
    request = (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    command_until(radio, [c for c in heard if c.home is None], request, lambda c: c.home)
    problems = list(radio.conflicts)
    fence = fence_polygons(model)
    for c in radio.contacts:
        problems += [f"{c.spec.label}: {p}" for p in _boat(c, read, model, fence, config, say)]
    for p in problems:
        say(f"problem: {p}")
    return problems


def _boat(c, read, model, fence, config, say) -> list[str]:
    label = c.spec.label
    if c.heard is None:
        return [f"no heartbeat within --connect-timeout {config.connect_timeout:g} s"]
    out = []
    (_, address), sysid, compid = c.pin
    where = f"{address[0]}:{address[1]}" if address is not None else c.spec.connection.text
    signed = "signed" if config.signing_key is not None else "UNAUTHENTICATED (no key)"
    say(f"{label}: link {where} system {sysid} component {compid}, {signed}")
    say(f"{label}: {'armed' if c.armed else 'disarmed'}, {c.mode_name}")
    fix = "no GPS_RAW_INT" if c.fix_type is None else f"fix type {c.fix_type}"
    say(f"{label}: GPS {fix}, {c.satellites} satellites")
    if not c.has_fix:
        out.append(f"no 3-D GPS fix ({fix})")
    latest = c.track.latest
    if latest is None:
        out.append("no position (GLOBAL_POSITION_INT) with a fix")
    else:
        _, inside = model.cells_of([latest[1]], [latest[2]])
        if not inside[0]:
            out.append(f"its position ({latest[1]:.7f}, {latest[2]:.7f}) is outside the area")
    home = "not set" if c.home is None else f"({c.home[0]:.7f}, {c.home[1]:.7f})"
    say(f"{label}: home {home}")
    out += _parameters(c, read.get(c.robot, []), fence, latest, config, say)
    return out + _readings(c, say)


def _values(params: dict, names, missing) -> str:
    """``NAME value`` for each of ``names`` (``?`` where it did not answer)."""
    return ", ".join(
        f"{n} {params[n]:g}" if n in params and n not in missing else f"{n} ?" for n in names
    )


def _parameters(c, missing, fence, latest, config, say) -> list[str]:
    """The GCS and fence parameters said, and the problems they make."""
    label, p, out = c.spec.label, c.params, []
    if len(missing) == len(GCS_PARAMS) + len(FENCE_PARAMS):
        out.append(
            f"it answered none of aslap's parameter reads: it may take packets only from its "
            f"GCS (SYSID_ENFORCE 1, or MAV_OPTIONS bit 0 on ArduPilot 4.7+, with a GCS id "
            f"other than aslap's system {config.source_system}; GCS_Common.cpp, "
            "accept_packet), and would ignore every command"
        )
    out += _gcs(label, {n: p[n] for n in GCS_PARAMS if n in p and n not in missing}, config, say)
    say(f"{label}: {_values(p, FENCE_PARAMS, missing)}")
    if config.fence_policy != "keep":
        if not all(n in p and n not in missing for n in FENCE_PARAMS):
            out.append("its fence parameters did not answer (--fence-policy keep flies without)")
        elif latest is not None:
            lines = hazards(p, c.home, latest[1:], fence)
            if lines and config.fence_policy == "check":
                out.append(lines[0])
    return out


def gcs_ids(gcs: dict) -> tuple[str, bool | None, range | None]:
    """Which names a boat answered (``"4.7"``, ``"4.6"`` or ``""``), whether it takes
    packets only from its GCS (None: unknown) and the system ids it takes for its GCS
    (None: unknown), from its answered GCS parameters (module notes)."""
    if any(n in gcs for n in GCS_NEW):
        options, lo = gcs.get("MAV_OPTIONS"), gcs.get("MAV_GCS_SYSID")
        enforced = None if options is None else bool(int(options) & 1)
        if lo is None:
            return "4.7", enforced, None
        hi = gcs.get("MAV_GCS_SYSID_HI", lo)
        return "4.7", enforced, range(int(lo), max(int(lo), int(hi)) + 1)
    if any(n in gcs for n in GCS_OLD):
        enforce, lo = gcs.get("SYSID_ENFORCE"), gcs.get("SYSID_MYGCS")
        ids = None if lo is None else range(int(lo), int(lo) + 1)
        return "4.6", None if enforce is None else int(enforce) == 1, ids
    return "", None, None


def _gcs(label: str, gcs: dict, config, say) -> list[str]:
    """The GCS parameters said under the names the boat has; a lockout is a problem,
    aslap counted as the GCS a warning."""
    names, enforced, ids = gcs_ids(gcs)
    me = config.source_system
    if names == "4.7":
        say(f"{label}: GCS parameters (ArduPilot 4.7+ names): {_answered(gcs, GCS_NEW)}")
        switch, who = "MAV_OPTIONS bit 0", "MAV_GCS_SYSID..MAV_GCS_SYSID_HI"
    elif names == "4.6":
        say(f"{label}: GCS parameters (names before ArduPilot 4.7): {_answered(gcs, GCS_OLD)}")
        switch, who = "SYSID_ENFORCE 1", "SYSID_MYGCS"
    else:
        say(f"{label}: GCS parameters: none answered ({', '.join(GCS_PARAMS)})")
        return []
    shown = "?" if ids is None else f"{ids.start}" + (f"..{ids.stop - 1}" if len(ids) > 1 else "")
    if enforced and ids is not None and me not in ids:
        return [
            f"{switch} and {who} {shown}: the boat ignores aslap's system {me} "
            "(GCS_Common.cpp, accept_packet)"
        ]
    if ids is not None and me in ids:
        say(
            f"warning: {label}: {who} {shown} includes aslap's system {me}: the boat takes "
            "aslap's heartbeat for its ground station's, so a crew station that falls silent "
            "would not trigger the GCS failsafe while aslap runs"
        )
    return []


def _answered(gcs: dict, names) -> str:
    return ", ".join(f"{n} {gcs[n]:g}" if n in gcs else f"{n} ?" for n in names)


def _readings(c, say) -> list[str]:
    """Whether readings flow, and the boat's clock, said; the problem if none flow."""
    label, out = c.spec.label, []
    flowing = c.last_reading is not None and time.time() - c.last_reading < LISTEN_S + 1
    if c.tail is not None:
        flowing = True
        say(f"{label}: readings from {c.spec.readings_log}")
    else:
        say(f"{label}: readings {'flowing' if flowing else 'NOT flowing'} ({c.spec.value_name!r})")
    if not flowing:
        out.append(f"no reading named {c.spec.value_name!r} in {LISTEN_S:g} s")
    clock = c.clock
    if clock.system is not None and clock.received is not None:
        say(f"{label}: its clock is {clock.system - clock.received:+.2f} s from this computer's")
    else:
        say(f"{label}: its clock: no SYSTEM_TIME yet")
    return out
