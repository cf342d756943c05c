"""The flights (tests marked ``flight``: ``aslap boats`` and ``aslap fly`` processes on the
wall clock) run N times under the full suite's load; the failures per test (issue 33).

Each run puts side by side what ``pytest`` (``-n auto``, tests/conftest.py) puts side by
side:

- the flights, one after another, in one pytest process at the priority it starts with
  (the suite's flights worker);
- the load: the rest of the suite (``-m "not flight"``) on one worker per core, niced as
  the suite nices them, started again whenever it ends before the flights do.

Every flight test's outcome comes from the flights' JUnit XML; the table lists each
test with its failures out of N, and what failed is kept under ``--keep``.

Usage::

    python scripts/flake_check.py --runs 20 [--out docs/flake-check.md] [--keep DIR]
        [-- PYTEST_ARGS…]   (e.g. -- -k fix_lost: only some flights)
    python scripts/flake_check.py --tally DIR [DIR…]   (the table of runs kept before)
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def pytest(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", *args],
        cwd=REPO,
        stdout=kw.pop("stdout", subprocess.DEVNULL),
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: the load is stopped whole
        **kw,
    )


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def outcomes(junit: Path) -> dict[str, str]:
    """test id → "passed", "failed" or "skipped", from a JUnit XML file."""
    out = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        name = f"{case.get('classname', '').replace('.', '/')}.py::{case.get('name')}"
        if case.find("failure") is not None or case.find("error") is not None:
            out[name] = "failed"
        elif case.find("skipped") is not None:
            out[name] = "skipped"
        else:
            out[name] = "passed"
    return out


def one_run(k: int, work: Path, extra: list[str], cores: int) -> tuple[dict[str, str], float, int]:
    """Run ``k``: the flights' outcomes, their wall seconds and the load's rounds."""
    junit = work / f"flights-{k}.xml"
    log = open(work / f"flights-{k}.log", "w")  # noqa: SIM115 - closed below
    t0 = time.monotonic()
    flights = pytest("-n", "0", "-m", "flight", f"--junitxml={junit}", *extra, stdout=log)
    rounds, load = 0, None
    try:
        while flights.poll() is None:
            if load is None or load.poll() is not None:
                rounds += 1
                load = pytest("-n", str(cores), "-m", "not flight")
            time.sleep(0.5)
    finally:
        if load is not None:
            stop(load)
        stop(flights)
        log.close()
    return outcomes(junit), time.monotonic() - t0, rounds


def table(results: list[dict[str, str]]) -> str:
    n = len(results)
    failed, ran = Counter(), Counter()
    for run in results:
        for test, outcome in run.items():
            ran[test] += outcome != "skipped"
            failed[test] += outcome == "failed"
    lines = ["| flight test | runs | failures |", "|---|---:|---:|"]
    for test in sorted(ran):
        lines.append(f"| `{test.removeprefix('tests/live/')}` | {ran[test]} | {failed[test]} |")
    total = sum(failed.values())
    lines.append(f"| **all {len(ran)} flight tests** | {n} | **{total}** |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=20, help="how many runs (default 20)")
    p.add_argument("--out", type=Path, help="also write the table (Markdown) here")
    p.add_argument("--keep", type=Path, help="keep each run's JUnit XML and log here")
    cores = len(os.sched_getaffinity(0))
    p.add_argument("--cores", type=int, default=cores, help=f"load workers (default {cores})")
    p.add_argument("--tally", type=Path, nargs="+", help="no run: the table of the runs kept here")
    p.add_argument("pytest_args", nargs="*", help="more pytest arguments for the flights")
    args = p.parse_args(argv)
    if args.tally:
        results = [outcomes(x) for d in args.tally for x in sorted(d.glob("flights-*.xml"))]
        if not results:
            p.error("--tally: no flights-*.xml in " + ", ".join(map(str, args.tally)))
        print(table(results))
        return 1 if any(o == "failed" for run in results for o in run.values()) else 0
    if args.runs < 1 or args.cores < 1:
        p.error("--runs and --cores must be at least 1")
    work = args.keep or Path(tempfile.mkdtemp(prefix="aslap-flake-"))
    work.mkdir(parents=True, exist_ok=True)
    results = []
    for k in range(1, args.runs + 1):
        run, wall, rounds = one_run(k, work, args.pytest_args, args.cores)
        results.append(run)
        bad = sorted(t for t, o in run.items() if o == "failed")
        print(
            f"run {k}/{args.runs}: {len(run)} flight tests in {wall:.0f} s under {rounds} "
            f"round(s) of the load; {len(bad)} failed" + "".join(f"\n  {t}" for t in bad),
            flush=True,
        )
    text = table(results)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n", encoding="utf-8")
    print(f"logs and JUnit XML: {work}")
    return 1 if any(o == "failed" for run in results for o in run.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
