import numpy as np
import pytest

from aslap.models.gaussian_tables import GaussianTables, hosvd
from aslap.models.propagation import hat_expectations


def lattice(L=161, lo=-0.5, hi=1.5):
    return np.linspace(lo, hi, L)


def test_hosvd_recovers_an_exact_low_rank_tensor():
    rng = np.random.default_rng(0)
    U = [rng.normal(size=(30, 3)) for _ in range(3)]
    core = rng.normal(size=(3, 3, 3))
    T = np.einsum("abc,ia,jb,kc->ijk", core, *U)
    c, factors = hosvd(T, 1e-10)
    assert c.shape == (3, 3, 3)
    approx = np.einsum("abc,ia,jb,kc->ijk", c, *factors)
    assert np.abs(approx - T).max() <= 1e-10


def test_hosvd_error_bound_holds_on_a_smooth_table():
    x = lattice(81)
    T = np.exp(-((x[:, None] - 0.3) ** 2) / 0.02 - (x[None, :] - 0.6) ** 2 / 0.05) + np.sin(
        3 * x[:, None] * x[None, :]
    )
    for tol in (1e-4, 1e-7):
        c, (U1, U2) = hosvd(T, tol)
        assert np.abs(U1 @ c @ U2.T - T).max() <= tol
        assert c.shape[0] < 81  # compressed


def smooth(z1, z2):
    return np.sin(3 * z1) * np.cos(2 * z2) + 0.5 * z1**2 * z2


def direct(values, axes, mu, sd):
    """Exact expectation of the lattice interpolant: Σ_ij f_ij E[h_i(Z1)] E[h_j(Z2)]."""
    H = [hat_expectations(mu[:, s], sd[:, s], axes[s]) for s in range(2)]
    return np.einsum("ni,ij,nj->n", H[0], values, H[1])


@pytest.fixture(scope="module")
def tables():
    fine = [lattice(321), lattice(321)]
    coarse = [a[::4] for a in fine]
    f_fine = smooth(*np.meshgrid(*fine, indexing="ij"))
    f_coarse = smooth(*np.meshgrid(*coarse, indexing="ij")) ** 2
    E = GaussianTables(fine, [(f_fine, 1, 1e-9), (f_coarse, 4, 1e-9)], np.array([0.3, 0.5]))
    return E, fine, coarse, f_fine, f_coarse


def test_lookup_matches_direct_expectations(tables):
    """From σ = 0 to the tabulated maximum, and beyond it (the direct path)."""
    E, fine, coarse, f_fine, f_coarse = tables
    rng = np.random.default_rng(1)
    n = 2000
    mu = rng.uniform(-0.4, 1.4, size=(n, 2))
    sd = np.exp(rng.uniform(np.log(1e-4), np.log(0.5), size=(n, 2)))
    sd[:50] = 0.0  # exactly observed
    sd[50:100] = 2.0  # beyond sd_max in both fields: computed directly
    out = E(mu, sd)
    ref0 = direct(f_fine, fine, mu, np.maximum(sd, 1e-12))
    ref1 = direct(f_coarse, coarse, mu, np.maximum(sd, 1e-12))
    # Lookup error, linear in μ between fine nodes: h²/8 · (|f₁₁| + |f₂₂|), with
    # |f₁₁| ≤ 9 + 1.5 and |f₂₂| ≤ 4 here; linear in ln σ with step d: d²/8 · |∂²F/∂(ln σ)²|,
    # where (heat equation) ∂F/∂ln σ = σ² F_μμ, so |∂²F/∂(ln σ)²| ≤ 2σ² |f⁽²⁾| + σ⁴ |f⁽⁴⁾|.
    h = fine[0][1] - fine[0][0]
    d, smax = E.log_step, 0.5
    curv2, curv4 = 10.5 + 4.0, 81.0 + 16.0 + 3.0
    bound = h**2 / 8 * curv2 + d**2 / 8 * (2 * smax**2 * curv2 + smax**4 * curv4)
    assert np.abs(out[:, 0] - ref0).max() < bound
    # On the coarse sub-lattice the interpolant has kinks between μ nodes: linear
    # interpolation across a kink of slope change Δ errs by at most h·Δ/4 per axis.
    hc = coarse[0][1] - coarse[0][0]
    kink = sum(np.abs(np.diff(np.moveaxis(f_coarse, a, 0), 2, axis=0)).max() / hc for a in (0, 1))
    assert np.abs(out[:, 1] - ref1).max() < h * kink / 4 + 4 * bound  # f²: 4× the derivatives
    np.testing.assert_allclose(out[50:100], np.stack([ref0, ref1], 1)[50:100], atol=1e-8)


def test_observed_exactly_is_within_the_smoothing_bound(tables):
    """σ = 0 on a lattice node: σ is read as lo (the tables' smallest σ), which
    smooths every kink of the interpolant by at most 0.4·lo·(its slope change)."""
    E, fine, _, f_fine, _ = tables
    h = fine[0][1] - fine[0][0]
    lo = E.sd_lo[0]
    assert lo <= h / 2
    kinks = []
    for axis in (0, 1):
        f = np.moveaxis(f_fine, axis, 0)
        kinks.append(max(np.abs(np.diff(f, 2, axis=0)).max() / h, np.abs(f[1] - f[0]).max() / h))
    bound = 0.4 * lo * sum(kinks)
    i, j = np.array([10, 200, 320]), np.array([5, 160, 0])
    mu = np.stack([fine[0][i], fine[1][j]], 1)
    out = E(mu, np.zeros_like(mu), which=(0,))
    err = np.abs(out[:, 0] - f_fine[i, j])
    assert (err <= bound).all()
    assert err[1] < 1e-4  # an interior node: small kinks only


def test_affine_function_closed_form():
    """An affine f is its own interpolant: E[f(Z)] = f(μ) away from the lattice's ends."""
    axes = [lattice(161), lattice(161)]
    Z1, Z2 = np.meshgrid(*axes, indexing="ij")
    E = GaussianTables(axes, [(0.3 + 2.0 * Z1 - 0.7 * Z2, 1, 1e-12)], np.array([0.2, 0.2]))
    rng = np.random.default_rng(2)
    mu = rng.uniform(0.2, 0.8, size=(500, 2))
    sd = rng.uniform(0.0, 0.1, size=(500, 2))
    out = E(mu, sd)[:, 0]
    np.testing.assert_allclose(out, 0.3 + 2.0 * mu[:, 0] - 0.7 * mu[:, 1], atol=1e-9)


def test_sigma_interpolation_is_second_order():
    """On μ nodes only the σ interpolation errs; halving the log-σ step quarters it."""
    axes = [lattice(161), lattice(161)]
    f = smooth(*np.meshgrid(*axes, indexing="ij"))
    rng = np.random.default_rng(5)
    idx = rng.integers(20, 140, size=(400, 2))
    mu = np.stack([axes[0][idx[:, 0]], axes[1][idx[:, 1]]], 1)
    sd = np.exp(rng.uniform(np.log(0.02), np.log(0.3), size=(400, 2)))
    ref = direct(f, axes, mu, sd)
    err = []
    for d in (0.2, 0.1):
        E = GaussianTables(axes, [(f, 1, 1e-10)], np.array([0.3, 0.3]), log_step=d)
        err.append(np.abs(E(mu, sd)[:, 0] - ref).max())
    assert 3.0 < err[0] / err[1] < 5.0


@pytest.mark.parametrize("S", [2, 3])
def test_varied_contraction_equals_the_direct_one(S):
    """contract_varied: the core contracted with every field's rows, one field's taken
    from the varied set, against a direct einsum."""
    rng = np.random.default_rng(S)
    axes = [lattice(21) for _ in range(S)]
    values = rng.random((21,) * S)
    tables = GaussianTables(axes, [(values, 1, 1e-9)], np.full(S, 0.3))
    r = tables.cores[0].shape[0]
    F, V = rng.random((S, 40, r)), rng.random((S, 40, r))
    letters = "abc"[:S]
    spec = f"{letters}," + ",".join(f"n{c}" for c in letters) + "->n"
    for t in range(S):
        rows = [V[s] if s == t else F[s] for s in range(S)]
        np.testing.assert_allclose(
            tables.contract_varied(0, F, V)[t], np.einsum(spec, tables.cores[0], *rows), rtol=1e-12
        )


def test_evaluation_reads_the_tables_once_and_their_slopes_only_when_asked(tables, monkeypatch):
    """A benchmark regression check (counts and shapes, no timing): φ̂'s three tables are
    read through one sparse matrix of 4 weights per (field, cell), built once, with no
    product with the cores (for S = 2 the rows read are folded with the core, which
    equals reading the plain rows and contracting them); the slopes' gathers of tables
    0 and 1 happen only when the slopes are asked for."""
    E, fine, *_ = tables
    rng = np.random.default_rng(9)
    n = 300
    mu, sd = rng.uniform(-0.4, 1.4, size=(2, n)), rng.uniform(0.01, 0.3, size=(2, n))
    d = E.decompositions_
    three = GaussianTables(
        fine,
        [(None, 1, 0.0), (None, 4, 0.0), (None, 1, 0.0)],
        [0.3, 0.5],
        decompositions=[d[0], d[1], d[0]],
    )
    calls = {"read": [], "rows_and_slopes": [], "contract": []}
    originals = {name: getattr(three, name) for name in calls}
    for name in calls:

        def counted(*args, name=name):
            calls[name].append(args)
            out = originals[name](*args)
            if name == "read":
                calls[name][-1] = out
            return out

        monkeypatch.setattr(three, name, counted)
    ev = three.evaluate(mu, sd)
    assert len(calls["read"]) == 1 and not calls["rows_and_slopes"] and not calls["contract"]
    W = calls["read"][0]
    assert W.shape == (2 * n, three.n_rows) and W.nnz == 4 * 2 * n
    slopes = ev.slopes()
    assert len(calls["read"]) == 1 and [a[0] for a in calls["rows_and_slopes"]] == [0, 1]
    assert three.folded
    core = three.cores[0]  # padded to one rank r
    r = core.shape[0]
    U0, U1 = (np.pad(U, ((0, 0), (0, r - U.shape[1]))) for U in d[0][1])
    plain = np.concatenate([three.tabulate(0, U0), three.tabulate(1, U1)])
    F = (W @ plain).reshape(2, n, r)
    np.testing.assert_allclose(
        ev.mean, np.einsum("na,ab,nb->n", F[0], core, F[1]), rtol=1e-12, atol=1e-14
    )
    # The slopes' unfolded rows are the same numbers as the folded read, unfolded.
    F0, _ = originals["rows_and_slopes"](0, three.locate(mu, sd))
    np.testing.assert_allclose(F0, F, rtol=1e-12, atol=1e-14)
    assert slopes.shape == (2, n)


def test_built_tables_are_kept_and_read_back_bit_for_bit(tmp_path, monkeypatch):
    """The second build of the same tables reads the user cache (no tabulation), with
    the bits of a build; other inputs are another entry; a damaged entry is rebuilt;
    ASLAP_TABLE_CACHE=0 neither reads nor writes."""
    monkeypatch.setenv("ASLAP_CACHE_DIR", str(tmp_path))
    axes = [lattice(81), lattice(81)]
    f = smooth(*np.meshgrid(*axes, indexing="ij"))
    coarse = smooth(*np.meshgrid(*[a[::2] for a in axes], indexing="ij")) ** 2
    spec = [(f, 1, 1e-9), (coarse, 2, 1e-9)]
    first = GaussianTables(axes, spec, np.array([0.3, 0.5]))
    entries = list((tmp_path / "tables").iterdir())
    assert len(entries) == 1

    def no_tabulation(*a, **k):
        raise AssertionError("tabulated again")

    with monkeypatch.context() as m:
        m.setattr(GaussianTables, "tabulate", no_tabulation)
        again = GaussianTables(axes, spec, np.array([0.3, 0.5]))
    for a, b in zip(first.tables_ + first._plain, again.tables_ + again._plain, strict=True):
        assert np.array_equal(a, b)
    mu, sd = np.array([[0.2, 0.9], [0.4, 0.1]]), np.array([[0.05, 0.2], [0.1, 0.3]])
    np.testing.assert_array_equal(first.mean(mu, sd), again.mean(mu, sd))
    GaussianTables(axes, spec, np.array([0.3, 0.6]))  # another σ range: another entry
    assert len(list((tmp_path / "tables").iterdir())) == 2
    entries[0].write_bytes(b"damaged")
    rebuilt = GaussianTables(axes, spec, np.array([0.3, 0.5]))
    assert np.array_equal(rebuilt.tables_[1], first.tables_[1])
    assert entries[0].stat().st_size > 1000  # replaced by a good one
    monkeypatch.setenv("ASLAP_TABLE_CACHE", "0")
    monkeypatch.setattr(GaussianTables, "tabulate", no_tabulation)
    with pytest.raises(AssertionError, match="tabulated again"):
        GaussianTables(axes, spec, np.array([0.3, 0.5]))
