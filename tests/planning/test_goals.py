"""Goals' scores against independent computations: Owen's T closed form, a Monte Carlo
of the readings' effect on a level set, the joint falls of readings conditioned for
real, the exact argmax of the expected fall over a robot's candidates, and the
coordination's chain rule."""

import dataclasses

import numpy as np
import pytest
from scipy.special import ndtr, owens_t

from aslap.config import MissionConfig
from aslap.errors import InputError
from aslap.planning.gain import SiteSet, latent_slopes
from aslap.planning.goals import (
    Goal,
    GoalScore,
    goal_score,
    misclassification_fall,
    region_areas,
    region_cells,
)
from aslap.planning.infogain import InfoGainPlanner
from aslap.planning.planners import MyopicPlanner
from aslap.planning.registry import make_planner
from aslap.world.metrics import extreme_metrics, level_set_metrics, reliability_counts
from tests.planning.test_gain import conditioned


def exact_fall(h, share):
    """Φ(−h) − 2 T(h, σ'/√Δ), the closed form of the module notes (ψ > 0)."""
    psi = np.arcsin(np.sqrt(share))
    return ndtr(-h) - 2.0 * owens_t(h, 1.0 / np.tan(psi))


def test_the_table_matches_owens_t_closed_form():
    rng = np.random.default_rng(0)
    h = rng.uniform(0.0, 7.0, 50_000)
    share = rng.uniform(1e-6, 1.0 - 1e-9, 50_000) ** 2
    np.testing.assert_allclose(misclassification_fall(h, share), exact_fall(h, share), atol=1e-5)


def test_the_fall_at_its_ends():
    """Nothing read: no fall; everything read: the whole misclassification Φ(−h); at
    the threshold ψ/π."""
    h = np.array([0.0, 0.5, 1.0, 2.5])
    np.testing.assert_array_equal(misclassification_fall(h, np.zeros(4)), 0.0)
    np.testing.assert_allclose(misclassification_fall(h, np.ones(4)), ndtr(-h), atol=1e-5)
    share = np.array([0.01, 0.2, 0.5, 0.9])
    np.testing.assert_allclose(
        misclassification_fall(np.zeros(4), share), np.arcsin(np.sqrt(share)) / np.pi, atol=1e-9
    )


@pytest.mark.parametrize("mu,var,delta,tau", [(0.3, 0.5, 0.2, 0.6), (0.0, 1.0, 0.7, -0.2)])
def test_the_fall_is_what_readings_do_to_a_level_set_by_monte_carlo(mu, var, delta, tau):
    """Readings that lower the variance by Δ move the mean by N(0, Δ) and leave σ'² =
    σ² − Δ: the expected misclassification after them, by simulation, is Φ(−h) less
    the fall."""
    rng = np.random.default_rng(1)
    after_mean = mu + np.sqrt(delta) * rng.standard_normal(2_000_000)
    after = np.mean(ndtr(-np.abs(tau - after_mean) / np.sqrt(var - delta)))
    h = abs(tau - mu) / np.sqrt(var)
    fall = misclassification_fall(np.array(h), np.array(delta / var))
    assert ndtr(-h) - after == pytest.approx(float(fall), abs=5e-4)


def test_goal_text_is_canonical_and_bad_goals_are_refused():
    assert MissionConfig(goal=" Below : 140 ").goal == "below:140.0"
    assert MissionConfig(goal="MAX").goal == "max"
    for bad, words in [
        ("below", "needs a value"),
        ("below:", "needs a value"),
        ("above:abc", "finite number"),
        ("below:inf", "finite number"),
        ("deepest", "unknown goal"),
        ("max:3", "takes no value"),
    ]:
        with pytest.raises(InputError, match=words):
            MissionConfig(goal=bad)
    with pytest.raises(InputError, match="plan-for"):
        MissionConfig(plan_for="goals")


def test_a_value_outside_the_survey_is_refused(synthetic_world):
    s = synthetic_world.scalers[synthetic_world.latent]
    Goal("below", (s.low + s.high) / 2).check(synthetic_world)  # inside: fine
    with pytest.raises(InputError, match="empty"):
        Goal("below", s.low - 1.0).check(synthetic_world)
    with pytest.raises(InputError, match="the whole lake"):
        Goal("below", s.high + 1.0).check(synthetic_world)
    with pytest.raises(InputError, match="the whole lake"):
        Goal("above", s.low).check(synthetic_world)


def median_goal(world) -> Goal:
    s = world.scalers[world.latent]
    return Goal("below", float(s.inverse(np.median(world.latent_truth))))


def test_variance_falls_sum_to_the_gains(state):
    """A reading's falls cell by cell add up to its map gain Σ_x D ΔV."""
    world, team, belief, pos = state
    D = latent_slopes(belief)
    kinds = np.repeat(np.repeat(team.sensors, 3)[None, :], 2, axis=0)
    cells = np.random.default_rng(5).integers(0, world.grid.n_cells, size=kinds.shape)
    sites = SiteSet(belief, kinds, cells)
    np.testing.assert_allclose(sites.variance_falls(D).sum(axis=-1), sites.gains(D), rtol=1e-10)


def test_subset_falls_are_the_really_conditioned_ones_and_bounded(state):
    """The joint fall of a pair of readings at every cell (the lookahead's closed form)
    against a belief conditioned on both for real; and no pair falls more than
    joint_fall's bound anywhere."""
    world, team, belief, pos = state
    D = latent_slopes(belief)
    kinds = np.repeat(np.repeat(team.sensors, 3)[None, :], 2, axis=0)
    cells = np.random.default_rng(6).integers(0, world.grid.n_cells, size=kinds.shape)
    sites = SiteSet(belief, kinds, cells)
    k = kinds.shape[1]
    block = np.broadcast_to(np.arange(k), (2, k))
    subsets = np.array([[0, 3], [1, 4], [0, 5], [2, 4]])
    seen = []
    totals = sites.subset_scores(D, block, subsets, lambda f: seen.append(f) or f.sum(-1))
    falls = np.concatenate(seen, axis=2)[:, 0]  # (B, P, n), subsets in canonical order
    order = np.unique(np.sort(subsets, axis=1), axis=0).tolist()
    bound = sites.joint_fall(D)
    for pair in subsets.tolist():
        p = order.index(sorted(pair))
        after = conditioned(belief, kinds[:, pair], cells[:, pair])
        drop = (D * (belief.zvar() - after.zvar())).sum(axis=1)  # (B, n)
        np.testing.assert_allclose(falls[:, p], drop, rtol=1e-7, atol=1e-13)
        assert (falls[:, p] <= bound + 1e-12).all()
    np.testing.assert_allclose(
        totals, falls.sum(-1)[:, [order.index(sorted(q)) for q in subsets.tolist()]]
    )


def test_restricting_the_cells_changes_no_score(state):
    """The pruned sums (over the cells the readings can move) equal the sums over every
    cell."""
    world, team, belief, pos = state
    D = latent_slopes(belief)
    kinds = np.repeat(team.sensors[None, :], 2, axis=0)
    sites = SiteSet(belief, kinds, pos)
    s = world.scalers[world.latent]
    goal = Goal("below", float(s.inverse(np.quantile(world.latent_truth, 0.1))))
    whole = goal_score(goal, belief).total(sites.variance_falls(D))
    pruned = goal_score(goal, belief)
    pruned.restrict(sites.joint_fall(D))
    assert pruned.cols.shape[1] < world.grid.n_cells  # it did prune something
    np.testing.assert_allclose(
        pruned.total(sites.variance_falls(D, pruned.cols)), whole, rtol=1e-12, atol=1e-15
    )


def test_commit_is_the_chain_rule():
    """After committing Δ₁, Δ₂ gains fall(Δ₁ + Δ₂) − fall(Δ₁)."""
    rng = np.random.default_rng(8)
    mean, var = rng.normal(0.5, 0.2, (2, 30)), rng.uniform(0.01, 0.05, (2, 30))
    goal = Goal("max")
    score = GoalScore(goal, None, mean, var)
    d1, d2 = var * rng.uniform(0, 0.4, var.shape), var * rng.uniform(0, 0.4, var.shape)
    h = np.abs(mean.max(axis=1, keepdims=True) - mean) / np.sqrt(var)
    score.commit(d1)
    expect = (misclassification_fall(h, (d1 + d2) / var) - misclassification_fall(h, d1 / var)).sum(
        1
    )
    np.testing.assert_allclose(score.total(d2), expect, rtol=1e-12)


def test_the_info_gain_planner_takes_the_exact_argmax_of_the_expected_fall(state):
    """One robot moving: its move is the neighbour whose reading's expected fall of the
    misclassified mass, computed here from Owen's T at every cell, is largest."""
    world, team, belief, pos = state
    goal = median_goal(world)
    planner = InfoGainPlanner(goal=goal)
    robots = np.array([0])
    scores = planner.scores(belief, team, pos, world.grid, robots)[:, 0]  # (B, 8)
    D = latent_slopes(belief)
    now = belief.mapped()
    tau = goal.thresholds(world, now.mean)[:, None]
    h = np.abs(tau - now.mean) / np.sqrt(now.var)
    cand = world.grid.neighbours[pos[:, 0]]
    tolerance = 1e-5 * world.grid.n_cells  # the table's error, summed over the lake
    moved = planner.plan(belief, team, pos, world.grid, [np.random.default_rng(0)] * 2, robots)
    for b in range(2):
        exact = np.full(8, -np.inf)
        for m, c in enumerate(cand[b]):
            if c < 0:
                continue
            sites = SiteSet(belief, team.sensors[robots][None].repeat(2, 0), np.full((2, 1), c))
            share = np.clip(sites.variance_falls(D)[b, 0] / now.var[b], 1e-300, 1.0)
            exact[m] = exact_fall(h[b], share).sum()
        ok = np.isfinite(exact)
        np.testing.assert_allclose(scores[b][ok], exact[ok], atol=tolerance)
        top2 = np.sort(exact[ok])[-2:]
        if top2[1] - top2[0] > 2 * tolerance:  # a clear best: the planner takes it
            assert moved[b, 0] == cand[b][int(np.argmax(exact))]


def test_the_goal_reaches_every_planner_and_plan_for_map_keeps_the_maps():
    for name in ("paper", "info-gain", "lookahead"):
        cfg = MissionConfig(planner=name, goal="max")
        assert make_planner(cfg).goal == Goal("max")
        assert make_planner(dataclasses.replace(cfg, plan_for="map")).goal == Goal("map")


def test_plan_for_map_moves_as_the_map_goal_and_scores_the_goals_metrics(synthetic_world):
    """--plan-for map: the map planner's paths and MSE, bit for bit, and the goal's
    metrics besides (which the map goal does not keep)."""
    from aslap.sim.mission import run_mission

    world = synthetic_world
    goal = median_goal(world).text
    starts = np.array([3, 40])
    run = [
        run_mission(
            world,
            MissionConfig(horizon=8, goal=g, plan_for=p),
            starts,
            np.random.default_rng(4),
            np.random.default_rng(5),
        )
        for g, p in (("map", "goal"), (goal, "map"), (goal, "goal"))
    ]
    np.testing.assert_array_equal(run[0].paths, run[1].paths)
    np.testing.assert_array_equal(run[0].mse, run[1].mse)
    assert run[0].goal == {} and set(run[1].goal) == {
        "misclassified_share",
        "uncertain_share",
        "brier",
    }
    assert not np.array_equal(run[1].paths, run[2].paths)  # the goal's planner moves otherwise


def test_the_paper_planner_scores_a_goal_by_the_straddle_rule(state):
    world, team, belief, pos = state
    goal = median_goal(world)
    planner = MyopicPlanner(None, goal)
    now = belief.mapped()
    tau = goal.thresholds(world, now.mean)[:, None]
    straddle = 1.96 * np.sqrt(now.var) - np.abs(now.mean - tau)
    cand = world.grid.neighbours[pos[:, 0]]
    moved = planner.plan(
        belief, team, pos, world.grid, [np.random.default_rng(0)] * 2, np.array([0])
    )
    for b in range(2):
        s = np.where(cand[b] >= 0, straddle[b][np.maximum(cand[b], 0)], -np.inf)
        assert moved[b, 0] == cand[b][int(np.argmax(s))]


def test_level_set_metrics_in_closed_form():
    event = np.array([True, True, False, False])
    p = np.array([[0.9, 0.4, 0.6, 0.01], [1.0, 1.0, 0.0, 0.0]])
    wrong, unsure, brier = level_set_metrics(event, p)
    np.testing.assert_allclose(wrong, [0.5, 0.0])
    np.testing.assert_allclose(unsure, [0.75, 0.0])
    np.testing.assert_allclose(brier, [(0.01 + 0.36 + 0.36 + 0.0001) / 4, 0.0])
    table = reliability_counts(event, p[:1])[0]
    assert table[:, 0].sum() == 4 and table[9, 0] == 1 and table[0, 0] == 1
    assert table[4, 2] == 1 and table[6, 2] == 0  # p 0.4 is in the event, 0.6 is not


def test_extreme_metrics_in_closed_form():
    centres = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])
    truth = np.array([1.0, 5.0, 2.0])
    mean = np.array([[0.0, 1.0, 3.0], [5.0, 9.0, 1.0]])
    dist, regret = extreme_metrics(centres, truth, mean, upper=True)
    np.testing.assert_allclose(dist, [5.0, 0.0])
    np.testing.assert_allclose(regret, [3.0, 0.0])
    dist, regret = extreme_metrics(centres, truth, mean, upper=False)
    np.testing.assert_allclose(dist, [0.0, 10.0])
    np.testing.assert_allclose(regret, [0.0, 1.0])


def test_regions_split_the_lake(synthetic_world):
    p = np.linspace(0.0, 1.0, synthetic_world.grid.n_cells)
    cells = region_cells(p)
    assert sum(v.sum() for v in cells.values()) == len(p)
    assert cells["in"][-1] and cells["out"][0] and cells["uncertain"][len(p) // 2]
    areas = region_areas(synthetic_world, p)
    dx, dy = synthetic_world.grid.cell
    assert sum(areas.values()) == pytest.approx(len(p) * dx * dy)
    assert areas["in"] == pytest.approx(cells["in"].sum() * dx * dy)


@pytest.mark.parametrize("planner", ["paper", "info-gain", "lookahead"])
@pytest.mark.parametrize("goal", ["level", "max"])
def test_every_planner_keeps_its_budget_for_a_goal(synthetic_world, planner, goal):
    """With a distance budget every robot planning for a goal ends on its recovery cell
    within its budget, as for the map."""
    from aslap.sim.mission import run_mission

    world = synthetic_world
    text = median_goal(world).text if goal == "level" else goal
    cfg = MissionConfig(horizon=30, planner=planner, goal=text, budget=600.0)
    starts = np.array([10, 60])
    res = run_mission(world, cfg, starts, np.random.default_rng(1), np.random.default_rng(2))
    assert res.ended_home.all()
    assert (res.distance[-1] <= 600.0 + 1e-9).all()
    assert set(res.goal) and np.isfinite(np.stack(list(res.goal.values()))).all()
