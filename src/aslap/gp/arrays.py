"""Arrays computed from arrays, kept in the user cache between runs: the ground truth's
dense solves, g's table decompositions (:func:`cached`).

Such a result is a pure function of its inputs, so, as the fits are
(:mod:`aslap.gp.fit`), it is kept under ``arrays/KIND/`` in
:func:`aslap.data.fetch.cache_dir`, named by the SHA-256 of everything it depends on:
the inputs' bytes and shapes, the caller's settings, the source of the code that
computes it, and :func:`aslap.gp.fit.arithmetic` (the BLAS and numpy's kernels round
differently). A result read is therefore the one computing would give, to the bit; it
saves a world's build most of its time once its fits are cached (issue 33: every test
and every ``aslap simulate`` builds one). ``ASLAP_ARRAY_CACHE=0`` turns it off; an entry
that cannot be read, or holds other arrays than asked for, is computed again and
replaced; a cache that cannot be written is skipped. Processes that want an entry at the
same time compute it once (:func:`aslap.data.fetch.computing`).

Written by hand: numpy's ``.npy`` format and the project's atomic writes are the parts;
what goes into a key is specific to each result.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from aslap.data.fetch import cache_dir, computing
from aslap.gp.fit import arithmetic
from aslap.io import atomic_write, json_text, sha256_hex

Array = NDArray[np.float64]


@functools.cache
def _sources(files: tuple[str, ...]) -> str:
    return sha256_hex(b"".join(Path(f).read_bytes() for f in files))


def entry(kind: str, code: Sequence[str], settings: dict, inputs: Sequence) -> Path | None:
    """The cache file of a result of ``kind`` (None: the cache is off). ``code``: the
    source files it is computed by; ``settings``: what else it depends on (JSON);
    ``inputs``: its input arrays."""
    if os.environ.get("ASLAP_ARRAY_CACHE", "1") == "0":
        return None
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in inputs]
    head = json_text(
        {
            "kind": kind,
            "code": _sources(tuple(sorted(map(str, code)))),
            "arithmetic": arithmetic(),
            "settings": settings,
            "shapes": [list(a.shape) for a in arrays],
        },
        indent=None,
    ).encode()
    body = b"".join(a.tobytes() for a in arrays)
    return cache_dir() / "arrays" / kind / f"{sha256_hex(head + body)}.npy"


def cached(
    kind: str,
    code: Sequence[str],
    settings: dict,
    inputs: Sequence,
    compute: Callable[[], Sequence[Array]],
) -> list[Array]:
    """``compute()`` (float64 arrays), or what it gave before for the same key
    (:func:`entry`; the module notes)."""
    path = entry(kind, code, settings, inputs)
    if path is None:
        return [np.asarray(a, dtype=np.float64) for a in compute()]
    got = _read(path)
    if got is None:
        with computing(path):  # another process computing it: wait, then read it
            got = _read(path)
            if got is None:
                got = [np.asarray(a, dtype=np.float64) for a in compute()]
                _write(path, got)
    return got


def _read(path: Path) -> list[Array] | None:
    """The arrays kept at ``path``: one flat float64 vector, its first element the count
    of arrays, then each array's number of dimensions and shape, then the values."""
    try:
        flat = np.load(path, allow_pickle=False)
        if flat.dtype != np.float64 or flat.ndim != 1:
            return None
        count, at, shapes = int(flat[0]), 1, []
        if not 0 <= count <= len(flat):
            return None
        for _ in range(count):
            ndim = int(flat[at])
            shape = tuple(int(v) for v in flat[at + 1 : at + 1 + ndim])
            if not 0 <= ndim <= 32 or len(shape) != ndim or min(shape, default=0) < 0:
                return None
            shapes.append(shape)
            at += 1 + ndim
        out = []
        for shape in shapes:
            size = int(np.prod(shape, dtype=np.int64))
            if at + size > len(flat):
                return None
            out.append(flat[at : at + size].reshape(shape).copy())
            at += size
        return out if at == len(flat) else None
    except (OSError, ValueError, IndexError, EOFError):
        return None


def _write(path: Path, arrays: list[Array]) -> None:
    head = [float(len(arrays))]
    for a in arrays:
        head += [float(a.ndim), *map(float, a.shape)]
    flat = np.concatenate([np.asarray(head), *(a.reshape(-1) for a in arrays)])
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda p: np.save(p, flat, allow_pickle=False))
    except OSError:
        pass
