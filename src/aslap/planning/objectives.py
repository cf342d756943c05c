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
from aslap.models.propagation import LatentBelief

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


class Objective(Protocol):
    name: str

    def __call__(self, latent: LatentBelief, cells: IntArray | None = None) -> Array:
        """Scores at ``cells`` (any shape), or of shape (n,) for every water cell."""
        ...


class TotalVariance:
    name = "total"

    def __call__(self, latent: LatentBelief, cells: IntArray | None = None) -> Array:
        return latent.var if cells is None else latent.at(cells).var


class EpistemicVariance:
    name = "epistemic"

    def __call__(self, latent: LatentBelief, cells: IntArray | None = None) -> Array:
        return latent.epistemic if cells is None else latent.at(cells).epistemic


OBJECTIVES: dict[str, type] = {"total": TotalVariance, "epistemic": EpistemicVariance}


def make_objective(name: str) -> Objective:
    try:
        return OBJECTIVES[name]()
    except KeyError:
        raise InputError(f"unknown objective {name!r}; valid: {', '.join(OBJECTIVES)}") from None
