"""The live link measured: ``aslap fly`` (in this process) flying ``aslap boats`` (its own
process) over loopback UDP.

    python benchmarks/bench_fly.py --data lac-hertel [--parts latency,intake,rehearsal]

- **latency**: per decision, the seconds from its inputs being complete (the boat has
  arrived and its reading there is placed) to the last command leaving the socket (the
  journal synced, the tell, the ask and the commit, which come before any command), and
  from the arrival itself to then (which adds the wait for that reading); median and
  p95, on Lac Hertel's default grid (455 water cells) and on 2.1 m cells (≈ 10 000).
- **cpu**: fly's CPU seconds per wall second outside decisions, boats in real time.
- **intake**: readings per second taken in (placed, told, committed) against readings
  per second offered, at 2 and 8 boats, each sending NAMED_VALUE_FLOAT at ``--rates``
  (a simulated boat sends at most one reading per 10 ms tick); "kept" is the share of
  the readings each boat sent over the span of its kept readings (UDP loss on
  loopback, a socket buffer overrun or a loop that fell behind would all lower it).
- **rehearsal**: two boats, ``--decisions`` decisions each at ``--speedup 20``: wall time
  and final MSE of φ̂ against the truth, paired with ``session replay`` of as many steps
  on the same seeds (the same truth and noise model; fly also reads along the legs).

The boats' fences are left alone (``--fence-policy keep``): fencing is a start-up step
and takes no part in what is measured.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from aslap.config import MissionConfig, ScenarioConfig
from aslap.field.model import Model
from aslap.field.replay import replay
from aslap.field.store import new_session
from aslap.live.fleet import build_fleet
from aslap.live.fly import Flight
from aslap.live.link import parse_connection
from aslap.live.settings import FlyConfig
from aslap.world.metrics import mse_per_row

ENTRY = "from aslap.cli import console_main; console_main()"


def free_ports(n: int) -> int:
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            first = s.getsockname()[1]
        try:
            socks = []
            for p in range(first, first + n):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", p))
            return first
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()


def start_of(model: Model) -> str:
    lat, lon = model.cell_degrees([model.world.grid.center_cell()])
    return f"{lat[0]},{lon[0]}"


def boats(model_dir, team, start, port, *extra):
    cmd = [
        sys.executable,
        "-c",
        ENTRY,
        "boats",
        "--model",
        str(model_dir),
        "--team",
        team,
        "--start",
        start,
        "--port",
        str(port),
        *map(str, extra),
    ]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stop(proc) -> None:
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


def flight(folder, team_size, port, config, seconds=None):
    """Fly ``folder``'s robots 0..team_size-1 on ports PORT+i; returns the Flight, its wall
    time and CPU time."""
    from aslap.field.folder import session_of

    session = session_of(Path(folder))
    sensors = [session.robot_sensor(r) for r in range(session.team.n_robots)]
    entries = [
        {"robot": r, "connection": parse_connection(f"udpin:127.0.0.1:{port + r}"), "sysid": None}
        for r in range(team_size)
    ]
    f = Flight(
        folder,
        build_fleet(entries, sensors, None, {}, {}),
        config,
        say=lambda line: print(line, file=sys.stderr) if os.environ.get("BENCH_VERBOSE") else None,
    )
    if seconds is not None:
        threading.Timer(seconds, lambda: setattr(f, "stop", True)).start()
    t0, c0 = time.perf_counter(), time.process_time()
    f.run()
    return f, time.perf_counter() - t0, time.process_time() - c0


def fly_boats(model_dir, folder, n, team, config, *boat_options, seconds=None, seed=0):
    """A new session of ``team`` (``seed``) at the centre cell in ``folder``, its ``n``
    boats (the same ``seed``) in their own process, flown in this one; the Flight and
    its wall time."""
    start = start_of(Model.load(model_dir))
    lat, lon = (float(v) for v in start.split(","))
    new_session(folder, model_dir, team=team, starts=[(lat, lon)] * n, seed=seed)
    port = free_ports(n)
    proc = boats(model_dir, team, start, port, "--seed", seed, *boat_options)
    try:
        f, wall, _ = flight(folder, n, port, config, seconds=seconds)
    finally:
        stop(proc)
    return f, wall


def fitted(args, tmp: Path, name: str, **kw) -> tuple[Model, Path]:
    model = Model.fit(ScenarioConfig(data=args.data, **kw))
    model.save(tmp / name)
    return model, tmp / name


def pct(values, q):
    return float(np.percentile(np.asarray(values) * 1e3, q))


def latency(args, tmp: Path) -> None:
    print("## Decision latency (2 boats, speedup 20)\n")
    print(
        "| grid | water cells | decisions | inputs → command, median / p95 (ms) | "
        "of which tell / ask / commit, p95 (ms) | arrival → command, median / p95 (ms) |"
    )
    print("|---|---|---|---|---|---|")
    for label, kw, decisions in (
        ("default", {}, args.decisions_latency),
        ("2.1 m cells", {"cell_size": 2.1}, args.decisions_fine),
    ):
        model, mdir = fitted(args, tmp, f"model-{label}", **kw)
        config = FlyConfig(steps=decisions, maps_every=30, fence_policy="keep")
        f, _ = fly_boats(mdir, tmp / f"lat-{label}", 2, "temp_c:1,ph:1", config, "--speedup", 20)
        s = f.stats
        print(
            f"| {label} | {model.world.grid.n_cells} | {s.decisions} | "
            f"{pct(s.latency, 50):.1f} / {pct(s.latency, 95):.1f} | "
            f"{pct(s.tell, 95):.1f} / {pct(s.ask, 95):.1f} / {pct(s.commit, 95):.1f} | "
            f"{pct(s.hold, 50):.0f} / {pct(s.hold, 95):.0f} |"
        )
    print()


def cpu(args, tmp: Path) -> None:
    print(f"## CPU while the boats transit (2 boats in real time, {args.cpu_seconds:g} s)\n")
    print("| grid | water cells | decisions | fly CPU share outside decisions | overall |")
    print("|---|---|---|---|---|")
    for label, kw in (("default", {}), ("2.1 m cells", {"cell_size": 2.1})):
        model, mdir = fitted(args, tmp, f"model-cpu-{label}", **kw)
        config = FlyConfig(maps_every=30, fence_policy="keep")
        f, _ = fly_boats(
            mdir, tmp / f"cpu-{label}", 2, "temp_c:1,ph:1", config, seconds=args.cpu_seconds
        )
        s = f.stats
        print(
            f"| {label} | {model.world.grid.n_cells} | {s.decisions} | "
            f"{s.transit_cpu_share:.1%} | {s.loop_cpu / s.loop_wall:.1%} |"
        )
    print()


def intake(args, tmp: Path) -> None:
    print(f"## Readings taken in ({args.intake_seconds:g} s per run, boats at speedup 1)\n")
    print("| boats | offered (readings/s) | taken in (readings/s) | kept | fly CPU share |")
    print("|---|---|---|---|---|")
    _, mdir = fitted(args, tmp, "model-intake")
    for n in (2, 8):
        team = f"temp_c:{n // 2},ph:{n // 2}"
        for rate in (float(r) for r in args.rates.split(",")):
            config = FlyConfig(maps_every=30, fence_policy="keep")
            f, _ = fly_boats(
                mdir,
                tmp / f"intake-{n}-{rate:g}",
                n,
                team,
                config,
                "--rate",
                rate,
                seconds=args.intake_seconds,
            )
            log = f.session.log
            kept = spans = 0.0
            for _, t in log.groupby("robot")["time"]:
                kept += len(t)
                spans += (t.max() - t.min()) * rate + 1  # readings sent over its span
            span = float(log["time"].max() - log["time"].min())
            share = f.stats.transit_cpu_share
            print(f"| {n} | {n * rate:g} | {kept / span:.0f} | {kept / spans:.1%} | {share:.0%} |")
    print()


def rehearsal(args, tmp: Path) -> None:
    model, mdir = fitted(args, tmp, "model-rehearsal")
    lat, lon = (float(v) for v in start_of(model).split(","))
    w = model.world
    rows = []
    for seed in range(args.seeds):
        config = FlyConfig(steps=args.decisions, maps_every=60)
        f, wall = fly_boats(
            mdir, tmp / f"fly-{seed}", 2, "temp_c:1,ph:1", config, "--speedup", 20, seed=seed
        )
        now = f.session.belief.latent().everywhere()
        mse_fly = float(mse_per_row(w.latent_truth, now.mean)[0])
        t0 = time.perf_counter()
        table = replay(
            mdir,
            tmp / f"replay-{seed}",
            team="temp_c:1,ph:1",
            starts=[(lat, lon)] * 2,
            steps=args.decisions,
            planner=MissionConfig.planner,
            seed=seed,
        )
        rows.append(
            (
                seed,
                wall,
                f.session.n_readings,
                mse_fly,
                time.perf_counter() - t0,
                float(table["mse"].iloc[-1]),
            )
        )
    print(f"## Rehearsal: 2 boats, {args.decisions} decisions each, speedup 20\n")
    print(
        "| seed | fly wall (s) | readings | fly MSE | replay wall (s) | replay MSE | fly − replay |"
    )
    print("|---|---|---|---|---|---|---|")
    for seed, wall, n, a, rwall, b in rows:
        print(f"| {seed} | {wall:.0f} | {n} | {a:.4g} | {rwall:.0f} | {b:.4g} | {a - b:+.3g} |")
    d = np.array([r[3] - r[5] for r in rows])
    rng = np.random.default_rng(0)
    boot = rng.choice(d, size=(10_000, len(d))).mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    print(
        f"\nmean paired difference (fly − replay) {d.mean():+.3g}, 95 % bootstrap interval "
        f"[{lo:+.3g}, {hi:+.3g}] over {len(d)} seeds\n"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--parts", default="latency,cpu,intake,rehearsal")
    ap.add_argument("--cpu-seconds", type=float, default=60.0)
    ap.add_argument("--decisions-latency", type=int, default=60)
    ap.add_argument("--decisions-fine", type=int, default=30)
    ap.add_argument("--rates", default="1,10,50,100")
    ap.add_argument("--intake-seconds", type=float, default=20.0)
    ap.add_argument("--decisions", type=int, default=150)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="aslap-fly-"))
    try:
        parts = args.parts.split(",")
        print(f"# bench_fly ({args.data}; {os.cpu_count()} CPUs)\n")
        if "latency" in parts:
            latency(args, tmp)
        if "cpu" in parts:
            cpu(args, tmp)
        if "intake" in parts:
            intake(args, tmp)
        if "rehearsal" in parts:
            rehearsal(args, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
