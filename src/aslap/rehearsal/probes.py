"""What a rehearsal boat's sensors read (:mod:`.boats`): its observable's truth at its
cell plus the sensor's noise (:class:`TruthProbe`), the latent's truth plus the survey's
latent noise for a latent sample (:class:`LatentProbe`), in physical units; nothing
outside the area."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aslap.belief.team import Team
from aslap.field.model import Model
from aslap.field.team import parse_team


@dataclass(frozen=True)
class TruthProbe:
    """A sensor reading ``truth[:, sensor]`` (normalised, shape (n,)) at the boat's cell
    plus Gaussian noise of sd ``noise_sd`` (normalised), in physical units; None outside
    the area. ``name``: the observable's name."""

    model: Model
    truth: np.ndarray = field(repr=False)
    sensor: int
    noise_sd: float

    @property
    def name(self) -> str:
        return self.model.world.observables[self.sensor]

    def read(self, lat: float, lon: float, rng: np.random.Generator) -> float | None:
        cells, inside = self.model.cells_of([lat], [lon])
        if not inside[0]:
            return None
        z = self.truth[cells[0], self.sensor] + self.noise_sd * rng.standard_normal()
        return float(self.model.world.scalers[self.name].inverse(z))


@dataclass(frozen=True)
class LatentProbe:
    """A latent sample: ``truth`` (normalised, shape (n,)) at the boat's cell plus
    Gaussian noise of sd ``noise_sd`` (normalised), in the latent's physical units; None
    outside the area."""

    model: Model
    truth: np.ndarray = field(repr=False)
    noise_sd: float

    @property
    def name(self) -> str:
        return self.model.world.latent

    def read(self, lat: float, lon: float, rng: np.random.Generator) -> float | None:
        cells, inside = self.model.cells_of([lat], [lon])
        if not inside[0]:
            return None
        z = self.truth[cells[0]] + self.noise_sd * rng.standard_normal()
        return float(self.model.world.scalers[self.name].inverse(z))


def team_of(model: Model, team) -> Team:
    """The team ``team`` (``"temp_c:1,ph:1"``, a dict or pairs) on ``model``, robots
    numbered as a session numbers them."""
    w = model.world
    index = {n: i for i, n in enumerate(w.observables)}
    pairs = parse_team(team, w.observables)
    sensors = np.concatenate([np.full(k, index[n], dtype=np.int64) for n, k in pairs])
    return Team(sensors, np.array([m.noise for m in w.spatial]), w.observables)
