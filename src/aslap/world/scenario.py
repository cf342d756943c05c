"""Build a :class:`World` from a scenario configuration: survey → grid, truth, models.

Data flow (DESIGN.md): the survey is normalised with one min–max scaler per quantity;
its track's concave hull is the water; a GP regression of each quantity on the survey,
predicted at the water cells' centres, is the ground truth; the same history trains the
spatial kernels of the observables, g, and h_s.
"""

from __future__ import annotations

import ctypes
import dataclasses
import gc
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import NDArray

from aslap.config import ScenarioConfig
from aslap.data.fetch import DATASETS, cached_path
from aslap.data.survey import Survey, load_survey
from aslap.data.synthetic import mission_day_fields, synthetic_survey
from aslap.errors import InputError
from aslap.gp import arrays, fit, kernels
from aslap.gp.fit import SpatialModel, dense_posterior_mean, fit_gp, pool_samples
from aslap.gp.incremental import KernelRows
from aslap.gp.kernels import RBF
from aslap.gp.sparse import InducingBasis, inducing_cells
from aslap.io import sha256_file, sha256_hex
from aslap.models.correlation import CorrelationModel, ResidualModel
from aslap.models.discrepancy import DiscrepancyPrior, survey_discrepancy
from aslap.models.latent_map import LatentMap
from aslap.world.area import Area
from aslap.world.grid import Grid, make_grid, survey_region
from aslap.world.metrics import mse
from aslap.world.scaler import MinMaxScaler
from aslap.world.splits import fit_mask

Array = NDArray[np.float64]

DISCREPANCY_KEY = 0xD17A  # the stream of δ's prior fit (g's held-out fits, the subset)


@dataclass(frozen=True)
class World:
    """Everything a mission needs, in normalised units.

    Attributes
    ----------
    survey : Survey
        The (physical-unit) history the world was built from.
    grid : Grid
        n water cells.
    scalers : dict of str to MinMaxScaler
        One per quantity (observables and latent).
    truth : ndarray of shape (n, S)
        Normalised observable fields at the cell centres (gt_0 … gt_{S-1}).
    latent_truth : ndarray of shape (n,)
        Normalised latent field at the cell centres (the paper's gt_2).
    spatial : tuple of SpatialModel
        The "known" spatial prior of each observable (kernel in metres, sensor noise,
        prior mean), fitted offline.
    latent_spatial : SpatialModel
        The latent's spatial fit, used only to interpolate its ground truth.
    latent_map : LatentMap
        g.
    correlations : tuple of CorrelationModel
        h_s per sensor type s (empty when S = 1).
    residuals : dict of (int, int) to ResidualModel
        How the error of h_s's pseudo-readings of field t is spread in space, by (s, t).
    kernel_rows : tuple of KernelRows
        Each field's kernel between cell centres (computed on first use by missions).
    """

    survey: Survey
    grid: Grid
    scalers: dict[str, MinMaxScaler]
    truth: Array
    latent_truth: Array
    spatial: tuple[SpatialModel, ...]
    latent_spatial: SpatialModel
    latent_map: LatentMap
    correlations: tuple[CorrelationModel, ...]
    residuals: dict[tuple[int, int], ResidualModel] = field(default_factory=dict)
    fit_keep: NDArray[np.bool_] | None = field(default=None, repr=False, compare=False)
    kernel_rows: tuple[KernelRows, ...] = field(default=(), init=False, repr=False, compare=False)

    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def inducing_basis(self, s: int, source: int | None = None) -> InducingBasis:
        """Field s's inducing cells (within a third of its length scale of every cell)
        and their projection, computed on first use (large grids only); with ``source``,
        those of the place part of h_source's errors on s, within one length scale of
        every cell (the residual is short-ranged, about a cell on Lac Hertel's default
        grid: a third of it would keep nearly every cell of a fine grid; what the coarser
        cover misses is FITC noise)."""
        key = ("inducing", s, source)
        if key not in self._cache:
            rows = self.kernel_rows[s] if source is None else self.residual_rows(source, s)
            ls = float(np.max(np.atleast_1d(rows.kernel.length_scale)))
            spacing = ls / 3 if source is None else ls
            self._cache[key] = InducingBasis(rows, inducing_cells(rows.points, spacing))
        return self._cache[key]

    def residual_rows(self, source: int, target: int) -> KernelRows:
        """The unit-variance kernel of the place part of h_source's errors on field
        target, between cell centres (computed on first use, shared by every mission)."""
        key = ("residual", source, target)
        if key not in self._cache:
            model = self.residuals[(source, target)]
            self._cache[key] = KernelRows(RBF(1.0, model.length_scale), self.grid.centres)
        return self._cache[key]

    def __post_init__(self) -> None:
        # Per field, the spatial kernel's rows between cell centres, computed by the
        # missions' GPs on first use and shared by every mission on this world.
        rows = tuple(KernelRows(m.kernel, self.grid.centres) for m in self.spatial)
        object.__setattr__(self, "kernel_rows", rows)

    def with_spatial(self, spatial: tuple[SpatialModel, ...]) -> World:
        """This world with other field models (online kernels): the same survey, grid,
        truth, g and h_s; δ's prior and h_s's residual kernels carried over."""
        out = dataclasses.replace(self, spatial=tuple(spatial))
        out._cache.update(
            {k: v for k, v in self._cache.items() if k == "discrepancy" or k[0] == "residual"}
        )
        return out

    def use_discrepancy_prior(self, prior: DiscrepancyPrior) -> None:
        """Take δ's prior as given (a field session keeps the one it started with)
        instead of fitting it from the survey on first use."""
        self._cache["discrepancy"] = prior

    def discrepancy_prior(self) -> DiscrepancyPrior:
        """δ's prior, g's error as a spatial GP (:func:`~aslap.models.discrepancy.
        survey_discrepancy`), from the samples the models were learned from
        (``fit_keep``), computed on first use and seeded by the survey alone."""
        if "discrepancy" not in self._cache:
            keep = self.fit_keep if self.fit_keep is not None else slice(None)
            xy = self.survey.xy[keep]
            Z = np.stack(
                [self.scalers[k].transform(self.survey.column(k))[keep] for k in self.observables],
                axis=1,
            )
            phi = self.scalers[self.latent].transform(self.survey.column(self.latent))[keep]
            rng = np.random.default_rng(np.random.SeedSequence([len(phi), DISCREPANCY_KEY]))
            prior = survey_discrepancy(xy, Z, phi, rng)
            # A δ shorter than two cells cannot be mapped on this grid: what the survey
            # shows below that (errors correlated along its track) is left to the
            # prior's width and the mission's latent readings.
            floor = 2.0 * float(max(self.grid.cell))
            if prior.length_scale < floor:
                prior = dataclasses.replace(
                    prior,
                    length_scale=floor,
                    source=f"{prior.source}; length scale {prior.length_scale:.3g} m raised "
                    f"to two cells, {floor:.3g} m",
                )
            self._cache["discrepancy"] = prior
        return self._cache["discrepancy"]

    @property
    def observables(self) -> tuple[str, ...]:
        return self.survey.observables

    @property
    def latent(self) -> str:
        return self.survey.latent

    @property
    def n_sensors(self) -> int:
        """S, the number of sensor types (observable fields)."""
        return len(self.survey.observables)

    def describe(self) -> dict:
        """What the world was built from and its grid, JSON-ready (for result files)."""
        g = self.grid
        return {
            "source": self.survey.source,
            "crs": self.survey.crs,
            "source_sha256": self.source_checksum(),
            "samples": self.survey.n_samples,
            "dropped_rows": self.survey.dropped,
            "observables": list(self.observables),
            "latent": self.latent,
            "grid": {
                "shape": list(g.shape),
                "cell_m": list(g.cell),
                "origin_m": list(g.origin),
                "water_cells": g.n_cells,
            },
            "units": {k: {"low": s.low, "high": s.high} for k, s in self.scalers.items()},
        }

    def source_checksum(self) -> str:
        """SHA-256 of the survey file the world was built from; for a generated survey
        (no file), of its samples: positions then values, float64 bytes."""
        src = Path(self.survey.source)
        if self.survey.source != "synthetic" and src.is_file():
            return sha256_file(src)
        xy = np.ascontiguousarray(self.survey.xy, dtype=np.float64).tobytes()
        values = np.ascontiguousarray(self.survey.values.to_numpy(np.float64)).tobytes()
        return sha256_hex(xy + values)

    def oracle_floor(self) -> float:
        """MSE of g's mean applied to the true observables at every cell: the error no
        sampling can remove (g is not the truth's generating process)."""
        m, _ = self.latent_map.predict(self.truth)
        return mse(self.latent_truth, m)


def load_scenario_survey(cfg: ScenarioConfig) -> Survey:
    """The survey a scenario names: synthetic, a cached dataset, or a CSV path."""
    if cfg.data == "synthetic":
        return synthetic_survey(cfg.seed, cfg.observables, cfg.latent)
    path = cached_path(cfg.data) if cfg.data in DATASETS else Path(cfg.data)
    return load_survey(
        path, cfg.observables, cfg.latent, lat_column=cfg.lat_column, lon_column=cfg.lon_column
    )


def release_memory() -> None:
    """Give the heap freed by the offline fits back to the operating system.

    The fits' temporaries (kernel matrices of thousands of points, the propagation tables'
    FFTs) are freed but, under glibc's adaptive allocation thresholds, stay in the
    process's heap: about 100 MB of resident memory that the main process would hold
    while the mission workers run. glibc only (elsewhere nothing happens).
    """
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _water(survey: Survey, area: Area | None) -> tuple[shapely.Geometry, shapely.Geometry | None]:
    """The water's region and exclusions: the survey track's concave hull, or ``area``
    (which must hold a survey sample) projected to the survey's CRS."""
    if area is None:
        return survey_region(survey.xy), None
    region, exclusions = area.project(survey.crs)
    inside = int(shapely.contains_xy(region, survey.xy[:, 0], survey.xy[:, 1]).sum())
    if inside == 0:
        raise InputError(
            f"{area.source}: no survey sample lies inside the area; is it the same lake "
            f"as {survey.source}?"
        )
    return region, exclusions


def _fit_spatial(
    xy: Array,
    norm: dict[str, Array],
    names: list[str] | tuple[str, ...],
    rng: np.random.Generator,
    extent: float,
) -> dict[str, SpatialModel]:
    """Each named quantity's GP regression on the samples, in the order of ``names``."""
    return {
        k: fit_gp(
            xy, norm[k], rng, length_scale=extent / 5, length_bounds=(extent / 200, 5 * extent)
        )
        for k in names
    }


def _ground_truth(
    spatial: dict[str, SpatialModel], xy: Array, norm: dict[str, Array], grid: Grid
) -> dict[str, Array]:
    """Each quantity's posterior mean at the cell centres, from every sample."""
    # Ground truth from every sample, pooled in squares of 1/32 of each field's length
    # scale (pool_samples: exact for co-located samples, (size/ℓ)² otherwise).
    # Kept in the user cache between runs (aslap.gp.arrays): the dense solves are most
    # of a world's build once the fits are cached.
    truth_all = {}
    for k, model in spatial.items():
        pos, val, counts = pool_samples(xy, norm[k], float(model.kernel.length_scale) / 32)
        args = (model, pos, val[:, 0], grid.centres, model.noise / counts)
        (truth_all[k],) = arrays.cached(
            "truth",
            [fit.__file__, kernels.__file__],
            model.to_dict(),
            args[1:],
            lambda args=args: [dense_posterior_mean(*args)],
        )
    return truth_all


def _team_models(
    Z: Array, latent: Array, xy: Array, prior_sd: Array, rng: np.random.Generator
) -> tuple[LatentMap, tuple[CorrelationModel, ...], dict[tuple[int, int], ResidualModel]]:
    """g, the h_s (for S > 1) and their errors' spread, learned from observables ``Z``
    and the ``latent`` at positions ``xy`` (drawing from ``rng`` in that order)."""
    g = LatentMap().fit(Z, latent, rng, input_sd=prior_sd)
    S = Z.shape[1]
    h = tuple(CorrelationModel().fit(Z, s, rng) for s in range(S)) if S > 1 else ()
    residuals = {
        (s, t): ResidualModel.fit(h[s], Z, xy, t, rng) for s in range(len(h)) for t in h[s].targets_
    }
    return g, h, residuals


def _mission_day_truth(
    cfg: ScenarioConfig, survey: Survey, scalers: dict[str, MinMaxScaler], grid: Grid
) -> dict[str, Array]:
    """Each quantity's noise-free value on the mission day at the cell centres, in the
    survey's normalised units (a shifted field may leave [0, 1])."""
    if survey.source != "synthetic":
        raise InputError(
            "--mission-day needs the synthetic scenario (on real data use --fit-split)"
        )
    day = mission_day_fields(cfg.seed, cfg.mission_day, grid.centres)
    return {k: scalers[k].transform(day[k]) for k in scalers}


def build_world(
    cfg: ScenarioConfig, survey: Survey | None = None, area: Area | None = None
) -> World:
    """Grid, ground truth and learned models for a scenario (seeded by ``cfg.seed``).

    ``area``: the water is this area (minus its exclusions) instead of the concave hull
    of the survey's track.

    The scalers, the water, and the ground truth (each quantity's GP regression on every
    sample, with its own fitted kernel) come from the whole survey; the models the team
    is given come from the part ``cfg.fit_split`` keeps (:mod:`aslap.world.splits`).
    With ``cfg.mission_day`` > 0 (synthetic only) the truth is instead the mission
    day's noise-free fields at the cell centres (:func:`_mission_day_truth`); the
    models are the same.
    """
    survey = survey if survey is not None else load_scenario_survey(cfg)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0xA51A]))
    names = [*survey.observables, survey.latent]
    scalers = {k: MinMaxScaler.fit(survey.column(k)) for k in names}
    norm = {k: scalers[k].transform(survey.column(k)) for k in names}

    region, exclusions = _water(survey, area)
    grid = make_grid(
        region, cfg.grid, cfg.cell_size, cfg.default_cells_long_side, exclusions=exclusions
    )
    xy = survey.xy
    extent = float(max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1])))
    spatial = _fit_spatial(xy, norm, names, rng, extent)
    if cfg.mission_day > 0:
        truth_all = _mission_day_truth(cfg, survey, scalers, grid)
    else:
        truth_all = _ground_truth(spatial, xy, norm, grid)
    truth = np.stack([truth_all[k] for k in survey.observables], axis=1)

    # The models the team is given (spatial kernels, g, h_s, their errors) are learned
    # from the part of the survey the fit split keeps (all of it by default).
    keep = fit_mask(xy, cfg.fit_split)
    if not keep.all():
        xy = xy[keep]
        norm = {k: v[keep] for k, v in norm.items()}
        spatial = _fit_spatial(xy, norm, survey.observables, rng, extent) | {
            survey.latent: spatial[survey.latent]
        }
    Z = np.stack([norm[k] for k in survey.observables], axis=1)
    prior_sd = np.sqrt([spatial[k].kernel.amplitude for k in survey.observables])
    g, h, residuals = _team_models(Z, norm[survey.latent], xy, prior_sd, rng)
    release_memory()
    return World(
        survey=survey,
        grid=grid,
        scalers=scalers,
        truth=truth,
        latent_truth=truth_all[survey.latent],
        spatial=tuple(spatial[k] for k in survey.observables),
        latent_spatial=spatial[survey.latent],
        latent_map=g,
        correlations=h,
        residuals=residuals,
        fit_keep=keep,
    )
