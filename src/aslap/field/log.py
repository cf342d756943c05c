"""A session's log of accepted readings, in memory: the rows of ``readings.csv`` (the
observables) or of ``latent.csv`` (direct readings of the latent), the same columns.

Rows come in chunks (one per :meth:`ReadingLog.append`) and are joined into one table
only when something reads it, so taking readings costs the same at hour five as at
minute one. A reading is the same reading only if the whole of it, (robot, time, lat,
lon, value), was taken before (:data:`READING_KEY`): a re-fed file adds nothing, while
two distinct readings of a fast sonde in the same second both count.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from aslap.errors import InputError

LOG_COLUMNS = ("robot", "time", "lat", "lon", "value", "cell", "batch", "step")
#: What makes a reading the same reading.
READING_KEY = ("robot", "time", "lat", "lon", "value")


def log_dtype(col: str):
    return np.int64 if col in ("robot", "cell", "batch", "step") else np.float64


def place(
    cols: dict[str, np.ndarray], model, log: ReadingLog, label: str, batch: int, step: int
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray] | None]:
    """Where the readings ``cols`` (:data:`READING_KEY`'s columns, (k,) each) go in
    ``log``: the water cell of each fix (:meth:`~aslap.field.model.Model.cells_of`),
    those outside the area or taken before left out. Returns which are outside (k,),
    which are repeats (k,), and the rows to take, in time order (equal times in file
    order), with their ``cell``, ``batch`` and ``step`` (None: none). An InputError
    names ``label`` if every fix is outside the area (the wrong lake, lat and lon
    swapped)."""
    cells, inside = model.cells_of(cols["lat"], cols["lon"])
    if not inside.any():
        raise InputError(f"{label}: all {len(cells)} fixes are outside the area")
    repeats = log.repeats(cols)
    keep = inside & ~repeats
    if not keep.any():
        return ~inside, repeats, None
    order = np.flatnonzero(keep)[np.argsort(cols["time"][keep], kind="stable")]
    new = {c: v[order] for c, v in cols.items()}
    new["cell"] = cells[order]
    new["batch"] = np.full(len(order), batch, dtype=np.int64)
    new["step"] = np.full(len(order), step, dtype=np.int64)
    return ~inside, repeats, new


class ReadingLog:
    """Accepted readings in the order taken: :data:`LOG_COLUMNS`, physical units.

    ``batch`` is the observable tell a row came in (for a latent reading, the observable
    tells before it) and ``step`` the asks answered before it."""

    def __init__(self) -> None:
        self._chunks: list[dict[str, np.ndarray]] = []
        self._frame: pd.DataFrame | None = None
        self._seen: set[tuple] | None = set()
        self.n = 0

    def append(self, new: dict[str, np.ndarray]) -> None:
        """Add rows (every column of :data:`LOG_COLUMNS`, equal lengths)."""
        chunk = {c: np.asarray(new[c], dtype=log_dtype(c)) for c in LOG_COLUMNS}
        self._chunks.append(chunk)
        self.n += len(chunk["robot"])
        self._frame = None
        if self._seen is not None:
            self._seen.update(zip(*(chunk[c].tolist() for c in READING_KEY), strict=True))

    def repeats(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        """Which rows of ``cols`` (the :data:`READING_KEY` columns) were taken before, or
        repeat an earlier row of ``cols`` itself: bool (k,)."""
        seen, fresh = self.seen, set()
        keys = zip(*(cols[c].tolist() for c in READING_KEY), strict=True)
        out = np.zeros(len(cols["robot"]), dtype=bool)
        for i, key in enumerate(keys):
            out[i] = key in seen or key in fresh
            fresh.add(key)
        return out

    @property
    def seen(self) -> set[tuple]:
        """The readings taken, as (robot, time, lat, lon, value)."""
        if self._seen is None:
            frame = self.frame
            self._seen = set(zip(*(frame[c].tolist() for c in READING_KEY), strict=True))
        return self._seen

    @property
    def frame(self) -> pd.DataFrame:
        """Every row, in the order taken."""
        if self._frame is None:
            cols = {
                c: np.concatenate([ch[c] for ch in self._chunks])
                if self._chunks
                else np.empty(0, dtype=log_dtype(c))
                for c in LOG_COLUMNS
            }
            self._chunks = [cols] if self._chunks else []
            self._frame = pd.DataFrame(cols)
        return self._frame

    # ------------------------------------------------------------------ checkpoints
    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """The columns as arrays named ``prefix.column``."""
        frame = self.frame
        return {f"{prefix}.{c}": frame[c].to_numpy() for c in LOG_COLUMNS}

    def restore(self, arrays: dict[str, np.ndarray], prefix: str) -> None:
        """Take the columns :meth:`arrays` gave (a ValueError or KeyError if they do not
        fit together)."""
        cols = {c: np.asarray(arrays[f"{prefix}.{c}"]) for c in LOG_COLUMNS}
        if len({len(v) for v in cols.values()}) != 1 or any(
            v.dtype != log_dtype(c) or v.ndim != 1 for c, v in cols.items()
        ):
            raise ValueError(f"the saved {prefix} columns do not fit together")
        self._chunks, self._frame, self._seen = [cols], None, None
        self.n = len(cols["robot"])
