"""Kernels and means that follow the day: each observable field's GP hyperparameters
re-estimated from the team's own readings (``--online-kernels map``).

For one mission (its fields then have their own priors), :class:`OnlineKernels` keeps
every field's own readings (not the h_s pseudo-readings: those are h_s's predictions,
with their own error model) and, since the field's last refit, each new reading's
residual against the belief's predictive distribution just before the reading was
conditioned on (mean, and variance with the reading's noise). After each step a field
whose buffer the rule calls for (:class:`~aslap.gp.online.RefitRule`: enough readings
and a failed calibration test, or many readings) is refitted by MAP with the survey's
values as the prior (:func:`~aslap.gp.online.map_refit`), and the team's belief is built
again from every observation so far under the new model
(:meth:`~aslap.belief.team.TeamBelief.rebuilt`): exactly the belief the new
hyperparameters give.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aslap.gp.fit import SpatialModel
from aslap.gp.online import KernelPrior, RefitRule, calibration_pvalue, map_refit

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# A refit is fitted on at most this many of the field's readings, evenly spread over
# the mission: the MAP fit is O(m³) (0.09 s at 300 readings, 0.43 s at 600 on one core,
# gp/online.py), and a refit must not hold a live decision up for a second however long
# the session has run.
MAX_FIT_READINGS = 400


@dataclass(frozen=True)
class Refit:
    """One refit of one field: when, why, from what to what, and its cost.

    Attributes
    ----------
    step : int
    field : int
    readings : int
        The field's own readings it was fitted on.
    buffered : int
        Readings since the field's previous refit.
    pvalue : float
        The calibration test's p-value of those readings.
    before, after : SpatialModel
    seconds : float
        Wall time of the fit and of building the belief again.
    """

    step: int
    field: int
    readings: int
    buffered: int
    pvalue: float
    before: SpatialModel
    after: SpatialModel
    seconds: float

    def to_dict(self) -> dict:
        return {
            "step": self.step,
            "field": self.field,
            "readings": self.readings,
            "buffered": self.buffered,
            "pvalue": self.pvalue,
            "before": self.before.to_dict(),
            "after": self.after.to_dict(),
            "seconds": self.seconds,
        }


class OnlineKernels:
    """The online refits of one mission's fields.

    Parameters
    ----------
    spatial : tuple of SpatialModel
        The survey's fields (the priors' centres).
    centres : ndarray of shape (n, 2)
        The water cells' centres.
    rule : RefitRule
    """

    def __init__(
        self,
        spatial: tuple[SpatialModel, ...],
        centres: Array,
        rule: RefitRule | None = None,
    ):
        self.priors = [KernelPrior.around(m) for m in spatial]
        self.models = list(spatial)
        self.centres = centres
        self.rule = rule if rule is not None else RefitRule()
        S = len(spatial)
        self.cells: list[list[int]] = [[] for _ in range(S)]
        self.values: list[list[float]] = [[] for _ in range(S)]
        self.residuals: list[list[float]] = [[] for _ in range(S)]
        self.variances: list[list[float]] = [[] for _ in range(S)]
        self.refits: list[Refit] = []
        self._pending: list[Refit] = []

    def record(
        self,
        mean: Array,
        var: Array,
        noise: Array,
        kinds: IntArray,
        cells: IntArray,
        readings: Array,
        present: NDArray[np.bool_] | None = None,
    ) -> None:
        """Readings (k,) of sensors ``kinds`` at ``cells``, before they are conditioned
        on: ``mean`` and ``var`` (S, n) the fields' posterior then, ``noise`` (k,) each
        reading's noise variance."""
        rows = zip(kinds.tolist(), cells.tolist(), readings.tolist(), strict=True)
        for j, (t, c, z) in enumerate(rows):
            if present is not None and not present[j]:
                continue
            self.cells[t].append(c)
            self.values[t].append(z)
            self.residuals[t].append(z - float(mean[t, c]))
            self.variances[t].append(float(var[t, c]) + float(noise[j]))

    def pvalue(self, t: int) -> float:
        """The calibration test of field t's readings since its last refit (1 if none)."""
        if not self.residuals[t]:
            return 1.0
        return calibration_pvalue(np.array(self.residuals[t]), np.array(self.variances[t]))

    def due(self) -> list[int]:
        """The fields whose refit is due now."""
        return [
            t
            for t in range(len(self.models))
            if self.residuals[t] and self.rule.due(len(self.residuals[t]), self.pvalue(t))
        ]

    def refit(self, t: int, step: int) -> SpatialModel:
        """Field t's MAP model from all its own readings; its buffer starts again. The
        caller builds the belief again and then calls :meth:`done` with the time."""
        tic = time.perf_counter()
        cells, values = np.asarray(self.cells[t], dtype=np.int64), np.asarray(self.values[t])
        if len(cells) > MAX_FIT_READINGS:  # evenly spread over the mission, oldest to newest
            keep = np.linspace(0, len(cells) - 1, MAX_FIT_READINGS).round().astype(np.int64)
            cells, values = cells[keep], values[keep]
        result = map_refit(self.priors[t], self.centres[cells], values)
        before = self.models[t]
        self.models[t] = result.model
        self._pending.append(
            Refit(
                step,
                t,
                len(self.values[t]),
                len(self.residuals[t]),
                self.pvalue(t),
                before,
                result.model,
                time.perf_counter() - tic,
            )
        )
        self.residuals[t], self.variances[t] = [], []
        return result.model

    def done(self, seconds: float) -> list[Refit]:
        """Log the refits :meth:`refit` began, each with its share of ``seconds`` (the
        belief built again once for all of them)."""
        share = seconds / max(len(self._pending), 1)
        out = [
            Refit(
                r.step,
                r.field,
                r.readings,
                r.buffered,
                r.pvalue,
                r.before,
                r.after,
                r.seconds + share,
            )
            for r in self._pending
        ]
        self._pending = []
        self.refits.extend(out)
        return out
