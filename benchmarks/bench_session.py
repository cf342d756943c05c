"""Field sessions: fit time and model size; session step latency in the API and as a
whole command-line call.

    python benchmarks/bench_session.py --data lac-hertel [--steps 60] [--cli-calls 5]

For each grid (Lac Hertel's default, 455 water cells, and 2.1 m cells, about 10 000):
``aslap fit`` equivalent (``Model.fit`` + ``save``) wall time and the model folder's
size; then a two-boat session (temperature and pH, the default planner), each step
telling every boat's readings along its last leg (``--per-leg`` readings, GPS fixes
between its previous and its current waypoint) and asking for the next waypoints. The
API latency is ``tell`` + ``ask`` per step (median and p95 over the steps), one BLAS
thread, for each planner. The command-line latency is ``aslap session step`` as a fresh process on a
session of ``--steps`` steps (start-up, model load, rebuilding the belief from the log,
planning and the files written), median of ``--cli-calls`` calls.
"""

from __future__ import annotations

import argparse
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
from aslap.field.model import Model
from aslap.field.session import Session
from aslap.field.store import advance, new_session


def leg_readings(model: Model, session: Session, before, t0: float, per_leg: int, rng):
    """Readings along every boat's leg from ``before`` to its current waypoint."""
    w = model.world
    rows = []
    for r, k in enumerate(session.team.sensors):
        a, b = w.grid.centres[before[r]], w.grid.centres[session.waypoints[r]]
        for j in range(per_leg):
            f = (j + 1) / per_leg
            xy = a + f * (b - a) + rng.normal(0, 0.5, 2)  # GPS jitter
            c = w.grid.index[
                min(max(int((xy[1] - w.grid.origin[1]) // w.grid.cell[1]), 0), w.grid.shape[0] - 1),
                min(max(int((xy[0] - w.grid.origin[0]) // w.grid.cell[0]), 0), w.grid.shape[1] - 1),
            ]
            c = session.waypoints[r] if c < 0 else c
            z = w.truth[c, k] + np.sqrt(w.spatial[k].noise) * rng.standard_normal()
            lat, lon = model.to_degrees(np.array([xy[0]]), np.array([xy[1]]))
            name = w.observables[k]
            rows.append(
                (r, t0 + j, float(lat[0]), float(lon[0]), float(w.scalers[name].inverse(z)))
            )
    return pd.DataFrame(rows, columns=["robot", "time", "lat", "lon", "value"])


def bench(
    label: str,
    scenario: ScenarioConfig,
    planners: list[str],
    steps: int,
    per_leg: int,
    cli_calls: int,
):
    tmp = Path(tempfile.mkdtemp(prefix="aslap-bench-"))
    try:
        tic = time.perf_counter()
        model = Model.fit(scenario)
        model.save(tmp / "model")
        fit_s = time.perf_counter() - tic
        size = sum(p.stat().st_size for p in (tmp / "model").iterdir())
        tic = time.perf_counter()
        Model.load(tmp / "model")
        load_s = time.perf_counter() - tic
        w = model.world
        c = w.grid.center_cell()
        far = int(np.argmax(np.hypot(*(w.grid.centres - w.grid.centres[c]).T)))
        lat, lon = model.cell_degrees([c, far])
        starts = list(zip(lat.tolist(), lon.tolist(), strict=True))
        api = {}
        for planner in planners:
            rng = np.random.default_rng(0)
            session = Session.create(model, "temp_c:1,ph:1", starts, planner, horizon=steps)
            secs = []
            with threadpool_limits(1):
                before = session.waypoints.copy()
                for t in range(steps):
                    frame = leg_readings(model, session, before, 10.0 * t, per_leg, rng)
                    before = session.waypoints.copy()
                    tic = time.perf_counter()
                    session.tell(frame)
                    session.ask()
                    secs.append(time.perf_counter() - tic)
            api[planner] = np.array(secs[1:])  # step 0 has no h_s
        if not cli_calls:
            return _print(label, w, fit_s, load_s, size, steps, per_leg, api, [], planners)
        # The command line: a session folder of `steps` steps, then fresh processes.
        folder = tmp / "session"
        new_session(folder, tmp / "model", team="temp_c:1,ph:1", starts=starts, horizon=steps)
        rng = np.random.default_rng(0)
        from aslap.field.store import open_session

        sess, state = open_session(folder)
        before = sess.waypoints.copy()
        for t in range(steps):
            frame = leg_readings(model, sess, before, 10.0 * t, per_leg, rng)
            before = sess.waypoints.copy()
            advance(folder, sess, state, frame, "readings")
        cli = []
        for i in range(cli_calls):
            frame = leg_readings(model, sess, before, 10.0 * (steps + i), per_leg, rng)
            path = tmp / f"r{i}.csv"
            frame.to_csv(path, index=False)
            tic = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "aslap",
                    "session",
                    "step",
                    str(folder),
                    "--readings",
                    str(path),
                ],
                check=True,
                stdout=subprocess.DEVNULL,
            )
            cli.append(time.perf_counter() - tic)
            sess, _ = open_session(folder)
            before = sess.waypoints.copy()
        _print(label, w, fit_s, load_s, size, steps, per_leg, api, cli, planners)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _print(label, w, fit_s, load_s, size, steps, per_leg, api, cli, planners) -> None:
    for planner, secs in api.items():
        shown = f"{np.median(cli):.2f}" if cli and planner == planners[0] else ""
        print(
            f"| {label} | {w.grid.n_cells} | {fit_s:.1f} | {load_s:.2f} | {size / 1e6:.2f} | "
            f"{steps} × {2 * per_leg} | {planner} | {1e3 * np.median(secs):.2f} | "
            f"{1e3 * np.percentile(secs, 95):.2f} | {shown} |",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--per-leg", type=int, default=5)
    ap.add_argument("--cli-calls", type=int, default=5)
    ap.add_argument("--skip-fine", action="store_true", help="only the default grid")
    args = ap.parse_args()
    print(
        "| grid | water cells | fit + save s | load s | model MB | steps × readings per "
        "step | planner | API step ms (median) | API step ms (p95) | CLI call s (median, "
        "default planner) |"
    )
    print("|---|---:|---:|---:|---:|---|---|---:|---:|---:|")
    planners = ["lookahead", "info-gain", "paper"]
    bench(
        "default",
        ScenarioConfig(data=args.data),
        planners,
        args.steps,
        args.per_leg,
        args.cli_calls,
    )
    if not args.skip_fine:
        fine = ScenarioConfig(data=args.data, cell_size=2.1)
        bench("2.1 m cells", fine, planners, args.steps, args.per_leg, args.cli_calls)


if __name__ == "__main__":
    main()
