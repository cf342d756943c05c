"""The fit cache: a fit's answer kept under the SHA-256 of its inputs gives the same
hyperparameters to the bit, is never read for other inputs, and a bad entry is fitted
again."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import numpy as np
import pytest

from aslap.data.fetch import cache_dir
from aslap.gp import fit as fitmod
from aslap.gp.fit import fit_gp
from aslap.io import current_umask


def samples(seed: int = 0, m: int = 60):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 100, size=(m, 2))
    y = np.sin(X[:, 0] / 20) + np.cos(X[:, 1] / 15) + 0.1 * rng.standard_normal(m)
    return X, y


def fit(X, y, seed=1):
    return fit_gp(X, y, np.random.default_rng(seed), length_scale=20.0, length_bounds=(1, 500))


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ASLAP_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("ASLAP_FIT_CACHE", "1")
    return tmp_path / "fits"


def no_fitting(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("fitted again")

    monkeypatch.setattr(fitmod, "_maximum_likelihood", refuse)


def test_kept_fit_is_the_same_to_the_bit_and_skips_the_fit(cache, monkeypatch):
    X, y = samples()
    monkeypatch.setenv("ASLAP_FIT_CACHE", "0")
    direct = fit(X, y)
    assert not cache.exists()
    monkeypatch.setenv("ASLAP_FIT_CACHE", "1")
    first = fit(X, y)
    assert len(list(cache.iterdir())) == 1
    no_fitting(monkeypatch)
    again = fit(X, y)
    for m in (first, again):
        assert m.to_dict() == direct.to_dict()  # floats compared exactly
        assert m.kernel.length_scale == direct.kernel.length_scale


def test_other_inputs_are_fitted_apart(cache):
    X, y = samples()
    fit(X, y)
    y2 = y.copy()
    y2[3] = np.nextafter(y2[3], np.inf)  # one sample one ulp away: another entry
    fit(X, y2)
    fit_gp(X, y, np.random.default_rng(1), length_scale=20.0, length_bounds=(1, 400))
    assert len(list(cache.iterdir())) == 3  # another search interval: another entry
    # The subsample is drawn before the cache is asked: the generator moves as without it.
    X3, y3 = samples(m=700)
    r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
    fit_gp(X3, y3, r1, length_scale=20.0, length_bounds=(1, 500), max_points=100)
    fit_gp(X3, y3, r2, length_scale=20.0, length_bounds=(1, 500), max_points=100)
    assert r1.integers(1 << 30) == r2.integers(1 << 30)
    assert len(list(cache.iterdir())) == 4


@pytest.mark.parametrize(
    "content",
    [
        "",
        "{not json",
        "[]",
        json.dumps({"amplitude": 1.0, "noise": 0.1}),
        json.dumps({"amplitude": -1.0, "noise": 0.1, "length_scale": 3.0}),
        json.dumps({"amplitude": 1.0, "noise": 0.1, "length_scale": "3"}),
        json.dumps({"amplitude": 1, "noise": 0.1, "length_scale": 3.0}),
        '{"amplitude": NaN, "noise": 0.1, "length_scale": 3.0}',
        '{"amplitude": 1.0, "noise": Infinity, "length_scale": 3.0}',
        json.dumps({"amplitude": 1.0, "noise": 0.1, "length_scale": [3.0, None]}),
    ],
)
def test_a_bad_entry_is_fitted_again_and_replaced(cache, content):
    X, y = samples()
    good = fit(X, y)
    (entry,) = cache.iterdir()
    entry.write_text(content, encoding="utf-8")
    assert fit(X, y).to_dict() == good.to_dict()
    assert fitmod._read_fit(entry) is not None  # replaced by the fit's answer


def test_an_unwritable_cache_still_fits(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv("ASLAP_CACHE_DIR", str(blocked))
    monkeypatch.setenv("ASLAP_FIT_CACHE", "1")
    X, y = samples()
    assert fit(X, y).noise > 0


def test_entries_follow_the_umask(cache):
    X, y = samples()
    fit(X, y)
    (entry,) = cache.iterdir()
    assert stat.S_IMODE(entry.stat().st_mode) == 0o666 & ~current_umask()


def test_the_key_covers_the_fitting_code_and_the_blas_library(cache, monkeypatch):
    """Another fitting code (its source's SHA-256), BLAS library or set of numpy
    kernels gets another entry: no hand-bumped number decides when an old answer is stale."""
    source = (fitmod.__file__, fitmod.kernels.__file__)
    code = b"".join(Path(f).read_bytes() for f in source)
    assert fitmod._code_digest() == fitmod.sha256_hex(code)
    X, y = samples()
    fit(X, y)
    assert len(list(cache.iterdir())) == 1
    monkeypatch.setattr(fitmod, "_code_digest", lambda: "0" * 64)
    fit(X, y)
    assert len(list(cache.iterdir())) == 2
    blas = fitmod._blas()
    assert blas and all(len(b) == 5 and b[2] for b in blas)  # build, version, file, …
    monkeypatch.setattr(
        fitmod, "_blas", lambda: [("openblas", "0.0.1", "/other/libblas.so", "x", 1)]
    )
    fit(X, y)
    assert len(list(cache.iterdir())) == 3


def test_the_tests_never_use_the_users_cache():
    home = Path.home() / ".cache" / "aslap"
    assert cache_dir().resolve() != home.resolve()
