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

import json
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from tqdm.auto import tqdm

from aslap.config import to_dict
from aslap.errors import InputError
from aslap.io import prepare_out_dir, write_json
from aslap.sim.mission import check_team, team_sensors
from aslap.sim.streams import trial_starts
from aslap.sweep.assembly import assemble
from aslap.sweep.backends import BATCH, run_local, run_on_dask
from aslap.sweep.experiment import ExperimentResult, run_experiment
from aslap.sweep.spec import Setting, load_sweep, make_setting, setting_key
from aslap.sweep.store import read_unit, world_path, write_unit
from aslap.version import __version__
from aslap.world.scenario import World, build_world

IntArray = NDArray[np.int64]

__all__ = [
    "ExperimentResult",
    "Setting",
    "SweepResult",
    "load_sweep",
    "make_setting",
    "read_unit",
    "run_experiment",
    "run_sweep",
    "setting_key",
    "write_unit",
]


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


def source_revision() -> str | None:
    """The git revision aslap runs from, if it runs from a checkout."""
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
        Prebuilt worlds by scenario JSON; the worlds built here are added to it (so a
        caller can use them afterwards, e.g. for maps).
    """
    t0 = time.perf_counter()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    worlds = worlds if worlds is not None else {}
    pending, done, skipped = _pending_units(settings, out)
    info = _worlds_and_info(settings, pending, out, worlds)
    # Every world is built (bad data or options have failed by now): only then write.
    out = prepare_out_dir(out)
    write_json(out / "manifest.json", _manifest(settings))
    for s in settings:
        path = world_path(out, s)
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
            run_on_dask(scheduler, pending, worlds, scenario_id, record)
        else:
            run_local(pending, lambda s: worlds[scenario_id(s)], workers, record)

    mse, summaries = assemble(settings, done, info)
    return SweepResult(
        settings,
        mse,
        summaries,
        failures,
        computed=total - len(failures),
        skipped=skipped,
        runtime_s=time.perf_counter() - t0,
    )


def _setting_starts(world: World, s: Setting) -> IntArray:
    """Every trial's start cells of a setting (B, N), as its missions will draw them."""
    N = len(team_sensors(world.n_sensors, s.config.mission.robots_per_sensor))
    return trial_starts(world.grid.n_cells, N, s.config.trials, s.config.scenario.seed)


def scenario_id(s: Setting) -> str:
    """The key of a setting's world: its scenario's resolved configuration."""
    return json.dumps(to_dict(s.config.scenario), sort_keys=True)


def _manifest(settings: list[Setting]) -> dict[str, Any]:
    """What ``manifest.json`` records: the version, the revision, every setting."""
    return {
        "aslap_version": __version__,
        "source_revision": source_revision(),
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


def _pending_units(
    settings: list[Setting], out: Path
) -> tuple[list[tuple[Setting, list[int]]], dict[tuple[str, int], dict[str, Any]], int]:
    """The units not yet finished in ``out``, in batches of :data:`BATCH` trials; the
    finished ones' results; how many were finished."""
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
        for i in range(0, len(todo), BATCH):
            pending.append((s, todo[i : i + BATCH]))
    return pending, done, skipped


def _worlds_and_info(
    settings: list[Setting], pending: list, out: Path, worlds: dict[str, Any]
) -> dict[str, dict[str, Any]]:
    """Each setting's world description and oracle floor (kept in ``out``, or from its
    world); builds into ``worlds`` every world a pending unit needs, and refuses settings
    the engine cannot run, before anything is written."""
    info: dict[str, dict[str, Any]] = {}
    for s in settings:
        sid = scenario_id(s)
        path = world_path(out, s)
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
            check_team(w, s.config.mission, _setting_starts(w, s))
    return info
