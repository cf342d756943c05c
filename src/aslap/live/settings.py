"""What ``aslap fly`` is asked to do (:class:`FlyConfig`, the CLI's options, checked) and
what a flight measured (:class:`Stats`, read by ``benchmarks/bench_fly.py``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aslap.errors import InputError
from aslap.live.link import SOURCE_SYSTEM

#: What fly does with the boats' fences (:mod:`.fencing`).
FENCE_POLICIES = ("check", "keep", "replace")


@dataclass(frozen=True)
class FlyConfig:
    """How to fly (the CLI's options; see the module notes)."""

    command: str = "guided"
    resend: float = 3.0
    radius: float | None = None
    source_system: int = SOURCE_SYSTEM
    link_timeout: float = 5.0
    connect_timeout: float = 15.0
    maps_every: float = 30.0
    fence_policy: str = "check"
    restore_fence: bool = False
    check: bool = False
    dry_run: bool = False
    take_control: bool = False
    steps: int | None = None
    until_sd: float | None = None
    timezone: str | None = None
    latent_samples: int = 0
    latent_dwell: float = 120.0
    latent_logs: tuple = ()
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.fence_policy not in FENCE_POLICIES:
            raise InputError(
                f"--fence-policy must be one of {', '.join(FENCE_POLICIES)}, got "
                f"{self.fence_policy!r}"
            )
        if self.command not in ("guided", "mission"):
            raise InputError(f"--command must be guided or mission, got {self.command!r}")
        for name in ("resend", "link_timeout", "connect_timeout"):
            v = getattr(self, name)
            if not (v > 0 and np.isfinite(v)):
                raise InputError(f"--{name.replace('_', '-')} must be > 0 seconds, got {v}")
        if not (self.maps_every >= 0):
            raise InputError(f"--maps-every must be ≥ 0 seconds, got {self.maps_every}")
        if self.radius is not None and not (self.radius > 0 and np.isfinite(self.radius)):
            raise InputError(f"--radius must be > 0 metres, got {self.radius}")
        if not 1 <= self.source_system <= 254 or self.source_system == 255:
            raise InputError(f"--source-system must be 1..254, got {self.source_system}")
        if self.steps is not None and self.steps < 1:
            raise InputError(f"--steps must be at least 1, got {self.steps}")
        if self.until_sd is not None and not (self.until_sd > 0):
            raise InputError(f"--until-sd must be > 0, got {self.until_sd}")
        if self.latent_samples < 0:
            raise InputError(f"--latent-samples must be at least 0, got {self.latent_samples}")
        if not (self.latent_dwell > 0 and np.isfinite(self.latent_dwell)):
            raise InputError(f"--latent-dwell must be > 0 seconds, got {self.latent_dwell}")


@dataclass
class Stats:
    """What a flight measured: per decision, the seconds from its inputs being complete
    (arrival and a reading there) to the last command leaving the socket, and from
    arrival to then; readings taken in."""

    latency: list = field(default_factory=list)
    hold: list = field(default_factory=list)
    tell: list = field(default_factory=list)  # the parts of latency: tell, ask, commit
    ask: list = field(default_factory=list)
    commit: list = field(default_factory=list)
    decisions: int = 0
    readings: int = 0
    commands: int = 0
    loop_wall: float = 0.0  # the loop's wall and CPU seconds, and those of its decisions
    loop_cpu: float = 0.0
    decide_wall: float = 0.0
    decide_cpu: float = 0.0

    @property
    def transit_cpu_share(self) -> float:
        """CPU seconds per wall second of the loop outside decisions (boats in transit)."""
        wall = self.loop_wall - self.decide_wall
        return (self.loop_cpu - self.decide_cpu) / wall if wall > 0 else float("nan")
