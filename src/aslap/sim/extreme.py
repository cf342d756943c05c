"""An extreme goal's summary of a recorded mission's final belief: the belief rebuilt
from the record, and joint draws of φ from it (:mod:`aslap.belief.extreme`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.belief.extreme import extreme_summary, sample_latent
from aslap.belief.team import Team, TeamBelief
from aslap.planning.goals import Goal
from aslap.sim.streams import extreme_rng

Array = NDArray[np.float64]

#: The argmax distribution's credible mass that an extreme's summary outlines.
CREDIBLE_MASS = 0.9

#: Joint draws of φ behind an extreme's summary (its argmax distribution to about
#: ±0.016 at a cell's probability 0.5).
EXTREME_DRAWS = 1000


def replayed_belief(world, config, result):
    """Mission ``result``'s belief at its end, rebuilt: a :class:`~aslap.belief.team.
    TeamBelief` of one mission (``config`` the mission's, its condition included) that
    takes the recorded readings as the mission loop gave them (Algorithm 1, line 3,
    then lines 9–13 step by step: the whole team at once, or one robot after another
    with ``team_update="sequential"``; with a budget, no reading from a robot whose
    mission had ended before the step). The fields are then the mission's own, which
    :func:`mission_extreme` checks against the recorded Ẑ; the rebuilt belief carries
    their joint covariances, which the result does not keep.

    None where the record cannot rebuild it: direct latent samples (their values are
    not kept) or online kernel refits (the fields' models changed part way)."""
    if result.latent_samples or result.refits:
        return None
    team = Team.of(world, config.robots_per_sensor)
    belief = TeamBelief(world, team, config, 1, [np.random.default_rng(0)])
    paths, readings = result.paths[:, None, :], result.readings[:, None, :]  # (T+1, 1, N)
    everyone = np.arange(team.n_robots, dtype=np.int64)
    belief.observe(everyone, paths[0], readings[0], first=True)  # line 3
    one = config.team_update == "sequential"
    groups = [everyone[r : r + 1] for r in everyone] if one else [everyone]
    for t in range(1, len(paths)):
        ended = None if result.ended is None else result.ended[t - 1]
        if ended is not None and ended.all():
            continue  # every robot home for good: the loop took nothing
        for group in groups:
            present = None if ended is None else ~ended[None, group]
            belief.observe(group, paths[t][:, group], readings[t][:, group], present=present)
    return belief


def mission_extreme(world, config, result, goal: Goal, seed: int = 0) -> dict:
    """An extreme goal's summary (:func:`~aslap.belief.extreme.extreme_summary`, mass
    :data:`CREDIBLE_MASS`) of one recorded mission's final belief, from
    :data:`EXTREME_DRAWS` draws of φ (stream :func:`~aslap.sim.streams.extreme_rng` of
    ``seed``) of the field without g's white noise (``white=False``: the lake's field,
    not one reading of it), about φ̂'s mean as mapped (the estimate the metrics
    score), with ``joint``: whether the draws were joint.

    Joint draws (:func:`~aslap.belief.extreme.sample_latent`) need the belief's
    covariances, which a result does not keep: they come from :func:`replayed_belief`
    where its fields match the recorded Ẑ (to 1e-8). Where they cannot (direct latent
    samples, refits), the draws are independent per cell from φ̂'s final mean and
    variance less g's white noise, ``joint`` False: that ignores the spatial
    correlation, so the argmax spreads over more cells and the extreme's value is biased
    (up for a max, down for a min) against the joint draws'."""
    h = result.history
    mean, var = h["mean"][-1], h["var"][-1]
    rng = extreme_rng(seed)
    belief = replayed_belief(world, config, result)
    joint = belief is not None and all(
        np.allclose(got, want, rtol=1e-8, atol=1e-10)
        for got, want in ((belief.zmean()[0], h["zmean"][-1]), (belief.zvar()[0], h["zvar"][-1]))
    )
    if joint:
        samples = sample_latent(belief, 0, EXTREME_DRAWS, rng, white=False)
    else:
        field = np.maximum(var - world.latent_map.noise, 0.0)  # the field's, as the joint's
        samples = mean + np.sqrt(field) * rng.standard_normal((EXTREME_DRAWS, len(mean)))
    summary = extreme_summary(world, samples, goal.upper, CREDIBLE_MASS, mean=mean)
    return summary | {"joint": bool(joint)}
