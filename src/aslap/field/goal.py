"""What a session knows about its goal (``session new --goal``, :mod:`aslap.planning.goals`),
from φ̂ as it is mapped: the parts of the water confidently in and out of a level set and
still uncertain (m²), or where the latent is highest or lowest, with the 90 % credible
region of that place and the interval of the value there.

``session status``, the session's maps (:mod:`aslap.field.maps`) and its report read
the same :class:`SessionGoal`. An extreme's place is a property of the whole field, so
it comes from :data:`~aslap.sim.extreme.EXTREME_DRAWS` joint draws of φ
(:func:`~aslap.belief.extreme.sample_latent`), drawn from the stream
:func:`~aslap.sim.streams.extreme_rng` of the session's seed and step alone (apart from
the planner's and a rehearsal's streams, which it never touches), so every reader of
one committed step reports the same place, region and interval.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.belief.extreme import extreme_summary, sample_latent
from aslap.gis import units_of
from aslap.planning.goals import Goal, region_areas, region_names
from aslap.sim.extreme import CREDIBLE_MASS, EXTREME_DRAWS
from aslap.sim.streams import extreme_rng

Array = NDArray[np.float64]


class SessionGoal:
    """A session's goal on its belief as it is now (the last committed step, for a
    reader): φ̂'s normalised ``mean`` and ``var`` (n,) as mapped, p of a level set,
    the summary of an extreme (drawn once, on first use)."""

    def __init__(self, session):
        self.session = session
        self.goal: Goal = session.goal
        self.world = session.model.world
        now = session.belief.mapped()
        self.mean, self.var = now.mean[0], now.var[0]
        self._extreme: dict | None = None

    @property
    def probability(self) -> Array:
        """A level set's p (n,): P(φ < VALUE) for ``below``, P(φ > VALUE) for ``above``."""
        return self.goal.probability(self.world, self.mean[None], self.var[None])[0]

    @property
    def extreme(self) -> dict | None:
        """An extreme's :func:`~aslap.belief.extreme.extreme_summary` (None for the
        other goals), about φ̂'s mean as mapped."""
        if not self.goal.is_extreme:
            return None
        if self._extreme is None:
            s = self.session
            rng = extreme_rng(s.seed, s.steps)
            draws = sample_latent(s.belief, 0, EXTREME_DRAWS, rng, white=False)
            self._extreme = extreme_summary(
                self.world, draws, self.goal.upper, CREDIBLE_MASS, mean=self.mean
            )
        return self._extreme

    def status(self) -> dict:
        """The goal as ``session status`` reports it (JSON-able): ``goal`` (its text),
        ``plan_for``, ``kind``, ``units`` (the latent's), ``water_m2``.

        A level set adds ``value`` (the latent's units), ``areas_m2`` ({``in``,
        ``out``, ``uncertain``}: p ≥ 0.95, p ≤ 0.05 and between, summing to
        ``water_m2``) and ``regions`` (what each is called, e.g. ``below 140``).

        An extreme adds ``extreme``: the estimate (the cell where φ̂'s mean is highest
        or lowest, as the metrics place it) as ``cell``, ``lat``, ``lon``, and φ̂'s
        ``mean`` and ``sd`` there; ``mode_cell``, ``mode_probability`` (the cell most
        draws put it in); the credible region's ``mass`` (0.9), ``region_cells``,
        ``region_mass`` and ``region_m2``; the extreme value's ``value_low``,
        ``value_median`` and ``value_high`` (its 5 %, 50 % and 95 % quantiles, the
        latent's units); ``draws``."""
        world, goal = self.world, self.goal
        dx, dy = world.grid.cell
        out = {
            "goal": goal.text,
            "plan_for": self.session.config.plan_for,
            "kind": goal.kind,
            "units": units_of(world.latent),
            "water_m2": float(world.grid.n_cells * dx * dy),
        }
        if goal.is_level:
            out |= {
                "value": goal.value,
                "areas_m2": region_areas(world, self.probability),
                "regions": region_names(goal),
            }
        elif goal.is_extreme:
            e = self.extreme
            cell = int(e["mean_cell"])
            lat, lon = self.session.model.cell_degrees([cell])
            sc = world.scalers[world.latent]
            out["extreme"] = {
                "cell": cell,
                "lat": float(lat[0]),
                "lon": float(lon[0]),
                "mean": float(sc.inverse(self.mean[cell])),
                "sd": float(np.sqrt(sc.inverse_variance(self.var[cell]))),
                "mode_cell": int(e["mode_cell"]),
                "mode_probability": e["mode_probability"],
                "mass": e["mass"],
                "region_cells": len(e["region"]),
                "region_mass": e["region_mass"],
                "region_m2": e["region_area_m2"],
                "value_low": e["value_low"],
                "value_median": e["value_median"],
                "value_high": e["value_high"],
                "draws": e["draws"],
            }
        return out


def _m2(area: float) -> str:
    """An area in m², thousands apart (``12 300 m²``)."""
    return f"{area:,.0f}".replace(",", " ") + " m²"


def goal_line(g: dict) -> str | None:
    """The goal's line of ``session step``, ``status`` and ``fly`` from
    :meth:`SessionGoal.status` (None for the map): a level set's areas confidently in,
    out and uncertain, or where an extreme is."""
    planned = "" if g["plan_for"] == "goal" else " (planned for the map)"
    if "areas_m2" in g:
        a, names, unit = g["areas_m2"], g["regions"], g["units"]
        return (
            f"goal {g['goal']}{planned}: {names['in']} {unit}: {_m2(a['in'])} confident, "
            f"{names['out']} {unit}: {_m2(a['out'])} confident, uncertain: "
            f"{_m2(a['uncertain'])} (of {_m2(g['water_m2'])} of water)"
        )
    if "extreme" in g:
        e, unit = g["extreme"], g["units"]
        return (
            f"goal {g['goal']}{planned}: estimated at {e['lat']:.7f}, {e['lon']:.7f} (cell "
            f"{e['cell']}); {100 * e['mass']:.0f} % credible region {_m2(e['region_m2'])}; "
            f"the {g['kind']} {e['value_low']:.4g} to {e['value_high']:.4g} {unit} "
            f"({100 * e['mass']:.0f} % interval)"
        )
    return None
