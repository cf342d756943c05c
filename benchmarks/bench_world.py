"""What a world's build costs (``build_world``: most tests and every ``aslap simulate``
and ``experiment`` do one): with an empty user cache, with the fits cached but no
computed arrays (``ASLAP_ARRAY_CACHE=0``, the code before issue 33), and with both
cached. Each figure is one build in a fresh process (imports not counted), CPU and wall
seconds, one BLAS thread.

Usage: python benchmarks/bench_world.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

SCENARIOS = {
    "synthetic, 14×16": "ScenarioConfig(data='synthetic', seed=3, grid=(14, 16))",
    "synthetic, four sensors, 10×12": (
        "ScenarioConfig(grid=(10, 12), observables=('z1', 'z2', 'z3', 'z4'))"
    ),
}
ONE = """
import json, time
from aslap.config import ScenarioConfig
from aslap.world.scenario import build_world
cfg = {cfg}
w, c = time.perf_counter(), time.process_time()
build_world(cfg)
print(json.dumps([time.process_time() - c, time.perf_counter() - w]))
"""


def build(cfg: str, cache: str, arrays: bool) -> tuple[float, float]:
    env = os.environ | {"ASLAP_CACHE_DIR": cache, "OMP_NUM_THREADS": "1"}
    env |= {"OPENBLAS_NUM_THREADS": "1", "ASLAP_ARRAY_CACHE": "1" if arrays else "0"}
    out = subprocess.run(
        [sys.executable, "-c", ONE.format(cfg=cfg)], env=env, capture_output=True, text=True
    )
    if out.returncode:
        raise SystemExit(out.stderr)
    return tuple(json.loads(out.stdout.splitlines()[-1]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3, help="warm builds per row (median)")
    args = p.parse_args(argv)
    print("| scenario | empty cache | fits cached | fits and arrays cached |")
    print("|---|---:|---:|---:|")
    for name, cfg in SCENARIOS.items():
        with tempfile.TemporaryDirectory() as cache:
            cold = build(cfg, cache, arrays=True)
            rows = [cold]
            for arrays in (False, True):
                runs = sorted(build(cfg, cache, arrays) for _ in range(args.repeats))
                rows.append(runs[len(runs) // 2])
        cells = " | ".join(f"{c:.1f} CPU-s ({w:.1f} s)" for c, w in rows)
        print(f"| {name} | {cells} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
