"""A model learned once from a survey and kept as data: ``model.json`` plus one ``.npz``.

Everything a mission needs is in it: the grid and its water mask, the CRS, the scalers,
the spatial kernels and sensor noise, g and h_s (with the errors of their pseudo-
readings), the area, and the survey's own gridded truth and samples (for rehearsals,
:mod:`aslap.field.replay`). Nothing is pickled: numbers go to JSON (floats round-trip
exactly), arrays to an ``.npz`` read with ``allow_pickle=False``, and the tables of g are
rebuilt on load from what determines them, so predictions are identical.

The folder is updated safely: the arrays go to a new file named by its SHA-256, then
``model.json`` (which names that file and its hash) replaces the old one atomically, and
only then is the previous arrays file removed. A crash at any point leaves a complete
model, the old or the new one. Reading it back, whatever others did to the files, is
:mod:`aslap.field.manifest`'s work.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pyproj import Transformer

from aslap.config import ScenarioConfig, to_dict
from aslap.data.survey import Survey
from aslap.field.manifest import (
    ARRAYS_NAME,
    KIND,
    MANIFEST,
    SCHEMA,
    arrays_file,
    read_manifest,
    read_model,
)
from aslap.io import atomic_write, prepare_out_dir, sha256_hex, write_json
from aslap.models.discrepancy import DiscrepancyPrior
from aslap.version import __version__
from aslap.world.grid import survey_region
from aslap.world.scenario import World, build_world

# The names callers have always taken from here; manifest.py reads what this module writes.
__all__ = ["ARRAYS_NAME", "MANIFEST", "Model", "arrays_file", "read_manifest"]


@dataclass(frozen=True)
class Model:
    """A world without the need to refit it: see the module notes.

    Attributes
    ----------
    world : World
        The grid, the models and (for rehearsals) the survey's gridded truth.
    scenario : ScenarioConfig
        How it was built.
    region : shapely geometry
        The area in the world's CRS, exclusions already cut out.
    exclusions : shapely geometry or None
        Never entered.
    area_source : str or None
        The ``--area`` file, or None (the concave hull of the survey's track).
    data_sha256 : str or None
        The survey file's hash (None for the synthetic scenario).
    """

    world: World
    scenario: ScenarioConfig
    region: shapely.Geometry
    exclusions: shapely.Geometry | None
    area_source: str | None
    data_sha256: str | None

    # ------------------------------------------------------------------ building it
    @classmethod
    def fit(cls, scenario: ScenarioConfig, area=None, survey: Survey | None = None) -> Model:
        """Learn a model from the survey ``scenario`` names (``area``: an
        :class:`~aslap.world.area.Area` instead of the track's concave hull; ``survey``:
        the survey already loaded)."""
        world = build_world(scenario, survey, area=area)
        if area is None:
            region, exclusions = survey_region(world.survey.xy), None
        else:
            region, exclusions = area.project(world.survey.crs)
        path = Path(world.survey.source)
        digest = sha256_hex(path.read_bytes()) if path.is_file() else None
        return cls(
            world, scenario, region, exclusions, None if area is None else area.source, digest
        )

    def use_discrepancy_prior(self, prior: DiscrepancyPrior) -> None:
        """Make ``prior`` the world's δ prior (:meth:`World.discrepancy_prior`) instead
        of fitting it again from the survey.

        The fit takes seconds to tens of seconds on a real lake (g refitted on five
        strips of the survey), and a session's commands are each a fresh process, so a
        session fits δ's prior once, at ``session new``, keeps it in ``session.json``,
        and gives it back here on every open: each command skips the fit, and a session
        keeps the prior it started with whatever a later aslap would fit."""
        self.world.use_discrepancy_prior(prior)

    # ------------------------------------------------------------------ coordinates
    @property
    def crs(self) -> str:
        return self.world.survey.crs

    def _transformer(self, inverse: bool) -> Transformer:
        """WGS 84 ↔ the world's CRS, built once (building one costs more than using it)."""
        cache = self.__dict__.setdefault("_transformers", {})
        if inverse not in cache:
            a, b = ("EPSG:4326", self.crs) if not inverse else (self.crs, "EPSG:4326")
            cache[inverse] = Transformer.from_crs(a, b, always_xy=True)
        return cache[inverse]

    def to_metres(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """WGS 84 degrees to the world's CRS (metres)."""
        x, y = self._transformer(False).transform(
            np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)
        )
        return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)

    def to_degrees(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """The world's CRS (metres) to WGS 84 (lat, lon)."""
        lon, lat = self._transformer(True).transform(
            np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        )
        return np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64)

    def cells_of(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """The water cell of each fix and whether the fix is inside the area (cell −1
        outside). A fix inside the area but in a cell that is not water (its centre
        outside the area, or the cell touching an exclusion) goes to the nearest water
        cell centre."""
        x, y = self.to_metres(lat, lon)
        inside = shapely.contains_xy(self.region, x, y)
        g = self.world.grid
        col = np.floor((x - g.origin[0]) / g.cell[0]).astype(np.int64)
        row = np.floor((y - g.origin[1]) / g.cell[1]).astype(np.int64)
        on = inside & (row >= 0) & (row < g.shape[0]) & (col >= 0) & (col < g.shape[1])
        cells = np.full(len(x), -1, dtype=np.int64)
        cells[on] = g.index[row[on], col[on]]
        lost = inside & (cells < 0)
        if lost.any():
            d = (x[lost, None] - g.centres[None, :, 0]) ** 2
            d += (y[lost, None] - g.centres[None, :, 1]) ** 2
            cells[lost] = np.argmin(d, axis=1)
        return cells, inside

    def cell_degrees(self, cells) -> tuple[np.ndarray, np.ndarray]:
        """(lat, lon) of water cells' centres."""
        c = self.world.grid.centres[np.asarray(cells, dtype=np.int64)]
        return self.to_degrees(c[:, 0], c[:, 1])

    # ------------------------------------------------------------------ saving it
    def save(self, folder: str | Path) -> Path:
        """Write the model into ``folder`` (see the module notes); returns the manifest."""
        folder = prepare_out_dir(Path(folder))
        meta, arrays = self._state()
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        blob = buf.getvalue()
        digest = sha256_hex(blob)
        name = f"arrays-{digest[:16]}.npz"
        atomic_write(folder / name, lambda p: p.write_bytes(blob))
        meta["arrays"] = {"file": name, "sha256": digest}
        write_json(folder / MANIFEST, meta)
        for old in folder.glob("arrays-*.npz"):
            if old.name != name:
                old.unlink()
        return folder / MANIFEST

    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        w = self.world
        s = w.survey
        names = [*s.observables, s.latent]
        g_meta, g_arrays = w.latent_map.to_state()
        arrays: dict[str, np.ndarray] = {
            "survey_xy": s.xy,
            "survey_values": s.values[names].to_numpy(dtype=np.float64),
            "water": w.grid.water,
            "truth": w.truth,
            "latent_truth": w.latent_truth,
        }
        arrays |= {f"g_{k}": v for k, v in g_arrays.items()}
        h_meta = []
        for i, h in enumerate(w.correlations):
            m, a = h.to_state()
            h_meta.append(m)
            arrays |= {f"h{i}_{k}": v for k, v in a.items()}
        meta = {
            "kind": KIND,
            "schema": SCHEMA,
            "aslap_version": __version__,
            "scenario": to_dict(self.scenario),
            "survey": {
                "source": s.source,
                "sha256": self.data_sha256,
                "crs": s.crs,
                "observables": list(s.observables),
                "latent": s.latent,
                "samples": s.n_samples,
                "dropped": s.dropped,
                "notes": s.notes,
                "remarks": list(s.remarks),
            },
            "grid": {
                "origin_m": list(w.grid.origin),
                "cell_m": list(w.grid.cell),
                "shape": list(w.grid.shape),
                "water_cells": w.grid.n_cells,
            },
            "area": {
                "source": self.area_source,
                "region_wkb": shapely.to_wkb(self.region, hex=True),
                "exclusions_wkb": None
                if self.exclusions is None
                else shapely.to_wkb(self.exclusions, hex=True),
            },
            "scalers": {k: {"low": v.low, "high": v.high} for k, v in w.scalers.items()},
            "spatial": [m.to_dict() for m in w.spatial],
            "latent_spatial": w.latent_spatial.to_dict(),
            "sensor_noise": {
                k: {"normalised": m.noise, "physical": m.noise * w.scalers[k].span ** 2}
                for k, m in zip(s.observables, w.spatial, strict=True)
            },
            "g": g_meta,
            "h": h_meta,
            "residuals": [
                {
                    "source": a,
                    "target": b,
                    "place_fraction": r.place_fraction,
                    "length_scale_m": r.length_scale,
                }
                for (a, b), r in sorted(w.residuals.items())
            ],
        }
        return meta, arrays

    # ------------------------------------------------------------------ loading it
    @classmethod
    def load(cls, folder: str | Path) -> Model:
        """The model saved in ``folder``; an InputError names a missing, damaged or newer
        model (whatever the damage to ``model.json`` or the arrays file)."""
        return cls(*read_model(folder))
