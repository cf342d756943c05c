"""Planners: choose every robot's next cell from per-cell scores (search, not scoring)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from aslap.world.grid import Grid

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


Scores = Array | Callable[[IntArray], Array]


class Planner(Protocol):
    def choose(self, scores: Scores, positions: IntArray, grid: Grid) -> IntArray:
        """Next cells of shape (N,) for robots at ``positions`` (N,).

        ``scores`` is either every cell's score, shape (n,), or a function giving the
        scores of the cells it is passed (so only the candidates are evaluated).
        """
        ...


class MyopicPlanner:
    """The paper's planner (Sec. IV-B): each robot moves to the one of its 8 neighbour
    cells inside the water with the largest score.

    All robots of a step choose from the same belief. Ties go to the first neighbour in
    the fixed order of :data:`aslap.world.grid.OFFSETS` (N, NE, E, …). A robot with no
    water neighbour stays where it is.
    """

    def choose(self, scores: Scores, positions: IntArray, grid: Grid) -> IntArray:
        cand = grid.neighbours[np.asarray(positions, dtype=np.int64)]  # (N, 8)
        valid = cand >= 0
        if callable(scores):
            values = np.asarray(scores(cand[valid]), dtype=np.float64)
        else:
            scores = np.asarray(scores, dtype=np.float64)
            if scores.shape != (grid.n_cells,):
                raise ValueError(f"scores must have shape ({grid.n_cells},), got {scores.shape}")
            values = scores[cand[valid]]
        s = np.full(cand.shape, -np.inf)
        s[valid] = values
        best = np.argmax(s, axis=1)  # first maximum: deterministic ties
        nxt = cand[np.arange(len(cand)), best]
        return np.where(valid.any(axis=1), nxt, positions).astype(np.int64)

    def choose_batch(
        self, score: Callable[[IntArray], Array], positions: IntArray, grid: Grid
    ) -> IntArray:
        """:meth:`choose` for B missions at once: ``positions`` (B, N); ``score`` maps
        candidate cells (B, M) to their scores (B, M) in each mission's own belief."""
        positions = np.asarray(positions, dtype=np.int64)
        cand = grid.neighbours[positions]  # (B, N, 8)
        valid = cand >= 0
        safe = np.where(valid, cand, positions[..., None])  # any water cell, masked below
        B = len(positions)
        values = np.asarray(score(safe.reshape(B, -1)), dtype=np.float64).reshape(cand.shape)
        values[~valid] = -np.inf
        best = np.argmax(values, axis=2)  # first maximum: deterministic ties
        B, N = best.shape
        nxt = cand[np.arange(B)[:, None], np.arange(N)[None, :], best]
        return np.where(valid.any(axis=2), nxt, positions)
