"""The random streams of missions and experiments, each apart from the others.

Trial k draws its robots' start cells and its sensor-noise stream from the experiment's
seed and k alone, so both conditions of a trial start from the same cells with the same
noise (a paired comparison), and results do not depend on how trials are spread over
worker processes. The planner has its own stream, so every planner sees the same noise.
Every key below is written once, here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]

STARTS_KEY = 0x57A7  # the trials' start cells
NOISE_KEY = 0x7E57  # a trial's sensor noise
PLAN_KEY = 0x91A4  # a planner's stream, apart from the noise stream
MAP_TRIAL_KEY = 0x3A95  # the representative trial whose maps an experiment writes
LATENT_KEY = 0x1A7E  # a mission's direct latent samples: their noise and naive cells
EXTREME_KEY = 0xE47E  # the joint draws behind an extreme goal's summary


def trial_starts(n_cells: int, n_robots: int, trials: int, seed: int) -> IntArray:
    """Start cells of shape (trials, N), uniform over the water cells."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, STARTS_KEY]))
    return rng.integers(0, n_cells, size=(trials, n_robots)).astype(np.int64)


def trial_rng(seed: int, trial: int) -> np.random.Generator:
    """The noise stream of one trial (shared by its conditions)."""
    return np.random.default_rng(np.random.SeedSequence([seed, NOISE_KEY, trial]))


def plan_rng(seed: int, trial: int) -> np.random.Generator:
    """The planner's stream of one trial, apart from its noise stream, so that every
    planner sees the same sensor noise."""
    return np.random.default_rng(np.random.SeedSequence([seed, PLAN_KEY, trial]))


def derived_rng(rng: np.random.Generator, key: int) -> np.random.Generator:
    """A stream derived from (not drawn from) a generator's seed and ``key``."""
    seq = rng.bit_generator.seed_seq
    return np.random.default_rng(
        np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, key))
    )


def default_plan_rng(rng: np.random.Generator) -> np.random.Generator:
    """A planner stream derived from (not drawn from) a mission's noise generator."""
    return derived_rng(rng, PLAN_KEY)


def latent_rng(rng: np.random.Generator) -> np.random.Generator:
    """A mission's latent-sample stream (their noise, a naive rule's cells), derived from
    its noise generator, so that the observable readings' noise is the same with and
    without latent samples (a paired comparison)."""
    return derived_rng(rng, LATENT_KEY)


def representative_trial(seed: int, trials: int) -> int:
    """The trial of an experiment whose maps it writes, drawn from its seed alone."""
    return int(np.random.default_rng([seed, MAP_TRIAL_KEY]).integers(trials))


def extreme_rng(seed: int, *more: int) -> np.random.Generator:
    """The stream of the joint draws behind an extreme goal's summary (its credible
    region), from a seed and, for a session, its step (``more``): apart from every
    mission's streams, so drawing it changes no plan."""
    return np.random.default_rng(np.random.SeedSequence([seed, EXTREME_KEY, *more]))
