"""Objectives: score candidate cells for the robots that move (larger = more worth it).

Scoring is kept apart from search (:mod:`aslap.planning.planners`), as BoTorch keeps
acquisition functions apart from their optimisers. An objective sees the team's belief
and the team, so a score may depend on which sensor a robot carries.

The paper scores a candidate cell by the variance of φ̂ there, its stand-in for the
information gain (Sec. IV-B). DESIGN.md reads that two ways, both kept:

* :class:`TotalVariance` — Var[φ̂] = E[v_g] + Var[m_g], the paper's literal text;
* :class:`EpistemicVariance` — Var[m_g(Ẑ)] only, the part a measurement can reduce.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from aslap.errors import InputError

if TYPE_CHECKING:
    from aslap.belief.team import Team, TeamBelief

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


class Objective(Protocol):
    """Scores of candidate cells.

    ``candidates`` (B, N', M): for each of B missions, M candidate cells for each of the
    N' robots ``robots`` (indices into the team, shape (N',)). Returns (B, N', M).
    """

    name: str

    def __call__(
        self, belief: TeamBelief, team: Team, candidates: IntArray, robots: IntArray
    ) -> Array: ...


class TotalVariance:
    """Var φ̂ at the candidate cell, whoever moves there (the paper's score)."""

    name = "total"

    def __call__(
        self, belief: TeamBelief, team: Team, candidates: IntArray, robots: IntArray
    ) -> Array:
        B = candidates.shape[0]
        return belief.latent().at(candidates.reshape(B, -1)).var.reshape(candidates.shape)


class EpistemicVariance:
    """The epistemic part of Var φ̂ at the candidate cell, Var[m_g(Ẑ)]."""

    name = "epistemic"

    def __call__(
        self, belief: TeamBelief, team: Team, candidates: IntArray, robots: IntArray
    ) -> Array:
        B = candidates.shape[0]
        lat = belief.latent().at(candidates.reshape(B, -1))
        return lat.epistemic.reshape(candidates.shape)


class CellScores:
    """A fixed score per water cell, whoever moves there (e.g. a map of interest, or a
    belief computed elsewhere).

    Parameters
    ----------
    scores : ndarray of shape (n,)
    """

    name = "cell-scores"

    def __init__(self, scores: Array):
        self.scores = np.asarray(scores, dtype=np.float64)

    def __call__(
        self, belief: TeamBelief, team: Team, candidates: IntArray, robots: IntArray
    ) -> Array:
        return self.scores[candidates]


# The objectives by their names in aslap.config.OBJECTIVES (registered where they are
# defined, so the paper's planner finds them without the registry above it).
OBJECTIVES: dict[str, type] = {"total": TotalVariance, "epistemic": EpistemicVariance}


def make_objective(name: str) -> Objective:
    """The objective registered as ``name`` (an InputError listing the valid names)."""
    try:
        return OBJECTIVES[name]()
    except KeyError:
        raise InputError(f"unknown objective {name!r}; valid: {', '.join(OBJECTIVES)}") from None
