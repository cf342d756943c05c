"""scripts/extreme_rule_check.py: its numbers on a tiny setting are well formed, its
pathwise conditioning is the exact posterior, its entropy bound and comparisons match
hand-worked cases, and bad input is one error line with exit 2."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from aslap.belief import Team, TeamBelief
from aslap.belief.extreme import field_covariance
from aslap.config import MissionConfig

SCRIPT = Path(__file__).parents[2] / "scripts" / "extreme_rule_check.py"


@pytest.fixture(scope="module")
def check():
    spec = importlib.util.spec_from_file_location("extreme_rule_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def test_a_tiny_check_is_well_formed(check, synthetic_world):
    """Two decision points: every rule scores the valid moves (finite) and only those,
    the summary's shares and agreements lie in [0, 1] and its ρ in [−1, 1], and the
    table has a line per comparison."""
    w = synthetic_world
    settings = check.Settings(trials=1, steps=(2, 4), draws=256, direct_draws=32)
    rows = check.run_check(w, settings)
    assert [(r["step"], r["robot"]) for r in rows] == [(2, 0), (4, 1)]
    for r in rows:
        assert r["valid"].shape == (8,) and r["valid"].any()
        for key in ("cheap", "bound_a", "bound_b", "direct_a", "direct_b"):
            assert np.isfinite(r[key][r["valid"]]).all(), key
            assert np.isnan(r[key][~r["valid"]]).all(), key
        assert all(v >= 0 for v in r["seconds"].values())
    summary = check.summarise(rows)
    assert len(summary) == 7
    for s in summary:
        assert 0 <= s["agree"] <= 1
        assert np.isnan(s["spearman"]) or -1 <= s["spearman"] <= 1
        assert np.isnan(s["share"]) or s["share"] <= 1 + 1e-12
    text = check.table(rows, settings, w)
    # 7 comparisons, 2 steps, 3 rules' seconds, 3 heads
    assert text.count("\n| ") == 7 + 2 + 3 + 3


def test_pathwise_draws_are_the_exact_posterior_after_a_reading(check, synthetic_world):
    """Without h_s a reading is one plain observation: the draws after candidate j reads
    y are centred on the posterior mean of a twin belief that observed y there (to
    rounding), with that twin's covariance (within 5 standard errors)."""
    w = synthetic_world
    cfg = MissionConfig(horizon=10, correlation=False)
    team = Team.of(w, 1)
    b = TeamBelief(w, team, cfg, 1)
    rng = np.random.default_rng(0)
    for t in range(4):
        cells = rng.integers(0, w.grid.n_cells, (1, 2))
        b.observe(np.array([0, 1]), cells, w.truth[cells[0], [0, 1]][None], first=t == 0)
    cand = np.array([30, 31, 50, 51])
    D = 5000
    draws = check.ReadingDraws(b, 1, cand, D, np.random.default_rng(2))
    j, iota = 2, 0.15
    after = draws.after(j, np.array([0.0, iota]))  # robot 1 carries sensor 1
    twin = TeamBelief(w, team, cfg, 1)
    twin.restore(*b.state())
    y = b.zmean()[0, 1, cand[j]] + iota
    twin.observe(np.array([1]), np.array([[cand[j]]]), np.array([[y]]))
    exact = draws.after(j, np.array([0.0, iota])) - draws.after(j, np.zeros(2))
    want_shift = twin.zmean()[0] - b.zmean()[0]
    np.testing.assert_allclose(exact.mean(axis=0), want_shift, atol=1e-12)
    for t in range(2):
        cov = field_covariance(twin.fields[t], 0)
        emp = np.cov(after[:, t].T)
        v = np.diag(cov)
        se = np.sqrt((np.outer(v, v) + cov**2) / D)
        assert (np.abs(emp - cov) < 5 * se + 1e-12).all()
        centred = (after[:, t] - twin.zmean()[0, t]).mean(axis=0)
        assert (np.abs(centred) < 5 * np.sqrt(v / D) + 1e-12).all()
    np.testing.assert_array_equal(after[:, 0], draws.now[:, 0])  # field 0 not read


def test_entropy_bound_by_hand(check):
    """The argmax in one of two cells, equally often; the site's value a or −a with it
    exactly; noise R. Then W = R and Σ_r = a² + R: the bound is ½ log((a² + R)/R). Site
    values that ignore the argmax bound nothing, once the chance differences between
    the cells' means are taken off."""
    a, R, D = 0.3, 0.05, 1000
    where = np.repeat([4, 9], D // 2)
    site = np.where(where == 4, a, -a)[:, None, None]
    draws = SimpleNamespace(site=site, active=np.ones((1, 1), bool), var=np.full((1, 1), a * a + R))
    got = check.bound_falls(draws, np.array([True]), where)
    assert got[0] == pytest.approx(0.5 * np.log((a * a + R) / R), rel=1e-12)

    # Site values that ignore where the argmax is, over 100 cells: no information. The
    # cells' means differ by chance by (K − 1)/D of the variance, ½·0.099·0.64 ≈ 0.03
    # nats uncorrected; corrected, the noise is about √(2(K − 1))/D·0.64/2 ≈ 0.005.
    rng = np.random.default_rng(0)
    draws.site = rng.standard_normal((D, 1, 1)) * a
    where = np.arange(D) % 100
    got = check.bound_falls(draws, np.array([True]), where)
    assert abs(got[0]) < 0.015


def test_compare_by_hand(check):
    """Scores 1, 2, 3, NaN against falls .1, .3, .2, .5: the best move is the third
    (fall .2, not the best .3 among the moves both score); ρ = 0.5; share 2/3."""
    agree, rho, share, got, best = check.compare(
        np.array([1.0, 2.0, 3.0, np.nan]), np.array([0.1, 0.3, 0.2, 0.5])
    )
    assert not agree
    assert rho == pytest.approx(0.5)
    assert share == pytest.approx(2 / 3)
    assert (got, best) == (pytest.approx(0.2), pytest.approx(0.3))


@pytest.mark.parametrize(
    "args", [["--trials", "0"], ["--steps", "5,x"], ["--draws", "3"], ["--direct-draws", "-1"]]
)
def test_bad_settings_are_one_error_line(check, args, capsys):
    assert check.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.strip().count("\n") == 0


def test_a_bad_option_is_one_error_line_from_the_command(tmp_path):
    got = subprocess.run(
        [sys.executable, str(SCRIPT), "--trials", "many"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert got.returncode == 2
    assert got.stderr.startswith("error: ") and got.stderr.strip().count("\n") == 0
    assert "Traceback" not in got.stderr
