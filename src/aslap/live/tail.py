"""Follow a sonde logger's CSV as it grows (``--readings-log ROBOT=PATH``), like
``tail -f``: columns ``time,value``, times by the rules of session readings
(:func:`aslap.data.times.parse_times`).

Only whole lines are read (a line the logger is still writing waits for its newline).
A file that shrinks was replaced (a new log): it is read again from its start, and
readings already told are dropped as repeats. A line that does not parse is skipped
with a note naming it; the file is a live feed, not an input to refuse whole.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from aslap.data.times import parse_times
from aslap.errors import InputError


class ReadingsTail:
    """The new whole lines of ``path`` on each :meth:`poll`, as (UTC s, value)."""

    def __init__(self, path: str | Path, timezone: str | None):
        self.path, self.timezone = Path(path), timezone
        self.offset = 0
        self.columns: tuple[int, int] | None = None
        self.line = 0

    def poll(self) -> tuple[list[tuple[float, float]], list[str]]:
        """The readings added since the last poll, and notes on lines skipped."""
        try:
            size = self.path.stat().st_size
        except OSError:
            return [], []
        if size < self.offset:  # replaced by a new log
            self.offset, self.columns, self.line = 0, None, 0
        if size == self.offset:
            return [], []
        with open(self.path, "rb") as fh:
            fh.seek(self.offset)
            data = fh.read(size - self.offset)
        end = data.rfind(b"\n")
        if end < 0:
            return [], []
        self.offset += end + 1
        lines = data[: end + 1].decode("utf-8", errors="replace").splitlines()
        notes: list[str] = []
        rows = []
        for text in lines:
            self.line += 1
            cells = [c.strip() for c in text.split(",")]
            if self.columns is None:
                names = [c.lower() for c in cells]
                if "time" not in names or "value" not in names:
                    notes.append(f"{self.path}: line 1 is not a header with time,value; skipped")
                    self.columns = (0, 1)
                    continue
                self.columns = (names.index("time"), names.index("value"))
                continue
            if not text.strip():
                continue
            ti, vi = self.columns
            if len(cells) <= max(ti, vi):
                notes.append(f"{self.path}: line {self.line}: not time,value; skipped")
                continue
            rows.append((self.line, cells[ti], cells[vi]))
        out = []
        for line, t, v in rows:
            try:
                time = float(
                    parse_times(pd.Series([t]), f"{self.path}: line {line}", self.timezone)[0]
                )
                value = float(v)
            except (InputError, ValueError) as exc:
                notes.append(
                    f"{exc}; skipped"
                    if isinstance(exc, InputError)
                    else f"{self.path}: line {line}: value {v!r} is not a number; skipped"
                )
                continue
            out.append((time, value if np.isfinite(value) else float("nan")))
        return out, notes
