"""What a report reads from a finished run: its settings from summary.json (checked
enough to build the report from) and each map's belief.nc."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aslap.errors import InputError
from aslap.io import inside

# What a damaged summary.json makes the report's code raise as it reads it (a list where
# a number was, a missing key, an inf where an int was, ...): experiment_report turns
# these into one InputError naming the file.
DAMAGE = (KeyError, TypeError, ValueError, IndexError, AttributeError, ArithmeticError, OSError)


@dataclass
class Setting:
    """One setting of an experiment as its summary.json tells it."""

    name: str
    params: dict[str, Any]
    summary: dict[str, Any]

    @property
    def conditions(self) -> list[str]:
        return [c for c in self.summary["config"]["conditions"] if c in self.summary]


def damaged(path: Path, why: str) -> InputError:
    return InputError(f"{path}: damaged summary.json ({why})")


def read_settings(folder: Path) -> tuple[list[Setting], dict[str, Any]]:
    """The settings of the experiment in ``folder`` and its top-level summary, checked
    enough that the report can be built from them."""
    path = folder / "summary.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise damaged(path, f"not JSON: {exc}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    if not isinstance(doc, dict):
        raise damaged(path, "not a JSON object")
    if "settings" in doc:
        entries = doc["settings"]
        if not isinstance(entries, list) or not entries:
            raise damaged(path, "'settings' is not a non-empty list")
        try:
            settings = [Setting(str(e["name"]), dict(e["params"]), e["summary"]) for e in entries]
        except (KeyError, TypeError, ValueError) as exc:
            raise damaged(path, f"a setting lacks {exc}") from None
    else:
        settings = [Setting(str(doc.get("setting", "base")), {}, doc)]
    for s in settings:
        _check_summary(path, s)
    if not any(s.summary.get("trials_done") for s in settings):
        raise InputError(f"{folder}: the experiment has no finished trial to report")
    return settings, doc


def _check_summary(path: Path, s: Setting) -> None:
    sm = s.summary
    if not isinstance(sm, dict):
        raise damaged(path, f"setting {s.name!r} is not a JSON object")
    for key in ("config", "world", "oracle_floor", "trials_done"):
        if key not in sm:
            raise damaged(path, f"setting {s.name!r} lacks {key!r}")
    try:
        conditions = list(sm["config"]["conditions"])
        float(sm["oracle_floor"])
        int(sm["trials_done"])
        str(sm["world"]["latent"])
    except (KeyError, TypeError, ValueError) as exc:
        raise damaged(path, f"setting {s.name!r}: {type(exc).__name__} {exc}") from None
    lengths = set()
    for cond in conditions:
        if cond not in sm:
            continue
        for key in ("median", "q25", "q75", "coverage95_median"):
            values = sm[cond].get(key) if isinstance(sm[cond], dict) else None
            if key == "coverage95_median" and values is None:
                continue  # runs from before calibration was scored have none
            if not isinstance(values, list) or not values:
                raise damaged(path, f"setting {s.name!r}, {cond}: no {key!r} curve")
            try:
                [float(v) for v in values]
            except (TypeError, ValueError):
                raise damaged(
                    path, f"setting {s.name!r}, {cond}: {key!r} holds a non-number"
                ) from None
            lengths.add(len(values))
    if len(lengths) > 1:
        raise damaged(path, f"setting {s.name!r}: its curves differ in length")


@dataclass
class MapData:
    """One condition's representative trial, from its belief.nc (physical units)."""

    condition: str
    steps: np.ndarray  # (T,)
    x: np.ndarray  # (cols,) cell centres, metres, ascending
    y: np.ndarray  # (rows,) ascending
    truth: np.ndarray  # (rows, cols), NaN off the water
    mean: np.ndarray  # (T, rows, cols)
    sd: np.ndarray  # (T, rows, cols)
    robot_xy: np.ndarray  # (T, N, 2)
    sensors: list[str]


def maps_folder(folder: Path, setting: str, recorded: Any) -> Path:
    """The folder of a setting's maps from the ``folder`` its summary.json records: a
    name relative to the experiment ``folder`` (``maps``, ``maps/<setting>``), checked
    to stay inside it; an absolute path (older runs) only where it lies inside too."""
    what = f"{folder / 'summary.json'}: setting {setting!r}, maps folder"
    if isinstance(recorded, str) and Path(recorded).is_absolute() and "\x00" not in recorded:
        try:
            recorded = Path(recorded).resolve().relative_to(folder.resolve()).as_posix()
        except (OSError, RuntimeError, ValueError):
            raise InputError(f"{what}: {recorded!r} points outside {folder}") from None
    return inside(folder, recorded, what)


def _stem(ds, name: str) -> str:
    """The variable stem of quantity ``name`` in a belief.nc: the one whose ``_mean``
    has it as ``quantity``; files from before aslap slugged names used the name."""
    for v in ds.data_vars:
        if str(v).endswith("_mean") and ds[v].attrs.get("quantity") == name:
            return str(v)[: -len("_mean")]
    return name


def read_map(path: Path, latent: str, condition: str) -> MapData:
    """The latent's truth, mean and sd per step and the robots' positions."""
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="scipy") as ds:
            ds.load()
    except FileNotFoundError:
        raise InputError(f"{path}: missing (summary.json records a map here)") from None
    except Exception as exc:  # netCDF readers raise many kinds; all mean the same here
        raise InputError(f"{path}: damaged belief.nc ({type(exc).__name__}: {exc})") from None
    stem = _stem(ds, latent)
    need = [f"{stem}_mean", f"{stem}_var", f"{stem}_truth", "robot_x", "robot_y", "robot_sensor"]
    missing = [v for v in need if v not in ds]
    if missing:
        raise InputError(
            f"{path}: lacks {', '.join(missing)} (written by an older aslap; run the "
            "experiment again into a new folder for its maps)"
        )
    # belief.nc stores rows north first; plotly's heatmaps want ascending y.
    flip = slice(None, None, -1)
    sensors = ds["robot_sensor"].values
    return MapData(
        condition=condition,
        steps=ds["step"].values.astype(np.int64),
        x=ds["x"].values.astype(np.float64),
        y=ds["y"].values[flip].astype(np.float64),
        truth=ds[f"{stem}_truth"].values[flip],
        mean=ds[f"{stem}_mean"].values[:, flip],
        sd=np.sqrt(np.maximum(ds[f"{stem}_var"].values[:, flip], 0.0)),
        robot_xy=np.stack([ds["robot_x"].values, ds["robot_y"].values], axis=-1),
        sensors=[v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v) for v in sensors],
    )
