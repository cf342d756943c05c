"""The lattice-free tables (S > 3) refuse, before allocating, what would not fit: the
uniform-random S = 4 problem whose Tucker ranks blow up (over 10 GB before the guard)
runs under a 3 GiB address-space limit and ends with g without tables and a clear
message, not a MemoryError or an OOM kill."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from aslap.models.axis_tables import AxisTables
from aslap.models.separable import (
    MAX_BYTES,
    NODES,
    TUCKER_TOL,
    SeparableMoments,
    kept_table_bytes,
    mode_grams,
    table_bytes,
)

LIMIT = 3 * 2**30  # address space of the subprocess

GUARDED_BUILD = textwrap.dedent(
    """
    import json, resource, sys
    import numpy as np
    resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
    from types import SimpleNamespace
    from aslap.config import MissionConfig
    from aslap.errors import InputError
    from aslap.models.latent_map import LatentMap
    from aslap.sim.mission import check_supported

    rng = np.random.default_rng(0)
    Z, phi = rng.uniform(size=(300, 4)), rng.uniform(size=300)
    g = LatentMap(max_points=300).fit(Z, phi, np.random.default_rng(1))
    out = {{
        "tables": g.expectations_ is not None,
        "why": g.no_tables_,
        "length_scale": list(g.model_.kernel.length_scale),
        "mean": g.model_.mean,
        "weights": (g.model_.kernel.amplitude * g.alpha_).tolist(),
        "X": g.X_.tolist(), "low": g.low_.tolist(), "high": g.high_.tolist(),
    }}
    world = SimpleNamespace(latent_map=g)
    for name, cfg in {{
        "quadrature": MissionConfig(),
        "monte-carlo": MissionConfig(planner="paper", propagation="monte-carlo"),
    }}.items():
        try:
            check_supported(world, cfg)
            out[name] = None
        except InputError as err:
            out[name] = str(err)
    # The fallback's numbers: exact predictions through g (what Monte Carlo reads).
    z = rng.uniform(size=(5, 4))
    out["predict"] = [a.tolist() for a in g.predict(z)]
    out["z"] = z.tolist()
    json.dump(out, sys.stdout)
    """
)


@pytest.fixture(scope="module")
def guarded():
    run = subprocess.run(
        [sys.executable, "-c", GUARDED_BUILD.format(limit=LIMIT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout)


def ranks_of(out) -> tuple[int, ...]:
    """The Tucker ranks of that g, recomputed here from its mode Gram matrices."""
    X, w, ls = np.array(out["X"]), np.array(out["weights"]), np.array(out["length_scale"])
    axes = [np.linspace(lo, hi, NODES) for lo, hi in zip(out["low"], out["high"], strict=True)]
    bumps = [np.exp(-0.5 * ((a[:, None] - X[None, :, s]) / ls[s]) ** 2) for s, a in enumerate(axes)]
    grams, total = mode_grams(bumps, w)
    ranks = []
    for G in grams:
        ev = np.sort(np.linalg.eigvalsh(G))[::-1].clip(min=0.0)
        tail = np.cumsum(ev[::-1])[::-1]  # tail[r]: the energy beyond the first r
        ranks.append(int(np.argmax(tail <= TUCKER_TOL**2 * total / len(grams))))
    return tuple(ranks)


def test_uniform_random_four_inputs_fall_back_to_no_tables(guarded):
    assert not guarded["tables"]
    why = guarded["why"]
    ranks = ranks_of(guarded)
    assert f"Tucker ranks {', '.join(map(str, ranks))}" in why
    assert max(ranks) > 100  # the blow-up: hundreds of basis functions per field
    # The memory it names is the estimate for those ranks, far above the limit.
    low, high = np.array(guarded["low"]), np.array(guarded["high"])
    axis = AxisTables(
        [np.linspace(lo, hi, NODES) for lo, hi in zip(low, high, strict=True)], high - low
    )
    need = table_bytes(ranks, [NODES * int(k) for k in axis.n_sd])
    assert f"{need / 1e9:.1f} GB" in why and need > 5 * MAX_BYTES


def test_the_fallback_is_refused_for_quadrature_and_runs_monte_carlo(guarded):
    msg = guarded["quadrature"]
    assert msg.startswith("--propagation quadrature needs g's expectation tables")
    assert guarded["why"] in msg and "\n" not in msg and msg.endswith("monte-carlo")
    assert guarded["monte-carlo"] is None  # the paper's planner with Monte Carlo: allowed


def test_the_fallback_predicts_exactly(guarded):
    """Without tables g predicts by its GP formulas: the mean against c + k(z, X) w."""
    X, w = np.array(guarded["X"]), np.array(guarded["weights"])
    z, ls = np.array(guarded["z"]), np.array(guarded["length_scale"])
    bumps = np.exp(-0.5 * (((z[:, None, :] - X[None, :, :]) / ls) ** 2).sum(-1))  # (5, M)
    mean, var = (np.array(a) for a in guarded["predict"])
    np.testing.assert_allclose(mean, guarded["mean"] + bumps @ w, rtol=1e-10, atol=1e-12)
    assert (var > 0).all()


def test_kept_bytes_are_those_of_the_tables_built():
    """The estimate's kept part is exactly what a built model holds (tables and core)."""
    rng = np.random.default_rng(7)
    S, M = 4, 40
    X = rng.uniform(size=(M, S))
    sep = SeparableMoments(
        X,
        rng.normal(size=M),
        np.full(S, 0.4),
        1e-3,
        np.full(S, -0.5),
        np.full(S, 1.5),
        np.full(S, 0.3),
        np.random.default_rng(0),
    )
    rows = [len(T) for T in sep._mean_tables]
    held = sum(T.nbytes for T in sep._mean_tables + sep._product_tables) + sep.core.nbytes
    assert kept_table_bytes(sep.ranks, rows) == held
    assert table_bytes(sep.ranks, rows) > held


def test_tabulating_in_blocks_equals_one_block(monkeypatch):
    rng = np.random.default_rng(8)
    axes = [np.linspace(-0.5, 1.5, 81)]
    U = rng.normal(size=(81, 23))
    one = AxisTables(axes, np.array([0.4])).tabulate(0, U)
    monkeypatch.setattr(AxisTables, "BLOCK", 5)
    blocks = AxisTables(axes, np.array([0.4])).tabulate(0, U)
    np.testing.assert_allclose(blocks, one, rtol=0, atol=1e-15)
