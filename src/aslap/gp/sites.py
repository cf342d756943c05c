"""What an observation observes: a field at a cell, plus (for an h_s pseudo-reading) a
weighted residual field at the same cell.

A field's state is the field at the n cells (block 0) followed by residual blocks, one
per source of pseudo-readings (unit-variance fields at the same cells, mean 0; see
:mod:`aslap.belief.team`). A real reading at cell c observes block 0 at c; a pseudo-
reading observes block 0 at c plus w times block j at c, so that pseudo-readings at
nearby places share their error through block j (DESIGN.md: the error of a pseudo-
reading belongs to its place, not to the visit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aslap.gp.incremental import KernelRows

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Sites:
    """k observation sites for each of B missions.

    Attributes
    ----------
    cells : ndarray of shape (B, k)
        Water cell of each site.
    block : ndarray of shape (B, k)
        Residual block observed too (0: none, the field alone).
    weight : ndarray of shape (B, k)
        Weight of the residual term (unused where ``block`` is 0).
    """

    cells: IntArray
    block: IntArray
    weight: Array

    @classmethod
    def at(cls, cells: IntArray) -> Sites:
        """The field alone at cells (B, k)."""
        cells = np.asarray(cells, dtype=np.int64)
        return cls(cells, np.zeros(cells.shape, dtype=np.int64), np.zeros(cells.shape))

    @classmethod
    def of(cls, sites: Sites | IntArray) -> Sites:
        """``sites`` itself, or the field alone at an array of cells."""
        return sites if isinstance(sites, Sites) else cls.at(sites)

    @property
    def residual_weight(self) -> Array:
        """The residual term's weight, 0 where a site has none: (B, k)."""
        return np.where(self.block > 0, self.weight, 0.0)

    @property
    def plain(self) -> bool:
        """Whether every site observes the field alone."""
        return not self.block.any()

    @property
    def shape(self) -> tuple[int, int]:
        return self.cells.shape

    def take(self, index: IntArray) -> Sites:
        """The sites ``index`` (along k)."""
        return Sites(self.cells[:, index], self.block[:, index], self.weight[:, index])

    @staticmethod
    def join(parts: list[Sites]) -> Sites:
        """The sites of ``parts`` side by side (along k)."""
        return Sites(
            np.concatenate([p.cells for p in parts], axis=1),
            np.concatenate([p.block for p in parts], axis=1),
            np.concatenate([p.weight for p in parts], axis=1),
        )


class StatePrior:
    """The block-diagonal prior of a field's state at n cells.

    Parameters
    ----------
    field : KernelRows
        The field's kernel between the cells (block 0; prior mean ``mean``).
    residuals : list of KernelRows
        Blocks 1, 2, …: unit-variance residual fields at the same cells (mean 0).
    mean : float
        The field's prior mean.
    """

    def __init__(self, field: KernelRows, residuals: list[KernelRows], mean: float):
        self.blocks = [field, *residuals]
        self.mean = float(mean)
        self.n = len(field.points)
        self.size = self.n * len(self.blocks)
        self.diag = np.concatenate([b.kernel.diag(b.points) for b in self.blocks]).astype(
            np.float64
        )

    @property
    def points(self) -> Array:
        """The cells' positions (n, d)."""
        return self.blocks[0].points

    def indices(self, sites: Sites) -> tuple[IntArray, IntArray]:
        """State indices of each site's two terms, (B, k) each (the second one is the
        first where the site has no residual term; its weight is then unused)."""
        return sites.cells, sites.cells + self.n * sites.block

    def rows(self, sites: Sites) -> Array:
        """Prior covariance of the site values with every state entry: (B, k, size)."""
        B, k = sites.shape
        first = self.blocks[0].rows(sites.cells.reshape(-1)).reshape(B, k, -1)
        if self.size == self.n:
            return first
        out = np.zeros((B, k, self.size))
        out[:, :, : self.n] = first
        for j in np.unique(sites.block[sites.block > 0]).tolist():
            bi, ki = np.nonzero(sites.block == j)
            K = self.blocks[j].rows(sites.cells[bi, ki])
            out[bi, ki, j * self.n : (j + 1) * self.n] = sites.weight[bi, ki, None] * K
        return out

    def field_rows(self, sites: Sites) -> Array:
        """Prior covariance of the site values with the field at every cell, (B, k, n):
        the field's kernel rows (residual blocks are independent of the field)."""
        B, k = sites.shape
        return self.blocks[0].rows(sites.cells.reshape(-1)).reshape(B, k, -1)

    def between(self, a: Sites, b: Sites) -> Array:
        """Prior covariance between the values of sites a and b: (B, k_a, k_b), the
        field's kernel plus, where two sites share a residual block, w_a w_b times its."""
        out = self.blocks[0].between(a.cells, b.cells)
        if a.plain or b.plain:
            return out
        for j in np.unique(a.block[a.block > 0]).tolist():
            both = (a.block == j)[:, :, None] & (b.block == j)[:, None, :]
            if both.any():
                K = self.blocks[j].between(a.cells, b.cells)
                out += np.where(both, a.weight[:, :, None] * b.weight[:, None, :] * K, 0.0)
        return out

    def gather(self, values: Array, sites: Sites) -> Array:
        """Each site's combination of state entries of ``values``, whose last axis runs
        over the state: (B, size) → (B, k); (B, X, size) → (B, k, X)."""
        first, second = self.indices(sites)
        bi = np.arange(len(first))[:, None]
        if values.ndim == 2:
            out = values[bi, first]
            return out if sites.plain else out + sites.residual_weight * values[bi, second]
        out = values[bi, :, first]  # (B, k, X): advanced indices first
        if sites.plain:
            return out
        return out + sites.residual_weight[..., None] * values[bi, :, second]

    def site_variance(self, sites: Sites) -> Array:
        """Prior variance of the site values, (B, k)."""
        first, second = self.indices(sites)
        out = self.diag[first]
        return out if sites.plain else out + sites.residual_weight**2 * self.diag[second]
