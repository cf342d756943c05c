"""Download public datasets into a user cache, verified by SHA-256.

The data is never shipped with aslap; ``aslap data fetch lac-hertel`` downloads it from
the authors' public repository at a fixed commit and checks its hash.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import tempfile
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from aslap.errors import InputError
from aslap.io import sha256_file


@dataclass(frozen=True)
class Dataset:
    name: str
    filename: str
    url: str
    sha256: str
    licence: str


LAC_HERTEL = Dataset(
    name="lac-hertel",
    filename="water_quality_measurments.csv",
    url=(
        "https://raw.githubusercontent.com/SandeepManjanna/water_quality_dataset/"
        "cdaa0b36de7fb994a372c7ce6c0cef80ecb552bb/water_quality_measurments.csv"
    ),
    sha256="46e31f6b354bb63017d230982a15b3c29cc12a93dc9c1c50112611b4893336d5",
    licence="MIT (Sandeep Manjanna, water_quality_dataset)",
)
DATASETS = {LAC_HERTEL.name: LAC_HERTEL}


def cache_dir() -> Path:
    """``$ASLAP_CACHE_DIR``, else ``$XDG_CACHE_HOME/aslap``, else ``~/.cache/aslap``."""
    if os.environ.get("ASLAP_CACHE_DIR"):
        return Path(os.environ["ASLAP_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "aslap"


@contextlib.contextmanager
def computing(entry: Path) -> Iterator[None]:
    """While one process computes the cache ``entry`` (a fit, g's tables, an array of
    :mod:`aslap.gp.arrays`), the others that want it wait, then find it written: a
    sweep's workers, or a test suite's, building the same world compute it once. An
    exclusive ``fcntl.flock`` on a file in ``locks/`` of :func:`cache_dir` (the kernel
    drops it however its holder exits); one that cannot be taken (an unwritable cache)
    is skipped, each process then computing its own."""
    locks = cache_dir() / "locks"
    try:
        locks.mkdir(parents=True, exist_ok=True)
        name = f"{entry.parent.name}-{entry.name}.lock"
        fd = os.open(locks / name, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # and the lock with it


def dataset(name: str) -> Dataset:
    try:
        return DATASETS[name]
    except KeyError:
        raise InputError(f"unknown dataset {name!r}; valid: {', '.join(DATASETS)}") from None


def cached_path(name: str) -> Path:
    """Path of a dataset's verified cached copy; a clear error if it is not there."""
    ds = dataset(name)
    path = cache_dir() / ds.name / ds.filename
    if not path.is_file():
        raise InputError(
            f"dataset {name!r} is not in the cache ({path}); run: aslap data fetch {name}"
        )
    if sha256_file(path) != ds.sha256:
        raise InputError(
            f"cached {path} does not match its SHA-256; run: aslap data fetch {name} --force"
        )
    return path


def fetch(name: str, url: str | None = None, force: bool = False, timeout: float = 60.0) -> Path:
    """Download ``name`` into the cache (atomically) and verify its hash.

    Parameters
    ----------
    url : str, optional
        Another address serving the same file (a mirror); the hash is still checked.
    force : bool
        Download even if a verified copy is cached.
    """
    ds = dataset(name)
    target = cache_dir() / ds.name / ds.filename
    if target.is_file() and not force and sha256_file(target) == ds.sha256:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    source = url or ds.url
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=".download-")
    tmp = Path(tmp_name)
    try:
        h = hashlib.sha256()
        with os.fdopen(fd, "wb") as out, urllib.request.urlopen(source, timeout=timeout) as resp:
            for chunk in iter(lambda: resp.read(1 << 16), b""):
                h.update(chunk)
                out.write(chunk)
        if h.hexdigest() != ds.sha256:
            raise InputError(
                f"download from {source} has SHA-256 {h.hexdigest()}, expected {ds.sha256}"
            )
        os.replace(tmp, target)
    except (urllib.error.URLError, OSError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"cannot download {name} from {source}: {exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return target
