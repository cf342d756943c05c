"""Arrays kept in the user cache (aslap.gp.arrays): what is read is what computing gives,
to the bit; another input, setting or source is another entry; a damaged entry is
computed again and replaced; the cache off or unwritable computes every time."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from aslap.gp import arrays

CODE = [arrays.__file__]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ASLAP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("ASLAP_ARRAY_CACHE", raising=False)
    return tmp_path / "cache"


def counted(x: np.ndarray):
    calls = []

    def compute():
        calls.append(1)
        return [np.linalg.cholesky(x @ x.T + np.eye(len(x))), np.array(3.0), x[:, 0] / 7]

    return compute, calls


def test_a_result_read_back_is_the_computed_one_to_the_bit(cache):
    x = np.random.default_rng(1).standard_normal((30, 4))
    compute, calls = counted(x)
    first = arrays.cached("test", CODE, {"a": 0.1}, [x], compute)
    again = arrays.cached("test", CODE, {"a": 0.1}, [x], compute)
    assert len(calls) == 1
    for a, b, want in zip(first, again, compute(), strict=True):
        assert a.shape == b.shape == want.shape and a.dtype == b.dtype == np.float64
        assert a.tobytes() == b.tobytes() == want.tobytes()
    assert len(list((cache / "arrays" / "test").glob("*.npy"))) == 1


def test_another_input_setting_kind_or_source_is_another_entry(cache, tmp_path):
    x = np.random.default_rng(2).standard_normal((10, 3))
    compute, calls = counted(x)
    arrays.cached("test", CODE, {"a": 0.1}, [x], compute)
    y = x.copy()
    y[3, 1] = np.nextafter(y[3, 1], np.inf)  # one bit
    other = tmp_path / "other.py"
    other.write_text("# other code\n")
    arrays.cached("test", CODE, {"a": 0.1}, [y], compute)
    arrays.cached("test", CODE, {"a": 0.1 + 1e-17 + 1e-16}, [x], compute)
    arrays.cached("test", CODE, {"a": 0.1}, [x.reshape(3, 10)], compute)
    arrays.cached("other", CODE, {"a": 0.1}, [x], compute)
    arrays.cached("test", [*CODE, str(other)], {"a": 0.1}, [x], compute)
    assert len(calls) == 6


@pytest.mark.parametrize(
    "damage", ["empty", "cut", "text", "wrong count", "negative count", "negative ndim"]
)
def test_a_damaged_entry_is_computed_again_and_replaced(cache, damage):
    x = np.random.default_rng(3).standard_normal((8, 2))
    compute, calls = counted(x)
    want = arrays.cached("test", CODE, {}, [x], compute)
    (path,) = (cache / "arrays" / "test").glob("*.npy")
    if damage == "empty":
        path.write_bytes(b"")
    elif damage == "cut":
        path.write_bytes(path.read_bytes()[:-40])
    elif damage == "text":
        path.write_text("not an array")
    else:
        flat = np.load(path)
        if damage == "wrong count":
            flat[0] = 7.0  # seven arrays announced, three kept
        elif damage == "negative count":
            flat[0] = -1.0
        else:
            flat[1] = -1.0  # the first array's number of dimensions
        np.save(path, flat)
    got = arrays.cached("test", CODE, {}, [x], compute)
    assert len(calls) == 2
    assert all(a.tobytes() == b.tobytes() for a, b in zip(got, want, strict=True))
    assert arrays.cached("test", CODE, {}, [x], compute) and len(calls) == 2  # replaced


def test_the_cache_off_or_unwritable_computes_every_time(cache, monkeypatch):
    x = np.ones((4, 4))
    compute, calls = counted(x)
    monkeypatch.setenv("ASLAP_ARRAY_CACHE", "0")
    arrays.cached("test", CODE, {}, [x], compute)
    arrays.cached("test", CODE, {}, [x], compute)
    assert len(calls) == 2 and not cache.exists()
    monkeypatch.delenv("ASLAP_ARRAY_CACHE")
    cache.write_text("a file where the cache's folder would be")
    got = arrays.cached("test", CODE, {}, [x], compute)
    arrays.cached("test", CODE, {}, [x], compute)
    assert len(calls) == 4 and got[1] == 3.0


def test_two_at_once_compute_it_once(cache):
    """Two threads (separate lock descriptions, as two processes) want one entry: one
    computes, the other waits for it and reads it."""
    x = np.arange(12.0).reshape(3, 4)
    calls, got = [], []

    def compute():
        calls.append(1)
        time.sleep(0.3)
        return [x * 2]

    def want():
        got.append(arrays.cached("test", CODE, {}, [x], compute)[0])

    threads = [threading.Thread(target=want) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert len(calls) == 1 and len(got) == 2
    assert all(g.tobytes() == (x * 2).tobytes() for g in got)
