"""Objectives: map the latent belief to a score per cell (larger = more worth visiting).

The paper scores a candidate cell by the variance of φ̂ there, its stand-in for the
information gain (Sec. IV-B). DESIGN.md reads that two ways, both kept:

* :class:`TotalVariance` — Var[φ̂] = E[v_g] + Var[m_g], the paper's literal text;
* :class:`EpistemicVariance` — Var[m_g(Ẑ)] only, the part a measurement can reduce.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from aslap.errors import InputError
from aslap.models.propagation import LatentMoments

Array = NDArray[np.float64]


class Objective(Protocol):
    name: str

    def __call__(self, latent: LatentMoments) -> Array:
        """Scores of shape (n,), one per water cell."""
        ...


class TotalVariance:
    name = "total"

    def __call__(self, latent: LatentMoments) -> Array:
        return latent.var


class EpistemicVariance:
    name = "epistemic"

    def __call__(self, latent: LatentMoments) -> Array:
        return latent.epistemic


OBJECTIVES: dict[str, type] = {"total": TotalVariance, "epistemic": EpistemicVariance}


def make_objective(name: str) -> Objective:
    try:
        return OBJECTIVES[name]()
    except KeyError:
        raise InputError(f"unknown objective {name!r}; valid: {', '.join(OBJECTIVES)}") from None
