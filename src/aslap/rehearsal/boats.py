"""Simulated boats to rehearse ``aslap fly`` with (``aslap boats``): one ArduPilot Rover
boat per robot of the team (:mod:`.boat`), each on its own pymavlink link
``udpout:HOST:PORT+i`` as system ``sysid_base + i``, component MAV_COMP_ID_AUTOPILOT1,
reading its sensor from a model's truth.

**Readings** are drawn as rehearsals draw them (:mod:`aslap.field.replay`): the truth at
the boat's cell (the model's own gridded survey, or another survey through
:func:`~aslap.field.replay.truth_from_survey`) plus the sensor's noise (sd
``sqrt(team.noise)`` in normalised units), back in the model's physical units. A boat
outside the area reads nothing.

**Clocks**: simulated time runs ``speedup`` times faster than the wall clock and starts
at 0 when the fleet does; ``time_boot_ms`` is simulated, and SYSTEM_TIME gives the UTC
time at the start plus the simulated time elapsed. Rates, outages and mode switches are
in simulated seconds.

**Randomness** comes only from ``seed``: one ``numpy.random.Generator`` per boat, spawned
from one SeedSequence, so the same seed and the same messages give the same run; the
latent samples (``latent_after``) draw from a second generator per boat, spawned from
the same SeedSequence after the boats' own, so turning them on changes no other draw.

**Latent samples** (``latent_after``, :mod:`.readings`): the latent's truth at the
boat's cell (the model's own gridded survey, or the other survey's) plus the survey's
latent noise (sd ``sqrt(latent_spatial.noise)`` in normalised units, as
:mod:`aslap.sim.latent_samples` draws them), in the latent's physical units.

**The loop** (:meth:`Fleet.run`) sleeps in ``select`` on the boats' sockets (10 ms at
most), then hands each boat what it heard and steps it to the current time. Simulated
time follows the wall clock, so a busy machine that wakes the loop late would make the
boats jump; a late tick steps them through the missed times at the loop's own pace
first (:meth:`Fleet.tick`): a busy machine delays what the boats send, never their
times or their tracks. What a boat received is stamped with the tick that handled it.
"""

from __future__ import annotations

import json
import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aslap.errors import InputError
from aslap.field.model import Model
from aslap.live.link import MODE_NUMBERS, MODES, drain, mavlink, open_link, parse_connection
from aslap.rehearsal.boat import Boat, BoatSpec
from aslap.rehearsal.events import describe
from aslap.rehearsal.options import (
    CrewGoto,
    Window,
    fields,
    number,
    parse_crew_goto,
    parse_gps_loss,
    parse_sensor_stop,
    parse_window,
)
from aslap.rehearsal.params import GENERATIONS, Params
from aslap.rehearsal.params import check as check_param
from aslap.rehearsal.probes import LatentProbe, TruthProbe, team_of

__all__ = ["describe", "parse_crew_goto", "parse_gps_loss", "parse_sensor_stop"]

TICK_S = 0.01  # the longest wait in select (wall seconds)
AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1


@dataclass(frozen=True)
class ModeSwitch:
    """At ``time`` the crew sets robot ``robot``'s mode to ``mode`` (a Rover mode name)."""

    robot: int
    time: float
    mode: str


def parse_reboot(text: str) -> Window:
    """``--reboot ROBOT:START:SECONDS`` (simulated seconds): silent for SECONDS, then
    the boat boots again (:meth:`~.boat.Boat.reboot`)."""
    return parse_window(text, "--reboot")


def parse_outage(text: str) -> Window:
    """``--outage ROBOT:START:SECONDS`` (simulated seconds): the boat sends and hears
    nothing."""
    return parse_window(text, "--outage")


def parse_mode_switch(text: str) -> ModeSwitch:
    """``ROBOT:TIME:MODE``, MODE a Rover mode name (MANUAL, HOLD, GUIDED …)."""
    r, t, mode = fields(text, "--mode-switch", "ROBOT:TIME:MODE, e.g. 0:20:MANUAL", 3)
    return ModeSwitch(
        int(number(r, "--mode-switch", "ROBOT", True)),
        number(t, "--mode-switch", "TIME"),
        check_mode(mode, "--mode-switch"),
    )


def parse_circle(text: str) -> tuple[float, float, float]:
    """``LAT,LON,RADIUS`` (degrees, degrees, metres: ``--crew-fence-circle``)."""
    parts = [p.strip() for p in str(text).split(",")]
    form = "LAT,LON,RADIUS, e.g. 45.5,-73.6,150"
    if len(parts) != 3:
        raise InputError(f"--crew-fence-circle {text!r}: expected {form}")
    try:
        lat, lon, radius = (float(p) for p in parts)
    except ValueError:
        raise InputError(f"--crew-fence-circle {text!r}: expected {form}") from None
    return check_circle(lat, lon, radius)


def check_circle(lat: float, lon: float, radius: float) -> tuple[float, float, float]:
    if not (abs(lat) <= 90 and abs(lon) <= 180 and 0 < radius < math.inf):
        raise InputError(
            f"--crew-fence-circle {lat},{lon},{radius}: expected a latitude within ±90, a "
            "longitude within ±180 (degrees) and a radius > 0 m"
        )
    return float(lat), float(lon), float(radius)


def check_mode(name: str, option: str) -> str:
    """A Rover mode name, upper-cased; an InputError lists the valid ones."""
    mode = str(name).strip().upper()
    if mode not in MODE_NUMBERS:
        raise InputError(
            f"{option}: unknown mode {name!r}; Rover modes are {', '.join(MODES.values())}"
        )
    return mode


@dataclass(frozen=True)
class BoatsConfig:
    """The fleet's settings (``aslap boats``'s options): see :class:`~.boat.BoatSpec`
    for what each boat does with them. ``duration``: stop after this many simulated
    seconds (None: run until stopped). ``params``: (name, value) pairs set on every boat
    at boot (``--param``); ``crew_fence``: inclusion circles (lat, lon, radius m) already
    stored on every boat (``--crew-fence-circle``); ``signing_key``: 32 bytes
    (``--signing-key``, ``--signing-passphrase-file``), None for no signing;
    ``fix_after``: every boat's first fix (simulated s); ``gps_losses``,
    ``sensor_stops``, ``crew_gotos``: per robot; ``value_component``: the readings'
    component id (None: the autopilot's), its boot ``companion_boot_offset`` s after
    the autopilot's; ``param_names``: ``"4.6"`` or ``"4.7"``, the firmware whose
    parameter names the boats answer to (``--param-names``, :mod:`.params`)."""

    host: str = "127.0.0.1"
    port: int = 14551
    speed: float = 1.5
    rate: float = 1.0
    loss: float = 0.0
    outages: tuple[Window, ...] = ()
    mode_switches: tuple[ModeSwitch, ...] = ()
    gps_noise: float = 0.0
    speedup: float = 1.0
    mode: str = "GUIDED"
    armed: bool = True
    sysid_base: int = 1
    wp_radius: float = 2.0
    fence_capacity: int | None = None
    fence_union: bool = False
    seed: int = 0
    duration: float | None = None
    params: tuple[tuple[str, float], ...] = ()
    crew_fence: tuple[tuple[float, float, float], ...] = ()
    signing_key: bytes | None = None
    fix_after: float = 0.0
    gps_losses: tuple[Window, ...] = ()
    sensor_stops: tuple[Window, ...] = ()
    value_component: int | None = None
    companion_boot_offset: float = 7.3
    crew_gotos: tuple[CrewGoto, ...] = ()
    latent_after: float | None = None
    param_names: str = "4.6"
    reboots: tuple[Window, ...] = ()

    def __post_init__(self):
        positive = {"--speed": self.speed, "--rate": self.rate, "--speedup": self.speedup}
        positive["--wp-radius"] = self.wp_radius
        for option, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{option} must be a positive number, got {value}")
        if not 0 <= self.loss < 1:
            raise InputError(f"--loss must be a probability in [0, 1), got {self.loss}")
        if not (math.isfinite(self.gps_noise) and self.gps_noise >= 0):
            raise InputError(f"--gps-noise must be metres ≥ 0, got {self.gps_noise}")
        if self.duration is not None and not (self.duration >= 0 and math.isfinite(self.duration)):
            raise InputError(f"--duration must be simulated seconds ≥ 0, got {self.duration}")
        if self.fence_capacity is not None and self.fence_capacity < 0:
            raise InputError(f"--fence-capacity must be at least 0, got {self.fence_capacity}")
        if not 1 <= self.sysid_base <= 255:
            raise InputError(
                f"--sysid-base must be a MAVLink system id 1..255, got {self.sysid_base}"
            )
        if not 0 < self.port < 65536:
            raise InputError(f"--port must be 1..65535, got {self.port}")
        object.__setattr__(self, "mode", check_mode(self.mode, "--mode"))
        object.__setattr__(self, "params", tuple(check_param(n, v) for n, v in self.params))
        if self.param_names not in GENERATIONS:
            raise InputError(f"--param-names must be one of {', '.join(GENERATIONS)}")
        Params(*self.params, names=self.param_names)  # a name of the other generation: error
        object.__setattr__(self, "crew_fence", tuple(check_circle(*c) for c in self.crew_fence))
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise InputError(f"--signing-key: a key has 32 bytes, got {len(self.signing_key)}")
        for option, value in (
            ("--fix-after", self.fix_after),
            ("companion_boot_offset", self.companion_boot_offset),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"{option} must be simulated seconds ≥ 0, got {value}")
        after = self.latent_after
        if after is not None and not (math.isfinite(after) and after > 0):
            raise InputError(f"--latent-after must be simulated seconds > 0, got {after}")
        vc = self.value_component
        if vc is not None and not (2 <= vc <= 255 and vc != AUTOPILOT):
            raise InputError(
                f"--value-component must be a MAVLink component id 2..255 other than the "
                f"autopilot's ({AUTOPILOT}), got {vc}"
            )

    def spec(self, robot: int, start: tuple[float, float]) -> BoatSpec:
        """Robot ``robot``'s boat."""
        return BoatSpec(
            robot=robot,
            sysid=self.sysid_base + robot,
            start=start,
            speed=self.speed,
            wp_radius=self.wp_radius,
            rate=self.rate,
            gps_noise=self.gps_noise,
            loss=self.loss,
            outages=_windows(self.outages, robot),
            mode_switches=tuple(
                (m.time, MODE_NUMBERS[m.mode]) for m in self.mode_switches if m.robot == robot
            ),
            mode=MODE_NUMBERS[self.mode],
            armed=self.armed,
            fence_capacity=self.fence_capacity,
            fence_union=self.fence_union,
            speedup=self.speedup,
            params=self.params,
            crew_fence=self.crew_fence,
            signing_key=self.signing_key,
            fix_after=self.fix_after,
            gps_losses=_windows(self.gps_losses, robot),
            sensor_stops=_windows(self.sensor_stops, robot),
            value_component=self.value_component,
            companion_boot_offset=self.companion_boot_offset,
            crew_gotos=tuple((g.time, g.lat, g.lon) for g in self.crew_gotos if g.robot == robot),
            latent_after=self.latent_after,
            param_names=self.param_names,
            reboots=_windows(self.reboots, robot),
        )


def _windows(windows, robot: int) -> tuple[tuple[float, float], ...]:
    return tuple((w.start, w.start + w.seconds) for w in windows if w.robot == robot)


def build_boats(
    model: Model,
    team,
    starts: list[tuple[float, float]],
    config: BoatsConfig,
    links: list,
    *,
    truth: np.ndarray | None = None,
    latent_truth: np.ndarray | None = None,
    unix_start: float = 0.0,
    log: Callable[[dict], None] | None = None,
) -> list[Boat]:
    """One :class:`~.boat.Boat` per robot of ``team``, on ``links`` (one each: anything
    with ``write(bytes)``); ``starts``: one (lat, lon) per robot or one for all;
    ``truth``: (n, S) normalised (default the model's own); ``latent_truth``: (n,)
    normalised, what latent samples read (default the model's own)."""
    t = team_of(model, team)
    N = t.n_robots
    if len(starts) == 1:
        starts = list(starts) * N
    if len(starts) != N:
        raise InputError(
            f"the team has {N} robot(s); give one --start each or one for all, got {len(starts)}"
        )
    for what, robots in (
        ("--outage", config.outages),
        ("--mode-switch", config.mode_switches),
        ("--gps-loss", config.gps_losses),
        ("--sensor-stop", config.sensor_stops),
        ("--crew-goto", config.crew_gotos),
    ):
        for item in robots:
            if not 0 <= item.robot < N:
                raise InputError(f"{what}: no robot {item.robot}; the team's robots are 0..{N - 1}")
    if not 1 <= config.sysid_base + N - 1 <= 255:
        raise InputError(f"--sysid-base {config.sysid_base}: {N} boats need ids up to 255")
    if len(links) != N:
        raise ValueError(f"expected {N} links, got {len(links)}")
    truth = model.world.truth if truth is None else truth
    if truth.shape != model.world.truth.shape:
        raise ValueError(f"truth must have shape {model.world.truth.shape}, got {truth.shape}")
    phi = model.world.latent_truth if latent_truth is None else latent_truth
    if phi.shape != model.world.latent_truth.shape:
        raise ValueError(
            f"latent_truth must have shape {model.world.latent_truth.shape}, got {phi.shape}"
        )
    # The boats' own streams are the first N children, as before latent samples were.
    seeds = np.random.SeedSequence(config.seed).spawn(2 * N)
    rngs = [np.random.default_rng(s) for s in seeds]
    sampler = LatentProbe(model, phi, float(np.sqrt(model.world.latent_spatial.noise)))
    boats = []
    for r in range(N):
        k = int(t.sensors[r])
        probe = TruthProbe(model, truth, k, float(np.sqrt(t.noise[k])))
        spec = config.spec(r, starts[r])
        latent = (sampler, rngs[N + r]) if config.latent_after is not None else None
        boats.append(
            Boat(spec, links[r], probe, rngs[r], unix_start=unix_start, log=log, latent=latent)
        )
    return boats


class Fleet:
    """Boats on their links, stepped by one clock (see the module notes)."""

    def __init__(self, boats: list[Boat], links: list, speedup: float, clock=time.monotonic):
        self.boats, self.links, self.speedup, self.clock = boats, links, speedup, clock
        self.t0 = clock()
        self._stepped = 0.0  # the simulated time the boats were last stepped to

    def sim_time(self) -> float:
        """Simulated seconds since the fleet started."""
        return (self.clock() - self.t0) * self.speedup

    def tick(self) -> float:
        """Hand each boat what its link holds and step it; returns the simulated time.

        A tick that comes late (the machine was busy for more than two of the loop's
        waits) first steps the boats through the times it missed, one wait
        (``TICK_S``, simulated ``TICK_S * speedup``) at a time, so that their streams
        keep their times and their tracks their shape whatever the machine's load; what
        arrived meanwhile is handled at ``now``, the earliest time the boats can be sure
        it had come (the module notes)."""
        now = self.sim_time()
        pace = TICK_S * self.speedup
        if now - self._stepped > 2 * pace:
            for k in range(1, int((now - self._stepped) / pace)):
                for boat in self.boats:
                    boat.step(self._stepped + k * pace)
        self._stepped = now
        for boat, link in zip(self.boats, self.links, strict=True):
            for msg in drain(link, bad_data=True):  # refused signed packets: BAD_DATA
                boat.handle(msg, now)
            boat.step(now)
        return now

    def run(self, duration: float | None = None, stop: Callable[[], bool] = lambda: False) -> None:
        """Until ``stop()`` or ``duration`` simulated seconds."""
        while not stop():
            if self.tick() >= (math.inf if duration is None else duration):
                return
            socks = [link.port for link in self.links if hasattr(link, "port")]
            if socks:
                select.select(socks, [], [], TICK_S)
            else:
                time.sleep(TICK_S)

    def close(self) -> None:
        for link in self.links:
            link.close()


def open_fleet(
    model: Model,
    team,
    starts: list[tuple[float, float]],
    config: BoatsConfig,
    *,
    truth: np.ndarray | None = None,
    latent_truth: np.ndarray | None = None,
    log: Callable[[dict], None] | None = None,
) -> Fleet:
    """The boats on their own ``udpout:HOST:PORT+i`` links, started now."""
    N = team_of(model, team).n_robots
    if config.port + N - 1 > 65535:
        raise InputError(f"--port {config.port}: {N} boats need ports up to 65535")
    conns = [
        parse_connection(f"udpout:{config.host}:{config.port + r}", "--host/--port")
        for r in range(N)
    ]
    links = []
    try:
        for r, conn in enumerate(conns):
            links.append(open_link(conn, config.sysid_base + r, AUTOPILOT))
        boats = build_boats(
            model,
            team,
            starts,
            config,
            links,
            truth=truth,
            latent_truth=latent_truth,
            unix_start=time.time(),
            log=log,
        )
    except BaseException:
        for link in links:
            link.close()
        raise
    return Fleet(boats, links, config.speedup)


class Recorder:
    """``--record``: one JSON line per dict, flushed at once (others read it live), with
    the wall clock's UTC seconds when it was recorded (``wall``): a message sent is
    recorded as it goes out, so a test can tell what went out before a moment of its
    own (a kill of fly)."""

    def __init__(self, path):
        self.file = open(path, "a", encoding="utf-8")  # closed by close()

    def __call__(self, entry: dict) -> None:
        entry = {"wall": round(time.time(), 6)} | entry
        self.file.write(json.dumps(entry, default=_plain) + "\n")
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def _plain(value):
    if isinstance(value, bytes | bytearray):
        return value.decode("latin-1")
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
