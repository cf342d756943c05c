"""Follow a CSV as a logger appends to it, like ``tail -f``: a sonde logger's
(``--readings-log ROBOT=PATH``, :class:`ReadingsTail`: columns ``time,value``) or the
crew's latent readings (``--latent-log FILE``, :class:`LatentTail`: the columns of
``session step --latent-readings`` files, ``robot,time,lat,lon,value``, ``value`` also
named after the latent). Times follow the rules of session readings
(:func:`aslap.data.times.parse_times`).

Only whole lines are read (a line the logger is still writing waits for its newline).
A file that shrinks was replaced (a new log): it is read again from its start, and
readings already told are dropped as repeats. A line that does not parse is skipped
with a note naming it; the file is a live feed, not an input to refuse whole. A first
line that is not a header with the columns is skipped with a note, and the columns are
then taken in their order.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from aslap.data.times import parse_times
from aslap.errors import InputError


class LineTail:
    """The new whole lines of ``path`` after its header, on each :meth:`poll`, as (line
    number, the cells of ``columns``, text); ``aliases`` maps another header name
    (lower case) to one of ``columns``."""

    def __init__(self, path: str | Path, columns: tuple[str, ...], aliases: dict | None = None):
        self.path, self.columns = Path(path), columns
        self.aliases = aliases or {}
        self.offset = 0
        self.index: tuple[int, ...] | None = None
        self.line = 0

    def poll(self) -> tuple[list[tuple[int, list[str]]], list[str]]:
        """The lines added since the last poll, and notes on lines skipped."""
        try:
            size = self.path.stat().st_size
        except OSError:
            return [], []
        if size < self.offset:  # replaced by a new log
            self.offset, self.index, self.line = 0, None, 0
        if size == self.offset:
            return [], []
        with open(self.path, "rb") as fh:
            fh.seek(self.offset)
            data = fh.read(size - self.offset)
        end = data.rfind(b"\n")
        if end < 0:
            return [], []
        self.offset += end + 1
        notes: list[str] = []
        rows = []
        for text in data[: end + 1].decode("utf-8", errors="replace").splitlines():
            self.line += 1
            cells = [c.strip() for c in text.split(",")]
            if self.index is None:
                names = [self.aliases.get(c.lower(), c.lower()) for c in cells]
                if not all(n in names for n in self.columns):
                    notes.append(
                        f"{self.path}: line 1 is not a header with {','.join(self.columns)}; "
                        "skipped"
                    )
                    self.index = tuple(range(len(self.columns)))
                    continue
                self.index = tuple(names.index(n) for n in self.columns)
                continue
            if not text.strip():
                continue
            if len(cells) <= max(self.index):
                notes.append(
                    f"{self.path}: line {self.line}: not {','.join(self.columns)}; skipped"
                )
                continue
            rows.append((self.line, [cells[i] for i in self.index]))
        return rows, notes

    def time(self, text: str, line: int, timezone: str | None) -> float:
        """A time cell as UTC seconds (an InputError naming the line)."""
        return float(parse_times(pd.Series([text]), f"{self.path}: line {line}", timezone)[0])

    def number(self, text: str, line: int, what: str) -> float:
        """A number cell (NaN for a non-finite one; an InputError naming the line)."""
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"{self.path}: line {line}: {what} {text!r} is not a number") from None
        return value if math.isfinite(value) else float("nan")


class ReadingsTail:
    """A sonde log's new readings on each :meth:`poll`, as (UTC s, value)."""

    def __init__(self, path: str | Path, timezone: str | None):
        self.lines, self.timezone = LineTail(path, ("time", "value")), timezone

    @property
    def path(self) -> Path:
        return self.lines.path

    def poll(self) -> tuple[list[tuple[float, float]], list[str]]:
        """The readings added since the last poll, and notes on lines skipped."""
        rows, notes = self.lines.poll()
        out = []
        for line, (t, v) in rows:
            try:
                out.append(
                    (self.lines.time(t, line, self.timezone), self.lines.number(v, line, "value"))
                )
            except InputError as exc:
                notes.append(f"{exc}; skipped")
        return out, notes


class LatentTail:
    """The crew's latent log: its new rows on each :meth:`poll`, as (robot, UTC s, lat,
    lon, value), ``value`` in the latent's units (column ``value`` or the latent's
    name); ``n_robots``: the session's (another robot's line is skipped)."""

    def __init__(self, path: str | Path, latent: str, n_robots: int, timezone: str | None):
        columns = ("robot", "time", "lat", "lon", "value")
        self.lines = LineTail(path, columns, {latent.strip().lower(): "value"})
        self.n_robots, self.timezone = n_robots, timezone

    @property
    def path(self) -> Path:
        return self.lines.path

    def poll(self) -> tuple[list[tuple[int, float, float, float, float]], list[str]]:
        """The rows added since the last poll, and notes on lines skipped."""
        rows, notes = self.lines.poll()
        out = []
        for line, (r, t, lat, lon, v) in rows:
            try:
                robot = int(r)
            except ValueError:
                robot = -1
            if not 0 <= robot < self.n_robots:
                notes.append(
                    f"{self.path}: line {line}: robot {r!r} is not one of the session's "
                    f"0..{self.n_robots - 1}; skipped"
                )
                continue
            try:
                when = self.lines.time(t, line, self.timezone)
                place = [self.lines.number(x, line, n) for x, n in ((lat, "lat"), (lon, "lon"))]
                value = self.lines.number(v, line, "value")
            except InputError as exc:
                notes.append(f"{exc}; skipped")
                continue
            if not all(math.isfinite(x) for x in place):
                notes.append(f"{self.path}: line {line}: no fix ({lat!r}, {lon!r}); skipped")
                continue
            out.append((robot, when, place[0], place[1], value))
        return out, notes
