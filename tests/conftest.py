"""Shared fixtures: a built synthetic world, a small field model fitted on it, and the
Lac Hertel survey from ../shared."""

from __future__ import annotations

import http.server
import os
import tempfile
import threading
from functools import partial
from pathlib import Path

import pytest
from threadpoolctl import threadpool_limits

from aslap.config import ScenarioConfig
from aslap.world.scenario import build_world

REPO = Path(__file__).resolve().parents[1]
FIELD_SCENARIO = ScenarioConfig(data="synthetic", seed=3, grid=(14, 16))
DEFAULT_LAC_HERTEL = (
    REPO.parent / "shared" / "data" / "lac-hertel" / "water_quality_measurments.csv"
)


#: The xdist group of the flights (pyproject.toml runs ``--dist loadgroup``).
FLIGHTS = "flights"
#: How much nicer than the flights the other tests' workers run (``os.nice``).
NICER = 10
NICED = pytest.StashKey[bool]()  # whether this worker has given way to the flights


def renamed_synthetic_log(path: Path, observables, latent: str):
    """The synthetic survey (every 4th sample) as a sonde log at ``path`` whose two
    observables and latent are named ``observables`` and ``latent``; returns the
    samples' (lat, lon)."""
    import pandas as pd
    from pyproj import Transformer

    from aslap.data.synthetic import CRS, synthetic_survey

    sv = synthetic_survey(3)
    to_deg = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    lon, lat = to_deg.transform(sv.xy[:, 0], sv.xy[:, 1])
    columns = dict(zip([*observables, latent], ["z1", "z2", "phi"], strict=True))
    frame = pd.DataFrame(
        {"latitude": lat, "longitude": lon} | {k: sv.values[v] for k, v in columns.items()}
    )
    frame.iloc[::4].to_csv(path, index=False, encoding="utf-8")
    return lat, lon


def pytest_configure(config):
    """The tests never read or write the user's cache (fits, downloads): a throwaway one
    unless ``ASLAP_CACHE_DIR`` names one (as ``.ci/run`` does)."""
    config.stash[NICED] = False
    if not os.environ.get("ASLAP_CACHE_DIR"):
        os.environ["ASLAP_CACHE_DIR"] = tempfile.mkdtemp(prefix="aslap-test-cache-")
    if os.environ.get("PYTEST_XDIST_WORKER"):
        # The workers are the parallelism (pytest-xdist, one per core and the flights'):
        # one BLAS thread each, and for the commands they run, rather than two workers of
        # two threads each on two cores.
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        threadpool_limits(1)


def pytest_collection_modifyitems(config, items):
    """The suite's shape under pytest-xdist (``--dist loadgroup``, pyproject.toml): the
    flights (tests marked ``flight``: an ``aslap boats`` and an ``aslap fly`` process
    each, on the wall clock) are one group, run one after another on one worker and
    first, so two flights never compete with each other for the cores; every other
    test is grouped by its file, as ``--dist loadfile`` would (a module's fixtures are
    built once), and gives the flights the cores first (:func:`_flights_first_on_the_cores`)."""
    root = config.rootpath
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            flight = item.get_closest_marker("flight") is not None
            group = FLIGHTS if flight else item.path.relative_to(root).as_posix()
            item.add_marker(pytest.mark.xdist_group(group))
    items.sort(key=lambda item: item.get_closest_marker("flight") is None)


@pytest.fixture(autouse=True)
def _flights_first_on_the_cores(request):
    """A worker gives way to the flights once it runs anything else: the flights run
    first in their worker, at the priority they started with, and every other test
    (and what it starts) runs ``NICER`` lower, so fly and the boats get a core when they
    ask for one however busy the others keep the machine (Linux's scheduler weighs
    nice 0 against nice 10 about 10 to 1). Only ever lowered: no privilege needed."""
    flight = request.node.get_closest_marker("flight") is not None
    if os.environ.get("PYTEST_XDIST_WORKER") and not flight and not request.config.stash[NICED]:
        os.nice(NICER)
        request.config.stash[NICED] = True
    yield


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject.toml): a worker per core for the tests that compute, and
    one more for the flights, which mostly wait on the wall clock (and get the cores
    first when they do not: :func:`_flights_first_on_the_cores`)."""
    return len(os.sched_getaffinity(0)) + 1


@pytest.fixture(scope="session")
def synthetic_world():
    return build_world(ScenarioConfig(data="synthetic", seed=3, grid=(14, 16)))


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory):
    """A small synthetic model (the synthetic world's scenario), fitted and saved once."""
    from aslap.field.model import Model

    folder = tmp_path_factory.mktemp("model")
    Model.fit(FIELD_SCENARIO).save(folder)
    return folder


@pytest.fixture(scope="session")
def model(model_dir):
    from aslap.field.model import Model

    return Model.load(model_dir)


@pytest.fixture(scope="session")
def lac_hertel_csv() -> Path:
    """The Lac Hertel survey: ``$ASLAP_LAC_HERTEL_CSV`` or ``../shared``. Missing in CI is
    a failure (CI must test the real-data path); elsewhere the test is skipped."""
    path = Path(os.environ.get("ASLAP_LAC_HERTEL_CSV", DEFAULT_LAC_HERTEL))
    if not path.is_file():
        if os.environ.get("CI"):
            pytest.fail(f"Lac Hertel survey not found at {path} (set ASLAP_LAC_HERTEL_CSV)")
        pytest.skip(f"Lac Hertel survey not found at {path}")
    return path


@pytest.fixture
def http_root(tmp_path):
    """A loopback HTTP server over a temporary folder: (folder, base URL)."""
    root = tmp_path / "www"
    root.mkdir()
    handler = partial(http.server.SimpleHTTPRequestHandler, directory=str(root))
    handler.log_message = lambda *a, **k: None
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield root, f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()
