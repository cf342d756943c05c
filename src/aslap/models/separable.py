"""φ̂'s moments for more than three observables, without the S-dimensional lattice.

For S ≤ 3 g is tabulated on a full lattice (:mod:`aslap.models.gaussian_tables`); at
S = 5 a lattice fine enough for g's length scales would have 10¹¹ nodes. But g's mean is
a sum over its M training points of *products* of per-field Gaussian bumps (its kernel
is a squared exponential with one length scale per input):

    m_g(z) − c = Σ_i w_i Π_s κ_s(z_s − x_is),   w = a·α,   κ_s(u) = exp(−u² / 2ℓ_s²),

a tensor in CP form with M terms. From that structure alone:

1. **Tucker bases.** Per field s, an orthonormal basis U_s (L × r_s) of the functions the
   tensor spans along axis s: the leading eigenvectors of its exact mode-s Gram matrix,
   Σ_ii' w_i w_i' κ_is κ_i'sᵀ Π_{s'≠s} ⟨κ_is', κ_i's'⟩ (per-field L × M bump matrices and
   M × M Gram matrices; never the tensor). The Tucker core is Σ_i w_i ⊗_s U_sᵀ κ_is.
2. **The mean.** E[m_g(Z) − c] = core ×_s E[ū_s(Z_s)], the per-field expectations of
   the basis functions tabulated over (μ, ln σ) exactly as for S ≤ 3 (AxisTables).
3. **The variance.** The core in CP form, Σ_q λ_q ⊗_s v_qs (rank Q = 32, alternating
   least squares on the small core), so that
   E[(m − c)²] = Σ_qq' λ_q λ_q' Π_s v_qsᵀ E[ū_s ū_sᵀ] v_q's, with E[ū_s ū_sᵀ] (r_s × r_s)
   tabulated the same way (the basis functions' products, node by node); Var[m_g] is
   that minus the square of the CP form's own mean, so it is never negative.
4. **g's own variance.** E[v_g(Z)] is taken as g's aleatoric variance: for S > 3 its
   model variance (which grows away from the history) is left out.

**Memory.** The ranks follow g: a g that varies fast along its inputs (short length
scales, as a fit to unstructured data gives) needs many basis functions per field, and
the tables grow as Σ_s r_s² (the products) and the core as Π_s r_s. Before anything of
that size is allocated the ranks are known (step 1 costs O(S·M²·L)), and tables that
would need more than :data:`MAX_BYTES` are refused with :class:`TablesTooLarge` naming
the ranks and the memory; :class:`~aslap.models.latent_map.LatentMap` then goes on
without tables (Monte Carlo propagation through the exact g still works).

Written by hand: the construction is specific to a GP with a product kernel and
Gaussian inputs. The tests measure it against Monte Carlo through the exact g and
against the lattice tables where both exist (S ≤ 3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.errors import NumericalError
from aslap.gp import arrays
from aslap.models import axis_tables
from aslap.models.axis_tables import AxisTables

Array = NDArray[np.float64]

NODES = 321  # per axis
TUCKER_TOL = 1e-6  # relative (Frobenius) error of the Tucker form on the lattice
CP_RANK = 32  # measured: Var[m_g] within a few per cent of Monte Carlo at Lac Hertel, S = 5
MAX_BYTES = 2**30  # the tables, the core and the CP fit's work arrays: at most 1 GiB


class TablesTooLarge(NumericalError):
    """The lattice-free tables of a g would need more than :data:`MAX_BYTES`."""


def kept_table_bytes(ranks: tuple[int, ...], rows: list[int]) -> int:
    """Memory the built tables hold, field s's tables having ``rows[s]`` rows: per field
    the bases' and their products' tables (r_s + r_s(r_s+1)/2 columns), and the core
    (Π r_s)."""
    cols = [r + r * (r + 1) // 2 for r in ranks]
    tables = sum(k * c for k, c in zip(rows, cols, strict=True))
    return 8 * (tables + int(np.prod(ranks, dtype=np.float64)))


def table_bytes(ranks: tuple[int, ...], rows: list[int]) -> int:
    """Peak memory of building them: :func:`kept_table_bytes`, and, while the CP form is
    fitted, two more arrays of the core's size (its reconstruction and error) and its
    factors, and the tabulation's work arrays for one block of columns
    (:meth:`AxisTables.tabulate`, ≲ 6 table rows' worth per column)."""
    core = int(np.prod(ranks, dtype=np.float64))
    work = max(rows) * AxisTables.BLOCK * 6 + CP_RANK * sum(ranks)
    return kept_table_bytes(ranks, rows) + 8 * (2 * core + work)


def mode_grams(bumps: list[Array], weights: Array) -> tuple[list[Array], float]:
    """The mode-s Gram matrices T_(s) T_(s)ᵀ (L_s × L_s) of the tensor
    T = Σ_i w_i ⊗_s bumps[s][:, i], and ‖T‖², from per-field Gram matrices alone
    (O(S·M²·L) instead of the tensor's Π L_s entries)."""
    gram = [K.T @ K for K in bumps]  # (M, M): ⟨κ_is, κ_i's⟩
    w = np.asarray(weights, dtype=np.float64)
    out = []
    for s, K in enumerate(bumps):
        other = np.prod([gram[j] for j in range(len(bumps)) if j != s], axis=0)
        out.append(K @ ((w[:, None] * other * w[None, :]) @ K.T))
    return out, float(w @ (np.prod(gram, axis=0) @ w))


def cp_start(shape: tuple[int, ...], rank: int, rng: np.random.Generator) -> list[Array]:
    """:func:`cp_als`'s random starting factors (r_s, Q) for a tensor of ``shape``."""
    return [rng.standard_normal((r, rank)) for r in shape]


def cp_als(X: Array, rank: int, rng: np.random.Generator, sweeps: int = 300) -> tuple:
    """A rank-``rank`` CP decomposition of the tensor X by alternating least squares:
    weights λ (Q,) and unit-norm factors A_s (r_s, Q); and its relative error."""
    return cp_als_from(X, cp_start(X.shape, rank, rng), sweeps)


def cp_als_from(X: Array, start: list[Array], sweeps: int = 300) -> tuple:
    """:func:`cp_als` from the starting factors ``start`` (r_s, Q)."""
    S = X.ndim
    A = [np.array(a, dtype=np.float64) for a in start]
    rank = A[0].shape[1]
    letters = "abcdefgh"[:S]
    norm = float(np.linalg.norm(X))
    err = np.inf
    for _ in range(sweeps):
        for s in range(S):
            others = [j for j in range(S) if j != s]
            gram = np.ones((rank, rank))
            for j in others:
                gram *= A[j].T @ A[j]
            spec = f"{letters}," + ",".join(f"{letters[j]}q" for j in others)
            mttkrp = np.einsum(f"{spec}->{letters[s]}q", X, *(A[j] for j in others), optimize=True)
            A[s] = np.linalg.lstsq(gram, mttkrp.T, rcond=None)[0].T
        lam = np.ones(rank)
        for s in range(S):
            n = np.linalg.norm(A[s], axis=0)
            n[n == 0] = 1.0
            A[s] = A[s] / n
            lam *= n
        approx = np.einsum(
            f"q,{','.join(f'{c}q' for c in letters)}->{letters}", lam, *A, optimize=True
        )
        new = float(np.linalg.norm(approx - X)) / norm
        if abs(err - new) < 1e-7 * max(new, 1e-12):
            err = new
            break
        err = new
    return lam, A, err


def _cp_arrays(core: Array, start: list[Array]) -> list[Array]:
    lam, factors, err = cp_als_from(core, start)
    return [lam, np.array(err), *factors]


class SeparableMoments:
    """E[m_g − c], Var[m_g] and E[v_g] at independent Gaussian inputs, for any S.

    Parameters
    ----------
    X : ndarray of shape (M, S)
        g's training inputs.
    weights : ndarray of shape (M,)
        w = a·α, so that m_g(z) − c = Σ_i w_i Π_s κ_s(z_s − X_is).
    length_scales : ndarray of shape (S,)
    noise : float
        g's aleatoric variance (E[v_g] for S > 3).
    low, high : ndarrays of shape (S,)
        Extent of each axis (the lattice's for S ≤ 3).
    sd_max : ndarray of shape (S,)
        Largest input standard deviation tabulated (Ẑ's prior).
    """

    def __init__(
        self,
        X: Array,
        weights: Array,
        length_scales: Array,
        noise: float,
        low: Array,
        high: Array,
        sd_max: Array,
        rng: np.random.Generator | None,
        parts: dict[str, Array] | None = None,
    ):
        X = np.asarray(X, dtype=np.float64)
        M, S = X.shape
        self.n_inputs = S
        self.noise = float(noise)
        axes = [np.linspace(lo, hi, NODES) for lo, hi in zip(low, high, strict=True)]
        self.axis = AxisTables(axes, sd_max)
        if parts is None:
            self._decompose(X, weights, length_scales, axes, rng)
        else:  # computed before (:meth:`parts`), e.g. saved with a model
            self.bases = [np.asarray(parts[f"basis{s}"]) for s in range(S)]
            self.core = np.asarray(parts["core"])
            self.cp_weights = np.asarray(parts["cp_weights"])
            self.cp_factors = [np.asarray(parts[f"cp_factor{s}"]) for s in range(S)]
            self.cp_error = float(parts["cp_error"])
            self._check_size()
        self._tabulate()

    def parts(self) -> dict[str, Array]:
        """The decomposition (bases, core, CP form): what :meth:`__init__` takes back as
        ``parts`` instead of computing it."""
        out = {f"basis{s}": U for s, U in enumerate(self.bases)}
        out |= {f"cp_factor{s}": F for s, F in enumerate(self.cp_factors)}
        return out | {
            "core": self.core,
            "cp_weights": self.cp_weights,
            "cp_error": np.array(self.cp_error),
        }

    def _decompose(self, X, weights, length_scales, axes, rng) -> None:
        S = X.shape[1]
        bumps = [
            np.exp(-0.5 * ((a[:, None] - X[None, :, s]) / length_scales[s]) ** 2)
            for s, a in enumerate(axes)
        ]  # (L, M) per field
        w = np.asarray(weights, dtype=np.float64)
        grams, total = mode_grams(bumps, w)  # total: ‖tensor‖² on the lattice
        self.bases = []
        for G in grams:
            ev, vec = np.linalg.eigh(G)
            ev, vec = np.maximum(ev[::-1], 0.0), vec[:, ::-1]
            tail = np.cumsum(ev[::-1])[::-1]  # tail[r] = energy beyond the first r
            r = int(np.searchsorted(-tail, -(TUCKER_TOL**2) * total / S))
            self.bases.append(np.ascontiguousarray(vec[:, : max(r, 1)]))
        self._check_size()  # before the core, the CP fit and the tables are allocated
        proj = [U.T @ K for U, K in zip(self.bases, bumps, strict=True)]  # (r_s, M)
        letters = "abcdefgh"[:S]
        self.core = np.einsum(
            f"i,{','.join(f'{c}i' for c in letters)}->{letters}", w, *proj, optimize=True
        )
        # The CP fit (most of the build) is kept in the user cache (aslap.gp.arrays),
        # keyed by the core and its random start, which is drawn either way (so the
        # generator moves on as it would).
        start = cp_start(self.core.shape, min(CP_RANK, self.core.size), rng)
        lam, error, *factors = arrays.cached(
            "cp", [__file__], {}, [self.core, *start], lambda: _cp_arrays(self.core, start)
        )
        self.cp_weights, self.cp_factors, self.cp_error = lam, factors, float(error)

    def _check_size(self) -> None:
        rows = [self.axis.n_nodes * int(k) for k in self.axis.n_sd]
        need = table_bytes(self.ranks, rows)
        if need > MAX_BYTES:
            raise TablesTooLarge(
                f"g's lattice-free tables for its {self.n_inputs} inputs would need "
                f"{need / 1e9:.1f} GB (Tucker ranks {', '.join(map(str, self.ranks))}; limit "
                f"{MAX_BYTES / 1e9:.1f} GB): g varies too fast along its inputs for them"
            )

    def _tabulate(self) -> None:
        S = self.n_inputs
        letters = "abcdefgh"[:S]
        # Per field: the tables of E[ū_a] and of E[ū_a ū_b] (a ≤ b).
        self._upper = [np.triu_indices(U.shape[1]) for U in self.bases]
        self._products = [
            U[:, i] * U[:, j] for U, (i, j) in zip(self.bases, self._upper, strict=True)
        ]
        # The CP form's pairs (q ≤ q'), weighted λ_q λ_q' (twice off the diagonal): e2 is
        # their sum over Π_s Z_s[q, q'] (symmetric in q, q').
        Q = len(self.cp_weights)
        self._cp_upper = np.triu_indices(Q)
        a, b = self._cp_upper
        self._pair_weights = self.cp_weights[a] * self.cp_weights[b] * np.where(a == b, 1.0, 2.0)
        # Kept in the user cache (aslap.gp.arrays), keyed by the functions and the axes.
        ax = self.axis
        key = {"nodes": ax.n_nodes, "sds": ax.n_sd.tolist(), "log_step": ax.log_step}
        tables = arrays.cached(
            "separable-tables",
            [__file__, axis_tables.__file__],
            key,
            [ax.low, ax.step, ax.sd_lo, *self.bases, *self._products],
            lambda: [ax.tabulate(s % S, U) for s, U in enumerate(self.bases + self._products)],
        )
        self._mean_tables, self._product_tables = tables[:S], tables[S:]
        self._core_path = np.einsum_path(
            f"{letters},{','.join(f'n{c}' for c in letters)}->n",
            self.core,
            *(np.ones((1, U.shape[1])) for U in self.bases),
            optimize="optimal",
        )[0]

    @property
    def ranks(self) -> tuple[int, ...]:
        return tuple(U.shape[1] for U in self.bases)

    def _core_mean(self, F: list[Array]) -> Array:
        letters = "abcdefgh"[: self.n_inputs]
        spec = f"{letters},{','.join(f'n{c}' for c in letters)}->n"
        return np.einsum(spec, self.core, *F, optimize=self._core_path)

    def mean(self, mean: Array, sd: Array) -> Array:
        """E[m_g(Z) − c] at inputs ``mean``, ``sd`` of shape (S, k): (k,)."""
        where = self.axis.locate(np.ascontiguousarray(mean), np.ascontiguousarray(sd))
        F = [
            self.axis.field_rows(s, T, U, where)
            for s, (T, U) in enumerate(zip(self._mean_tables, self.bases, strict=True))
        ]
        return self._core_mean(F)

    def evaluate(self, mean: Array, sd: Array) -> SeparableEvaluation:
        """φ̂'s moments at inputs (S, k)."""
        return SeparableEvaluation(self, mean, sd)

    def evaluate_exact(self, mean: Array, sd: Array) -> SeparableEvaluation:
        """The planners' reads (:meth:`~aslap.models.gaussian_tables.GaussianTables.
        evaluate_exact`'s twin): these moments have one arithmetic, :meth:`evaluate`."""
        return self.evaluate(mean, sd)


class SeparableEvaluation:
    """The moments of :class:`SeparableMoments` at k inputs, with what the slopes need
    kept (same attributes as :class:`~aslap.models.gaussian_tables.TableEvaluation`)."""

    def __init__(self, model: SeparableMoments, mean: Array, sd: Array):
        self._m = model
        ax = model.axis
        self._where = where = ax.locate(np.ascontiguousarray(mean), np.ascontiguousarray(sd))
        S = model.n_inputs
        F = [ax.field_rows(s, model._mean_tables[s], model.bases[s], where) for s in range(S)]
        self.mean = model._core_mean(F)
        # CP form: per field P_s = F_s V_s (k, Q) and Z_s = V_sᵀ E[ū ūᵀ] V_s (k, Q, Q).
        self._P = [F[s] @ model.cp_factors[s] for s in range(S)]
        self._Z = [
            self._quadratic(
                s, ax.field_rows(s, model._product_tables[s], model._products[s], where)
            )
            for s in range(S)
        ]
        lam = model.cp_weights
        self._e1 = _product(self._P) @ lam
        e2 = model._pair_weights @ _product(self._Z)
        self.epistemic = np.maximum(e2 - self._e1 * self._e1, 0.0)
        self.aleatoric = np.full(len(self.mean), model.noise)

    def _quadratic(self, s: int, products: Array) -> Array:
        """V_sᵀ E[ū ūᵀ] V_s from the upper-triangle products (k, r(r+1)/2): its upper
        triangle (Q(Q+1)/2, k) (it is symmetric). Two large matrix products over all
        cells at once (not k small ones)."""
        r = self._m.bases[s].shape[1]
        i, j = self._m._upper[s]
        k = len(products)
        # E[ū ūᵀ] laid out (a, n, b), so that neither product needs a transposed copy.
        M = np.zeros((r, k, r))
        M[i, :, j] = products.T
        M[j, :, i] = products.T
        V = self._m.cp_factors[s]
        Q = V.shape[1]
        Y = (M.reshape(r * k, r) @ V).reshape(r, k * Q)  # Σ_b M[a, n, b] V[b, q']
        Z = (V.T @ Y).reshape(Q, k, Q)  # Σ_a V[a, q] Y[a, n, q']: (q, n, q')
        a, b = self._m._cp_upper
        return Z[a, :, b]

    def slopes(self) -> Array:
        """∂ Var[m_g] / ∂ ln σ_s for every field s: (S, k), means held fixed."""
        m, ax, S = self._m, self._m.axis, self._m.n_inputs
        lam = m.cp_weights
        out = np.empty((S, len(self.mean)))
        others_P, others_Z = _products_but_one(self._P), _products_but_one(self._Z)
        for t in range(S):
            dF = ax.field_slopes(t, m._mean_tables[t], self._where)
            dP = dF @ m.cp_factors[t]
            dZ = self._quadratic(t, ax.field_slopes(t, m._product_tables[t], self._where))
            de1 = (dP * others_P[t]) @ lam
            de2 = m._pair_weights @ (dZ * others_Z[t])
            out[t] = de2 - 2.0 * self._e1 * de1
        return out


def _product(arrays: list[Array]) -> Array:
    """The elementwise product of equally shaped arrays."""
    out = arrays[0].copy()
    for a in arrays[1:]:
        out *= a
    return out


def _products_but_one(arrays: list[Array]) -> list[Array]:
    """For every t the elementwise product of all the arrays but the t-th, from prefix
    and suffix products (3S products, not S²)."""
    S = len(arrays)
    prefix = [np.ones_like(arrays[0])]
    for a in arrays[:-1]:
        prefix.append(prefix[-1] * a)
    out = [prefix[-1]]
    suffix = arrays[-1]
    for t in range(S - 2, -1, -1):
        out.append(prefix[t] * suffix)
        suffix = suffix * arrays[t]
    return out[::-1]
