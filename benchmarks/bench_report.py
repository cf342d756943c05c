"""What `aslap report` weighs and costs to build, for finished run folders.

    python benchmarks/bench_report.py runs/paper-lh runs/paper-variants [--repeat 3]

For each folder: the report's size with maps and without (``--maps none``), how much of
it is the packed plotly.js, the median wall time to build and write it over ``--repeat``
runs (reports go to a temporary folder; the run folders are only read), and, where
Debian's chromium and Playwright are installed, the time from opening the file to every
figure drawn. Prints a Markdown table (docs/benchmarks.md, "Reports").

    python benchmarks/bench_report.py --gif

times ``mission.gif`` instead: one default mission on the synthetic lake (T = 150, from
the centre, as ``aslap simulate``), then ``animate_mission`` alone, 3 times.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from plotly.offline import get_plotlyjs

from aslap.eval.report import pack
from aslap.eval.report.browser import launch, unavailable
from aslap.report import write_report


def measure(folder: Path, repeat: int, maps: str) -> tuple[int, float, float | None]:
    times, size = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeat):
            out = Path(tmp) / f"r{k}.html"
            t0 = time.perf_counter()
            write_report(folder, out, maps)
            times.append(time.perf_counter() - t0)
            size = out.stat().st_size
        return size, statistics.median(times), open_time(out)


def open_time(path: Path) -> float | None:
    """Seconds from navigating to the file to the loader's last figure (median of 3)."""
    if unavailable():
        return None
    from playwright.sync_api import sync_playwright

    times = []
    with sync_playwright() as p:
        browser = launch(p)
        for _ in range(3):
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            t0 = time.perf_counter()
            page.goto(path.as_uri())
            page.wait_for_function("document.body.dataset.ready", timeout=120_000)
            times.append(time.perf_counter() - t0)
            page.close()
        browser.close()
    return statistics.median(times)


def describe(folder: Path) -> str:
    doc = json.loads((folder / "summary.json").read_text())
    entries = doc["settings"] if "settings" in doc else [{"summary": doc}]
    sm = entries[0]["summary"]
    T = len(sm[sm["config"]["conditions"][0]]["median"]) - 1
    cells = sm["world"]["grid"]["water_cells"]
    return f"{len(entries)} setting(s), T = {T}, {cells} water cells"


def gif(repeat: int) -> None:
    import numpy as np
    from PIL import Image

    from aslap.config import MissionConfig, ScenarioConfig
    from aslap.eval.plots import animate_mission
    from aslap.sim.mission import run_mission
    from aslap.sim.streams import trial_rng
    from aslap.world.scenario import build_world

    world = build_world(ScenarioConfig())
    starts = np.full(world.n_sensors, world.grid.center_cell())
    result = run_mission(world, MissionConfig(), starts, trial_rng(0, 0), record=True)
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mission.gif"
        for _ in range(repeat):
            t0 = time.perf_counter()
            animate_mission(world, result, path)
            times.append(time.perf_counter() - t0)
        with Image.open(path) as im:
            frames, size = im.n_frames, im.size
        mb = path.stat().st_size / 1e6
    print(
        f"mission.gif: {frames} frames at {size[0]} × {size[1]}, {mb:.2f} MB, "
        f"{statistics.median(times):.2f} s (median of {repeat})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="*", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--gif", action="store_true", help="Time mission.gif instead.")
    args = ap.parse_args()
    if args.gif:
        gif(args.repeat)
        return
    if not args.folders:
        ap.error("name the run folders to report on (or --gif)")
    js = len(pack(get_plotlyjs()))
    print(f"plotly.js: {len(get_plotlyjs()) / 1e6:.2f} MB, packed {js / 1e6:.2f} MB\n")
    print(
        "| run | what | size (MB) | of it figures and tables (MB) | build (s) "
        "| open in chromium (s) | --maps none (MB) |"
    )
    print("|---|---|---|---|---|---|---|")
    for folder in args.folders:
        size, t, shown = measure(folder, args.repeat, "auto")
        bare, _, _ = measure(folder, 1, "none")
        opened = f"{shown:.2f}" if shown is not None else "no chromium"
        print(
            f"| `{folder}` | {describe(folder)} | {size / 1e6:.2f} | {(size - js) / 1e6:.2f} "
            f"| {t:.2f} | {opened} | {bare / 1e6:.2f} |"
        )


if __name__ == "__main__":
    main()
