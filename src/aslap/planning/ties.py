"""Ties are ties: every planner's choice among near-equal scores (docs/decisions.md,
"Ties are ties").

Scores within a relative :data:`RELATIVE` of the best (or within :data:`ABSOLUTE`, for
scores near zero) are tied, and a tie goes to a uniformly random choice from the
mission's own planning stream. So the last bits of a sum, which follow the order of the
arithmetic (another BLAS, another vector width, another order of the same cells), never
decide a choice, and no direction is favoured by being first (a first-index rule biased
the paper's planner towards the first neighbour, issue 18).

A mission draws only where it has a tie, one draw per tied row in row-major order, so
its draws depend on its own scores alone, not on the missions planned with it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Scores within this share of the best score are tied. Rounding differences of the
#: planners' sums are ~1e-15 relative; a real difference of 1e-9 in a gain changes no
#: measured result.
RELATIVE = 1e-9
#: And within this absolute distance (normalised units²): scores near zero (a cell known
#: exactly, a robot with nothing left to gain) differ by rounding alone. The smallest
#: oracle floor we measured is 2e-3, twelve orders of magnitude above.
ABSOLUTE = 1e-15


def tied(values: Array) -> NDArray[np.bool_]:
    """Which candidates along the last axis tie with the best (finite scores only)."""
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    top = np.max(np.where(finite, values, -np.inf), axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", over="ignore"):
        slack = RELATIVE * np.abs(top) + ABSOLUTE
        return finite & (values >= top - slack)


def argmax_tied(
    values: Array, rngs: list[np.random.Generator], missions: IntArray | None = None
) -> IntArray:
    """argmax over the last axis of ``values``, ties (:func:`tied`) broken uniformly at
    random, each row with its mission's generator.

    ``values`` (B, …, M) with one generator per mission ``rngs[b]``; or, with
    ``missions``, rows (K, M) and the mission of each row (K,). A row with no finite
    score gets index 0 (the callers mask such rows)."""
    values = np.asarray(values, dtype=np.float64)
    lead = values.shape[:-1]
    flat = values.reshape(-1, values.shape[-1])
    if missions is None:
        per = int(np.prod(lead[1:], dtype=np.int64)) if len(lead) > 1 else 1
        of_row = np.repeat(np.arange(lead[0] if lead else 1), per)
    else:
        of_row = np.asarray(missions, dtype=np.int64).reshape(-1)
    ties = tied(flat)
    best = np.argmax(ties, axis=-1)  # the first tied candidate (0 for a row with none)
    count = ties.sum(axis=-1)
    rows = np.flatnonzero(count > 1)
    if len(rows):
        pick = np.empty(len(rows), dtype=np.int64)
        owners = of_row[rows]
        for b in np.unique(owners):  # one call per mission with ties: its rows in order
            mine = owners == b
            pick[mine] = rngs[int(b)].integers(0, count[rows[mine]])
        # The pick-th tied candidate of each row.
        rank = np.cumsum(ties[rows], axis=-1) - 1
        best[rows] = np.argmax(ties[rows] & (rank == pick[:, None]), axis=-1)
    return best.reshape(lead)


def argmin_tied(
    values: Array, rngs: list[np.random.Generator], missions: IntArray | None = None
) -> IntArray:
    """:func:`argmax_tied` of ``-values`` (smallest scores, ties at random)."""
    return argmax_tied(-np.asarray(values, dtype=np.float64), rngs, missions)
