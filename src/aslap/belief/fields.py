"""Ẑ's fields: one posterior protocol over the three batched GP forms, and the rule that
picks a form.

Every form keeps, for B missions at once, the exact (or, for the sparse form, inducing-
cell) Gaussian-process posterior of one observable field at the n water cells:

* :class:`~aslap.gp.batch.BatchGP` — the whitened cross-covariance V (m × n per
  mission), O(k·m·n) per update of k readings;
* :class:`~aslap.gp.batch.BatchCovarianceGP` — the posterior covariance Σ (n × n),
  O(k·n²) per update whatever the number m of readings;
* :class:`~aslap.gp.sparse.BatchSparseGP` — the field through inducing cells (FITC
  readings), O(k·n·u), for large grids with many readings.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from aslap.gp.batch import BatchCovarianceGP, BatchGP
from aslap.gp.sites import Sites, StatePrior
from aslap.gp.sparse import BatchSparseGP
from aslap.world.scenario import World

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


class FieldPosterior(Protocol):
    """The posterior of one observable field for B missions at the n water cells.

    Attributes
    ----------
    mean, var : ndarray of shape (B, n)
        Posterior means and variances at every cell.
    """

    mean: Array
    var: Array

    @property
    def n_observations(self) -> int: ...

    def add(self, sites: Sites | IntArray, y: Array, noise: Array) -> None:
        """Condition mission b on observations y[b] at sites (or cells) [b] with noise
        variances noise[b], all of shape (B, k)."""
        ...

    def cross_covariance(self, sites: Sites | IntArray) -> Array:
        """Posterior covariance between the site values (B, k) and the field at every
        cell: (B, k, n). An observation at a site with noise ν lowers the variance at
        every cell by its square over (:meth:`site_variance` + :meth:`site_noise` + ν)."""
        ...

    def site_covariance(self, a: Sites | IntArray, b: Sites | IntArray) -> Array:
        """Posterior covariance between two sets of site values: (B, k_a, k_b)."""
        ...

    def covariances(self, sites: Sites | IntArray) -> tuple[Array, Array]:
        """:meth:`cross_covariance` of the sites and :meth:`site_covariance` of the sites
        with themselves, with the same bits as the two calls (a form may share work)."""
        ...

    def site_variance(self, sites: Sites | IntArray) -> Array:
        """Posterior variance of the site values (without noise): (B, k)."""
        ...

    def site_noise(self, sites: Sites | IntArray) -> Array:
        """Noise the form itself adds to an observation at the sites (the sparse form's
        FITC residual; 0 for the exact forms): (B, k)."""
        ...

    def observations(self, b: int) -> tuple[Array, Array, Array]:
        """Mission b's conditioning record: positions (m, 2), values (m,), noise (m,)."""
        ...


@dataclass(frozen=True)
class FormRule:
    """When each form is used (see :func:`field_posterior`).

    Attributes
    ----------
    covariance_ratio : float
        Keep Σ once a field's readings will exceed this many times the cells.
    covariance_bytes : int
        ... if the batch's covariances fit in this much memory.
    sparse_from_cells : float
        Grids of at least this many cells may use the sparse form.
    """

    covariance_ratio: float = 2.0
    covariance_bytes: int = 2**30
    sparse_from_cells: float = 4096


DEFAULT_RULE = FormRule()


FORMS = {"whitened": BatchGP, "covariance": BatchCovarianceGP, "sparse": BatchSparseGP}


def form_of(field: FieldPosterior) -> str:
    """The name of a field's form (a key of :data:`FORMS`)."""
    return next(name for name, cls in FORMS.items() if type(field) is cls)


def field_posterior(
    world: World,
    s: int,
    batch: int,
    capacity: int,
    rule: FormRule = DEFAULT_RULE,
    sources: tuple[int, ...] = (),
) -> BatchGP | BatchCovarianceGP | BatchSparseGP:
    """The form for field s of B missions that will take at most ``capacity`` readings.

    ``sources``: the sensors whose h_s pseudo-readings of s carry a place error; each
    gets a residual block in the state (block j + 1 for ``sources[j]``).

    V while the readings are few; Σ once they outnumber ``rule.covariance_ratio`` times
    the state's size (the same exact posterior either way, cheaper per update); on grids
    of at least ``rule.sparse_from_cells`` cells, with many readings, the sparse form (u
    inducing cells: it pays once the readings outnumber twice the inducing cells, or
    when V would not fit in memory).
    """
    n = world.grid.n_cells
    size = n * (1 + len(sources))
    form = "covariance" if _covariance_pays(capacity, size, batch, rule) else "whitened"
    if n >= rule.sparse_from_cells:
        bases = [world.inducing_basis(s)] + [world.inducing_basis(s, j) for j in sources]
        u = sum(len(b.inducing) for b in bases)
        if 4 * u <= size and (
            capacity > 2 * u or batch * capacity * size * 8 > rule.covariance_bytes
        ):
            form = "sparse"
    return make_form(world, s, batch, capacity, sources, form)


def _covariance_pays(observations: int, size: int, batch: int, rule: FormRule) -> bool:
    return (
        observations > rule.covariance_ratio * size
        and batch * size * size * 8 <= rule.covariance_bytes
    )


def make_form(
    world: World, s: int, batch: int, capacity: int, sources: tuple[int, ...], form: str
) -> BatchGP | BatchCovarianceGP | BatchSparseGP:
    """Field s's prior in the form named ``form`` (a key of :data:`FORMS`)."""
    model = world.spatial[s]
    if form == "sparse":
        bases = [world.inducing_basis(s)] + [world.inducing_basis(s, j) for j in sources]
        return BatchSparseGP(bases, model.mean, batch, capacity)
    prior = StatePrior(
        world.kernel_rows[s], [world.residual_rows(j, s) for j in sources], model.mean
    )
    return FORMS[form](prior, batch, capacity)


def settle(field: FieldPosterior, rule: FormRule = DEFAULT_RULE) -> FieldPosterior:
    """The field in the form the rule picks for the observations it holds now: V turns
    into Σ once they outnumber ``rule.covariance_ratio`` times the state's size (the
    same posterior; what a simulation that knew its horizon would have chosen at the
    start). A field session, whose length nobody knows, grows into it."""
    if isinstance(field, BatchGP) and _covariance_pays(
        field.n_observations, field.prior.size, field.batch, rule
    ):
        return field.to_covariance()
    return field
