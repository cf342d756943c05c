"""The journal of a live flight: every reading ``aslap fly`` placed, on disk before any
decision needs it, so that a flight killed between two decisions (``kill -9``, a hang
up, a power cut) loses nothing it had received.

``SESSION_DIR/journal.csv`` holds ``robot,time,lat,lon,value`` (the session's reading
columns, floats written to round-trip exactly). Each append goes to the operating
system at once (``os.write`` on the file, no buffer of Python's in between), so a
``kill -9`` of fly loses no reading it placed; the file is fsynced at least once a
second and before every decision, so a power cut loses at most the last second. A
commit of the session makes its rows redundant (the session takes a whole reading once:
a journal row already in the log is a repeat), so a resumed flight or ``aslap session
recover`` takes in what the log lacks, commits it, and starts the journal afresh. A line
cut by a crash, or one that does not parse, is skipped.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import pandas as pd

from aslap.io import atomic_write

JOURNAL = "journal.csv"
HEADER = b"robot,time,lat,lon,value\n"
#: The longest a placed reading stays unsynced (s).
SYNC_EVERY = 1.0


class Journal:
    """Append readings to ``folder``/journal.csv and sync them (see the module notes)."""

    def __init__(self, folder: str | Path):
        self.path = Path(folder) / JOURNAL
        new = not self.path.exists()
        # O_APPEND: every write lands whole at the end, after what is there.
        self.fd: int | None = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        self._dirty = False
        if new or os.fstat(self.fd).st_size == 0:
            self._write(HEADER)
        self._synced = -math.inf
        self.rows = 0

    def _write(self, data: bytes) -> None:
        """All of ``data`` to the operating system now (a write may take only part)."""
        view = memoryview(data)
        while view:
            view = view[os.write(self.fd, view) :]
        self._dirty = True

    def append(self, rows) -> None:
        """Rows (robot, utc, lat, lon, value, …) as :class:`~aslap.live.contact.Contact`
        places them."""
        if not rows:
            return
        lines = [
            f"{int(r[0])},{float(r[1])!r},{float(r[2])!r},{float(r[3])!r},{float(r[4])!r}\n"
            for r in rows
        ]
        self._write("".join(lines).encode())
        self.rows += len(lines)

    def sync(self, force: bool = False) -> None:
        """Sync what was appended, if a second has passed since the last sync (or
        ``force``)."""
        now = time.monotonic()
        if not self._dirty or (not force and now - self._synced < SYNC_EVERY):
            return
        os.fsync(self.fd)
        self._dirty, self._synced = False, now

    def close(self) -> None:
        if self.fd is not None:
            self.sync(force=True)
            os.close(self.fd)
            self.fd = None


def read_journal(folder: str | Path) -> pd.DataFrame:
    """The journal's whole, well-formed rows (robot, time, lat, lon, value); empty when
    there is none."""
    path = Path(folder) / JOURNAL
    columns = ["robot", "time", "lat", "lon", "value"]
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return pd.DataFrame({c: [] for c in columns})
    rows = []
    for line in data[: data.rfind(b"\n") + 1].decode("utf-8", errors="replace").splitlines()[1:]:
        parts = line.split(",")
        if len(parts) != 5:
            continue
        try:
            robot, values = int(parts[0]), [float(p) for p in parts[1:]]
        except ValueError:
            continue
        if robot >= 0 and all(math.isfinite(v) for v in values):
            rows.append((robot, *values))
    return pd.DataFrame(rows, columns=columns)


def restart_journal(folder: str | Path) -> None:
    """An empty journal (its rows committed), replaced atomically."""
    atomic_write(Path(folder) / JOURNAL, lambda p: p.write_bytes(HEADER))


def unlogged(folder: str | Path, session) -> pd.DataFrame:
    """The journal's rows that ``session`` has not taken (whole readings; robots the
    session has)."""
    rows = read_journal(folder)
    rows = rows[rows["robot"] < session.team.n_robots]
    seen = session.seen
    keys = zip(*(rows[c].tolist() for c in ("robot", "time", "lat", "lon", "value")), strict=True)
    fresh = [k not in seen for k in keys]
    return rows[fresh].reset_index(drop=True)
