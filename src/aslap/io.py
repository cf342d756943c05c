"""Writing results without ever leaving a half-written file behind, and reading names
from files that others wrote without letting them point anywhere else."""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from aslap.errors import InputError


def prepare_out_dir(path: Path) -> Path:
    """Create ``path`` (and parents) if needed; an error if it is a file or unwritable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"--out {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {path}: cannot create the folder ({exc.strerror})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"--out {path}: the folder is not writable")
    return path


def current_umask() -> int:
    """The process's umask, read without changing it where the system tells it
    (``/proc/self/status`` on Linux); elsewhere set and restored at once."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def fsync_path(path: Path) -> None:
    """Flush a file, or a folder's entries, to the disk."""
    flags = os.O_RDONLY | (os.O_DIRECTORY if Path(path).is_dir() else 0)
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into
    place, so ``path`` is either its old content or the complete new one, across a
    crash or a power cut too.

    The order that makes it durable: the new file's data is synced, then its folder
    (so the temporary name is on disk), then the rename, then the folder again (so the
    new name is). The file gets the mode ``open()`` would give it (0666 less the
    umask), not ``mkstemp``'s 0600.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~current_umask())
        fsync_path(Path(tmp))
        fsync_path(path.parent)
        os.replace(tmp, path)
        fsync_path(path.parent)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def inside(folder: Path, name: Any, what: str, pattern: str | None = None) -> Path:
    """``folder / name`` for a ``name`` read from a file in ``folder`` (data, never a
    path to follow): an InputError unless it is a string, matches ``pattern`` (a regular
    expression for the whole name) if given, is relative, and resolves (links followed)
    inside ``folder``."""
    if not isinstance(name, str) or not name:
        raise InputError(f"{what}: expected a file name, got {name!r}")
    if pattern is not None and not re.fullmatch(pattern, name):
        raise InputError(f"{what}: {name!r} is not a valid name (expected {pattern})")
    folder = Path(folder)
    if Path(name).is_absolute() or "\x00" in name:
        raise InputError(f"{what}: {name!r} must be a name inside {folder}")
    target = folder / name
    try:
        ok = target.resolve().is_relative_to(folder.resolve())
    except (OSError, RuntimeError):  # a loop of links
        ok = False
    if not ok:
        raise InputError(f"{what}: {name!r} points outside {folder}")
    return target


_TEMPORARY = re.compile(r"\.(?P<name>.+)\.[a-z0-9_]{8}(?P<suffix>\.[^.]+)?")


def is_temporary(name: str) -> bool:
    """Whether ``name`` is one of :func:`atomic_write`'s temporary files
    (``.<name>.<8 random characters><suffix>``)."""
    m = _TEMPORARY.fullmatch(name)
    return bool(m) and m["name"].endswith(m["suffix"] or "")


def clear_temporaries(folder: Path) -> list[Path]:
    """Remove the temporary files that writes killed part way (``kill -9``, a power cut)
    left in ``folder`` (not below it); their targets were never replaced, so nothing
    else is lost. Returns what was removed."""
    folder = Path(folder)
    gone = []
    if folder.is_dir():
        for p in folder.iterdir():
            if p.is_file() and is_temporary(p.name):
                p.unlink(missing_ok=True)
                gone.append(p)
    return gone


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def json_text(data: Any, indent: int | None = 2) -> str:
    """The JSON every aslap file is written as: strict (no NaN), numpy values as plain
    numbers, ``indent`` (None: one line), ending in a newline."""
    return json.dumps(data, indent=indent, default=_jsonable, allow_nan=False) + "\n"


def write_json(path: Path, data: Any, indent: int | None = 2) -> None:
    """Write :func:`json_text` of ``data`` atomically (:func:`atomic_write`)."""
    text = json_text(data, indent)
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def sha256_hex(data: bytes) -> str:
    """The SHA-256 of some bytes, as hex."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file's bytes, as hex, read in chunks (surveys can be large)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def digest_of(doc: Any) -> str:
    """The SHA-256 of a JSON document in canonical form (sorted keys, no spaces): the
    same document always gives the same digest."""
    return sha256_hex(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode())


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """Arrays as an ``.npz`` (read back with ``np.load(..., allow_pickle=False)``) whose
    bytes depend on the arrays alone: stored uncompressed with a fixed date, where
    ``np.savez`` stamps each member with the time of writing. So a file named by its
    hash is the same file whenever the same state is saved."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)
    return buf.getvalue()
