"""Flights for the tests: ``aslap boats`` and ``aslap fly``, each in its own process, over
loopback UDP; helpers to read what the boats recorded and what the session kept."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from aslap.field.store import new_session
from tests.field.conftest import centre_start

ENTRY = "from aslap.cli import console_main; console_main()"
#: Boats fast enough that a leg of a cell (≈ 41 m) takes a fraction of a second.
FAST = ["--speed", "5", "--speedup", "20", "--rate", "1"]
#: Rover's default circle fence (FENCE_RADIUS 300 m round home) is smaller than the test
#: lake (its vertices lie 222–353 m from the centre): fly would rightly refuse to enable
#: the area as the fence (test_fly_safety). The other tests' boats have a wider circle;
#: a test's own --param FENCE_RADIUS comes later and wins.
WIDE_CIRCLE = ["--param", "FENCE_RADIUS=1000"]


def command(*args) -> list[str]:
    return [sys.executable, "-c", ENTRY, *map(str, args)]


def free_ports(n: int = 2) -> int:
    """A first port of ``n`` consecutive free UDP ports on loopback."""
    for _ in range(200):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            first = s.getsockname()[1]
        if first + n >= 65535:
            continue
        socks = []
        try:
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
    raise RuntimeError("no free UDP ports")


class Boats:
    """``aslap boats`` in its own process, recording to ``record``."""

    def __init__(self, tmp: Path, model_dir: Path, port: int, *extra, start=None, team="z1:1,z2:1"):
        self.record = tmp / f"boats-{port}.jsonl"
        self.out = open(tmp / f"boats-{port}.log", "w")  # noqa: SIM115
        lat, lon = start
        self.proc = subprocess.Popen(
            command(
                "boats",
                "--model",
                model_dir,
                "--team",
                team,
                "--start",
                f"{lat},{lon}",
                "--port",
                port,
                "--record",
                self.record,
                *FAST,
                *WIDE_CIRCLE,
                *extra,
            ),
            stdout=self.out,
            stderr=subprocess.STDOUT,
        )

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.out.close()

    def lines(self) -> list[dict]:
        if not self.record.exists():
            return []
        out = []
        for text in self.record.read_text().splitlines():
            try:
                out.append(json.loads(text))
            except json.JSONDecodeError:  # a line being written
                pass
        return out


def fly(
    folder: Path, vehicles: list[str], *extra, timeout: float = 120
) -> subprocess.CompletedProcess:
    args = ["fly", folder]
    for v in vehicles:
        args += ["--vehicle", v]
    return subprocess.run(
        command(*args, *extra),
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def interrupt(flight: subprocess.Popen, boats: Boats, until, timeout: float = 90):
    """Wait for ``until()`` (or the flight's end), then Ctrl-C the flight and stop the
    boats; the flight's exit status, stdout and stderr."""
    try:
        wait_for(lambda: until() or flight.poll() is not None, timeout, every=0.2)
        flight.send_signal(signal.SIGINT)
        out, err = flight.communicate(timeout=30)
    finally:
        if flight.poll() is None:
            flight.kill()
        boats.stop()
    return flight.returncode, out, err


#: How many position targets may still reach a boat after it told fly something that
#: stops fly commanding it (a mode, a lost fix, the crew's own target): those of fly's
#: one loop pass under way when the news went out. A pass reads every packet waiting
#: before it decides, and sends a boat at most one target (a decision's, or a resend
#: ``--resend`` s after the last: ``aslap.live.fly``, ``Flight._turn``); a boat stamps a
#: packet with the tick that handled it and its reports with the tick that sent them
#: (``aslap.rehearsal.boats``). The bound depends on no clock, so the machine's load
#: cannot break it: only a boat's tick late by a whole ``--resend`` could (3 s by
#: default, 1 s in the flights that set it; a late tick under the suite's load is tens
#: of milliseconds).
IN_FLIGHT = 1


def events(boats: Boats, robot: int, kind: str) -> list[dict]:
    """``robot``'s boat's events of ``kind``, in its order."""
    return [d for d in boats.lines() if d.get("robot") == robot and d.get("event") == kind]


def targets(lines: list[dict], robot: int) -> list[dict]:
    """The position targets ``robot``'s boat received (of its record ``lines``), in order."""
    kind = "SET_POSITION_TARGET_GLOBAL_INT"
    return [d for d in lines if d.get("robot") == robot and d.get("type") == kind]


def targets_to(boats: Boats, robot: int) -> list[dict]:
    """:func:`targets` of the boats' record as it is now."""
    return targets(boats.lines(), robot)


def reported_between(boats: Boats, robot: int, message: str, condition) -> tuple[float, float]:
    """The simulated times at which ``robot``'s boat first told the link a ``message``
    for which ``condition(report)`` holds, and then the first one for which it does not
    (inf if none): the boat's own record of what went out (``report`` events)."""
    reports = [d for d in events(boats, robot, "report") if d["message"] == message]
    start = next((i for i, d in enumerate(reports) if condition(d)), None)
    assert start is not None, f"robot {robot}'s boat never reported such a {message}"
    end = next((d["sim_time"] for d in reports[start:] if not condition(d)), float("inf"))
    return reports[start]["sim_time"], end


def log_of(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "readings.csv")


@pytest.fixture
def session_dir(tmp_path, model_dir, model):
    """A new two-boat session (z1 and z2) starting at the centre cell."""
    start = centre_start(model)
    folder = tmp_path / "s"
    new_session(folder, model_dir, team="z1:1,z2:1", starts=[start, start])
    return folder


def wait_for(predicate, timeout: float, every: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(every)
    raise AssertionError("timed out")


class Flying:
    """``aslap fly`` in its own process, its output collected as it comes (so a test can
    wait for a line, then act)."""

    def __init__(self, folder: Path, vehicles: list[str], *extra):
        args = ["fly", folder]
        for v in vehicles:
            args += ["--vehicle", v]
        self.proc = subprocess.Popen(
            command(*args, *extra),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def out(self) -> str:
        return "\n".join(self.lines)

    def said(self, text: str) -> bool:
        return any(text in line for line in self.lines)

    def wait_said(self, text: str, timeout: float = 60) -> None:
        wait_for(lambda: self.said(text) or self.proc.poll() is not None, timeout)
        assert self.said(text), f"fly never said {text!r}:\n{self.out}"

    def stop(self, sig=signal.SIGINT, timeout: float = 60) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(5)
        return self.proc.returncode


def vehicles(port: int, n: int = 2) -> list[str]:
    return [f"{r}=udpin:127.0.0.1:{port + r}" for r in range(n)]
