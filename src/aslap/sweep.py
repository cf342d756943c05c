"""Sweeps: many experiment settings × trials as resumable, atomically written units.

A sweep file (TOML) names a base setting and lists to sweep over::

    [scenario]
    data = "lac-hertel"

    [mission]
    horizon = 150

    [experiment]
    trials = 50

    [sweep]                       # every combination of these
    "mission.objective" = ["total", "epistemic"]
    "mission.robots_per_sensor" = [1, 2]

Each (setting, trial) is one unit of work; its key is derived from the setting's resolved
configuration (everything but the trial count and the worker count) and the trial
number, so a unit's result never depends on the sweep it came from and a changed
setting never reuses another's results. Finished units are written one file each,
atomically, with a checksum; running the same sweep on the same folder again skips
them (a damaged file is recomputed), and the results are identical because a mission's
result depends only on its setting and trial (not on batching, workers or backend).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
import subprocess
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from aslap import __version__
from aslap.config import (
    ExperimentConfig,
    MissionConfig,
    ScenarioConfig,
    parse_grid,
    to_dict,
)
from aslap.errors import InputError
from aslap.io import prepare_out_dir, write_json

_SECTIONS = {"scenario": ScenarioConfig, "mission": MissionConfig}
_EXPERIMENT_KEYS = ("trials", "conditions")
_BATCH = 25  # trials per work item: one lock-step batch per condition


@dataclass(frozen=True)
class Setting:
    """One resolved experiment setting of a sweep.

    Attributes
    ----------
    name : str
        A label from the swept parameters (``"base"`` when nothing is swept).
    params : dict
        The swept parameters, dotted keys (``"mission.objective"``) to values.
    config : ExperimentConfig
    key : str
        Hex digest identifying the setting's results.
    """

    name: str
    params: dict[str, Any]
    config: ExperimentConfig
    key: str


def setting_key(config: ExperimentConfig) -> str:
    """SHA-256 of the canonical JSON of everything that determines a trial's result."""
    resolved = to_dict(config)
    resolved.pop("trials")
    resolved.pop("workers")
    resolved["mission"].pop("correlation")  # set per condition by the experiment
    text = json.dumps(resolved, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def make_setting(config: ExperimentConfig, params: dict[str, Any] | None = None) -> Setting:
    params = dict(params or {})
    name = "_".join(f"{k.split('.')[-1]}-{_label(v)}" for k, v in params.items()) or "base"
    # A folder name: letters, digits and . + - _ only.
    name = re.sub(r"[^A-Za-z0-9.+_-]", "-", name)
    return Setting(name, params, config, setting_key(config))


def _label(v: Any) -> str:
    if isinstance(v, list | tuple):
        return "+".join(map(str, v))
    return str(v)


def _coerce(section: str, key: str, value: Any) -> Any:
    """TOML values to the configuration's types (grids and observable lists)."""
    if section == "scenario" and key == "grid" and isinstance(value, str):
        return parse_grid(value)
    if section == "scenario" and key in ("grid", "observables") and isinstance(value, list):
        return tuple(value)
    if section == "scenario" and key == "observables" and isinstance(value, str):
        return tuple(p.strip() for p in value.split(",") if p.strip())
    return value


def _fields(section: str) -> tuple[str, ...]:
    names = tuple(f.name for f in dataclasses.fields(_SECTIONS[section]))
    return tuple(n for n in names if n != "correlation")


def load_sweep(path: Path) -> list[Setting]:
    """The settings a sweep file names, in a fixed order (the sweep lists' product in the
    order the lists are written)."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise InputError(f"--config {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--config {path}: cannot read it ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"--config {path}: not valid TOML ({exc})") from None
    where = f"--config {path}"
    valid_sections = (*_SECTIONS, "experiment", "sweep")
    for section in doc:
        if section not in valid_sections:
            raise InputError(
                f"{where}: unknown section [{section}]; valid: {', '.join(valid_sections)}"
            )
    base: dict[str, dict[str, Any]] = {s: {} for s in _SECTIONS}
    for section in _SECTIONS:
        for key, value in doc.get(section, {}).items():
            if key not in _fields(section):
                raise InputError(
                    f"{where}: unknown key {key!r} in [{section}]; valid: "
                    f"{', '.join(_fields(section))}"
                )
            base[section][key] = _coerce(section, key, value)
    experiment = dict(doc.get("experiment", {}))
    for key in experiment:
        if key not in _EXPERIMENT_KEYS:
            raise InputError(
                f"{where}: unknown key {key!r} in [experiment]; valid: "
                f"{', '.join(_EXPERIMENT_KEYS)}"
            )
    if "conditions" in experiment:
        experiment["conditions"] = tuple(experiment["conditions"])
    lists: list[tuple[str, str, list[Any]]] = []
    for dotted, values in doc.get("sweep", {}).items():
        section, _, key = dotted.partition(".")
        if section not in _SECTIONS or key not in _fields(section):
            valid = [f"{s}.{k}" for s in _SECTIONS for k in _fields(s)]
            raise InputError(f"{where}: unknown sweep key {dotted!r}; valid: {', '.join(valid)}")
        if not isinstance(values, list) or not values:
            raise InputError(f"{where}: sweep key {dotted!r} needs a non-empty list of values")
        lists.append((section, key, values))
    settings = []
    for combo in itertools.product(*(v for _, _, v in lists)) if lists else [()]:
        sections = {s: dict(base[s]) for s in _SECTIONS}
        params = {}
        for (section, key, _), value in zip(lists, combo, strict=True):
            sections[section][key] = _coerce(section, key, value)
            params[f"{section}.{key}"] = value
        try:
            config = ExperimentConfig(
                scenario=ScenarioConfig(**sections["scenario"]),
                mission=MissionConfig(**sections["mission"]),
                **experiment,
            )
        except TypeError as exc:
            raise InputError(f"{where}: {exc}") from None
        settings.append(make_setting(config, params))
    keys = [s.key for s in settings]
    if len(set(keys)) != len(keys):
        raise InputError(f"{where}: two swept settings resolve to the same configuration")
    return settings


# ----------------------------------------------------------------------------- units


def _unit_path(out: Path, setting: Setting, trial: int) -> Path:
    return out / "units" / setting.key[:16] / f"trial-{trial:05d}.json"


def _digest(payload: dict[str, Any]) -> str:
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def write_unit(out: Path, setting: Setting, trial: int, result: dict[str, Any]) -> None:
    """One finished unit: its results per condition, with a checksum, atomically."""
    payload = {"setting": setting.key, "trial": trial, "result": result}
    path = _unit_path(out, setting, trial)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, {**payload, "sha256": _digest(payload)})


def read_unit(out: Path, setting: Setting, trial: int) -> dict[str, Any] | None:
    """A finished unit's result, or None if it is missing or damaged (then recomputed)."""
    path = _unit_path(out, setting, trial)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        digest = data.pop("sha256")
        if digest != _digest(data) or data["setting"] != setting.key or data["trial"] != trial:
            return None
        return data["result"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _run_unit_batch(world, setting: Setting, trials: list[int]) -> list[tuple[int, Any]]:
    """Run the trials of one setting as lock-step batches; a failing batch is retried
    trial by trial so one bad unit does not take its neighbours with it. Returns
    (trial, result dict | error string) pairs."""
    from aslap.sim.experiment import _run_trials, trial_starts
    from aslap.sim.mission import team_sensors

    cfg = setting.config
    N = len(team_sensors(world.n_sensors, cfg.mission.robots_per_sensor))
    starts = trial_starts(world.grid.n_cells, N, max(trials) + 1, cfg.scenario.seed)

    def collect(rows):
        out: dict[int, dict[str, Any]] = {}
        for cond, k, mse, distinct in rows:
            out.setdefault(k, {})[cond] = {"mse": mse.tolist(), "distinct_cells": distinct}
        return out

    try:
        rows = _run_trials(world, cfg.mission, cfg.conditions, trials, starts, cfg.scenario.seed)
        done = collect(rows)
        return [(k, done[k]) for k in trials]
    except Exception:
        pass
    results: list[tuple[int, Any]] = []
    for k in trials:
        try:
            rows = _run_trials(world, cfg.mission, cfg.conditions, [k], starts, cfg.scenario.seed)
            results.append((k, collect(rows)[k]))
        except Exception as exc:  # recorded, the sweep goes on
            results.append((k, f"{type(exc).__name__}: {exc}"))
    return results


@dataclass(frozen=True)
class SweepResult:
    """What a sweep left in its folder (also returned)."""

    settings: list[Setting]
    mse: pd.DataFrame  # setting, name, <params>, condition, trial, step, mse
    summaries: dict[str, dict[str, Any]]  # by setting key
    failures: list[dict[str, Any]]
    computed: int
    skipped: int
    runtime_s: float


def _revision() -> str | None:
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return rev.stdout.strip() or None if rev.returncode == 0 else None


def run_sweep(
    settings: list[Setting],
    out: Path,
    workers: int = 0,
    scheduler: str | None = None,
    progress: bool = False,
    worlds: dict[str, Any] | None = None,
) -> SweepResult:
    """Run every unfinished unit of ``settings`` into ``out`` and assemble the results.

    Parameters
    ----------
    workers : int
        Local processes (0: all cores); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://HOST:PORT``) to run the units on.
    worlds : dict, optional
        Prebuilt worlds by scenario JSON (built here otherwise).
    """
    import joblib
    from tqdm.auto import tqdm

    from aslap.sim.experiment import summarise
    from aslap.sim.mission import check_team
    from aslap.world.scenario import build_world

    t0 = time.perf_counter()
    out = prepare_out_dir(Path(out))
    worlds = dict(worlds or {})

    def scenario_id(s: Setting) -> str:
        return json.dumps(to_dict(s.config.scenario), sort_keys=True)

    manifest = {
        "aslap_version": __version__,
        "source_revision": _revision(),
        "settings": [
            {
                "key": s.key,
                "name": s.name,
                "params": s.params,
                "config": to_dict(s.config),
                "seed": s.config.scenario.seed,
            }
            for s in settings
        ],
    }

    pending: list[tuple[Setting, list[int]]] = []
    done: dict[tuple[str, int], dict[str, Any]] = {}
    skipped = 0
    for s in settings:
        todo = []
        for k in range(s.config.trials):
            res = read_unit(out, s, k)
            if res is None:
                todo.append(k)
            else:
                done[(s.key, k)] = res
                skipped += 1
        for i in range(0, len(todo), _BATCH):
            pending.append((s, todo[i : i + _BATCH]))

    info: dict[str, dict[str, Any]] = {}
    for s in settings:
        sid = scenario_id(s)
        path = out / "units" / s.key[:16] / "world.json"
        try:
            info[s.key] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            if sid not in worlds:
                worlds[sid] = build_world(s.config.scenario)
            w = worlds[sid]
            info[s.key] = {"oracle_floor": w.oracle_floor(), "world": w.describe()}
    for s, _ in pending:
        sid = scenario_id(s)
        if sid not in worlds:
            worlds[sid] = build_world(s.config.scenario)
    for s in settings:  # settings the engine refuses fail here, before anything is written
        w = worlds.get(scenario_id(s))
        if w is not None:
            check_team(w, s.config.mission)
    # Every world is built (bad data or options have failed by now): only then write.
    write_json(out / "manifest.json", manifest)
    for s in settings:
        path = out / "units" / s.key[:16] / "world.json"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            write_json(path, info[s.key])

    failures: list[dict[str, Any]] = []
    total = sum(len(t) for _, t in pending)
    bar = tqdm(total=total, unit="unit", disable=not progress)

    def record(s: Setting, results: list[tuple[int, Any]]) -> None:
        for k, res in results:
            if isinstance(res, str):
                failures.append({"setting": s.key, "name": s.name, "trial": k, "error": res})
            else:
                write_unit(out, s, k, res)
                done[(s.key, k)] = res
        bar.update(len(results))

    with bar:
        if scheduler is not None:
            _run_on_dask(scheduler, pending, worlds, scenario_id, record)
        else:
            n = workers or joblib.cpu_count()
            n = max(1, min(n, len(pending))) if pending else 1
            jobs = (
                joblib.delayed(_run_unit_batch)(worlds[scenario_id(s)], s, t) for s, t in pending
            )
            if n == 1:
                stream = (j[0](*j[1], **j[2]) for j in jobs)
            else:
                stream = joblib.Parallel(n_jobs=n, return_as="generator")(jobs)
            for (s, _), results in zip(pending, stream, strict=True):
                record(s, results)

    rows = []
    summaries: dict[str, dict[str, Any]] = {}
    for s in settings:
        frames = []
        for k in range(s.config.trials):
            res = done.get((s.key, k))
            if res is None:
                continue
            for cond in s.config.conditions:
                mse = np.asarray(res[cond]["mse"], dtype=np.float64)
                frames.append(
                    pd.DataFrame(
                        {"condition": cond, "trial": k, "step": np.arange(len(mse)), "mse": mse}
                    )
                )
        df = (
            pd.concat(frames, ignore_index=True)
            if frames
            else pd.DataFrame(columns=["condition", "trial", "step", "mse"])
        )
        order = {c: i for i, c in enumerate(s.config.conditions)}
        df = df.sort_values(
            ["condition", "trial", "step"],
            key=lambda c: c.map(order) if c.name == "condition" else c,
        ).reset_index(drop=True)
        summary: dict[str, Any] = dict(summarise(df)) if len(df) else {}
        for cond in s.config.conditions:
            cells = [
                done[(s.key, k)][cond]["distinct_cells"]
                for k in range(s.config.trials)
                if (s.key, k) in done
            ]
            if cond in summary:
                summary[cond]["distinct_cells_median"] = float(np.median(cells))
        summary["oracle_floor"] = info[s.key]["oracle_floor"]
        summary["world"] = info[s.key]["world"]
        summary["config"] = to_dict(s.config)
        summary["trials_done"] = int(df.trial.nunique()) if len(df) else 0
        summaries[s.key] = summary
        tidy = df.assign(setting=s.key, name=s.name, **{k: _label(v) for k, v in s.params.items()})
        rows.append((s, df, tidy))
    mse = pd.concat([t for _, _, t in rows], ignore_index=True) if rows else pd.DataFrame()
    return SweepResult(
        settings,
        mse,
        summaries,
        failures,
        computed=total - len(failures),
        skipped=skipped,
        runtime_s=time.perf_counter() - t0,
    )


def _run_on_dask(scheduler, pending, worlds, scenario_id, record) -> None:
    """Run the work items on a Dask distributed cluster, recording them as they finish."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InputError(
            "--scheduler needs Dask distributed: pip install 'aslap[cluster]'"
        ) from None
    try:
        client = Client(scheduler, timeout="20s")
    except OSError as exc:
        raise InputError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    with client:
        remote = {sid: client.scatter(w, broadcast=True) for sid, w in worlds.items()}
        futures = {
            client.submit(_run_unit_batch, remote[scenario_id(s)], s, t, pure=False): s
            for s, t in pending
        }
        for fut in as_completed(futures):
            record(futures[fut], fut.result())
