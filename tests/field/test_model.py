import hashlib
import io
import json

import numpy as np
import pytest

from aslap.config import MissionConfig
from aslap.errors import InputError
from aslap.field.model import MANIFEST, Model, arrays_file
from aslap.sim.mission import run_mission
from aslap.sim.streams import trial_rng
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


def test_a_fit_split_model_loads_with_the_samples_it_was_fitted_on(tmp_path):
    """δ's prior is fitted on the samples the models were learned from: a loaded model
    of a fit split knows them, so its prior is the fitted world's."""
    from aslap.config import ScenarioConfig

    m = Model.fit(ScenarioConfig(data="synthetic", seed=1, grid=(8, 9), fit_split="halves"))
    m.save(tmp_path)
    back = Model.load(tmp_path)
    assert 0 < back.world.fit_keep.sum() < len(back.world.fit_keep)
    np.testing.assert_array_equal(back.world.fit_keep, m.world.fit_keep)
    assert back.world.discrepancy_prior() == m.world.discrepancy_prior()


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


def _with_manifest(src, dst, change):
    """A copy of the model in ``src`` whose manifest ``change(meta)`` has edited."""
    folder = _copy(src, dst)
    meta = json.loads((folder / MANIFEST).read_text())
    change(meta)
    (folder / MANIFEST).write_text(json.dumps(meta))
    return folder


def _refused(folder, match):
    with pytest.raises(InputError, match=match) as info:
        Model.load(folder)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"model {folder}: "), message
    return message


def test_the_arrays_file_is_a_name_inside_the_folder(tmp_path, model_dir):
    real = json.loads((model_dir / MANIFEST).read_text())["arrays"]["file"]
    assert arrays_file(model_dir, json.loads((model_dir / MANIFEST).read_text())) == (
        model_dir / real
    )
    (tmp_path / "x.npz").write_bytes((model_dir / real).read_bytes())
    names = ["../x.npz", str((model_dir / real).resolve()), str(tmp_path / "x.npz")]
    names += ["arrays-zz.npz", f"./{real}", real.upper(), real + "\n", "", 3, None, [real]]
    for i, name in enumerate(names):
        folder = _with_manifest(
            model_dir, tmp_path / f"m{i}", lambda m, n=name: m["arrays"].update(file=n)
        )
        expected = "no arrays file named" if name is None else "expected arrays-<16 hex digits>"
        message = _refused(folder, expected)
        assert name is None or repr(name) in message
        with pytest.raises(InputError, match=expected):
            arrays_file(folder, json.loads((folder / MANIFEST).read_text()))
    for meta in ({}, {"arrays": None}, {"arrays": []}, []):
        with pytest.raises(InputError, match="no arrays file named"):
            arrays_file(model_dir, meta)


def test_an_arrays_file_linked_outside_the_folder_is_refused(tmp_path, model_dir):
    real = json.loads((model_dir / MANIFEST).read_text())["arrays"]["file"]
    (tmp_path / "elsewhere").mkdir()
    outside = tmp_path / "elsewhere" / real
    outside.write_bytes((model_dir / real).read_bytes())
    folder = _copy(model_dir, tmp_path / "linked")
    (folder / real).unlink()
    (folder / real).symlink_to(outside)
    _refused(folder, "points outside")
    # A link that stays inside the folder is only another name for a file in it.
    inner = _copy(model_dir, tmp_path / "inner")
    (inner / real).rename(inner / "kept.npz")
    (inner / real).symlink_to("kept.npz")
    assert Model.load(inner).world.grid.n_cells > 0


def test_an_area_that_is_not_a_valid_polygon_is_refused(tmp_path, model_dir):
    import shapely

    line = shapely.to_wkb(shapely.LineString([(0, 0), (1, 1)]), hex=True)
    point = shapely.to_wkb(shapely.Point(0, 0), hex=True)
    bowtie = shapely.to_wkb(shapely.Polygon([(0, 0), (1, 1), (1, 0), (0, 1)]), hex=True)
    empty = shapely.to_wkb(shapely.Polygon(), hex=True)
    cases = [
        ("region_wkb", "zz", "damaged .*GEOSException"),
        ("region_wkb", "00", "damaged .*GEOSException"),
        ("region_wkb", line, "area.region_wkb is a LineString, not a polygon"),
        ("region_wkb", point, "area.region_wkb is a Point, not a polygon"),
        ("region_wkb", bowtie, "area.region_wkb is not a valid polygon"),
        ("region_wkb", empty, "area.region_wkb is not a valid polygon"),
        ("region_wkb", None, "area.region_wkb must be a string"),
        ("region_wkb", 7, "area.region_wkb must be a string"),
        ("exclusions_wkb", line, "area.exclusions_wkb is a LineString"),
        ("exclusions_wkb", "zz", "damaged .*GEOSException"),
    ]
    for i, (key, wkb, match) in enumerate(cases):
        folder = _with_manifest(
            model_dir, tmp_path / f"m{i}", lambda m, k=key, v=wkb: m["area"].update({k: v})
        )
        _refused(folder, match)


def test_values_that_would_fail_later_are_refused_at_load(tmp_path, model_dir):
    def put(*path_and_value):
        *path, value = path_and_value

        def change(meta):
            node = meta
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value

        return change

    cases = [
        (put("grid", "shape", [16, 14]), "the water mask is bool of shape \\(14, 16\\)"),
        (put("grid", "shape", [10**30, 1]), "the water mask"),
        (put("grid", "shape", [14.0, 16]), "grid.shape must be an integer"),
        (put("grid", "shape", [14]), "grid.shape must be a list of 2 numbers"),
        (put("grid", "cell_m", 0, -1.0), "grid.cell_m must be a number of at least 1e-09"),
        (put("grid", "origin_m", 0, "1"), "grid.origin_m must be a number"),
        (put("grid", "water_cells", 3), "grid.water_cells"),
        (put("scalers", "z1", "low", 1e308), "scalers.z1.low must be a number below 1e300"),
        (put("scalers", "z1", "low", 5.0), "scalers.z1: high must exceed low"),
        (put("spatial", 0, "mean", -(10**400)), "spatial\\[0\\].mean must be a number below"),
        (put("spatial", 0, "noise", -1.0), "spatial\\[0\\].noise"),
        (put("spatial", 0, "amplitude", "nan"), "spatial\\[0\\].amplitude must be a number"),
        (put("g", "tabulate", "false"), "g.tabulate must be true or false"),
        (put("h", 0, "source", 1), "h\\[0\\].source must be 0, got 1"),
        (put("h", 0, "source", -1), "h\\[0\\].source must be an integer of at least 0"),
        (put("h", 1, "targets", [1]), "h\\[1\\].targets must be the other fields"),
        (put("residuals", 0, "target", 2), "residuals.target"),
        (put("residuals", 0, "place_fraction", 1.5), "residuals.place_fraction"),
        (put("survey", "crs", "../x"), "survey.crs '../x' is not a coordinate system"),
        (put("survey", "remarks", "abc"), "survey.remarks must be a list"),
        (put("survey", "latent", "z1"), "must differ"),
        (put("scenario", "grid", [14, 16, 1]), "scenario: --grid must be ROWSxCOLS"),
        (put("scenario", "seed", [1]), "scenario"),
        (put("grid", []), "damaged \\(TypeError"),
    ]
    for i, (change, match) in enumerate(cases):
        _refused(_with_manifest(model_dir, tmp_path / f"m{i}", change), match)
    nan = _copy(model_dir, tmp_path / "nan")
    text = (nan / MANIFEST).read_text()
    for word in ("NaN", "Infinity", "-Infinity", "1e400"):
        (nan / MANIFEST).write_text(text.replace('"seed": 3', f'"seed": {word}'))
        _refused(nan, "model.json is damaged .* is (not a number|too large)")


def _with_arrays(src, dst, change):
    """A copy of the model in ``src`` whose arrays ``change(arrays)`` has edited, saved
    under a new name with its hash, as a writer that meant it would."""
    folder = _copy(src, dst)
    with np.load(folder / json.loads((folder / MANIFEST).read_text())["arrays"]["file"]) as npz:
        arrays = dict(npz)
    change(arrays)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return _with_blob(folder, buf.getvalue())


def _with_blob(folder, blob):
    """``folder``'s model with ``blob`` for its arrays file, named and hashed to match."""
    meta = json.loads((folder / MANIFEST).read_text())
    (folder / meta["arrays"]["file"]).unlink()
    digest = hashlib.sha256(blob).hexdigest()
    meta["arrays"] = {"file": f"arrays-{digest[:16]}.npz", "sha256": digest}
    (folder / meta["arrays"]["file"]).write_bytes(blob)
    (folder / MANIFEST).write_text(json.dumps(meta))
    return folder


def test_arrays_of_the_wrong_kind_or_shape_are_refused(tmp_path, model_dir):
    def put(name, f):
        return lambda arrays: arrays.update({name: f(arrays[name])})

    cases = [
        (put("water", lambda w: w.astype(np.int8)), "the water mask is int8 of shape"),
        (put("water", np.ravel), "the water mask is bool of shape \\(224,\\)"),
        (put("water", lambda w: w[None]), "the water mask is bool of shape \\(1, 14, 16\\)"),
        (put("truth", lambda t: t * np.nan), "the array truth is not finite real numbers"),
        (put("survey_values", lambda v: v.astype(str)), "survey_values is not finite real"),
        (put("truth", lambda t: t + 1j), "the array truth is not finite real numbers"),
        (put("truth", lambda t: t[:-1]), "the gridded truth does not match the grid"),
        (put("survey_xy", lambda xy: xy[:-1]), "damaged \\(ValueError: values has"),
        (lambda arrays: arrays.pop("g_X"), "damaged \\(KeyError: 'X'\\)"),
    ]
    for i, (change, match) in enumerate(cases):
        _refused(_with_arrays(model_dir, tmp_path / f"m{i}", change), match)
    for i, blob in enumerate([b"", b"not a zip", b"PK\x03\x04 truncated"]):
        _refused(_with_blob(_copy(model_dir, tmp_path / f"b{i}"), blob), "damaged \\(")
