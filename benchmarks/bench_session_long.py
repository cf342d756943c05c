"""A session under a live feed for hours: the cost of a step as the readings pile up.

    python benchmarks/bench_session_long.py --data lac-hertel [--steps 1000] [--at 10,100,1000]

A four-boat session (temperature ×2, pH ×2, the default planner) on the default grid,
each boat telling ``--per-boat`` readings per step along its last leg. At every step the
session is stepped as the CLI steps it, in this process (``advance``: tell, ask, commit
the checkpoint and the state, write the derived files), timed in two parts: the belief
(tell + ask) and the files (commit + outputs). At each of ``--at`` the step is instead a
fresh ``aslap session step`` process (start-up, model load, the checkpoint, the step,
the files), ``--cli-calls`` times. Then ``tell`` of 29 000 readings in one file (a 1 Hz
sonde on four boats for two hours), and what the fsyncs of one commit cost (the same
commit with ``os.fsync`` a no-op).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from aslap.config import ScenarioConfig
from aslap.field import store
from aslap.field.model import Model
from aslap.field.readings import read_readings
from aslap.field.store import advance, new_session, open_session

sys.path.insert(0, str(Path(__file__).parent))
from bench_session import leg_readings  # noqa: E402

TEAM = "temp_c:2,ph:2"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--at", default="10,100,1000")
    ap.add_argument("--per-boat", type=int, default=10)
    ap.add_argument("--cli-calls", type=int, default=3)
    args = ap.parse_args()
    at = [int(a) for a in args.at.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="aslap-long-"))
    try:
        model = Model.fit(ScenarioConfig(data=args.data))
        model.save(tmp / "model")
        w = model.world
        c = w.grid.center_cell()
        lat, lon = model.cell_degrees([c] * 4)
        starts = list(zip(lat.tolist(), lon.tolist(), strict=True))
        folder = tmp / "session"
        new_session(folder, tmp / "model", team=TEAM, starts=starts)
        rng = np.random.default_rng(0)
        sess, state = open_session(folder)
        before = sess.waypoints.copy()
        belief, files, cli = {}, {}, {}
        t = 0.0
        marks, commit = {}, store._commit

        def timed_commit(*a, **k):  # the belief's part of a step ends where its commit starts
            marks["commit"] = time.perf_counter()
            return commit(*a, **k)

        store._commit = timed_commit
        with threadpool_limits(1):
            while sess.steps < args.steps:
                frame = leg_readings(model, sess, before, t, args.per_boat, rng)
                t += args.per_boat
                before = sess.waypoints.copy()
                if sess.steps + 1 in at:
                    cli[sess.steps + 1] = secs = []
                    for _ in range(args.cli_calls):
                        path = tmp / "r.csv"
                        frame.to_csv(path, index=False)
                        tic = time.perf_counter()
                        subprocess.run(
                            [sys.executable, "-m", "aslap", "session", "step", str(folder)]
                            + ["--readings", str(path)],
                            check=True,
                            stdout=subprocess.DEVNULL,
                        )
                        secs.append(time.perf_counter() - tic)
                        sess, state = open_session(folder)
                        before = sess.waypoints.copy()
                        frame = leg_readings(model, sess, before, t, args.per_boat, rng)
                        t += args.per_boat
                    continue
                tic = time.perf_counter()
                advance(folder, sess, state, frame, "readings")
                toc = time.perf_counter()
                belief[sess.steps] = marks["commit"] - tic
                files[sess.steps] = toc - marks["commit"]
        store._commit = commit
        print(f"{w.grid.n_cells} water cells, team {TEAM}, {args.per_boat} readings per boat")
        print(
            "| step | readings so far | belief (tell + ask) ms | files (commit + maps) ms | "
            "API step ms | CLI call s (median) |"
        )
        print("|---:|---:|---:|---:|---:|---:|")
        for k in at:
            window = [s for s in belief if k - 10 <= s < k]
            b = np.median([belief[s] for s in window]) * 1e3
            f = np.median([files[s] for s in window]) * 1e3
            n = k * 4 * args.per_boat
            print(f"| {k} | {n} | {b:.1f} | {f:.1f} | {b + f:.1f} | {np.median(cli[k]):.2f} |")
        _fsync_cost(folder, sess)
        _big_tell(tmp, model)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _fsync_cost(folder: Path, sess) -> None:
    def commit_ms(n: int = 5) -> float:
        secs = []
        state = open_session(folder)[1]
        for _ in range(n):
            tic = time.perf_counter()
            store._commit(folder, sess, state["log_bytes"], state["history_rows"])
            secs.append(time.perf_counter() - tic)
        return 1e3 * float(np.median(secs))

    synced = commit_ms()
    real = os.fsync
    os.fsync = lambda fd: None
    try:
        unsynced = commit_ms()
    finally:
        os.fsync = real
    size = sum(p.stat().st_size for p in folder.glob("belief-*.npz")) / 1e6
    print(
        f"\ncommit (checkpoint {size:.1f} MB + state.json): {synced:.1f} ms with fsync, "
        f"{unsynced:.1f} ms without: fsync costs {synced - unsynced:.1f} ms per commit"
    )


def _big_tell(tmp: Path, model: Model) -> None:
    w = model.world
    rng = np.random.default_rng(1)
    n = 29_000
    lat0, lon0 = model.cell_degrees([w.grid.center_cell()] * 4)
    starts = list(zip(lat0.tolist(), lon0.tolist(), strict=True))
    folder = tmp / "big"
    new_session(folder, tmp / "model", team=TEAM, starts=starts)
    robot = np.repeat(np.arange(4), n // 4 + 1)[:n]
    # each boat drifts along a random walk over the lake, one fix a second
    cells = rng.integers(0, w.grid.n_cells, 4)[robot]
    steps = rng.integers(0, w.grid.n_cells, n) * (rng.random(n) < 0.01)
    cells = np.where(steps > 0, steps, cells)
    lat, lon = model.cell_degrees(cells)
    kinds = np.array([0, 0, 1, 1])[robot]
    z = w.truth[cells, kinds]
    value = np.where(
        kinds == 0, w.scalers[w.observables[0]].inverse(z), w.scalers[w.observables[1]].inverse(z)
    )
    frame = pd.DataFrame(
        {"robot": robot, "time": 1.78e9 + np.arange(n) / 4, "lat": lat, "lon": lon, "value": value}
    )
    path = tmp / "big.csv"
    frame.to_csv(path, index=False)
    sess, _ = open_session(folder)
    tic = time.perf_counter()
    table, _ = read_readings(path, 4)
    read = time.perf_counter() - tic
    tic = time.perf_counter()
    sess.tell(table)
    tell = time.perf_counter() - tic
    print(
        f"tell of {n} readings in one file: read {read:.2f} s + tell {tell:.2f} s "
        f"({sess.belief.fields[0].n_observations} observations of {w.observables[0]})"
    )


if __name__ == "__main__":
    main()
