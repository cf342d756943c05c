import json

import numpy as np
import pytest

from aslap.config import MissionConfig
from aslap.errors import InputError
from aslap.field.model import MANIFEST, Model
from aslap.sim.experiment import trial_rng
from aslap.sim.mission import run_mission
from aslap.world.scenario import build_world

from .conftest import SCENARIO


def test_fit_then_load_predicts_identically(model_dir, model):
    fitted = build_world(SCENARIO)
    w = model.world
    np.testing.assert_array_equal(w.grid.water, fitted.grid.water)
    np.testing.assert_array_equal(w.truth, fitted.truth)
    assert w.scalers == fitted.scalers and w.spatial == fitted.spatial
    assert w.residuals == fitted.residuals
    Z = fitted.truth
    for a, b in zip(w.latent_map.predict(Z), fitted.latent_map.predict(Z), strict=True):
        np.testing.assert_array_equal(a, b)
    sd = np.full(Z.T.shape, 0.07)
    a = w.latent_map.latent_moments(Z.T.copy(), sd)
    b = fitted.latent_map.latent_moments(Z.T.copy(), sd)
    for x, y in ((a.mean, b.mean), (a.var, b.var), (a.epistemic, b.epistemic)):
        np.testing.assert_array_equal(x, y)
    for h, h2 in zip(w.correlations, fitted.correlations, strict=True):
        z = np.linspace(-0.2, 1.2, 50)
        for x, y in zip(h.predict(z), h2.predict(z), strict=True):
            np.testing.assert_array_equal(x, y)
        refined = [(0.3, h.targets_[0], 0.6), (0.8, h.targets_[0], 0.1)]
        for x, y in zip(h.refine(refined).predict(z), h2.refine(refined).predict(z), strict=True):
            np.testing.assert_array_equal(x, y)
    # A whole mission on the loaded model is the fitted world's, bit for bit.
    cfg = MissionConfig(horizon=8)
    starts = np.array([3, 40])
    r1 = run_mission(w, cfg, starts, trial_rng(0, 0))
    r2 = run_mission(fitted, cfg, starts, trial_rng(0, 0))
    np.testing.assert_array_equal(r1.mse, r2.mse)
    np.testing.assert_array_equal(r1.paths, r2.paths)


def test_the_package_exports_the_field_api():
    import aslap
    from aslap.field.session import Session

    assert aslap.Model is Model and aslap.Session is Session


def test_more_than_three_sensors_round_trip(tmp_path):
    # S = 4: g's expectations come from the separable form (no lattice), whose
    # decomposition (bases, core, CP form from a random start) the model stores.
    from aslap.config import ScenarioConfig

    sc = ScenarioConfig(data="synthetic", seed=1, grid=(8, 9), observables=("z1", "z2", "z3", "z4"))
    m = Model.fit(sc)
    m.save(tmp_path)
    back = Model.load(tmp_path)
    Z = m.world.truth
    sd = np.full(Z.T.shape, 0.1)
    a = m.world.latent_map.latent_moments(Z.T.copy(), sd)
    b = back.world.latent_map.latent_moments(Z.T.copy(), sd)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.var, b.var)


def test_saving_again_replaces_the_arrays_file(tmp_path, model):
    model.save(tmp_path)
    model.save(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [MANIFEST, json.loads((tmp_path / MANIFEST).read_text())["arrays"]["file"]]
    )


def _copy(src, dst):
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


def test_missing_damaged_and_newer_models_are_refused(tmp_path, model_dir):
    with pytest.raises(InputError, match="no such folder"):
        Model.load(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no model.json"):
        Model.load(tmp_path / "empty")

    bad = _copy(model_dir, tmp_path / "bad-json")
    (bad / MANIFEST).write_text("{not json")
    with pytest.raises(InputError, match="model.json is damaged"):
        Model.load(bad)

    newer = _copy(model_dir, tmp_path / "newer")
    meta = json.loads((newer / MANIFEST).read_text())
    meta["schema"] = 99
    (newer / MANIFEST).write_text(json.dumps(meta))
    with pytest.raises(InputError, match="newer aslap .*schema 99"):
        Model.load(newer)

    flipped = _copy(model_dir, tmp_path / "flipped")
    arrays = next(flipped.glob("arrays-*.npz"))
    blob = bytearray(arrays.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    arrays.write_bytes(bytes(blob))
    with pytest.raises(InputError, match="damaged .*SHA-256"):
        Model.load(flipped)

    gone = _copy(model_dir, tmp_path / "gone")
    next(gone.glob("arrays-*.npz")).unlink()
    with pytest.raises(InputError, match="is missing"):
        Model.load(gone)

    keys = _copy(model_dir, tmp_path / "keys")
    meta = json.loads((keys / MANIFEST).read_text())
    del meta["g"]
    (keys / MANIFEST).write_text(json.dumps(meta))
    with pytest.raises(InputError, match="damaged"):
        Model.load(keys)


def test_fixes_snap_to_their_cells(model):
    import shapely

    g = model.world.grid
    rng = np.random.default_rng(0)
    cells = rng.integers(0, g.n_cells, 200)
    # Points anywhere inside a water cell map back to it (or are outside the area).
    xy = g.centres[cells] + rng.uniform(-0.49, 0.49, (200, 2)) * np.array(g.cell)
    lat, lon = model.to_degrees(xy[:, 0], xy[:, 1])
    got, inside = model.cells_of(lat, lon)
    assert inside.mean() > 0.9  # a few edge cells' corners lie outside the hull
    np.testing.assert_array_equal(got[inside], cells[inside])
    assert (got[~inside] == -1).all()
    # A fix inside the area in a cell that is not water (its centre outside the area)
    # goes to the nearest water cell centre.
    rows, cols = np.nonzero(~g.water)
    corner = np.c_[g.origin[0] + cols * g.cell[0], g.origin[1] + rows * g.cell[1]]
    pts = (corner[:, None, :] + rng.uniform(0, 1, (len(rows), 20, 2)) * g.cell).reshape(-1, 2)
    pts = pts[shapely.contains_xy(model.region, pts[:, 0], pts[:, 1])]
    assert len(pts) > 0
    lat, lon = model.to_degrees(pts[:, 0], pts[:, 1])
    got, inside = model.cells_of(lat, lon)
    assert inside.all()
    d = ((pts[:, None, :] - g.centres[None]) ** 2).sum(axis=2)
    np.testing.assert_array_equal(got, np.argmin(d, axis=1))
    far_lat, far_lon = model.to_degrees(np.array([g.origin[0] - 500.0]), np.array([g.origin[1]]))
    assert not model.cells_of(far_lat, far_lon)[1][0]
