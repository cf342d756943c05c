"""What a session is told: its team as the crew writes it, and what became of a table
of readings."""

from __future__ import annotations

from dataclasses import dataclass

from aslap.errors import InputError


def parse_team(spec: str | dict[str, int] | list[tuple[str, int]], names: tuple[str, ...]):
    """[(sensor, count), …] from ``"temp_c:1,ph:1"``, a dict or pairs, checked against the
    model's observables."""
    if isinstance(spec, str):
        pairs = []
        for part in (p.strip() for p in spec.split(",") if p.strip()):
            name, _, count = part.partition(":")
            try:
                k = int(count) if count else 1
            except ValueError:
                raise InputError(
                    f"--team: {part!r}: the count after ':' must be an integer"
                ) from None
            pairs.append((name.strip(), k))
    elif isinstance(spec, dict):
        pairs = list(spec.items())
    else:
        pairs = [(str(a), int(b)) for a, b in spec]
    if not pairs:
        raise InputError("--team needs at least one SENSOR:COUNT")
    seen = set()
    for name, k in pairs:
        if name not in names:
            raise InputError(
                f"--team: unknown sensor {name!r}; the model's sensors are {', '.join(names)}"
            )
        if name in seen:
            raise InputError(f"--team: sensor {name!r} is given twice")
        if not (isinstance(k, int) and k >= 1):
            raise InputError(f"--team: {name} needs at least 1 robot, got {k}")
        seen.add(name)
    return pairs


@dataclass(frozen=True)
class TellReport:
    """What :meth:`Session.tell` (or :meth:`Session.tell_latent`) did with a table of
    readings; for a step, ``latent`` is what became of its latent readings (None: it
    had none)."""

    accepted: int
    outside: int
    duplicates: int
    stale: int = 0
    latent: TellReport | None = None

    @staticmethod
    def total(reports: list[TellReport]) -> TellReport:
        """The counts of several tables' reports added up."""
        return TellReport(
            *(sum(getattr(r, k) for r in reports) for k in ("accepted", "outside", "duplicates"))
        )

    @property
    def taken(self) -> int:
        """Readings taken, the latent ones included."""
        return self.accepted + (0 if self.latent is None else self.latent.accepted)

    def notes(self, what: str = "reading(s)") -> list[str]:
        out = []
        if self.outside:
            out.append(f"dropped {self.outside} {what} with a fix outside the area")
        if self.duplicates:
            out.append(
                f"dropped {self.duplicates} duplicate {what} (the same robot, time, fix "
                "and value as one already taken)"
            )
        if self.stale:
            out.append(
                f"took {self.stale} {what} older than their robot's latest one: they "
                "count in the belief but cannot move the robot (a clock reset?)"
            )
        if self.latent is not None:
            out += self.latent.notes("latent reading(s)")
        return out
