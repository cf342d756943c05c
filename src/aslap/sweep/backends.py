"""Where the units run: local processes (joblib) or a Dask distributed cluster.

A work item is one setting's batch of trials; it returns (trial, result) pairs, the
result a dict per condition or, for a unit that raised, its error as a string.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from aslap.errors import InputError
from aslap.sim.experiment import run_trials
from aslap.sim.mission import team_sensors
from aslap.sim.streams import trial_starts
from aslap.sweep.spec import Setting

BATCH = 25  # trials per work item: one lock-step batch per condition

WorkItem = tuple[Setting, list[int]]
Record = Callable[[Setting, list[tuple[int, Any]]], None]


def run_unit_batch(world, setting: Setting, trials: list[int]) -> list[tuple[int, Any]]:
    """Run the trials of one setting as lock-step batches; a failing batch is retried
    trial by trial so one bad unit does not take its neighbours with it. Returns
    (trial, result dict | error string) pairs."""
    cfg = setting.config
    N = len(team_sensors(world.n_sensors, cfg.mission.robots_per_sensor))
    seed = cfg.scenario.seed
    starts = trial_starts(world.grid.n_cells, N, max(trials) + 1, seed)

    def run(ks: list[int]) -> dict[int, dict[str, Any]]:
        out: dict[int, dict[str, Any]] = {}
        for cond, k, res in run_trials(world, cfg.mission, cfg.conditions, ks, starts, seed):
            out.setdefault(k, {})[cond] = res
        return out

    try:
        done = run(trials)
        return [(k, done[k]) for k in trials]
    except Exception:
        pass
    results: list[tuple[int, Any]] = []
    for k in trials:
        try:
            results.append((k, run([k])[k]))
        except Exception as exc:  # recorded, the sweep goes on
            results.append((k, f"{type(exc).__name__}: {exc}"))
    return results


def run_local(pending: list[WorkItem], world_of, workers: int, record: Record) -> None:
    """Run the work items on ``workers`` local processes (0: all cores)."""
    import joblib

    n = workers or joblib.cpu_count()
    n = max(1, min(n, len(pending))) if pending else 1
    jobs = (joblib.delayed(run_unit_batch)(world_of(s), s, t) for s, t in pending)
    if n == 1:
        stream = (j[0](*j[1], **j[2]) for j in jobs)
    else:
        stream = joblib.Parallel(n_jobs=n, return_as="generator")(jobs)
    for (s, _), results in zip(pending, stream, strict=True):
        record(s, results)


def run_on_dask(
    scheduler: str, pending: list[WorkItem], worlds: dict[str, Any], scenario_id, record: Record
) -> None:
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
            client.submit(run_unit_batch, remote[scenario_id(s)], s, t, pure=False): s
            for s, t in pending
        }
        for fut in as_completed(futures):
            record(futures[fut], fut.result())
