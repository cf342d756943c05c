"""The expected reduction of φ̂'s reducible variance from readings: the information gain
that the sensor-aware planners maximise.

A reading of field t at site c with noise ν lowers t's posterior variance at every cell
x by ΔV_t(x | c) = C_t(x, c)² / (v_t(c) + ν), whatever value is read (fixed kernels): a
closed form, the cross-covariance C from the field's posterior (DESIGN.md, "one
reading"). With h_s a reading of sensor s also makes pseudo-readings of the other fields
at c (with their own sites and noise, :meth:`TeamBelief.observations`), each lowering
its field the same way.

To φ̂: the epistemic part of φ̂'s variance at x, V(x) = Var[m_g(Ẑ(x))], depends on Ẑ's
per-field variances there. Its sensitivity to each, D_t(x) = ∂V/∂v_t, is read from g's
tables once per decision (the derivative of the tabulated expectation, means held
fixed, from the same table rows as φ̂ itself), and the gain of
a set of readings is the linearised reduction Σ_x Σ_t D_t(x) ΔV_t(x) over all water
cells (DESIGN.md's delta method, with the slope taken from the exact tables rather than
from a linearisation of g). The irreducible part of Var φ̂ (g's own variance) drops out,
so it no longer attracts robots. A joint reduction of k readings of one field is
ΔV = C_Pᵀ (Σ_PP + R)⁻¹ C_P, so its gain is Σ_ij [(Σ_PP + R)⁻¹]_ij G_ij with
G_ij = Σ_x D(x) C_i(x) C_j(x): cheap for every path of a lookahead once G is known.

Written by hand: the gains are specific to this model (a GP per field pushed through a
tabulated g), and no library scores or conditions candidate readings this way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from aslap.belief.latent import TabulatedLatent
from aslap.gp.batch import forward_substitution

if TYPE_CHECKING:
    from aslap.belief.team import TeamBelief

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def latent_slopes(belief: TeamBelief) -> Array:
    """D_t(x) = ∂ Var[m_g] / ∂ v_t at every cell of every mission: (B, S, n), from g's
    tables (:meth:`TabulatedLatent.epistemic_slopes`), whatever the mission's
    propagation."""
    latent = belief.latent()
    if not isinstance(latent, TabulatedLatent):
        latent = TabulatedLatent(belief.world.latent_map, belief.zmean(), belief.zsd())
    return latent.epistemic_slopes()


@dataclass
class _FieldTerms:
    """One field's share of a SiteSet: ``rows`` (k,) maps each reading to its row here
    (−1: the reading does not concern the field); over the k_t readings that do, C
    (B, k_t, n), their values' covariance S (B, k_t, k_t), their noise R (B, k_t) and
    ``active`` (B, k_t)."""

    rows: IntArray
    C: Array
    S: Array
    R: Array
    active: NDArray[np.bool_]

    def pivots(self, pos: IntArray) -> Array:
        """S_PP + diag(R_P) for subsets of rows ``pos`` (B, …, K): (B, …, K, K)."""
        B = len(pos)
        bi = np.arange(B).reshape((B,) + (1,) * pos.ndim)
        S = self.S[bi, pos[..., :, None], pos[..., None, :]]
        R = np.take_along_axis(self.R, pos.reshape(B, -1), axis=1).reshape(pos.shape)
        return S + R[..., None] * np.eye(pos.shape[-1])

    def locate(self, index: IntArray) -> tuple[IntArray, NDArray[np.bool_]]:
        """Rows of readings ``index`` (B, …) and whether each concerns the field."""
        pos = self.rows[index]
        on = pos >= 0
        pos = np.where(on, pos, 0)
        B = len(index)
        on &= np.take_along_axis(self.active, pos.reshape(B, -1), axis=1).reshape(pos.shape)
        return pos, on


class SiteSet:
    """Readings the team might take, for B missions: robots of sensors ``kinds`` at
    ``cells`` (both (B, k)), with, for every field they concern, the sites they would
    observe, their noise, their covariance with the field at every cell and with each
    other. :meth:`condition` makes some of them happen (variance only: exact sequential
    conditioning of those covariances, no values needed), so a planner can score the
    others as if those picks had been read, without touching the belief.

    Parameters
    ----------
    belief : TeamBelief
    kinds, cells : ndarrays of shape (B, k)
    """

    def __init__(self, belief: TeamBelief, kinds: IntArray, cells: IntArray):
        self.shape = cells.shape
        self.terms: list[tuple[int, _FieldTerms]] = []
        for t, obs in enumerate(belief.observations(kinds, cells, None)):
            cols = np.flatnonzero(obs.active.any(axis=0))
            if not len(cols):
                continue
            f, sites = belief.fields[t], obs.sites.take(cols)
            rows = np.full(self.shape[1], -1)
            rows[cols] = np.arange(len(cols))
            C, S = f.covariances(sites)
            # Row-major, as condition updates them in place row by row (the covariance
            # form's S is a transposed view; strided in-place updates cost 10× more).
            C, S = np.ascontiguousarray(C), np.ascontiguousarray(S)
            terms = _FieldTerms(
                rows, C, S, f.site_noise(sites) + obs.noise[:, cols], obs.active[:, cols]
            )
            self.terms.append((t, terms))

    def gains(self, D: Array) -> Array:
        """Each reading's gain on its own, Σ_t Σ_x D_t(x) ΔV_t(x | reading): (B, k)."""
        gain = np.zeros(self.shape)
        for t, f in self.terms:
            cols = np.flatnonzero(f.rows >= 0)
            weighted = np.matmul(f.C * f.C, D[:, t, :, None])[..., 0]  # Σ_x D C²
            denom = np.einsum("bkk->bk", f.S) + f.R
            gain[:, cols] += np.where(f.active, weighted / denom, 0.0)
        return gain

    def subset_gains(self, D: Array, block: IntArray, subsets: IntArray) -> Array:
        """The joint gain of reading each subset of blocks of the readings: ``block``
        (B, W), or (B, J, W) for J blocks at once (each robot of a lookahead), indexes
        the k readings (per mission), ``subsets`` (P, K) indexes a block (order within
        a subset does not matter). Σ_t Σ_ij [(S_t,PP)⁻¹]_ij G_t,ij over each subset's
        readings that concern t, G_ij = Σ_x D_t(x) C_i(x) C_j(x). Shape (B, P), or
        (B, J, P).

        The J blocks are stacked along the batch: each block's G is its own (W, n) by
        (n, W) product, as if scored alone, so the gains have the same bits whether the
        blocks come one at a time or together (a lookahead's decisions rest on them:
        two paths over the same two cells in opposite orders gain the same in exact
        arithmetic). Each subset is scored from its readings in a canonical (sorted)
        order, once per distinct subset, so two orders of the same readings score the
        same bits, and tie (:mod:`aslap.planning.ties`)."""
        if block.ndim == 2:
            return self.subset_gains(D, block[:, None], subsets)[:, 0]
        canonical, index = np.unique(np.sort(subsets, axis=1), axis=0, return_inverse=True)
        if len(canonical) < len(subsets) or not np.array_equal(canonical, subsets):
            return self._subset_gains(D, block, canonical)[..., index.reshape(-1)]
        return self._subset_gains(D, block, subsets)

    def _subset_gains(self, D: Array, block: IntArray, subsets: IntArray) -> Array:
        """:meth:`subset_gains` of (B, J, W) blocks for subsets as given."""
        B, J, W = block.shape
        n = D.shape[-1]
        # Blocks per pass: the stacked C rows (and their weighted copy) stay within
        # about 32 MB (32 robots at 10 000 cells would otherwise take 128 MB).
        step = max(1, (2**22) // max(1, B * W * n))
        if J > step:
            return np.concatenate(
                [self._subset_gains(D, block[:, a : a + step], subsets) for a in range(0, J, step)],
                axis=1,
            )
        P, K = subsets.shape
        total = np.zeros((B, J, P))
        bi = np.arange(B)[:, None, None]
        r, c = subsets[:, :, None], subsets[:, None, :]  # (P, K, 1), (P, 1, K)
        for t, f in self.terms:
            pos, on = f.locate(block)  # (B, J, W)
            every = bool(on.all())  # with h_s every reading concerns every field
            Cb = f.C[bi, pos]  # (B, J, W, n)
            if not every:
                Cb = np.where(on[..., None], Cb, 0.0)
            G = (Cb * D[:, t, None, None, :]) @ Cb.swapaxes(-1, -2)  # (B, J, W, W)
            S = f.S[bi[..., None], pos[..., :, None], pos[..., None, :]]  # values' covariance
            R = np.take_along_axis(f.R, pos.reshape(B, -1), axis=1).reshape(pos.shape)
            if not every:
                # A reading that does not concern the field: a unit pivot coupled to nothing.
                S = np.where(on[..., :, None] & on[..., None, :], S, 0.0)
                R = np.where(on, R, 1.0)
            Spp = S[:, :, r, c] + R[:, :, subsets][..., None] * np.eye(K)  # (B, J, P, K, K)
            total += _trace_solve(Spp, G[:, :, r, c])
        return total

    def variance_falls(self, D: Array, cols: IntArray | None = None) -> Array:
        """Each reading's fall of φ̂'s reducible variance at every cell on its own,
        Σ_t D_t(x) ΔV_t(x | reading): (B, k, n), or at each mission's cells ``cols``
        (B, m) only: (B, k, m) (what a goal's score reads, cell by cell; :meth:`gains`
        is its sum over the cells)."""
        B = self.shape[0]
        bi = np.arange(B)[:, None]
        width = D.shape[-1] if cols is None else cols.shape[1]
        out = np.zeros((*self.shape, width))
        for t, f in self.terms:
            rows = np.flatnonzero(f.rows >= 0)
            C, Dt = (f.C, D[:, t]) if cols is None else (_columns(f.C, cols), D[bi, t, cols])
            denom = np.einsum("bkk->bk", f.S) + f.R
            fall = (C * C) * (Dt[:, None, :] / denom[..., None])
            out[:, rows] += np.where(f.active[..., None], fall, 0.0)
        return out

    def subset_scores(
        self,
        D: Array,
        block: IntArray,
        subsets: IntArray,
        score: Callable[[Array], Array],
        cols: IntArray | None = None,
    ) -> Array:
        """``score`` of the joint variance falls at every cell, Σ_t D_t(x) ΔV_t(x | subset),
        of reading each subset of each block (as :meth:`subset_gains`: ``block`` (B, J, W)
        or (B, W), ``subsets`` (P, K)): ``score`` maps falls (B, J, P', n) to (B, J, P'),
        or falls at each mission's cells ``cols`` (B, m) only, (B, J, P', m). Shape
        (B, J, P) or (B, P). Each subset is scored once, in canonical order."""
        B = len(block)
        if cols is None:
            cols = np.broadcast_to(np.arange(D.shape[-1]), (B, D.shape[-1]))
        if block.ndim == 2:
            return self.subset_scores(D, block[:, None], subsets, score, cols)[:, 0]
        canonical, index = np.unique(np.sort(subsets, axis=1), axis=0, return_inverse=True)
        B, J, W = block.shape
        P, K = canonical.shape
        m = cols.shape[1]
        # Subsets per pass: the readings' covariance rows of a pass within ~32 MB.
        step = max(1, (2**22) // max(1, B * J * K * m))
        out = np.concatenate(
            [
                score(self._subset_falls(D, block, canonical[a : a + step], cols))
                for a in range(0, P, step)
            ],
            axis=-1,
        )
        return out[..., index.reshape(-1)]

    def _subset_falls(self, D: Array, block: IntArray, subsets: IntArray, cols: IntArray) -> Array:
        """Σ_t D_t(x) c_Pᵀ (S_PP + R_P)⁻¹ c_P at each mission's cells x of ``cols`` (B, m):
        (B, J, P, m); closed forms for one or two readings per subset, LAPACK beyond."""
        B, J, W = block.shape
        P, K = subsets.shape
        total = np.zeros((B, J, P, cols.shape[1]))
        bi = np.arange(B)[:, None, None]
        r, c = subsets[:, :, None], subsets[:, None, :]
        Dc = D[np.arange(B)[:, None, None], np.arange(D.shape[1])[None, :, None], cols[:, None, :]]
        for t, f in self.terms:
            pos, on = f.locate(block)  # (B, J, W)
            Cb = np.where(on[..., None], _columns(f.C, cols)[bi, pos], 0.0)  # (B, J, W, m)
            S = f.S[bi[..., None], pos[..., :, None], pos[..., None, :]]
            S = np.where(on[..., :, None] & on[..., None, :], S, 0.0)
            R = np.take_along_axis(f.R, pos.reshape(B, -1), axis=1).reshape(pos.shape)
            R = np.where(on, R, 1.0)  # a reading that does not concern t: a unit pivot
            Spp = S[:, :, r, c] + R[:, :, subsets][..., None] * np.eye(K)  # (B, J, P, K, K)
            if K == 1:
                fall = Cb[:, :, subsets[:, 0]] ** 2 / Spp[..., 0, 0, None]
            elif K == 2:
                fall = _pair_falls(Cb[:, :, subsets[:, 0]], Cb[:, :, subsets[:, 1]], Spp)
            else:
                Cp = Cb[:, :, subsets]  # (B, J, P, K, n)
                fall = (Cp * np.linalg.solve(Spp, Cp)).sum(axis=-2)
            fall *= Dc[:, t, None, None, :]
            total += fall
        return total

    def joint_fall(self, D: Array, cols: IntArray | None = None) -> Array:
        """A bound on the fall of φ̂'s reducible variance at every cell from any subset of
        the readings: Σ_t max(D_t(x), 0) ΔV_t(x | all of them), (B, n), or at each
        mission's cells ``cols`` (B, m) only. No subset, in any order, lowers a field's
        variance more than all the readings together (a GP's variance only falls with
        more readings), and a field whose slope is negative only lessens the fall."""
        B = self.shape[0]
        bi = np.arange(B)[:, None]
        out = np.zeros((B, D.shape[-1] if cols is None else cols.shape[1]))
        for t, f in self.terms:
            on = f.active
            k = on.shape[1]
            S = np.where(on[:, :, None] & on[:, None, :], f.S, 0.0)
            S = S + np.where(on, f.R, 1.0)[:, :, None] * np.eye(k)
            L = np.linalg.cholesky(S)
            C, Dt = (f.C, D[:, t]) if cols is None else (_columns(f.C, cols), D[bi, t, cols])
            W = _solve_lower(L, np.where(on[..., None], C, 0.0))
            out += np.maximum(Dt, 0.0) * np.einsum("bkn,bkn->bn", W, W)
        return out

    def condition(self, picks: IntArray, D: Array | None = None) -> Array | None:
        """Make the readings ``picks`` (B, p) (indices into the k) happen, in place.
        With slopes ``D``: returns their joint fall of φ̂'s reducible variance at every
        cell, Σ_t D_t(x) ΔV_t(x | picks), (B, n)."""
        B, p = picks.shape
        bi = np.arange(B)[:, None]
        fallen = None if D is None else np.zeros((B, D.shape[-1]))
        for t, f in self.terms:
            pos, on = f.locate(picks)
            if not on.any():
                continue
            every = bool(on.all())
            mask = on[:, :, None] & on[:, None, :]
            Spp = np.where(mask, f.pivots(pos), 0.0)
            L = np.linalg.cholesky(Spp + np.eye(p) * ~on[:, :, None])
            Cp, Sp = f.C[bi, pos], f.S[bi, pos]  # (B, p, n), (B, p, k_t): copies
            if not every:
                Cp, Sp = np.where(on[..., None], Cp, 0.0), np.where(on[..., None], Sp, 0.0)
            Wc = _solve_lower(L, Cp)  # (B, p, n)
            Ws = _solve_lower(L, Sp)  # (B, p, k_t)
            if fallen is not None:
                fallen += D[:, t] * np.einsum("bpn,bpn->bn", Wc, Wc)
            # In place (the same differences as new arrays; no fresh pages per pick).
            f.C -= Ws.transpose(0, 2, 1) @ Wc
            f.S -= Ws.transpose(0, 2, 1) @ Ws
        return fallen


def _pair_falls(c0: Array, c1: Array, S: Array) -> Array:
    """c_Pᵀ S⁻¹ c_P for pairs of readings, (d c0² − 2b c0 c1 + a c1²)/(ad − b²) with
    S = [[a, b], [b, d]] (…, 2, 2) and the readings' covariances with the cells c0, c1
    (…, m); in place, in the order of that formula (the same bits as written out)."""
    a, b, d = (S[..., i, j, None] for i, j in ((0, 0), (0, 1), (1, 1)))
    out = d * c0
    out *= c0
    cross = (2.0 * b) * c0
    cross *= c1
    out -= cross
    cross = a * c1
    cross *= c1
    out += cross
    out /= a * d - b * b
    return out


def _columns(C: Array, cols: IntArray) -> Array:
    """C (B, k, n) at each mission's cells ``cols`` (B, m): (B, k, m)."""
    return np.take_along_axis(C, cols[:, None, :], axis=2)


def _trace_solve(S: Array, G: Array) -> Array:
    """tr(S⁻¹ G) for stacks of small symmetric positive definite S and symmetric G
    (…, K, K): in closed form for K ≤ 2 (a team's lookahead of one or two moves), by
    LAPACK beyond."""
    K = S.shape[-1]
    if K == 1:
        return G[..., 0, 0] / S[..., 0, 0]
    if K == 2:
        a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
        return (d * G[..., 0, 0] - 2.0 * b * G[..., 0, 1] + a * G[..., 1, 1]) / (a * d - b * b)
    return np.trace(np.linalg.solve(S, G), axis1=-2, axis2=-1)


def _solve_lower(L: Array, R: Array) -> Array:
    """L⁻¹ R for lower-triangular L (B, p, p) and R (B, p, ·), p small."""
    X = np.empty_like(R)
    forward_substitution(L, R, np.zeros(R.shape[:2]), X, np.empty(R.shape[:2]))
    return X
