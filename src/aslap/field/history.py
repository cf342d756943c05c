"""The belief each plan of a session was made on, in memory and in ``history.f64``.

One snapshot per step: (step, Ẑ's means and variances (S, n), φ̂'s mean and variance
(n,)), normalised units. φ̂ is kept as the session computed it at the step (the planner
reads it anyway), so writing ``belief.nc`` never computes a past step again.

On disk a snapshot is one record of float64 (little-endian): the step, then the four
arrays flattened, so the file is appended to at a constant cost per step and read back
by its committed number of records (``state.json``). A session opened from its
checkpoint reads the file only when something asks for the snapshots (the maps, every
few steps).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

Snapshot = tuple  # (step, zmean (S, n), zvar (S, n), mean (n,), var (n,))


class History:
    """Snapshots of one session: those saved in the file and those taken since.

    Parameters
    ----------
    n_sensors, n_cells : int
        S and n.
    """

    def __init__(self, n_sensors: int, n_cells: int):
        self.S, self.n = n_sensors, n_cells
        self._saved: list[Snapshot] | None = []  # None: in the file, not read yet
        self._reader: Callable[[], list[Snapshot]] | None = None
        self._saved_here: list[Snapshot] = []  # saved by us while the file was unread
        self._new: list[Snapshot] = []

    @property
    def width(self) -> int:
        """Floats per record."""
        return 1 + 2 * self.S * self.n + 2 * self.n

    def append(self, snapshot: Snapshot) -> None:
        self._new.append(snapshot)

    def all(self) -> list[Snapshot]:
        """Every snapshot, in step order."""
        if self._saved is None:
            self._saved = self._reader() + self._saved_here
            self._saved_here = []
        return self._saved + self._new

    def saved_in(self, reader: Callable[[], list[Snapshot]]) -> None:
        """The snapshots saved so far are ``reader()``'s, read when first asked for."""
        self._reader, self._saved = reader, None

    def unsaved(self) -> list[Snapshot]:
        """The snapshots taken since :meth:`mark_saved`."""
        return self._new

    def mark_saved(self) -> None:
        if self._saved is None:
            self._saved_here += self._new
        else:
            self._saved += self._new
        self._new = []

    # ------------------------------------------------------------------ the file
    def to_bytes(self, snapshots: list[Snapshot]) -> bytes:
        out = np.empty((len(snapshots), self.width), dtype="<f8")
        for i, (step, *parts) in enumerate(snapshots):
            out[i, 0] = step
            out[i, 1:] = np.concatenate([np.ravel(p) for p in parts])
        return out.tobytes()

    def read(self, path: Path, rows: int) -> list[Snapshot]:
        """The first ``rows`` records of ``path``; a ValueError if it has fewer."""
        size = rows * self.width * 8
        with open(path, "rb") as fh:
            data = fh.read(size)
        if len(data) != size:
            raise ValueError(f"{path.name} holds fewer than {rows} records")
        S, n = self.S, self.n
        cuts = np.cumsum([1, S * n, S * n, n])
        out = []
        for r in np.frombuffer(data, dtype="<f8").reshape(rows, self.width):
            _, zmean, zvar, mean, var = np.split(r, cuts)
            out.append((int(r[0]), zmean.reshape(S, n), zvar.reshape(S, n), mean, var))
        return out
