"""One writer at a time on a session folder: an OS file lock.

Every command that writes a session takes an exclusive ``fcntl.flock`` on the session
folder itself. The kernel drops the lock when its holder exits, however it exits
(``kill -9`` included), so a lock left by a dead process blocks nobody. While it holds
the lock, the holder says who it is (pid, command, since when) in ``SESSION_DIR/.lock``,
for the error a second writer gets, and removes it when done; a second writer only
reads it, so a refused command leaves the folder as it was. Readers (``session
status``, ``report``) take no lock: they read the last committed state, which a step
replaces atomically.
"""

from __future__ import annotations

import fcntl
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path

from aslap.errors import InputError

LOCK = ".lock"


def _holder(info: Path) -> str:
    try:
        text = info.read_text(encoding="utf-8", errors="replace")[:512].strip()
    except OSError:
        text = ""
    pid, _, rest = text.partition(" ")
    return f"pid {pid} ({rest})" if pid.isdigit() and rest else "another process"


@contextmanager
def writer_lock(folder: Path, command: str, wait: float = 0.0) -> Iterator[None]:
    """Hold ``folder``'s lock while the block runs; ``wait``: seconds to wait for it
    before an InputError says who holds it (nothing in the folder is changed then)."""
    if not (wait >= 0.0):  # NaN too
        raise InputError(f"--wait must be a number of seconds ≥ 0, got {wait}")
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such session folder")
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as exc:
        raise InputError(f"{folder}: cannot open the folder ({exc.strerror})") from None
    try:
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise InputError(f"{folder} is in use by {_holder(folder / LOCK)}") from None
                time.sleep(min(0.05, max(deadline - time.monotonic(), 0.0)))
        since = datetime.now().strftime("%H:%M:%S")
        info = folder / LOCK
        info.write_text(f"{os.getpid()} {command} since {since}\n", encoding="utf-8")
        try:
            yield
        finally:
            info.unlink(missing_ok=True)
    finally:
        os.close(fd)  # releases the lock
