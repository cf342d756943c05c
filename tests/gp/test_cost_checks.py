"""Benchmark regression checks without timing for the GP forms (issue 18): what a
planner's candidates cost and what a large grid's kernel rows cost, with the numbers
they must keep.

- ``covariances`` of the whitened form gathers the sites' whitened columns once (not
  once for the cross-covariance and once more for the sites' covariance), and every
  form gives the bits of the two separate calls.
- A large grid's kernel rows are computed once each, with the bits of the kernel
  called on the row alone.
"""

import pickle

import numpy as np
import pytest

from aslap.gp.batch import BatchCovarianceGP, BatchGP
from aslap.gp.incremental import KernelRows
from aslap.gp.kernels import RBF
from aslap.gp.sites import Sites, StatePrior
from aslap.gp.sparse import BatchSparseGP, InducingBasis, inducing_cells

g = np.arange(9) * 0.5
PTS = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
N = len(PTS)


def conditioned(form, blocks, rng):
    rows = [KernelRows(RBF(0.6, 1.1), PTS)] + [
        KernelRows(RBF(1.0, 0.45), PTS) for _ in range(blocks)
    ]
    if form == "sparse":
        f = BatchSparseGP([InducingBasis(r, inducing_cells(PTS, 0.4)) for r in rows], 0.2, 2, 40)
    else:
        cls = BatchGP if form == "V" else BatchCovarianceGP
        f = cls(StatePrior(rows[0], rows[1:], 0.2), 2, 40)
    for _ in range(3):
        sites = random_sites(rng, 4, blocks)
        f.add(sites, rng.normal(size=(2, 4)), np.full((2, 4), 0.05))
    return f


def random_sites(rng, k, blocks):
    cells = rng.integers(0, N, size=(2, k))
    block = rng.integers(0, blocks + 1, size=(2, k))
    return Sites(cells, block.astype(np.int64), rng.uniform(0.1, 0.4, size=(2, k)))


@pytest.mark.parametrize("blocks", [0, 2])
@pytest.mark.parametrize("form", ["V", "Σ", "sparse"])
def test_covariances_have_the_bits_of_the_two_calls(form, blocks, monkeypatch):
    rng = np.random.default_rng(11 + blocks)
    f = conditioned(form, blocks, rng)
    sites = random_sites(rng, 7, blocks)
    cross, cov = f.covariances(sites)
    assert cross.shape == (2, 7, N) and cov.shape == (2, 7, 7)
    assert np.array_equal(cross, f.cross_covariance(sites))
    assert np.array_equal(cov, f.site_covariance(sites, sites))
    if form == "V":
        calls = []
        whitened = BatchGP._whitened
        monkeypatch.setattr(
            BatchGP, "_whitened", lambda self, s: calls.append(s) or whitened(self, s)
        )
        f.covariances(sites)
        assert len(calls) == 1


def test_a_large_grids_rows_are_computed_once_with_the_bits_of_the_kernel():
    rng = np.random.default_rng(3)
    pts = rng.uniform(0.0, 400.0, size=(300, 2)) + [3.0e5, 5.0e6]  # UTM-sized
    kernel = RBF(0.7, (20.0, 31.0))
    rows = KernelRows(kernel, pts, full_below=100)  # 300 points: the large-grid path
    calls = []
    against = kernel.against(pts)
    monkeypatch = pytest.MonkeyPatch()
    monkeypatch.setattr(
        rows,
        "_against",
        type("Counted", (), {"__call__": lambda s, a: calls.append(a) or against(a)})(),
    )
    cells = rng.integers(0, 300, size=40)
    first = rows.rows(cells)
    assert len(calls) == len(np.unique(cells)) == rows.n_kept
    again = rows.rows(cells[::-1])
    assert len(calls) == rows.n_kept  # nothing computed twice
    direct = np.stack([kernel(pts[j : j + 1], pts)[0] for j in cells])
    assert np.array_equal(first, direct) and np.array_equal(again, direct[::-1])
    more = rng.integers(0, 300, size=200)  # grows the kept rows past their room
    assert np.array_equal(rows.rows(more), np.stack([kernel(pts[j : j + 1], pts)[0] for j in more]))
    monkeypatch.undo()
    fresh = pickle.loads(pickle.dumps(rows))  # caches are rebuilt, not carried
    assert fresh.n_kept == 0 and np.array_equal(fresh.rows(cells), direct)
