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
model, the old or the new one.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import shapely
import shapely.errors
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from aslap import __version__
from aslap.config import ScenarioConfig, to_dict
from aslap.data.survey import Survey
from aslap.errors import InputError
from aslap.gp.fit import SpatialModel
from aslap.io import atomic_write, inside, prepare_out_dir
from aslap.models.correlation import CorrelationModel, ResidualModel
from aslap.models.latent_map import LatentMap
from aslap.world.grid import Grid, survey_region
from aslap.world.scaler import MinMaxScaler
from aslap.world.scenario import World, build_world

SCHEMA = 1
KIND = "aslap-model"
MANIFEST = "model.json"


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
        :class:`~aslap.field.area.Area` instead of the track's concave hull; ``survey``:
        the survey already loaded)."""
        world = build_world(scenario, survey, area=area)
        if area is None:
            region, exclusions = survey_region(world.survey.xy), None
        else:
            region, exclusions = area.project(world.survey.crs)
        path = Path(world.survey.source)
        digest = _sha256(path.read_bytes()) if path.is_file() else None
        return cls(
            world, scenario, region, exclusions, None if area is None else area.source, digest
        )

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
        digest = _sha256(blob)
        name = f"arrays-{digest[:16]}.npz"
        atomic_write(folder / name, lambda p: p.write_bytes(blob))
        meta["arrays"] = {"file": name, "sha256": digest}
        text = json.dumps(meta, indent=2, allow_nan=False) + "\n"
        atomic_write(folder / MANIFEST, lambda p: p.write_text(text, encoding="utf-8"))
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
        folder = Path(folder)
        label = f"model {folder}"
        meta = read_manifest(folder)
        path = arrays_file(folder, meta)
        if not path.is_file():
            raise InputError(f"{label}: its arrays file {path.name} is missing")
        try:
            blob = path.read_bytes()
        except OSError as exc:
            raise InputError(f"{label}: cannot read {path.name} ({exc.strerror})") from None
        if _sha256(blob) != meta["arrays"].get("sha256"):
            raise InputError(f"{label}: {path.name} is damaged (its SHA-256 does not match)")
        # The one boundary: whatever a damaged manifest or arrays file makes the readers
        # below raise is reported as damage to this model.
        try:
            with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
            return cls._from_state(meta, arrays)
        except _DAMAGE as exc:
            raise InputError(f"{label}: damaged ({_brief(exc)})") from None

    @classmethod
    def _from_state(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Model:
        """The model ``meta`` and ``arrays`` describe; checks what would otherwise load
        and fail later, far from the file (``_Damaged``), and leaves the rest (a key
        missing, a list where a dict belongs) to the exceptions it raises."""
        for name, a in arrays.items():
            if a.dtype.kind not in "biuf" or (a.dtype.kind == "f" and not np.isfinite(a).all()):
                raise _Damaged(f"the array {name} is not finite real numbers ({a.dtype})")
        sv = meta["survey"]
        names = _seq(sv["observables"], "survey.observables")
        obs = tuple(_text(v, "survey.observables") for v in names)
        latent = _text(sv["latent"], "survey.latent")
        S = len(obs)
        if S == 0 or len({*obs, latent}) != S + 1:
            raise _Damaged(f"survey: observables {list(obs)} and latent {latent!r} must differ")
        values = pd.DataFrame(arrays["survey_values"], columns=[*obs, latent])
        survey = Survey(
            np.asarray(arrays["survey_xy"], dtype=np.float64),
            values,
            obs,
            latent,
            _crs(sv["crs"]),
            _text(sv["source"], "survey.source"),
            _tally(sv["dropped"], "survey.dropped"),
            _tally(sv["notes"], "survey.notes"),
            tuple(_text(v, "survey.remarks") for v in _seq(sv["remarks"], "survey.remarks")),
        )
        grid = _grid(meta["grid"], arrays["water"])
        for what, d in _spatial_dicts(meta, S):
            _check_spatial(d, what)
        g = meta["g"]
        _count(g["max_points"], "g.max_points", low=1)
        if not isinstance(g["tabulate"], bool):
            raise _Damaged(f"g.tabulate must be true or false, got {_show(g['tabulate'])}")
        g = LatentMap.from_state(g, {k[2:]: v for k, v in arrays.items() if k.startswith("g_")})
        h = tuple(
            CorrelationModel.from_state(
                m, {k[len(f"h{i}_") :]: v for k, v in arrays.items() if k.startswith(f"h{i}_")}
            )
            for i, m in enumerate(meta["h"])
        )
        truth = np.asarray(arrays["truth"], dtype=np.float64)
        latent_truth = np.asarray(arrays["latent_truth"], dtype=np.float64)
        if truth.shape != (grid.n_cells, S) or latent_truth.shape != (grid.n_cells,):
            raise _Damaged("the gridded truth does not match the grid")
        scalers = meta["scalers"]
        if not isinstance(scalers, dict) or set(scalers) != {*obs, latent}:
            raise _Damaged(f"scalers must be one per quantity ({', '.join([*obs, latent])})")
        world = World(
            survey=survey,
            grid=grid,
            scalers={k: _scaler(v, f"scalers.{k}") for k, v in scalers.items()},
            truth=truth,
            latent_truth=latent_truth,
            spatial=tuple(SpatialModel.from_dict(d) for d in meta["spatial"]),
            latent_spatial=SpatialModel.from_dict(meta["latent_spatial"]),
            latent_map=g,
            correlations=h,
            residuals=dict(_residual(r, S) for r in _seq(meta["residuals"], "residuals")),
        )
        area = meta["area"]
        source = area["source"]
        if source is not None:
            _text(source, "area.source")
        digest = sv["sha256"]
        if digest is not None:
            _text(digest, "survey.sha256")
        exclusions = area["exclusions_wkb"]
        return cls(
            world,
            _scenario_from_dict(meta["scenario"]),
            _polygonal(area["region_wkb"], "area.region_wkb"),
            None if exclusions is None else _polygonal(exclusions, "area.exclusions_wkb"),
            source,
            digest,
        )


ARRAYS_NAME = r"arrays-[0-9a-f]{16}\.npz"
"""The arrays file's name, as :meth:`Model.save` writes it (a regular expression)."""


def read_manifest(folder: str | Path) -> dict:
    """The parsed ``model.json`` of the model in ``folder``: a JSON object of this kind
    and a schema this aslap reads, numbers finite; an InputError naming the folder
    otherwise."""
    folder = Path(folder)
    label = f"model {folder}"
    manifest = folder / MANIFEST
    if not manifest.is_file():
        what = "no such folder" if not folder.exists() else f"no {MANIFEST} in it"
        raise InputError(f"{label}: {what} (make one with aslap fit)")
    try:
        text = manifest.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{label}: cannot read {MANIFEST} ({exc.strerror})") from None
    try:
        meta = json.loads(text, parse_constant=_not_a_number, parse_float=_finite)
    except (ValueError, RecursionError, MemoryError) as exc:
        raise InputError(f"{label}: {MANIFEST} is damaged ({_brief(exc)})") from None
    if not isinstance(meta, dict) or meta.get("kind") != KIND:
        raise InputError(f"{label}: {MANIFEST} is not an aslap model")
    schema = meta.get("schema")
    if not isinstance(schema, int) or isinstance(schema, bool) or schema < 1:
        raise InputError(f"{label}: {MANIFEST} is damaged (no schema version)")
    if schema > SCHEMA:
        raise InputError(
            f"{label}: written by a newer aslap (model schema {schema}; this aslap "
            f"{__version__} reads up to {SCHEMA}); upgrade aslap"
        )
    return meta


def arrays_file(folder: str | Path, meta: dict) -> Path:
    """The arrays file that ``meta`` (the parsed ``model.json`` of the model in
    ``folder``) names: a name :meth:`Model.save` writes (``arrays-<16 hex digits>.npz``)
    that resolves, links followed, inside ``folder``; an InputError naming the folder
    otherwise. The file itself may be missing."""
    folder = Path(folder)
    label = f"model {folder}"
    ref = meta.get("arrays") if isinstance(meta, dict) else None
    name = ref.get("file") if isinstance(ref, dict) else None
    if name is None:
        raise InputError(f"{label}: {MANIFEST} is damaged (no arrays file named)")
    if not isinstance(name, str) or not re.fullmatch(ARRAYS_NAME, name):
        raise InputError(
            f"{label}: {MANIFEST} names the arrays file {_show(name, 200)}; "
            "expected arrays-<16 hex digits>.npz"
        )
    return inside(folder, name, f"{label}: its arrays file", pattern=ARRAYS_NAME)


# ---------------------------------------------------------------------- damage


class _Damaged(ValueError):
    """A value in a model that would load but fail later; its message says which."""


# What a damaged manifest or arrays file makes numpy, pandas, shapely, pyproj and our
# constructors raise (RuntimeError: pyproj's CRSError, NumericalError, RecursionError).
_DAMAGE = (
    LookupError,
    TypeError,
    ValueError,
    AttributeError,
    ArithmeticError,
    OSError,
    EOFError,
    MemoryError,
    RuntimeError,
    zipfile.BadZipFile,
    zlib.error,
    shapely.errors.ShapelyError,
)


def _show(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _brief(exc: BaseException, limit: int = 200) -> str:
    """One line for ``exc``: its own message for ours, else its type and message."""
    text = " ".join(str(exc).split())
    if not isinstance(exc, _Damaged | InputError):
        text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _not_a_number(word: str) -> float:
    raise ValueError(f"{word} is not a number")


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text[:20]} is too large for a number")
    return value


def _seq(value: Any, what: str) -> list:
    if not isinstance(value, list):
        raise _Damaged(f"{what} must be a list, got {_show(value)}")
    return value


def _text(value: Any, what: str) -> str:
    if not isinstance(value, str):
        raise _Damaged(f"{what} must be a string, got {_show(value)}")
    return value


def _real(value: Any, what: str, low: float = -math.inf, high: float = math.inf) -> float:
    """``value`` as a float in [low, high], and below 1e300 in size (JSON's NaN and
    1e400 never get here: :func:`read_manifest` refuses them)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Damaged(f"{what} must be a number, got {_show(value)}")
    if not abs(value) < 1e300:  # what is computed from it must stay finite too
        raise _Damaged(f"{what} must be a number below 1e300 in size, got {_show(value)}")
    if not low <= value <= high:
        bounds = f"of at least {low:g}" if high == math.inf else f"in [{low:g}, {high:g}]"
        raise _Damaged(f"{what} must be a number {bounds}, got {_show(value)}")
    return float(value)


def _count(value: Any, what: str, low: int = 0, high: int | None = None) -> int:
    """``value`` as an integer in [low, high)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise _Damaged(f"{what} must be an integer, got {_show(value)}")
    if value < low or (high is not None and value >= high):
        top = "" if high is None else f" and below {high}"
        raise _Damaged(f"{what} must be an integer of at least {low}{top}, got {_show(value)}")
    return value


def _pair(value: Any, what: str) -> list:
    if not isinstance(value, list) or len(value) != 2:
        raise _Damaged(f"{what} must be a list of 2 numbers, got {_show(value)}")
    return value


def _tally(value: Any, what: str) -> dict[str, int]:
    if not isinstance(value, dict):
        raise _Damaged(f"{what} must be an object of counts, got {_show(value)}")
    return {k: _count(v, f"{what}.{k}") for k, v in value.items()}


def _crs(value: Any) -> str:
    try:
        CRS.from_user_input(_text(value, "survey.crs"))
    except CRSError:
        raise _Damaged(f"survey.crs {_show(value)} is not a coordinate system") from None
    return value


def _grid(gm: dict, water: np.ndarray) -> Grid:
    """The grid of ``gm`` (``model.json``'s ``grid``) and the water mask of the arrays."""
    origin = tuple(_real(v, "grid.origin_m") for v in _pair(gm["origin_m"], "grid.origin_m"))
    cell = tuple(_real(v, "grid.cell_m", low=1e-9) for v in _pair(gm["cell_m"], "grid.cell_m"))
    shape = tuple(_count(v, "grid.shape", low=1) for v in _pair(gm["shape"], "grid.shape"))
    if water.dtype != np.bool_ or water.shape != shape:
        raise _Damaged(
            f"the water mask is {water.dtype} of shape {water.shape}; expected bool of "
            f"grid.shape {list(shape)}"
        )
    grid = Grid(origin, cell, shape, water)
    if grid.n_cells < 1 or _count(gm["water_cells"], "grid.water_cells") != grid.n_cells:
        raise _Damaged(f"grid.water_cells is not the {grid.n_cells} cells of the water mask")
    return grid


def _spatial_dicts(meta: dict, S: int) -> list[tuple[str, Any]]:
    """Every spatial model's dict in ``meta`` with its place, once their lists are
    checked against the S observables."""
    spatial = _seq(meta["spatial"], "spatial")
    h = _seq(meta["h"], "h")
    if len(spatial) != S or len(h) != (S if S > 1 else 0):
        raise _Damaged("the number of fields does not match the observables")
    out = [(f"spatial[{i}]", d) for i, d in enumerate(spatial)]
    out += [("latent_spatial", meta["latent_spatial"]), ("g.model", meta["g"]["model"])]
    for i, m in enumerate(h):
        if _count(m["source"], f"h[{i}].source") != i:  # h_s is the s-th
            raise _Damaged(f"h[{i}].source must be {i}, got {_show(m['source'])}")
        targets = _seq(m["targets"], f"h[{i}].targets")
        if sorted(_count(t, f"h[{i}].targets") for t in targets) != [*range(i), *range(i + 1, S)]:
            raise _Damaged(f"h[{i}].targets must be the other fields, got {_show(targets)}")
        _count(m["bins"], f"h[{i}].bins", low=1)
        for key in ("mean_models", "std_models"):
            models = _seq(m[key], f"h[{i}].{key}")
            if len(models) != len(targets):
                raise _Damaged(f"h[{i}].{key} must have one model per target")
            out += [(f"h[{i}].{key}[{j}]", d) for j, d in enumerate(models)]
    return out


def _check_spatial(d: Any, what: str) -> None:
    if not isinstance(d, dict):
        raise _Damaged(f"{what} must be an object, got {_show(d)}")
    _real(d["amplitude"], f"{what}.amplitude", low=1e-300)
    _real(d["noise"], f"{what}.noise", low=0.0)
    _real(d["mean"], f"{what}.mean")
    ls = d["length_scale"]
    for v in ls if isinstance(ls, list) else [ls]:
        _real(v, f"{what}.length_scale", low=1e-300)


def _scaler(d: Any, what: str) -> MinMaxScaler:
    low, high = _real(d["low"], f"{what}.low"), _real(d["high"], f"{what}.high")
    if not high > low:
        raise _Damaged(f"{what}: high must exceed low, got {low:g} and {high:g}")
    return MinMaxScaler(low, high)


def _residual(r: Any, S: int) -> tuple[tuple[int, int], ResidualModel]:
    pair = (_count(r["source"], "residuals.source", high=S),)
    pair += (_count(r["target"], "residuals.target", high=S),)
    rho = _real(r["place_fraction"], "residuals.place_fraction", low=0.0, high=1.0)
    return pair, ResidualModel(rho, _real(r["length_scale_m"], "residuals.length_scale_m", 1e-9))


def _polygonal(wkb: Any, what: str) -> shapely.Geometry:
    """The valid, non-empty (multi)polygon whose hex WKB is ``wkb``."""
    geom = shapely.from_wkb(_text(wkb, what))
    if not isinstance(geom, shapely.Polygon | shapely.MultiPolygon):
        raise _Damaged(f"{what} is a {geom.geom_type}, not a polygon")
    if geom.is_empty or not shapely.is_valid(geom):
        raise _Damaged(f"{what} is not a valid polygon ({shapely.is_valid_reason(geom)})")
    return geom


def _scenario_from_dict(d: dict) -> ScenarioConfig:
    if not isinstance(d, dict):
        raise _Damaged(f"scenario must be an object, got {_show(d)}")
    d = dict(d)
    for key in ("observables", "grid"):
        if d.get(key) is not None:
            d[key] = tuple(_seq(d[key], f"scenario.{key}"))
    try:
        return ScenarioConfig(**d)
    except InputError as exc:
        raise _Damaged(f"scenario: {exc}") from None


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
