"""The geofence, as a crew can live with it: aslap never enables a fence that could take
a boat from them, and always puts their own back.

**Why.** ``MAV_CMD_DO_FENCE_ENABLE`` 1 turns on every type in ``FENCE_TYPE``
(``libraries/AC_Fence/AC_Fence.cpp``; a type mask in param2 exists only on newer
firmware, so aslap does not rely on it); on Rover the default is circle + polygon (6),
the circle being ``FENCE_RADIUS`` (300 m) round home. On a new breach an *armed* boat
in any mode, MANUAL too, is switched to ``FENCE_ACTION``'s mode (1: RTL, else HOLD;
``Rover/fence.cpp``, ``Rover::fence_check``), and it stays there when the breach
clears. An area farther from home than the radius, or a launch site (home) outside the
uploaded polygon, would do exactly that to a boat the crew is driving back to shore.

**Before anything is uploaded** (``--fence-policy check``, the default) each boat's
``FENCE_ENABLE``, ``FENCE_TYPE``, ``FENCE_ACTION``, ``FENCE_RADIUS`` and ``FENCE_MARGIN``
are read (PARAM_REQUEST_READ), its home (HOME_POSITION) must be known, and its current
fence is downloaded into ``SESSION_DIR/fence-backup/robot-<i>.json`` (kept as it is if a
killed flight left one: that one holds the crew's fence). The area is uploaded and
enabled only if no type that enabling turns on could breach where aslap sends the boat
(the area) or where the crew launches (home) and the boat is now; otherwise the flight
stops with one line naming the parameter. ``--fence-policy replace`` uploads and
enables all the same, printing each hazard as a warning (the crew's consent);
``--fence-policy keep`` (or ``--no-fence``) touches nothing.

**On every exit** (a stop, Ctrl-C, SIGTERM, SIGHUP, an error after the upload) the
crew's fence items and ``FENCE_ENABLE`` are put back and read back, and the backup is
removed once they are. After ``kill -9``, ``aslap fly DIR --vehicle … --restore-fence``
does it.
"""

from __future__ import annotations

import json
from pathlib import Path

import shapely

from aslap.errors import InputError
from aslap.field.formats import fence_polygons
from aslap.io import write_json
from aslap.live.exchange import command_until, download_all, read_params, upload_all
from aslap.live.link import fence_items, mavlink
from aslap.live.track import distance_m

PARAMS = ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_RADIUS", "FENCE_MARGIN")
#: FENCE_TYPE bits (AC_Fence.h).
ALT_MAX, CIRCLE, POLYGON, ALT_MIN = 1, 2, 4, 8
#: FENCE_ACTION on Rover (AC_Fence.cpp, Rover's parameter documentation).
ACTIONS = {
    0: "report only",
    1: "RTL (else HOLD)",
    2: "HOLD",
    3: "SmartRTL (else RTL, else HOLD)",
    4: "SmartRTL (else HOLD)",
    5: "disarm",
    6: "LOITER (else HOLD)",
}
BACKUP = "fence-backup"
ITEM_FIELDS = ("seq", "frame", "command", "param1", "param2", "param3", "param4", "x", "y", "z")


def hazards(
    params: dict[str, float],
    home: tuple[float, float] | None,
    here: tuple[float, float],
    fence: list[dict],
) -> list[str]:
    """Why enabling ``fence`` (the area, :func:`aslap.field.formats.fence_polygons`)
    could switch the boat's mode: one line per hazard, naming the parameter (empty: it
    cannot). ``params``: the boat's fence parameters; ``home``, ``here``: (lat, lon)."""
    action = int(params["FENCE_ACTION"])
    if action == 0:
        return []  # report only: a breach switches nothing
    types, margin = int(params["FENCE_TYPE"]), float(params.get("FENCE_MARGIN", 0.0))
    does = f"a breach would switch the armed boat to {ACTIONS.get(action, action)} " + (
        f"(FENCE_ACTION {action}), in any mode"
    )
    out = []
    if types & CIRCLE:
        radius = float(params["FENCE_RADIUS"])
        if home is None:
            return [f"FENCE_TYPE {types} includes the circle round home, and home is not known"]
        far = max(
            distance_m(home[0], home[1], lat, lon)
            for poly in fence
            if poly["inclusion"]
            for lat, lon in poly["polygon"]
        )
        far = max(far, distance_m(home[0], home[1], *here))
        if far >= radius - margin:
            out.append(
                f"FENCE_TYPE {types} includes the circle round home (FENCE_RADIUS {radius:g} m, "
                f"FENCE_MARGIN {margin:g} m) and the area reaches {far:.0f} m from home: {does}"
            )
    if types & POLYGON and home is not None and not _inside(fence, home):
        out.append(
            f"FENCE_TYPE {types} includes the polygon, and home ({home[0]:.7f}, {home[1]:.7f}), "
            f"where the crew launches and recovers, is outside the area: {does}"
        )
    return out


def _inside(fence: list[dict], place: tuple[float, float]) -> bool:
    """Whether (lat, lon) is inside every inclusion polygon and no exclusion (the
    polygons in degrees: at lake scale, planar containment is exact enough)."""
    point = shapely.Point(place)
    for poly in fence:
        inside = shapely.Polygon(poly["polygon"]).covers(point)
        if inside != poly["inclusion"]:
            return False
    return True


# ---------------------------------------------------------------------- the backup
def backup_path(folder: Path, robot: int) -> Path:
    return Path(folder) / BACKUP / f"robot-{int(robot)}.json"


def save_backup(folder: Path, c, items: list) -> None:
    """The crew's fence and fence parameters, before aslap changes them."""
    path = backup_path(folder, c.robot)
    path.parent.mkdir(exist_ok=True)
    doc = {
        "robot": c.robot,
        "sysid": c.sysid,
        "params": {n: c.params[n] for n in PARAMS},
        "items": [{f: getattr(it, f) for f in ITEM_FIELDS} for it in items],
    }
    write_json(path, doc)


def load_backup(folder: Path, robot: int) -> dict | None:
    path = backup_path(folder, robot)
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(doc.get("items"), list) or not isinstance(doc.get("params"), dict):
            raise ValueError("items and params")
        float(doc["params"]["FENCE_ENABLE"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: not a fence backup aslap wrote ({exc})") from None
    return doc


def backup_items(doc: dict, system: int, component: int) -> list:
    """The backup's fence items as MISSION_ITEM_INT messages to (system, component)."""
    items = []
    for seq, it in enumerate(doc["items"]):
        items.append(
            mavlink.MAVLink_mission_item_int_message(
                system,
                component,
                seq,
                int(it["frame"]),
                int(it["command"]),
                0,
                1,
                float(it["param1"]),
                float(it["param2"]),
                float(it["param3"]),
                float(it["param4"]),
                int(it["x"]),
                int(it["y"]),
                float(it["z"]),
                mavlink.MAV_MISSION_TYPE_FENCE,
            )
        )
    return items


# ---------------------------------------------------------------------- the flight
def prepare_fences(radio, model, config, folder: Path, say) -> None:
    """Before the flight: read, check, back up, then upload and enable the area as every
    boat's fence, or refuse (see the module notes)."""
    if config.fence_policy == "keep":
        say("note: --fence-policy keep: no geofence uploaded; the boats' own fences stand")
        return
    fence = fence_polygons(model)
    if config.dry_run:
        n = sum(len(p["polygon"]) for p in fence)
        say(f"dry run: would check the boats' fences and upload one of {n} vertices")
        return
    _check(radio, radio.contacts, fence, config.fence_policy, say)
    _back_up(radio, radio.contacts, folder, say)
    _replace(radio, radio.contacts, fence, say)


def _check(radio, boats, fence: list[dict], policy: str, say) -> None:
    """Each boat's fence parameters and home read, and the hazards of enabling ``fence``
    refused (``check``) or said (``replace``)."""
    missing = read_params(radio, boats, PARAMS)
    for c in boats:
        if missing[c.robot]:
            raise InputError(
                f"{c.spec.label}: no answer for {missing[c.robot][0]} (PARAM_REQUEST_READ) within "
                "3 s; aslap does not touch a fence it cannot read (fly with --fence-policy keep "
                "to leave it alone)"
            )
    request = (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    command_until(radio, [c for c in boats if c.home is None], request, lambda c: c.home)
    for c in boats:
        lines = hazards(c.params, c.home, c.track.latest[1:], fence)
        if lines and policy == "check":
            raise InputError(
                f"{c.spec.label}: {lines[0]}; refusing to enable the area as its fence (change "
                "that parameter, fly with --fence-policy keep to leave the crew's fence alone, or "
                "--fence-policy replace to enable it all the same)"
            )
        for line in lines:
            say(f"warning: {c.spec.label}: {line} (--fence-policy replace)")


def _back_up(radio, boats, folder: Path, say) -> None:
    """Each boat's own fence downloaded into its backup (one a killed flight left is
    kept); from then on an exit puts it back."""
    fresh = [c for c in boats if load_backup(folder, c.robot) is None]
    for c in boats:
        if c not in fresh:
            say(
                f"note: {c.spec.label}: keeping {backup_path(folder, c.robot)}, which a flight "
                "that did not end left: it holds the crew's fence"
            )
    errors = download_all(radio, fresh, mavlink.MAV_MISSION_TYPE_FENCE)
    for c in fresh:
        if errors[c.robot] is not None:
            raise InputError(
                f"{c.spec.label}: the download of its own fence failed: the boat "
                f"{errors[c.robot]}; aslap does not replace a fence it cannot put back (fly "
                "with --fence-policy keep)"
            )
        save_backup(folder, c, c.downloaded)
    for c in boats:
        c.fence_changed = True


def _replace(radio, boats, fence: list[dict], say) -> None:
    """``fence`` uploaded to every boat and enabled."""
    n = sum(len(p["polygon"]) for p in fence)
    parts = sum(p["inclusion"] for p in fence)
    if parts > 1:
        say(
            f"note: the area has {parts} parts; ArduPilot keeps a boat inside every inclusion "
            "polygon unless its FENCE_OPTIONS union bit is set (AC_PolyFence_loader)"
        )
    errors = upload_all(
        radio,
        boats,
        lambda c: fence_items(c.sysid, c.compid, fence),
        mavlink.MAV_MISSION_TYPE_FENCE,
    )
    for c in boats:
        if errors[c.robot] is not None:
            raise InputError(
                f"{c.spec.label}: the geofence upload failed: the boat {errors[c.robot]}; fly "
                "with --fence-policy keep to go on without one"
            )
    on = mavlink.MAV_CMD_DO_FENCE_ENABLE
    command_until(radio, boats, (on, 1), lambda c: on in c.acks)
    for c in boats:
        if c.acks.get(on) == mavlink.MAV_RESULT_ACCEPTED:
            say(f"{c.spec.label}: geofence uploaded ({n} vertices) and enabled")
        else:
            why = "did not answer" if on not in c.acks else f"answered {c.acks[on]}"
            say(f"note: {c.spec.label}: geofence uploaded ({n} vertices), but enabling it {why}")


def restore_fences(radio, folder: Path, say, boats=None) -> None:
    """Put every boat's backed-up fence and FENCE_ENABLE back, read it back, and remove
    the backups that took; a boat that does not take it keeps its backup, with a
    warning naming ``--restore-fence``."""
    boats = [c for c in (radio.contacts if boats is None else boats) if c.mav is not None]
    docs = {c.robot: load_backup(folder, c.robot) for c in boats}
    boats = [c for c in boats if docs[c.robot] is not None]
    if not boats:
        return
    errors = upload_all(
        radio,
        boats,
        lambda c: backup_items(docs[c.robot], c.sysid, c.compid),
        mavlink.MAV_MISSION_TYPE_FENCE,
    )
    # Both: on ArduPilot 4.6 and later DO_FENCE_ENABLE no longer sets FENCE_ENABLE (it
    # enables the types, AC_Fence::enable), so setting the parameter back to the value it
    # still has would leave the fence on; before 4.6 it set the parameter.
    enable_cmd = mavlink.MAV_CMD_DO_FENCE_ENABLE
    for on in (0.0, 1.0):
        group = [c for c in boats if (float(docs[c.robot]["params"]["FENCE_ENABLE"]) != 0) == on]
        command_until(radio, group, (enable_cmd, on), lambda c: enable_cmd in c.acks)
    for c in boats:
        enable = float(docs[c.robot]["params"]["FENCE_ENABLE"])
        c.params.pop("FENCE_ENABLE", None)
        c.mav.param_set_send(
            c.sysid, c.compid, b"FENCE_ENABLE", enable, mavlink.MAV_PARAM_TYPE_INT8
        )
    missing = read_params(radio, boats, ("FENCE_ENABLE",))
    for c in boats:
        doc, path = docs[c.robot], backup_path(folder, c.robot)
        enable = float(doc["params"]["FENCE_ENABLE"])
        if errors[c.robot] is None and not missing[c.robot] and c.params["FENCE_ENABLE"] == enable:
            path.unlink()
            c.fence_changed = False
            say(
                f"{c.spec.label}: the crew's fence put back ({len(doc['items'])} items, "
                f"FENCE_ENABLE {enable:g})"
            )
        else:
            why = errors[c.robot] or "FENCE_ENABLE did not read back"
            say(
                f"warning: {c.spec.label}: its own fence could not be put back ({why}); it stays "
                f"in {path}: run aslap fly with --restore-fence once the boat answers"
            )
    try:
        (Path(folder) / BACKUP).rmdir()
    except OSError:
        pass  # backups left
