"""Results unchanged: missions of every planner and option against the curves the engine
gave before it was made faster (tests/sim/golden.json), to 1e-12.

The file was written by the engine as it stood before the speed work of issue 18 (run
this module as a script, ``python tests/sim/test_golden.py --write``, to write it
again: only for a change that is meant to change results, said in its commit). Each case
is two missions in one lock-step batch on the small synthetic world of the field tests,
and, where the survey is at hand, three sensors on Lac Hertel.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.mission import run_missions
from aslap.world.scenario import build_world

GOLDEN = Path(__file__).with_name("golden.json")
SMALL = ScenarioConfig(data="synthetic", seed=3, grid=(14, 16))
T = 25
CASES: dict[str, dict] = {
    "paper": {"planner": "paper"},
    "paper-independent": {"planner": "paper", "correlation": False},
    "paper-epistemic-sequential": {
        "planner": "paper",
        "objective": "epistemic",
        "team_update": "sequential",
    },
    "paper-monte-carlo": {"planner": "paper", "propagation": "monte-carlo"},
    "info-gain": {"planner": "info-gain"},
    "info-gain-independent": {"planner": "info-gain", "correlation": False},
    "lookahead": {"planner": "lookahead"},
    "lookahead-independent": {"planner": "lookahead", "correlation": False},
    "lookahead-visit": {"planner": "lookahead", "pseudo_errors": "visit"},
    "lookahead-depth3": {"planner": "lookahead", "lookahead_depth": 3},
    "lookahead-2-robots-per-sensor": {"planner": "lookahead", "robots_per_sensor": 2},
    "info-gain-3-robots-per-sensor": {"planner": "info-gain", "robots_per_sensor": 3},
}
LAC_HERTEL_CASES = {
    "lh-3-sensors-lookahead": {"planner": "lookahead"},
    "lh-3-sensors-paper": {"planner": "paper"},
}


def curves(world, options: dict) -> dict[str, list]:
    """Two missions of ``options`` in one batch: each step's MSE, coverage and z², and
    the team's paths."""
    cfg = MissionConfig(horizon=T, **options)
    N = world.n_sensors * cfg.robots_per_sensor
    starts = np.random.default_rng([41, N]).integers(0, world.grid.n_cells, size=(2, N))
    rngs = [np.random.default_rng([7, b]) for b in range(2)]
    plans = [np.random.default_rng([8, b]) for b in range(2)]
    # One BLAS thread, as every experiment runs (sums in another order round otherwise,
    # and the paper planner's near-ties at step 1 follow the rounding).
    with threadpool_limits(1):
        out = run_missions(world, cfg, starts, rngs, plans)
    return {k: [getattr(r, k).tolist() for r in out] for k in ("mse", "coverage95", "z2", "paths")}


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def small_world():
    with threadpool_limits(1):  # as the file was written: the fits' sums in one order
        return build_world(SMALL)


@pytest.fixture(scope="module")
def three_sensors(lac_hertel_csv):
    cfg = ScenarioConfig(data=str(lac_hertel_csv), observables=("temp_c", "ph", "spcond_u"))
    with threadpool_limits(1):
        return build_world(cfg)


def check(got: dict, want: dict) -> None:
    assert got["paths"] == want["paths"]  # the same decisions, cell for cell
    for k in ("mse", "coverage95", "z2"):
        np.testing.assert_allclose(got[k], want[k], rtol=0, atol=1e-12, err_msg=k)


@pytest.mark.parametrize("name", list(CASES))
def test_results_are_as_before(name, small_world, golden):
    check(curves(small_world, CASES[name]), golden[name])


@pytest.mark.parametrize("name", list(LAC_HERTEL_CASES))
def test_three_sensor_results_are_as_before(name, three_sensors, golden):
    check(curves(three_sensors, LAC_HERTEL_CASES[name]), golden[name])


def test_the_check_sees_a_changed_result(small_world, golden):
    # A difference of 1e-9 in one step's MSE is caught (the check can fail).
    bad = json.loads(json.dumps(golden["paper"]))
    bad["mse"][0][5] += 1e-9
    with pytest.raises(AssertionError):
        check(curves(small_world, CASES["paper"]), bad)


def _write() -> None:
    doc = {}
    with threadpool_limits(1):
        world = build_world(SMALL)
        for name, options in CASES.items():
            doc[name] = curves(world, options)
        csv = os.environ.get(
            "ASLAP_LAC_HERTEL_CSV",
            Path(__file__).resolve().parents[3]
            / "shared/data/lac-hertel/water_quality_measurments.csv",
        )
        lh = build_world(ScenarioConfig(data=str(csv), observables=("temp_c", "ph", "spcond_u")))
        for name, options in LAC_HERTEL_CASES.items():
            doc[name] = curves(lh, options)
    GOLDEN.write_text(json.dumps(doc, separators=(",", ":")) + "\n", encoding="utf-8")


if __name__ == "__main__" and "--write" in sys.argv:
    _write()
