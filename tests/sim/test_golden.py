"""Results unchanged: missions of every planner and option against the curves in
tests/sim/golden.json, to 1e-12.

The file was last written for issue 25's tie rule (ties are ties, a one-time change of
results; run this module as a script, ``python tests/sim/test_golden.py --write``, to
write it again: only for a change that is meant to change results, said in its commit).
Each case is two missions in one lock-step batch on the small synthetic world of the
field tests, and, where the survey is at hand, three sensors on Lac Hertel.

**The same arithmetic.** The curves were written where numpy dispatched its AVX2 kernels
(``X86_V3``). On a processor with AVX-512 numpy picks other kernels for its sums, which
round differently in the last bit; through the kernels' fits that moves the curves by up
to 6e-9 (measured on an AMD EPYC with AVX-512), beyond 1e-12. So the cases are computed
in a child process whose numpy is held to the AVX2 kernels (``NPY_DISABLE_CPU_FEATURES``,
read when numpy loads), one BLAS thread: the arithmetic the file was written with, on any
x86-64 processor with AVX2. Since ties are ties the decisions no longer follow that
rounding (before, the paper planner's first move did): with the processor's own kernels
every path is the file's, cell for cell (checked too).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.mission import run_missions
from aslap.world.scenario import build_world

GOLDEN = Path(__file__).with_name("golden.json")
#: numpy's dispatch targets above AVX2, disabled in the child that computes the cases.
ABOVE_AVX2 = "X86_V4 AVX512_ICL AVX512_SPR"
REPO = Path(__file__).resolve().parents[2]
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


def compute(lac_hertel: str | None, avx2: bool = True) -> dict:
    """Every case's curves, computed in a child process held to the AVX2 kernels (see
    the module notes; ``avx2=False``: the processor's own); the Lac Hertel cases where
    ``lac_hertel`` names the survey."""
    env = {**os.environ}
    if avx2:
        env["NPY_DISABLE_CPU_FEATURES"] = ABOVE_AVX2
    else:
        env.pop("NPY_DISABLE_CPU_FEATURES", None)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    args = [sys.executable, str(Path(__file__)), "--compute"]
    if lac_hertel is not None:
        args.append(lac_hertel)
    out = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    doc = json.loads(out.stdout)
    if "X86_V3" not in doc.pop("dispatch"):
        pytest.skip("numpy cannot dispatch the AVX2 kernels the curves were written with")
    return doc


@pytest.fixture(scope="module")
def computed(request) -> dict:
    """All cases at once (one child, one world each)."""
    try:
        csv = str(request.getfixturevalue("lac_hertel_csv"))
    except pytest.skip.Exception:
        csv = None
    return compute(csv)


@pytest.fixture(scope="module")
def native(request) -> dict:
    """The synthetic cases with the processor's own kernels."""
    return compute(None, avx2=False)


def check(got: dict, want: dict) -> None:
    assert got["paths"] == want["paths"]  # the same decisions, cell for cell
    for k in ("mse", "coverage95", "z2"):
        np.testing.assert_allclose(got[k], want[k], rtol=0, atol=1e-12, err_msg=k)


@pytest.mark.parametrize("name", list(CASES))
def test_results_are_as_before(name, computed, golden):
    check(computed[name], golden[name])


@pytest.mark.parametrize("name", list(LAC_HERTEL_CASES))
def test_three_sensor_results_are_as_before(name, lac_hertel_csv, computed, golden):
    check(computed[name], golden[name])


@pytest.mark.parametrize("name", list(CASES))
def test_the_decisions_do_not_follow_the_rounding(name, native, golden):
    """Ties are ties: with other kernels (other last bits) every decision is the same."""
    assert native[name]["paths"] == golden[name]["paths"]
    for k in ("mse", "coverage95", "z2"):
        np.testing.assert_allclose(native[name][k], golden[name][k], rtol=0, atol=1e-7)


def test_the_check_sees_a_changed_result(computed, golden):
    # A difference of 1e-9 in one step's MSE is caught (the check can fail).
    bad = json.loads(json.dumps(golden["paper"]))
    bad["mse"][0][5] += 1e-9
    with pytest.raises(AssertionError):
        check(computed["paper"], bad)


def _cases(lac_hertel: str | None) -> dict:
    """Every case's curves in this process (the child's work)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    doc = {"dispatch": [k for k in __cpu_dispatch__ if __cpu_features__.get(k)]}
    with threadpool_limits(1):  # as the file was written: the fits' sums in one order
        world = build_world(SMALL)
        for name, options in CASES.items():
            doc[name] = curves(world, options)
        if lac_hertel is not None:
            cfg = ScenarioConfig(data=lac_hertel, observables=("temp_c", "ph", "spcond_u"))
            lh = build_world(cfg)
            for name, options in LAC_HERTEL_CASES.items():
                doc[name] = curves(lh, options)
    return doc


if __name__ == "__main__" and "--compute" in sys.argv:
    rest = sys.argv[sys.argv.index("--compute") + 1 :]
    print(json.dumps(_cases(rest[0] if rest else None)))
elif __name__ == "__main__" and "--write" in sys.argv:
    # Write the file again (only for a change meant to change results), held to the
    # AVX2 kernels like the check: NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL
    # AVX512_SPR" python tests/sim/test_golden.py --write
    csv = os.environ.get(
        "ASLAP_LAC_HERTEL_CSV",
        str(REPO.parent / "shared/data/lac-hertel/water_quality_measurments.csv"),
    )
    doc = _cases(csv)
    doc.pop("dispatch")
    GOLDEN.write_text(json.dumps(doc, separators=(",", ":")) + "\n", encoding="utf-8")
