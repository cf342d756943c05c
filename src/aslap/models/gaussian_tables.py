"""Gaussian expectations of lattice-tabulated functions, looked up instead of computed.

The hot path needs, at every cell and every step, E[f(Z)] for a few functions f of the S
observables (g's mean, its square, its variance) with Z ~ N(μ, diag σ²) independent per
field. For f the multilinear interpolant of values on a lattice these expectations are
exact sums of per-field one-dimensional expectations (the interpolant is a sum of
products of one-dimensional hat functions), but computing them per cell costs L normal
CDFs per field and an L^S contraction. Instead:

1. Each table is compressed once by a truncated higher-order SVD (Tucker form,
   f ≈ core ×₁ U₁ ×₂ U₂ …, ranks chosen so the largest error on the lattice is below
   ``tol``): f(z) ≈ Σ_a core[a₁…a_S] Π_s ū_{s,a_s}(z_s), with ū the piecewise-linear
   interpolant of a factor column.
2. E[ū(Z_s)] for one column is a function of (μ, σ) only. It is tabulated once per
   field, exactly (the expectation of a piecewise-linear function under a Gaussian is a
   sum of ramps R(d) = d Φ(d/σ) + σ φ(d/σ), a Toeplitz product on a regular lattice),
   on the lattice's own μ nodes × geometrically spaced σ nodes.
3. At a step, each cell reads its (μ, σ) cell of that table, bilinearly: linear in μ
   (exact at σ = 0, where the interpolant is linear between nodes) and in log σ (nodes
   ``log_step`` apart); then one small contraction with the core per function.

No library does this for us (it is specific to a fixed g and Gaussian inputs), hence by
hand. The errors of each stage are measured by the tests against the direct
expectations (:func:`aslap.models.propagation.hat_expectations`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from aslap.gp import arrays
from aslap.models.axis_tables import AxisTables, Located, bilinear_matrix, slope_weights
from aslap.models.propagation import hat_expectations
from aslap.models.table_cache import TableCache

Array = NDArray[np.float64]


def hosvd(values: Array, tol: float) -> tuple[Array, list[Array]]:
    """Truncated higher-order SVD: core (r_1, …, r_S) and factors U_s (L_s, r_s).

    Ranks are the smallest (per mode, by singular-value tail) for which the largest
    absolute error of the reconstruction on the lattice is at most ``tol``.
    """
    values = np.asarray(values, dtype=np.float64)
    S = values.ndim
    bases = []
    for s in range(S):
        unfolded = np.moveaxis(values, s, 0).reshape(values.shape[s], -1)
        # Left singular vectors from the (L × L) Gram matrix: cheap for long unfoldings.
        ev, vec = np.linalg.eigh(unfolded @ unfolded.T)
        order = np.argsort(ev)[::-1]
        sv = np.sqrt(np.maximum(ev[order], 0.0))
        bases.append((sv, vec[:, order]))
    # Loosest Frobenius tail first; tighten until the max error is within tol.
    scale = float(np.abs(values).max()) or 1.0
    tail_tol = scale * np.sqrt(values.size)
    while True:
        factors: list[Array] = []
        for sv, vec in bases:
            tail = np.sqrt(np.cumsum((sv**2)[::-1]))[::-1]  # tail[r] = ‖σ_r..‖
            r = int(np.searchsorted(-tail, -tail_tol))  # first r with tail[r] ≤ tol
            factors.append(vec[:, : max(r, 1)])
        core = values
        for s, U in enumerate(factors):
            core = np.moveaxis(np.tensordot(U.T, np.moveaxis(core, s, 0), axes=1), 0, s)
        approx = core
        for s, U in enumerate(factors):
            approx = np.moveaxis(np.tensordot(U, np.moveaxis(approx, s, 0), axes=1), 0, s)
        full = all(U.shape[1] == U.shape[0] for U in factors)
        if float(np.abs(approx - values).max()) <= tol or full:
            return core, factors
        tail_tol /= 2.0


def cached_hosvd(values: Array, tol: float) -> tuple[Array, list[Array]]:
    """:func:`hosvd`, kept in the user cache between runs (:mod:`aslap.gp.arrays`)."""
    core, *factors = arrays.cached(
        "tucker", [__file__], {"tol": float(tol)}, [values], lambda: _flat(hosvd(values, tol))
    )
    return core, factors


def _flat(decomposition: tuple[Array, list[Array]]) -> list[Array]:
    core, factors = decomposition
    return [core, *factors]


class GaussianTables(AxisTables):
    """E[f_c(Z)] at many (μ, σ) for functions f_c tabulated on lattices.

    For S = 2 each table's core is folded into field 0's rows once they are tabulated
    (rows E[ū₀] core instead of E[ū₀]: the read is linear, so reading the folded rows
    is reading the rows and then contracting), and E[f_c] at a cell is the dot product of
    its two fields' rows: no matrix product with the core at a step (:meth:`combine`).

    Parameters
    ----------
    axes : list of ndarray
        The finest lattice's nodes on each of the S axes (regularly spaced, the same
        number on every axis); also the μ nodes of the lookup tables. Means beyond them
        are read at the end nodes.
    tables : list of (values, q, tol)
        Function c's values on the sub-lattice taking every q-th node of ``axes`` on
        every axis, shape ((len(axis) − 1)/q + 1,)*S, and the largest Tucker error
        allowed on it (units of the function).
    sd_max : ndarray of shape (S,)
        As :class:`AxisTables`.
    log_step : float
        Spacing of the σ nodes in log σ.
    decompositions : list of (core, factors), optional
        The Tucker decompositions of the tables (:attr:`decompositions_` of tables built
        before, for instance saved with a model), used instead of computing them again;
        the values in ``tables`` are then not read.
    """

    def __init__(
        self,
        axes: list[Array],
        tables: list[tuple[Array | None, int, float]],
        sd_max: Array,
        log_step: float = 0.06,
        decompositions: list[tuple[Array, list[Array]]] | None = None,
    ):
        super().__init__(axes, sd_max, log_step)
        S = len(axes)
        self.folded = S == 2
        self.cores: list[Array] = []
        # tables_[c]: for every field, E[ū(Z_s)] for the factor columns of table c (rows
        # as above, columns zero-padded to the largest rank of c over the fields; field
        # 0's folded with the core when ``folded``).
        self.tables_: list[Array] = []
        # The factor columns themselves (folded alike), for the direct path beyond sd_max.
        self._factors: list[list[tuple[Array, Array]]] = []
        self.decompositions_: list[tuple[Array, list[Array]]] = []
        # Tables 0 and 1 unfolded, and their factors, for :meth:`rows_and_slopes`.
        self._plain: list[Array] = []
        self._plain_factors: list[list[tuple[Array, Array]]] = []
        for c, (values, _, tol) in enumerate(tables):
            if decompositions is None:
                core, factors = cached_hosvd(values, tol)
            else:
                core, factors = decompositions[c]
            self.decompositions_.append((core, factors))
        steps = [q for _, q, _ in tables]
        for c, q in enumerate(steps):
            core, factors = self.decompositions_[c]
            r = max(U.shape[1] for U in factors)
            padded = np.zeros((r,) * S)
            padded[tuple(slice(0, k) for k in core.shape)] = core
            self.cores.append(padded)
            direct, plain_direct = [], []
            for s, U in enumerate(factors):
                U = np.pad(U, ((0, 0), (0, r - U.shape[1])))
                plain_direct.append((axes[s][::q], U))
                direct.append((axes[s][::q], U @ padded if s == 0 and self.folded else U))
            self._factors.append(direct)
            # The slopes and the exact reads read the tables unfolded.
            self._plain_factors.append(plain_direct if self.folded else direct)
        self.tables_, self._plain = TableCache(self, steps).read()
        self.n_rows = self.tables_[0].shape[0] if self.tables_ else 0

    def built(self, steps: list[int]) -> tuple[list[Array], list[Array]]:
        """``tables_`` and the unfolded tables (the same arrays unless :attr:`folded`)
        from the decompositions: E[ū(Z_s)] of every factor column of table c (taken every
        ``steps[c]`` nodes) on every (μ, σ) node, stacked over the fields, the slow part
        of building the tables (FFTs)."""
        tables, plains = [], []
        for c, q in enumerate(steps):
            padded, (_, factors) = self.cores[c], self.decompositions_[c]
            r = padded.shape[0]
            blocks, plain = [], []
            for s, U in enumerate(factors):
                F = self.tabulate(s, U, q)
                F = np.pad(F, ((0, 0), (0, r - F.shape[1])))
                plain.append(F)
                blocks.append(F @ padded if s == 0 and self.folded else F)
            tables.append(np.ascontiguousarray(np.concatenate(blocks, axis=0)))
            plains.append(np.concatenate(plain, axis=0) if self.folded else tables[-1])
        return tables, plains

    def read(self, where: Located) -> sparse.csr_array:
        """The located cells' bilinear reads as one sparse matrix (S·n, rows), shared by
        every table: ``read @ tables_[c]`` are table c's rows at the cells."""
        return bilinear_matrix(where.base.reshape(-1, 2), where.weights.reshape(-1, 4), self.n_rows)

    def expect(self, c: int, where: Located, read: sparse.csr_array | None = None) -> Array:
        """E[f_c(Z)] at the located cells: shape (n,). ``read``: :meth:`read` of
        ``where``, if already made."""
        return self.combine(c, self.rows(c, where, read))

    def rows(self, c: int, where: Located, read: sparse.csr_array | None = None) -> Array:
        """E[ū(Z_s)] of table c's factor columns at the located cells (S, n, r); field 0's
        folded with the core when :attr:`folded`."""
        S, n, _ = where.base.shape
        read = self.read(where) if read is None else read
        F = (read @ self.tables_[c]).reshape(S, n, -1)
        if where.direct is not None:
            beyond, mean, sd = where.direct
            for s in range(S):
                k = np.flatnonzero(beyond[s])
                if len(k):
                    nodes, U = self._factors[c][s]
                    F[s, k] = hat_expectations(mean[s, k], sd[s, k], nodes) @ U
        return F

    def exact_rows(self, c: int, where: Located) -> Array:
        """Table c's unfolded rows at the located cells (S, n, r), computed as before the
        sparse reads: the 4 rows gathered around each (field, cell), one batched product
        with their weights (:class:`ExactEvaluation`)."""
        S, n, _ = where.base.shape
        G = self._gathered(c, where)
        F = np.matmul(where.weights, G).reshape(S, n, -1)
        self._exact_beyond(c, where, F)
        return F

    def _gathered(self, c: int, where: Located) -> Array:
        """The 4 rows of unfolded table c around each located (field, cell): (S·n, 4, r)."""
        S, n, _ = where.base.shape
        T = self._plain[c]
        b = where.base.reshape(-1, 2)
        rows = np.empty((S * n, 4), dtype=np.int64)
        rows[:, 0], rows[:, 2] = b[:, 0], b[:, 1]
        rows[:, 1], rows[:, 3] = b[:, 0] + 1, b[:, 1] + 1
        return np.take(T, rows.reshape(-1), axis=0).reshape(S * n, 4, T.shape[1])

    def _exact_beyond(self, c: int, where: Located, F: Array) -> None:
        """Cells beyond the tabulated σ, computed directly into F (unfolded rows)."""
        if where.direct is not None:
            beyond, mean, sd = where.direct
            for s in range(F.shape[0]):
                k = np.flatnonzero(beyond[s])
                if len(k):
                    nodes, U = self._plain_factors[c][s]
                    F[s, k] = hat_expectations(mean[s, k], sd[s, k], nodes) @ U

    def evaluate_exact(self, mean: Array, sd: Array) -> ExactEvaluation:
        """:meth:`evaluate` with the arithmetic of before the sparse reads, bit for bit
        (for the planners' reads at their candidates: :class:`ExactEvaluation`)."""
        return ExactEvaluation(self, mean, sd)

    def rows_and_slopes(self, c: int, where: Located) -> tuple[Array, Array]:
        """Table c's unfolded rows (c = 0, 1) and their slopes in ln σ at the located
        cells, (S, n, r) each, from one gather of the 4 rows around each (field, cell)
        and one batched product with their weights: the sensor-aware planners' inputs,
        computed as before the sparse reads (which round differently, by an ulp), so the
        planners' results keep their bits. Since ties are ties (issue 25) rounding no
        longer decides a choice, and reading them from the sparse read instead is a
        change of rounding for :mod:`aslap.eval.paired` to judge."""
        S, n, _ = where.base.shape
        G = self._gathered(c, where)
        w = where.weights[:, 0, :]
        both = np.stack([w, slope_weights(w, self.log_step)], axis=1)
        out = np.matmul(both, G)  # (S·n, 2, r)
        F, dF = out[:, 0].reshape(S, n, -1), out[:, 1].reshape(S, n, -1)
        if where.direct is not None:
            F[:] = np.matmul(where.weights, G).reshape(S, n, -1)
            self._exact_beyond(c, where, F)
        flat = where.below if where.direct is None else where.below | where.direct[0]
        dF[flat] = 0.0
        return F, dF

    def combine(self, c: int, F: Array) -> Array:
        """E[f_c(Z)] from :meth:`rows`: shape (n,)."""
        if self.folded:
            return np.einsum("na,na->n", F[0], F[1])
        return self.contract(c, F)

    def contract(self, c: int, F: Array) -> Array:
        """E[f_c(Z)] from the factor rows F (S, n, r) of :meth:`rows`: shape (n,)."""
        S, n, r = F.shape
        R = F[0] @ self.cores[c].reshape(r, -1)  # (n, r^(S-1))
        for s in range(1, S):
            R = np.einsum("nak,na->nk", R.reshape(n, r, -1), F[s])
        return R[:, 0]

    def contract_varied(self, c: int, F: Array, varied: Array) -> Array:
        """E[f_c(Z)] with field t's factor rows taken from ``varied`` instead of F (both
        (S, n, r)), for every t at once: shape (S, n). One partial contraction per field
        (the core with every other field's rows), then a dot product per cell."""
        S, n, r = F.shape
        core = self.cores[c]
        out = np.empty((S, n))
        if S == 3:
            # Two matrix products of the core with one field's rows each, then cheap
            # contractions (six times faster than a three-operand einsum).
            X = (F[0] @ core.reshape(r, -1)).reshape(n, r, r)  # modes 1, 2 open
            Y = (F[2] @ core.reshape(-1, r).T).reshape(n, r, r)  # modes 0, 1 open
            out[0] = np.einsum("nab,nb,na->n", Y, F[1], varied[0])
            out[1] = np.einsum("nbc,nc,nb->n", X, F[2], varied[1])
            out[2] = np.einsum("nbc,nb,nc->n", X, F[1], varied[2])
            return out
        letters = "abcdefgh"[:S]
        for t in range(S):
            others = [s for s in range(S) if s != t]
            spec = f"{letters}," + ",".join(f"n{letters[s]}" for s in others)
            partial = np.einsum(
                f"{spec}->n{letters[t]}", core, *(F[s] for s in others), optimize=True
            )
            out[t] = np.einsum("na,na->n", partial, varied[t])
        return out

    def evaluate(self, mean: Array, sd: Array) -> TableEvaluation:
        """φ̂'s moments at inputs ``mean``, ``sd`` (S, k), for a g tabulated as tables
        0, 1, 2 = m_g − c, (m_g − c)², v_g."""
        return TableEvaluation(self, mean, sd)

    def mean(self, mean: Array, sd: Array) -> Array:
        """E[f_0(Z)] alone (E[m_g − c]) at inputs (S, k): one table."""
        return self.expect(0, self.locate(np.ascontiguousarray(mean), np.ascontiguousarray(sd)))

    def __call__(self, mean: Array, sd: Array, which: tuple[int, ...] | None = None) -> Array:
        """E[f_c(Z)] at n cells for the tables ``which`` (default all): shape (n, C).

        ``mean`` and ``sd`` have shape (n, S).
        """
        which = tuple(range(len(self.cores))) if which is None else which
        where = self.locate(np.ascontiguousarray(mean.T), np.ascontiguousarray(sd.T))
        return np.stack([self.expect(c, where) for c in which], axis=1)


class TableEvaluation:
    """φ̂'s moments at k (field, cell) inputs read from :class:`GaussianTables` of g
    (tables 0, 1, 2: m_g − c, (m_g − c)², v_g), with what the slopes need kept.

    Attributes
    ----------
    mean : ndarray of shape (k,)
        E[m_g(Z) − c].
    epistemic : ndarray of shape (k,)
        Var[m_g(Z)].
    aleatoric : ndarray of shape (k,)
        E[v_g(Z)].
    """

    def __init__(self, tables: GaussianTables, mean: Array, sd: Array):
        self._tables = tables
        self._where = where = tables.locate(np.ascontiguousarray(mean), np.ascontiguousarray(sd))
        # One sparse read of the located rows, shared by the three tables; the slopes
        # (only the sensor-aware planners want them) are read when asked.
        read = tables.read(where)
        self._F = [tables.rows(c, where, read) for c in (0, 1)]
        self.mean = tables.combine(0, self._F[0])
        second = tables.combine(1, self._F[1])
        self.epistemic = np.maximum(second - self.mean * self.mean, 0.0)
        self.aleatoric = tables.expect(2, where, read)

    def slopes(self) -> Array:
        """∂ Var[m_g] / ∂ ln σ_s for every field s: (S, k), means held fixed (the
        tabulated interpolant's slope, at the cells already located), from the unfolded
        rows (:meth:`GaussianTables.rows_and_slopes`)."""
        E = self._tables
        rows = [E.rows_and_slopes(c, self._where) for c in (0, 1)]
        mean = E.contract(0, rows[0][0])
        dm = [E.contract_varied(c, F, dF) for c, (F, dF) in enumerate(rows)]
        return dm[1] - 2.0 * mean * dm[0]


class ExactEvaluation:
    """φ̂'s moments at a few (field, cell) inputs, computed exactly as before the sparse
    reads of :class:`TableEvaluation` (tables 0 and 1 read with their slope weights in
    one batched product, table 2 with its weights, each core contracted), for the
    planners' reads at their candidates and their what-ifs, so that their results keep
    their bits (the sparse read rounds differently, by an ulp; since issue 25 a near-tie
    is a tie, so that rounding decides no choice, but it still moves the curves' last
    bits). The few cells a planner asks about make this path cheap.

    Attributes: ``mean``, ``epistemic``, ``aleatoric`` as :class:`TableEvaluation`'s.
    """

    def __init__(self, tables: GaussianTables, mean: Array, sd: Array):
        where = tables.locate(np.ascontiguousarray(mean), np.ascontiguousarray(sd))
        F = [tables.rows_and_slopes(c, where)[0] for c in (0, 1)]
        self.mean = tables.contract(0, F[0])
        second = tables.contract(1, F[1])
        self.epistemic = np.maximum(second - self.mean * self.mean, 0.0)
        self.aleatoric = tables.contract(2, tables.exact_rows(2, where))
