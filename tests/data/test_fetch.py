"""Downloads, served from a loopback HTTP server: nothing here touches the internet."""

import hashlib

import pytest

from aslap.data import fetch as fetch_mod
from aslap.errors import InputError


@pytest.fixture
def cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("ASLAP_CACHE_DIR", str(d))
    return d


def test_fetch_verifies_and_caches(http_root, cache, lac_hertel_csv):
    root, base = http_root
    (root / "lh.csv").write_bytes(lac_hertel_csv.read_bytes())
    path = fetch_mod.fetch("lac-hertel", url=f"{base}/lh.csv")
    assert path == cache / "lac-hertel" / "water_quality_measurments.csv"
    assert hashlib.sha256(path.read_bytes()).hexdigest() == fetch_mod.LAC_HERTEL.sha256
    assert fetch_mod.cached_path("lac-hertel") == path
    # A second fetch finds the verified copy and does not download (the server is empty).
    (root / "lh.csv").unlink()
    assert fetch_mod.fetch("lac-hertel", url=f"{base}/lh.csv") == path


def test_fetch_rejects_wrong_hash_and_keeps_nothing(http_root, cache):
    root, base = http_root
    (root / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="SHA-256"):
        fetch_mod.fetch("lac-hertel", url=f"{base}/bad.csv")
    folder = cache / "lac-hertel"
    assert not folder.exists() or not any(folder.iterdir())


def test_unreachable_url_is_a_clear_error(http_root, cache):
    _, base = http_root
    with pytest.raises(InputError, match="cannot download lac-hertel"):
        fetch_mod.fetch("lac-hertel", url=f"{base}/missing.csv")


def test_missing_cache_says_how_to_fetch(cache):
    with pytest.raises(InputError, match="aslap data fetch lac-hertel"):
        fetch_mod.cached_path("lac-hertel")


def test_unknown_dataset_lists_valid(cache):
    with pytest.raises(InputError, match="valid: lac-hertel"):
        fetch_mod.fetch("lake-erie")
