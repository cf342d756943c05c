"""Which part of a survey the models are learned from (``--fit-split``).

Learning g, h_s and the spatial kernels from the very samples that define the ground
truth flatters them (h_s most: its errors are judged on the data it was fitted to). A
split learns them from one part of the survey while the truth, and the evaluation,
use all of it:

* ``legs``: every other leg of the track (a leg is a stretch between two turns, as the
  straight lines of a lawnmower survey), so the models see the whole lake, sparser;
* ``halves``: the half of the samples on one side of the median along the survey's
  longer extent, so the models must extrapolate to the other half.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.config import FIT_SPLITS
from aslap.errors import InputError

Array = NDArray[np.float64]

MIN_FIT_SAMPLES = 100  # fewer cannot support the models' fits (h_s alone bins 20 ways)
_TURN_WINDOW_M = 5.0  # the heading is smoothed over this much track before a turn counts
_MIN_LEG_M = 4 * _TURN_WINDOW_M  # shorter runs are turns, not legs


def track_legs(xy: Array) -> NDArray[np.int64]:
    """The leg of every sample (m,), numbered 0, 1, … along the track: legs are runs of
    samples moving the same way along the track's principal direction of motion (the
    direction of the steps' largest spread), the heading smoothed over a few metres so
    GPS jitter does not split them; runs shorter than a few times that (turns) join
    the leg before them."""
    xy = np.asarray(xy, dtype=np.float64)
    steps = np.diff(xy, axis=0)
    if len(steps) < 2:
        return np.zeros(len(xy), dtype=np.int64)
    _, vec = np.linalg.eigh(steps.T @ steps)
    along = steps @ vec[:, -1]
    length = np.hypot(steps[:, 0], steps[:, 1])
    k = max(1, int(round(_TURN_WINDOW_M / max(float(np.median(length)), 1e-9))))
    smooth = np.convolve(along, np.ones(k) / k, mode="same")
    sign = np.sign(smooth)
    sign[sign == 0] = 1
    run = np.concatenate([[0], np.cumsum(sign[1:] != sign[:-1])])  # per step
    run_length = np.bincount(run, weights=length)
    long = run_length >= _MIN_LEG_M
    if not long.any():
        return np.zeros(len(xy), dtype=np.int64)
    # A short run belongs to the last long run before it (the first long one at the start).
    owner = np.maximum.accumulate(np.where(long, np.arange(len(long)), -1))
    owner[owner < 0] = np.flatnonzero(long)[0]
    leg = np.cumsum(long) - 1  # long runs numbered 0, 1, …
    per_step = leg[owner[run]]
    return np.concatenate([per_step[:1], per_step]).astype(np.int64)


def fit_mask(xy: Array, split: str) -> NDArray[np.bool_]:
    """The samples the models are learned from under ``split`` (m,)."""
    xy = np.asarray(xy, dtype=np.float64)
    if split == "none":
        return np.ones(len(xy), dtype=bool)
    if split == "legs":
        legs = track_legs(xy)
        if legs.max() < 1:
            raise InputError("--fit-split legs: the track has a single leg (no turn found)")
        mask = legs % 2 == 0
    elif split == "halves":
        axis = int(np.argmax(np.ptp(xy, axis=0)))
        mask = xy[:, axis] < np.median(xy[:, axis])
    else:
        raise InputError(f"unknown fit split {split!r}; valid: {', '.join(FIT_SPLITS)}")
    if mask.sum() < MIN_FIT_SAMPLES:
        raise InputError(
            f"--fit-split {split} leaves {int(mask.sum())} of {len(xy)} samples to learn the "
            f"models from; at least {MIN_FIT_SAMPLES} are needed (use --fit-split none)"
        )
    return mask
