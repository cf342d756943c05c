"""Which boat is which robot: ``--vehicle ROBOT=CONNECTION[@SYSID]`` (repeatable) or a
fleet file, checked against the session before anything is opened.

A fleet file is TOML, one table per boat::

    [[vehicle]]
    robot = 0
    connection = "udpin:0.0.0.0:14551"
    sysid = 1                   # optional: one vehicle of several on the link
    value_name = "temp_c"       # optional: its NAMED_VALUE_FLOAT name
    value_component = 191       # optional: the companion component that sends them
    readings_log = "sonde0.csv" # optional: a CSV its logger appends to

A ``readings_log`` named in a fleet file is a name inside the file's folder (files from
users are data: a path read from one never leaves its folder).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from aslap.errors import InputError
from aslap.io import inside
from aslap.live.link import NAME_BYTES, Connection, parse_connection, value_name


@dataclass(frozen=True)
class Vehicle:
    """One boat: the session's ``robot``, its link, its system id (None: the first
    vehicle heard on the link), the NAMED_VALUE_FLOAT name of its readings, the readings
    file to follow instead (None: NAMED_VALUE_FLOAT), and the component that sends the
    readings (None: the autopilot's own, as a Lua script sends them; else a companion
    computer's, on its own clock)."""

    robot: int
    connection: Connection
    sysid: int | None = None
    value_name: str = ""
    readings_log: Path | None = None
    value_component: int | None = None

    @property
    def label(self) -> str:
        at = f"@{self.sysid}" if self.sysid is not None else ""
        return f"robot {self.robot} ({self.connection.text}{at})"


def _robot(text, what: str) -> int:
    try:
        r = int(str(text).strip())
    except ValueError:
        raise InputError(f"{what}: robot {text!r} is not a robot number") from None
    if r < 0:
        raise InputError(f"{what}: robot {r} is not a robot number")
    return r


def _sysid(text, what: str) -> int:
    try:
        s = int(str(text).strip())
    except ValueError:
        raise InputError(f"{what}: system id {text!r} is not a number 1..254") from None
    if not 1 <= s <= 254:
        raise InputError(f"{what}: system id {s} is not 1..254")
    return s


def parse_vehicle(text: str) -> tuple[int, Connection, int | None]:
    """``ROBOT=CONNECTION[@SYSID]``."""
    what = f"--vehicle {text!r}"
    robot, sep, rest = str(text).partition("=")
    if not sep or not rest:
        raise InputError(f"{what}: expected ROBOT=CONNECTION[@SYSID]")
    conn, at, sysid = rest.rpartition("@") if "@" in rest else (rest, "", "")
    return (
        _robot(robot, what),
        parse_connection(conn, f"{what}: connection"),
        _sysid(sysid, what) if at else None,
    )


def component(text, what: str) -> int:
    """A MAVLink component id, 1..255."""
    try:
        c = int(str(text).strip())
    except ValueError:
        raise InputError(f"{what}: component id {text!r} is not a number 1..255") from None
    if not 1 <= c <= 255:
        raise InputError(f"{what}: component id {c} is not 1..255")
    return c


def parse_pairs(values, option: str) -> dict[int, str]:
    """``ROBOT=TEXT`` options (``--value-name``, ``--readings-log``)."""
    out = {}
    for text in values:
        robot, sep, rest = str(text).partition("=")
        if not sep or not rest:
            raise InputError(f"{option} {text!r}: expected ROBOT=VALUE")
        r = _robot(robot, f"{option} {text!r}")
        if r in out:
            raise InputError(f"{option}: robot {r} is given twice")
        out[r] = rest
    return out


def read_fleet(path: str | Path) -> list[dict]:
    """The ``[[vehicle]]`` tables of a fleet file, checked, as keyword dictionaries."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"--fleet {path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"--fleet {path}: not a TOML file ({exc})") from None
    tables = doc.get("vehicle")
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise InputError(f"--fleet {path}: expected [[vehicle]] tables")
    known = {"robot", "connection", "sysid", "value_name", "readings_log", "value_component"}
    out = []
    for i, t in enumerate(tables):
        what = f"--fleet {path}: vehicle {i + 1}"
        extra = sorted(set(t) - known)
        if extra:
            raise InputError(f"{what}: unknown key {extra[0]!r} (keys: {', '.join(sorted(known))})")
        if "robot" not in t or "connection" not in t:
            raise InputError(f"{what}: needs robot and connection")
        if not isinstance(t["connection"], str):
            raise InputError(f"{what}: connection must be a string")
        log = t.get("readings_log")
        if log is not None:
            log = inside(path.parent, log, f"{what}: readings_log")
        name = t.get("value_name")
        if name is not None and not isinstance(name, str):
            raise InputError(f"{what}: value_name must be a string")
        out.append(
            {
                "robot": _robot(t["robot"], what),
                "connection": parse_connection(t["connection"], f"{what}: connection"),
                "sysid": _sysid(t["sysid"], what) if "sysid" in t else None,
                "value_name": name,
                "readings_log": log,
                "value_component": (
                    component(t["value_component"], f"{what}: value_component")
                    if "value_component" in t
                    else None
                ),
            }
        )
    return out


def build_fleet(
    entries: list[dict],
    sensors: list[str],
    robots: list[int] | None,
    value_names: dict[int, str],
    readings_logs: dict[int, str],
    value_components: dict[int, str] | None = None,
    latent: str | None = None,
) -> list[Vehicle]:
    """The session's boats from the ``entries`` given (``robot``, ``connection``,
    ``sysid``, optional ``value_name`` and ``readings_log``), checked against the
    session's robots (``sensors``: each robot's sensor name) and ``robots`` (those to
    fly; None: all); ``latent``: the session's latent, whose NAMED_VALUE_FLOAT name no
    boat's readings may take."""
    n = len(sensors)
    flown = list(range(n)) if robots is None else robots
    for r in flown:
        if not 0 <= r < n:
            raise InputError(f"--robots: the session has no robot {r} (its robots are 0..{n - 1})")
    by_robot: dict[int, dict] = {}
    for e in entries:
        r = e["robot"]
        if not 0 <= r < n:
            raise InputError(
                f"--vehicle for robot {r}: the session has no robot {r} (its robots are 0..{n - 1})"
            )
        if r in by_robot:
            raise InputError(f"robot {r} is given two vehicles")
        by_robot[r] = e
    value_components = value_components or {}
    given_by = (
        ("--value-name", value_names),
        ("--readings-log", readings_logs),
        ("--value-component", value_components),
    )
    for option, given in given_by:
        for r in given:
            if r not in by_robot:
                raise InputError(f"{option}: robot {r} has no --vehicle")
    missing = [r for r in flown if r not in by_robot]
    if missing:
        raise InputError(
            f"robot {missing[0]} has no --vehicle (give every robot of the session one, or "
            f"name the robots to fly with --robots)"
        )
    extra = sorted(set(by_robot) - set(flown))
    if extra:
        raise InputError(f"--vehicle for robot {extra[0]}, which --robots leaves out")
    shared: dict[tuple, int] = {}
    fleet = []
    for r in flown:
        e = by_robot[r]
        key = (e["connection"].device, e["sysid"])
        if (
            key in shared
            or (e["sysid"] is None and any(k[0] == key[0] for k in shared))
            or ((key[0], None) in shared)
        ):
            other = shared.get(key, next(v for k, v in shared.items() if k[0] == key[0]))
            raise InputError(
                f"robots {other} and {r} are on one vehicle ({e['connection'].text}); give "
                "each its own link or its own @SYSID"
            )
        shared[key] = r
        name = value_names.get(r) or e.get("value_name") or value_name(sensors[r])
        if len(name.encode()) > NAME_BYTES:
            raise InputError(
                f"--value-name for robot {r}: {name!r} is longer than NAMED_VALUE_FLOAT's "
                f"{NAME_BYTES} bytes"
            )
        if latent is not None and name == value_name(latent):
            raise InputError(
                f"robot {r}: its readings' NAMED_VALUE_FLOAT name {name!r} is the latent "
                f"{latent}'s (latent readings come under that name); give it another with "
                "--value-name"
            )
        log = readings_logs.get(r)
        comp = value_components.get(r)
        comp = component(comp, "--value-component") if comp is not None else None
        fleet.append(
            Vehicle(
                r,
                e["connection"],
                e["sysid"],
                name,
                Path(log) if log is not None else e.get("readings_log"),
                comp if comp is not None else e.get("value_component"),
            )
        )
    return fleet
