"""``aslap boats``'s fault options, parsed and checked where they are read: each bad value
is an :class:`~aslap.errors.InputError` of one line naming its option."""

from __future__ import annotations

import math
from dataclasses import dataclass

from aslap.errors import InputError


@dataclass(frozen=True)
class Window:
    """Robot ``robot``, for ``seconds`` from ``start`` (simulated seconds)."""

    robot: int
    start: float
    seconds: float


@dataclass(frozen=True)
class CrewGoto:
    """At ``time`` (simulated s) the crew sends robot ``robot`` to (``lat``, ``lon``)."""

    robot: int
    time: float
    lat: float
    lon: float


def fields(text: str, option: str, form: str, n: int) -> list[str]:
    parts = str(text).split(":")
    if len(parts) != n or not all(p.strip() for p in parts):
        raise InputError(f"{option} {text!r}: expected {form}")
    return [p.strip() for p in parts]


def number(text: str, option: str, what: str, integer: bool = False) -> float:
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise InputError(f"{option}: {what} must be {kind}, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise InputError(f"{option}: {what} must be finite and at least 0, got {text}")
    return value


def parse_window(text: str, option: str) -> Window:
    """``ROBOT:START:SECONDS`` (simulated seconds) for ``option``."""
    r, a, d = fields(text, option, "ROBOT:START:SECONDS, e.g. 0:30:10", 3)
    return Window(
        int(number(r, option, "ROBOT", True)),
        number(a, option, "START"),
        number(d, option, "SECONDS"),
    )


def parse_gps_loss(text: str) -> Window:
    """``--gps-loss ROBOT:START:SECONDS``."""
    return parse_window(text, "--gps-loss")


def parse_sensor_stop(text: str) -> Window:
    """``--sensor-stop ROBOT:START:SECONDS``."""
    return parse_window(text, "--sensor-stop")


def parse_crew_goto(text: str) -> CrewGoto:
    """``--crew-goto ROBOT:TIME:LAT,LON`` (degrees)."""
    r, t, place = fields(text, "--crew-goto", "ROBOT:TIME:LAT,LON, e.g. 0:60:45.5,6.5", 3)
    parts = place.split(",")
    if len(parts) != 2:
        raise InputError(f"--crew-goto {text!r}: expected ROBOT:TIME:LAT,LON")
    try:
        lat, lon = float(parts[0]), float(parts[1])
    except ValueError:
        raise InputError(f"--crew-goto {text!r}: LAT,LON must be numbers") from None
    if not (abs(lat) <= 90 and abs(lon) <= 180):
        raise InputError(f"--crew-goto {text!r}: LAT must be in [-90, 90] and LON in [-180, 180]")
    return CrewGoto(
        int(number(r, "--crew-goto", "ROBOT", True)), number(t, "--crew-goto", "TIME"), lat, lon
    )
