"""g's built lookup tables kept between runs (:class:`TableCache`): building them from
their decompositions (FFTs over every (μ, σ) node) was most of a model's load.

Written by hand: numpy's memory maps and the project's atomic writes are the parts; the
key (what the tables depend on, the arithmetic included) is specific to these tables.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from aslap.data.fetch import cache_dir, computing
from aslap.gp.fit import arithmetic
from aslap.io import atomic_write, json_text, sha256_hex
from aslap.models import axis_tables, propagation

if TYPE_CHECKING:
    from aslap.models.gaussian_tables import GaussianTables

Array = NDArray[np.float64]


@functools.cache
def _code_digest(tables_module: str) -> str:
    """The SHA-256 of the tabulating code's source: the tables' own module, the axes, the
    propagation and this module (the entry's layout)."""
    files = [sys.modules[tables_module].__file__, axis_tables.__file__, propagation.__file__]
    files.append(__file__)
    return sha256_hex(b"".join(Path(f).read_bytes() for f in files))


class TableCache:
    """:meth:`GaussianTables.built` kept in the user cache (``tables/`` under
    :func:`aslap.data.fetch.cache_dir`), named by the SHA-256 of everything it depends
    on: the nodes, the σ range and spacing, the decompositions, the node steps, the
    tabulating code's source and :func:`aslap.gp.fit.arithmetic`. A field session's
    every ``aslap session step`` loads its model, and building g's tables was most of
    that (1 s on Lac Hertel); reading them is a memory map (the pages a step reads).
    ``ASLAP_TABLE_CACHE=0`` turns it off; an entry that cannot be read, or of the wrong
    size, is built and replaced; a cache that cannot be written is skipped."""

    def __init__(self, tables: GaussianTables, steps: list[int]):
        """``tables``: a GaussianTables whose decompositions and cores are set."""
        self.tables, self.steps = tables, steps
        rows = tables.n_nodes * int(np.sum(tables.n_sd))
        cols = [core.shape[0] for core in tables.cores]
        self.shapes = [(rows, r) for r in cols] * (2 if tables.folded else 1)
        self.entry = None
        if os.environ.get("ASLAP_TABLE_CACHE", "1") != "0":
            head = json_text(
                {
                    "code": _code_digest(type(tables).__module__),
                    "arithmetic": arithmetic(),
                    "steps": steps,
                    "log_step": float(tables.log_step),
                    "shapes": self.shapes,
                },
                indent=None,
            ).encode()
            parts = [tables.low, tables.step, tables.sd_lo, tables.n_sd.astype(np.float64)]
            for core, factors in tables.decompositions_:
                parts += [core, *factors]
            body = b"".join(np.ascontiguousarray(p, dtype=np.float64).tobytes() for p in parts)
            self.entry = cache_dir() / "tables" / f"{sha256_hex(head + body)}.npy"

    def read(self) -> tuple[list[Array], list[Array]]:
        """The built tables: from the cache, else built (and kept)."""
        flat = self._load()
        if flat is None and self.entry is not None:
            with computing(self.entry):  # another process building them: wait, read
                flat = self._load()
                if flat is None:
                    tables, plains = self.tables.built(self.steps)
                    self._write(tables + (plains if self.tables.folded else []))
                    return tables, plains
        elif flat is None:
            return self.tables.built(self.steps)
        arrays, at = [], 0
        for rows, cols in self.shapes:
            arrays.append(flat[at : at + rows * cols].reshape(rows, cols))
            at += rows * cols
        C = len(self.steps)
        return arrays[:C], arrays[C:] if self.tables.folded else arrays[:C]

    def _load(self) -> Array | None:
        if self.entry is None:
            return None
        try:
            flat = np.load(self.entry, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError):
            return None
        if flat.dtype != np.float64 or flat.shape != (sum(r * c for r, c in self.shapes),):
            return None
        return flat

    def _write(self, arrays: list[Array]) -> None:
        if self.entry is None:
            return
        flat = np.concatenate([a.reshape(-1) for a in arrays])
        try:
            self.entry.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(self.entry, lambda p: np.save(p, flat, allow_pickle=False))
        except OSError:
            pass
