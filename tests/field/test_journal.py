"""The journal (``aslap.field.journal``): a row appended is the operating system's at once,
so a process killed with SIGKILL right after an append (no close, no sync, no exit
handler) leaves it on disk, whole and exact (issue 34)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np

from aslap.field.journal import Journal, read_journal

#: A child that appends rows one at a time and kills itself with no chance to flush.
CHILD = """
import os, signal, sys
from aslap.field.journal import Journal
j = Journal(sys.argv[1])
for i in range(int(sys.argv[2])):
    j.append([(i % 3, 1.7e9 + i / 7, 45.0 + i / 3e5, -74.0 - i / 7e5, 0.1 * i + 1 / 3)])
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_rows_appended_survive_a_kill_9_of_the_writer(tmp_path):
    n = 257
    proc = subprocess.run([sys.executable, "-c", CHILD, str(tmp_path), str(n)], check=False)
    assert proc.returncode == -signal.SIGKILL
    got = read_journal(tmp_path)
    i = np.arange(n)
    # The same arithmetic as the child's, in float64: the rows round-trip exactly.
    np.testing.assert_array_equal(got["robot"].to_numpy(), i % 3)
    np.testing.assert_array_equal(got["time"].to_numpy(), 1.7e9 + i / 7)
    np.testing.assert_array_equal(got["lat"].to_numpy(), 45.0 + i / 3e5)
    np.testing.assert_array_equal(got["lon"].to_numpy(), -74.0 - i / 7e5)
    np.testing.assert_array_equal(got["value"].to_numpy(), 0.1 * i + 1 / 3)


def test_an_append_is_visible_to_another_reader_before_any_sync(tmp_path):
    j = Journal(tmp_path)
    try:
        j.append([(1, 2.5, 45.5, -74.25, 3.0)])
        # Read through another descriptor: what the OS has, not what this process holds.
        with open(tmp_path / "journal.csv", "rb") as f:
            assert f.read() == b"robot,time,lat,lon,value\n1,2.5,45.5,-74.25,3.0\n"
    finally:
        j.close()


def test_a_reopened_journal_appends_after_its_rows_and_follows_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        Journal(tmp_path).close()
        j = Journal(tmp_path)
        j.append([(0, 1.0, 2.0, 3.0, 4.0)])
        j.close()
    finally:
        os.umask(old)
    path = tmp_path / "journal.csv"
    assert path.read_bytes() == b"robot,time,lat,lon,value\n0,1.0,2.0,3.0,4.0\n"
    assert path.stat().st_mode & 0o777 == 0o640
