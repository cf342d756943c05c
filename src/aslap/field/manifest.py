"""Reading a model's files (:mod:`aslap.field.model` writes them) safely: ``model.json``
is checked before anything it names is touched (this kind, a schema this aslap reads,
numbers finite, an arrays file of the name the model writes, inside the folder); the
arrays must match its SHA-256 and are read without pickle; then every value that would
load but fail later, far from the file, is checked (``_Damaged``), and whatever else a
damaged file makes the readers raise is one :class:`~aslap.errors.InputError` line
naming the folder."""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import shapely
import shapely.errors
from pyproj import CRS
from pyproj.exceptions import CRSError

from aslap.config import ScenarioConfig
from aslap.data.survey import Survey
from aslap.errors import InputError
from aslap.gp.fit import SpatialModel
from aslap.io import inside, sha256_hex
from aslap.models.correlation import CorrelationModel, ResidualModel
from aslap.models.latent_map import LatentMap
from aslap.version import refuse_newer
from aslap.world.grid import Grid
from aslap.world.scaler import MinMaxScaler
from aslap.world.scenario import World
from aslap.world.splits import fit_mask

SCHEMA = 1
"""The newest ``model.json`` schema this aslap writes and reads."""
KIND = "aslap-model"
MANIFEST = "model.json"

ARRAYS_NAME = r"arrays-[0-9a-f]{16}\.npz"
"""The arrays file's name, as :meth:`~aslap.field.model.Model.save` writes it (a regular
expression)."""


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
    refuse_newer(str(label), "model", schema, SCHEMA)
    return meta


def arrays_file(folder: str | Path, meta: dict) -> Path:
    """The arrays file that ``meta`` (the parsed ``model.json`` of the model in
    ``folder``) names: a name :meth:`~aslap.field.model.Model.save` writes
    (``arrays-<16 hex digits>.npz``) that resolves, links followed, inside ``folder``; an
    InputError naming the folder otherwise. The file itself may be missing."""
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


Contents = tuple[
    World, ScenarioConfig, shapely.Geometry, shapely.Geometry | None, str | None, str | None
]
"""What a saved model holds, in the order of :class:`~aslap.field.model.Model`'s fields:
world, scenario, region, exclusions, area_source, data_sha256."""


def read_model(folder: str | Path) -> Contents:
    """What the model saved in ``folder`` holds (:data:`Contents`); an InputError names
    a missing, damaged or newer model (whatever the damage to ``model.json`` or the
    arrays file)."""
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
    if sha256_hex(blob) != meta["arrays"].get("sha256"):
        raise InputError(f"{label}: {path.name} is damaged (its SHA-256 does not match)")
    # The one boundary: whatever a damaged manifest or arrays file makes the readers
    # below raise is reported as damage to this model.
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        return _contents(meta, arrays)
    except _DAMAGE as exc:
        raise InputError(f"{label}: damaged ({_brief(exc)})") from None


def _contents(meta: dict, arrays: dict[str, np.ndarray]) -> Contents:
    """What ``meta`` and ``arrays`` describe; checks what would otherwise load and fail
    later, far from the file (``_Damaged``), and leaves the rest (a key missing, a list
    where a dict belongs) to the exceptions it raises."""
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
    scenario = _scenario_from_dict(meta["scenario"])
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
        fit_keep=_fit_keep(survey, scenario),
    )
    area = meta["area"]
    source = area["source"]
    if source is not None:
        _text(source, "area.source")
    digest = sv["sha256"]
    if digest is not None:
        _text(digest, "survey.sha256")
    exclusions = area["exclusions_wkb"]
    return (
        world,
        scenario,
        _polygonal(area["region_wkb"], "area.region_wkb"),
        None if exclusions is None else _polygonal(exclusions, "area.exclusions_wkb"),
        source,
        digest,
    )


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


def _fit_keep(survey: Survey, scenario: ScenarioConfig) -> np.ndarray:
    """The samples the models were learned from, as :func:`~aslap.world.scenario.
    build_world` chose them (δ's prior is fitted on them)."""
    try:
        return fit_mask(survey.xy, scenario.fit_split)
    except InputError as exc:
        raise _Damaged(f"scenario: {exc}") from None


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
