"""Goals: what the team samples for (``--goal``), and the expected fall of a goal's
uncertainty that readings bring, the score every planner maximises for it.

* ``map``: φ̂ everywhere equally (the paper's; the planners' own scores).
* ``below:VALUE`` / ``above:VALUE``: a level set. With φ̂(x) ~ N(μ, σ²) under the
  belief, p(x) = P(φ(x) < τ) (or > τ) and the misclassified mass is Σ_x min(p, 1 − p)
  (Bryan et al., NIPS 2005; Gotovos et al., IJCAI 2013).
* ``max`` / ``min``: where the latent is highest or lowest. The documented cheaper rule
  in place of the argmax distribution's entropy (docs/decisions.md, "Goals"): the level
  set at the current extreme of the mean, τ = max_x μ(x) (or min), whose uncertain cells
  are exactly those that could still beat the current best, as TruVaR treats
  optimisation as level sets (Bogunovic et al., NIPS 2016).

The expected fall, in closed form. Readings that lower φ̂'s variance at x by Δ move its
mean by μ' − μ ~ N(0, Δ) and leave σ'² = σ² − Δ, so (φ, μ') are jointly Gaussian with
correlation ρ = √(Δ/σ²). The expected misclassification after them is
P(φ < τ, μ' > τ) + P(φ > τ, μ' < τ) = Φ(a) + Φ(a/ρ) − 2 Φ₂(a, a/ρ; ρ), a = (τ − μ)/σ,
which Owen's T reduces to 2 T(|a|, σ'/√Δ). Its fall from Φ(−|a|) is

    fall(h, ψ) = (1/π) ∫₀^ψ exp(−h² / (2 sin² w)) dw,   h = |a|,  ψ = arcsin(√(Δ/σ²)),

from ψ/π at the threshold to nothing far from it. :func:`misclassification_fall`
interpolates it in a table (a third of the cost of scipy's exact Owen's T for the 8^K
paths of every robot at every cell: ``benchmarks/bench_goals.py --only-lookups``); a
test checks it against ``owens_t``.

Written by hand: no library scores a fantasised reading's effect on a level set of a
field seen through g.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from aslap.config import LEVEL_GOALS, MissionConfig, goal_text, parse_goal
from aslap.errors import InputError
from aslap.world.metrics import CONFIDENT
from aslap.world.scenario import World

if TYPE_CHECKING:
    from aslap.belief.team import TeamBelief
    from aslap.planning.gain import SiteSet

Array = NDArray[np.float64]

#: Where h/ψ ≥ Q_MAX the fall is below exp(−Q_MAX²/2) ≈ 1e-14 of ψ/π: nothing.
Q_MAX = 8.0
_Q_STEPS, _PSI_STEPS = 1024, 256


@cache
def _fall_table() -> Array:
    """K(q, ψ) = π fall(qψ, ψ)/ψ = ∫₀¹ exp(−q²ψ² / (2 sin²(ψt))) dt on q = 0..Q_MAX
    (``_Q_STEPS`` + 1 nodes; the last set to 0) by ψ = 0..π/2 (``_PSI_STEPS`` + 1), by
    Gauss–Legendre on 64 nodes: smooth in both (the substitution takes the essential
    singularity of fall at h = ψ = 0 out of the interpolation), so bilinear
    interpolation is good to ~6e-6 absolute (tests/planning/test_goals.py). Kept as
    each square's bilinear coefficients (a, b, c, d), K = a + b u + c v + d u v, so a
    lookup gathers one row."""
    q = np.linspace(0.0, Q_MAX, _Q_STEPS + 1)[:, None, None]
    psi = np.linspace(0.0, np.pi / 2, _PSI_STEPS + 1)[None, :, None]
    t, w = np.polynomial.legendre.leggauss(64)
    t, w = (t + 1.0) / 2.0, w / 2.0
    s = np.where(psi > 0, np.sin(psi * t) / np.where(psi > 0, psi, 1.0), t)  # sin(ψt)/ψ
    K = (np.exp(-(q * q) / (2.0 * s * s)) * w).sum(axis=-1)
    K[-1] = 0.0  # exp(−Q_MAX²/2) of ψ/π: nothing, exactly
    f00, f01, f10, f11 = K[:-1, :-1], K[:-1, 1:], K[1:, :-1], K[1:, 1:]
    coef = np.stack([f00, f10 - f00, f01 - f00, f11 - f10 - f01 + f00], axis=-1)
    return np.ascontiguousarray(coef.reshape(-1, 4))


def misclassification_fall(h: Array, share: Array) -> Array:
    """The expected fall of a cell's misclassification Φ(−h) when readings remove the
    ``share`` Δ/σ² (0..1) of φ̂'s variance there, h = |τ − μ|/σ ≥ 0 (same shapes, or
    broadcasting): (ψ/π) K(h/ψ, ψ), ψ = arcsin √share, K bilinear in its table. (In
    place where it can: the planners call it on every path at every cell.)"""
    table = _fall_table()
    shape = np.broadcast_shapes(np.shape(h), np.shape(share))
    h = np.atleast_1d(np.asarray(h, dtype=np.float64))
    psi = np.atleast_1d(np.clip(np.asarray(share, dtype=np.float64), 0.0, 1.0))
    np.sqrt(psi, out=psi)
    np.arcsin(psi, out=psi)
    # h/ψ, with 0/0 = 0 at the threshold and anything beyond Q_MAX clamped to its row of 0.
    x = np.divide(h, np.maximum(psi, 1e-300))
    np.minimum(x, Q_MAX, out=x)
    x *= _Q_STEPS / Q_MAX
    y = psi * (_PSI_STEPS / (np.pi / 2))
    i = np.minimum(x.astype(np.int64), _Q_STEPS - 1)
    j = np.minimum(y.astype(np.int64), _PSI_STEPS - 1)
    x -= i  # u
    y -= j  # v
    i *= _PSI_STEPS
    i += j
    c = table.take(i, axis=0)  # (…, 4)
    out = c[..., 3] * y
    out += c[..., 1]
    out *= x
    out += c[..., 0]
    out += y * c[..., 2]
    out *= psi
    out *= 1.0 / np.pi
    return out.reshape(shape)


@dataclass(frozen=True)
class Goal:
    """A goal, its VALUE in the latent's own units (level sets only).

    Attributes
    ----------
    kind : str
        ``map``, ``below``, ``above``, ``max`` or ``min``.
    value : float or None
    """

    kind: str = "map"
    value: float | None = None

    @classmethod
    def parse(cls, text: str) -> Goal:
        """A goal from its text (``below:140``, ``max`` …; an InputError if bad)."""
        return cls(*parse_goal(text))

    @classmethod
    def of(cls, config: MissionConfig) -> Goal:
        """The goal a mission scores (its metrics)."""
        return cls.parse(config.goal)

    @classmethod
    def planned(cls, config: MissionConfig) -> Goal:
        """The goal a mission's planner scores moves for (``map`` with plan_for map)."""
        return cls.parse(config.planning_goal)

    @property
    def text(self) -> str:
        return goal_text(self.kind, self.value)

    @property
    def is_map(self) -> bool:
        return self.kind == "map"

    @property
    def is_level(self) -> bool:
        return self.kind in LEVEL_GOALS

    @property
    def is_extreme(self) -> bool:
        return self.kind in ("max", "min")

    @property
    def upper(self) -> bool:
        """Whether the goal's event is φ above τ (``above``, ``max``)."""
        return self.kind in ("above", "max")

    @property
    def event(self) -> str:
        """The event p is the probability of, as in file names: ``below`` or ``above``."""
        return "above" if self.upper else "below"

    def check(self, world: World) -> None:
        """Refuse a level set's VALUE outside the survey's range of the latent (the set
        would be empty or the whole lake), with a one-line message."""
        if not self.is_level:
            return
        s = world.scalers[world.latent]
        if not s.low < self.value < s.high:
            side = "below" if self.value <= s.low else "above"
            whole = (self.kind == "below") == (side == "above")
            raise InputError(
                f"--goal {self.text}: {self.value:g} is {side} the survey's range of "
                f"{world.latent} ({s.low:g} to {s.high:g}), so the level set would be "
                f"{'the whole lake' if whole else 'empty'}; give a value inside the range"
            )

    def level(self, world: World) -> float:
        """A level set's VALUE in the latent's normalised units."""
        return float(world.scalers[world.latent].transform(self.value))

    def thresholds(self, world: World, mean: Array) -> Array:
        """τ of every mission, normalised: (B,) for φ̂'s means ``mean`` (B, n). A level
        set's VALUE (:meth:`level`); an extreme's the current extreme of the mean."""
        if self.is_level:
            return np.full(len(mean), self.level(world))
        if self.kind == "max":
            return mean.max(axis=1)
        if self.kind == "min":
            return mean.min(axis=1)
        raise ValueError("the map goal has no threshold")

    def probability(self, world: World, mean: Array, var: Array) -> Array:
        """p at every cell (B, n): P(φ < τ) for ``below``/``min``, P(φ > τ) for
        ``above``/``max``, with φ ~ N(mean, var) and τ from :meth:`thresholds`."""
        tau = self.thresholds(world, mean)[:, None]
        z = (tau - mean) / np.sqrt(var)
        return ndtr(-z) if self.upper else ndtr(z)


class GoalScore:
    """A decision's goal scores for B missions: the expected fall of the misclassified
    mass Σ_x min(p, 1 − p) that readings lowering φ̂'s variance by Δ(x) would bring, on
    top of the fantasised readings committed before them (the robots that chose
    before, :meth:`commit`).

    The lake's sums run over ``cols`` (B, m), each mission's cells that any reading can
    still move (all of them until :meth:`restrict`); padding columns score nothing.

    Parameters
    ----------
    goal : Goal
        Not the map.
    world : World
    mean, var : ndarrays (B, n)
        φ̂ as mapped (:meth:`TeamBelief.mapped`).
    """

    def __init__(self, goal: Goal, world: World, mean: Array, var: Array):
        tau = goal.thresholds(world, mean)[:, None]
        self.h = np.abs(tau - mean) / np.sqrt(var)  # (B, n)
        self.var = var
        self.done = np.zeros_like(var)  # Δ of the readings committed, per cell
        self._base = np.zeros_like(var)  # their fall: none yet
        B, n = var.shape
        self.cols = np.broadcast_to(np.arange(n), (B, n))
        self._pad = np.zeros((B, n), dtype=bool)
        self._gather()

    def _gather(self) -> None:
        """The per-cell arrays at ``cols`` (padding: h = ∞, which falls by nothing)."""
        bi = np.arange(len(self.cols))[:, None]
        self._h = np.where(self._pad, np.inf, self.h[bi, self.cols])
        self._var = self.var[bi, self.cols]
        self._done = self.done[bi, self.cols]
        self._base_cols = self._base[bi, self.cols]

    def restrict(self, bound: Array, at_cols: bool = False) -> None:
        """Sum only over the cells whose fall can exceed nothing: h < Q_MAX ψ, with ψ
        from ``bound`` (B, n), the most the decision's readings can lower φ̂'s variance
        there (:meth:`~aslap.planning.gain.SiteSet.joint_fall`); ``at_cols``: ``bound``
        is (B, m) at the current ``cols``, of which the cells kept are a part."""
        cols = self.cols if at_cols else np.broadcast_to(np.arange(self.h.shape[1]), self.h.shape)
        bi = np.arange(len(cols))[:, None]
        share = (self.done[bi, cols] + bound) / self.var[bi, cols]
        psi = np.arcsin(np.sqrt(np.clip(share, 0.0, 1.0)))
        live = self.h[bi, cols] < Q_MAX * psi
        if at_cols:
            live &= ~self._pad
        m = int(live.sum(axis=1).max()) if live.size else 0
        order = np.argsort(~live, axis=1, kind="stable")[:, :m]  # live cells first
        self.cols = np.take_along_axis(cols, order, axis=1)
        self._pad = ~np.take_along_axis(live, order, axis=1)
        self._gather()

    def prune(self, sites: SiteSet, D: Array, zvar: Array) -> None:
        """Restrict the sums to the cells the readings of ``sites`` can move: first by
        Σ_t max(D_t, 0) v_t (no reading removes more than a field's variance), then by
        the readings' joint fall at the cells left (:meth:`SiteSet.joint_fall`)."""
        self.restrict((np.maximum(D, 0.0) * zvar).sum(axis=1))
        self.restrict(sites.joint_fall(D, self.cols), at_cols=True)

    def total(self, delta: Array) -> Array:
        """The fall summed over the lake for Δ (B, …, m) at ``cols``: (B, …)."""
        B, m = self.cols.shape
        shape = (B,) + (1,) * (delta.ndim - 2) + (m,)
        h, var, done, base = (
            a.reshape(shape) for a in (self._h, self._var, self._done, self._base_cols)
        )
        return (misclassification_fall(h, (done + delta) / var) - base).sum(axis=-1)

    def cells(self, delta: Array) -> Array:
        """The fall at each cell itself, for Δ (B, …, n) at every cell."""
        B, n = self.h.shape
        shape = (B,) + (1,) * (delta.ndim - 2) + (n,)
        h, var, done, base = (a.reshape(shape) for a in (self.h, self.var, self.done, self._base))
        return misclassification_fall(h, (done + delta) / var) - base

    def commit(self, delta: Array) -> None:
        """Add the variance falls Δ (B, n) of readings now taken as made."""
        self.done = self.done + delta
        self._base = misclassification_fall(self.h, self.done / self.var)
        self._gather()

    def straddle(self, cells: NDArray[np.int64]) -> Array:
        """The straddle score 1.96 σ − |μ − τ| (Bryan et al. 2005) at ``cells`` (B, …):
        the paper planner's pointwise score for a goal (it models no reading's effect
        elsewhere)."""
        B = len(cells)
        flat = cells.reshape(B, -1)
        bi = np.arange(B)[:, None]
        sd = np.sqrt(self.var[bi, flat])
        return (1.96 * sd - self.h[bi, flat] * sd).reshape(cells.shape)


def goal_score(
    goal: Goal | None, belief: TeamBelief, sites: SiteSet | None = None, D: Array | None = None
) -> GoalScore | None:
    """The decision's :class:`GoalScore` from φ̂ as mapped; None for the map goal (the
    planners then score as they always have, bit for bit). With the decision's readings
    ``sites`` and the latent slopes ``D``, its sums run only over the cells those
    readings can move (:meth:`GoalScore.prune`)."""
    if goal is None or goal.is_map:
        return None
    now = belief.mapped()
    score = GoalScore(goal, belief.world, now.mean, now.var)
    if sites is not None:
        score.prune(sites, D, belief.zvar())
    return score


#: The regions of a level set, by p (the probability of the goal's event at a cell):
#: ``in`` (p ≥ CONFIDENT), ``out`` (p ≤ 1 − CONFIDENT) and ``uncertain`` between.
REGIONS = ("in", "out", "uncertain")


def region_cells(p: Array) -> dict[str, NDArray[np.bool_]]:
    """Which cells of p (…, n) are confidently in the event's set, confidently out of
    it and uncertain (:data:`REGIONS`; CONFIDENT = 0.95)."""
    p = np.asarray(p, dtype=np.float64)
    inside, outside = p >= CONFIDENT, p <= 1.0 - CONFIDENT
    return {"in": inside, "out": outside, "uncertain": ~inside & ~outside}


def region_areas(world: World, p: Array) -> dict[str, float]:
    """Each region's area in m² for p (n,): its water cells times a cell's area."""
    dx, dy = world.grid.cell
    return {k: float(v.sum()) * dx * dy for k, v in region_cells(p).items()}


def region_names(goal: Goal) -> dict[str, str]:
    """What each region is called for a level set, as a water manager reads it: e.g.
    ``{"in": "below 140 mV"…}`` without units (``below 140``, ``above 140``,
    ``uncertain``)."""
    other = "above" if goal.event == "below" else "below"
    return {
        "in": f"{goal.event} {goal.value:g}",
        "out": f"{other} {goal.value:g}",
        "uncertain": "uncertain",
    }
