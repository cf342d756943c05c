"""Direct latent readings in a field session (issue 26, part B): they correct g's error δ
in what is mapped, are kept and deduplicated with the session, survive reopening and
recovery bit for bit, and say where the next one would pay most; bad latent input is
refused with one line, the folder untouched."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from aslap.belief.team import TeamBelief
from aslap.cli import main
from aslap.field.journal import Journal, read_journal
from aslap.field.latent import LATENT_JOURNAL, UNIT_SDS
from aslap.field.session import Session
from aslap.field.store import open_session, recover, step_session
from aslap.models.discrepancy import DiscrepancyPrior

from .conftest import centre_start, readings_at
from .test_session_store import _new, snapshot

TEAM = "z1:1,z2:1"


def _latent_rows(model, cells, values, t: float = 50.0, robot: int = 0) -> pd.DataFrame:
    """Latent readings (physical units) at the centres of ``cells``."""
    lat, lon = model.cell_degrees(np.asarray(cells, dtype=np.int64))
    k = len(lat)
    return pd.DataFrame(
        {
            "robot": np.full(k, robot),
            "time": t + np.arange(k, dtype=float),
            "lat": lat,
            "lon": lon,
            "value": np.asarray(values, dtype=float),
        }
    )


def _write(frame: pd.DataFrame, path: Path) -> Path:
    frame.to_csv(path, index=False)
    return path


def _off_truth(model, cells) -> np.ndarray:
    """A latent value well off the map at each cell (physical units): the survey's
    latent truth plus two survey sds, so δ has something to correct."""
    w = model.world
    sd = float(np.std(w.survey.column(w.latent)))
    return w.scalers[w.latent].inverse(w.latent_truth[np.asarray(cells)]) + 2.0 * sd


def _fresh_belief(sess: Session) -> TeamBelief:
    """A belief built as the session builds its own, before any reading."""
    return TeamBelief(sess.model.world, sess.team, sess.config, 1, None, sess.rule, True)


# ---------------------------------------------------------------------- the numbers
def test_a_latent_reading_moves_the_mapped_mean_towards_it(tmp_path, model_dir, model):
    """One latent reading at a cell: the session's φ̂ everywhere is a fresh belief's
    conditioned on the same reading (the value put in normalised units by hand, at the
    cell of the fix), bit for bit; φ̂'s mean there moves towards the reading and its
    variance falls (δ's hyperparameters held at their new values)."""
    folder = _new(tmp_path, model_dir, model)
    w = model.world
    c = int(w.grid.center_cell())
    before = open_session(folder)[0].belief.mapped()
    value = float(_off_truth(model, [c])[0])
    sess, report, _ = step_session(folder, latent=[_latent_rows(model, [c], [value])])
    assert report.latent.accepted == 1 and report.accepted == 0
    opened, _ = open_session(folder)
    mapped = opened.belief.mapped()

    fresh = _fresh_belief(opened)
    y = float(w.scalers[w.latent].transform(np.array([value]))[0])
    fresh.observe_latent(np.array([0]), np.array([c]), np.array([y]))
    np.testing.assert_array_equal(mapped.mean, fresh.mapped().mean)
    np.testing.assert_array_equal(mapped.var, fresh.mapped().var)

    # towards the reading, and surer there than with no reading and the same (re-
    # estimated: a reading 2 sds off widens them) hyperparameters
    assert abs(mapped.mean[0, c] - y) < abs(before.mean[0, c] - y)
    unread = _fresh_belief(opened)
    unread.discrepancy.hyper[0] = opened.belief.discrepancy.hyper[0]
    assert mapped.var[0, c] < unread.mapped().var[0, c]
    assert np.all(mapped.var[0] <= unread.mapped().var[0] * (1 + 1e-12))
    # what the session says in physical units is that φ̂
    mean, sd = opened.latent()
    np.testing.assert_allclose(mean[c], w.scalers[w.latent].inverse(mapped.mean[0, c]))
    np.testing.assert_allclose(sd[c] ** 2, w.scalers[w.latent].inverse_variance(mapped.var[0, c]))
    # a latent reading never moves a boat
    np.testing.assert_array_equal(opened.position, sess.start_cells)


def test_the_planner_reads_g_and_the_outputs_read_phi_with_delta(tmp_path, model_dir, model):
    """The history (belief.nc) and the rasters are φ̂ with δ; the planner reads g's
    part: the same waypoints as a session told nothing latent."""
    start = centre_start(model)
    plain, told = (Session.create(model, TEAM, [start, start]) for _ in range(2))
    frame = readings_at(model, plain, 0.0)
    c0 = int(plain.waypoints[0])
    for sess in (plain, told):
        sess.tell(frame)
    told.tell_latent(_latent_rows(model, [c0], _off_truth(model, [c0])))
    for _ in range(3):
        for sess in (plain, told):
            sess.ask()
            sess.tell(readings_at(model, sess, float(sess.steps)))
        np.testing.assert_array_equal(plain.waypoints, told.waypoints)
    assert not np.allclose(plain.belief.mapped().mean, told.belief.mapped().mean)

    folder = _new(tmp_path, model_dir, model)
    c = int(model.world.grid.center_cell())
    sess, _, _ = step_session(folder, latent=[_latent_rows(model, [c], _off_truth(model, [c]))])
    h = sess.latent_history()
    mapped = sess.belief.mapped()
    np.testing.assert_array_equal(h["mean"][-1], mapped.mean[0])
    np.testing.assert_array_equal(h["var"][-1], mapped.var[0])
    g = sess.belief.latent().everywhere()
    assert not np.allclose(mapped.mean[0], g.mean[0])
    rasterio = pytest.importorskip("rasterio")
    with rasterio.open(folder / "maps" / f"{model.world.latent}-mean.tif") as src:
        img = src.read(1)
    mean, _ = sess.latent()
    np.testing.assert_allclose(np.sort(img[np.isfinite(img)]), np.sort(mean), rtol=1e-6)


def test_the_same_latent_file_twice_changes_nothing(tmp_path, model_dir, model, capsys):
    folder = _new(tmp_path, model_dir, model)
    step_session(folder, readings_at(model, open_session(folder)[0], 0.0))
    c = int(model.world.grid.center_cell())
    path = _write(
        _latent_rows(model, [c, c + 1], _off_truth(model, [c, c + 1])), tmp_path / "l.csv"
    )
    assert main(["session", "step", str(folder), "--latent-readings", str(path)]) == 0
    before = snapshot(folder)
    capsys.readouterr()
    assert main(["session", "step", str(folder), "--latent-readings", str(path)]) == 0
    err = capsys.readouterr().err
    assert "dropped 2 duplicate latent reading(s)" in err and "no new readings" in err
    assert snapshot(folder) == before  # belief.nc, the checkpoint, state.json, the logs
    # the same file twice in one step adds it once
    again = _new(tmp_path, model_dir, model, "t")
    _, report, _ = step_session(again, latent=[path, path])
    assert report.latent.accepted == 2 and report.latent.duplicates == 2


def test_a_session_reopened_or_recovered_has_the_same_mapped_bits(tmp_path, model_dir, model):
    """Readings and latent readings interleaved (a latent-only step among them): the
    session opened from its checkpoint, rebuilt from its logs (no checkpoint) and
    recovered (no state.json) maps the same φ̂ as the session kept in memory, and
    recovery writes the same files."""
    folder = _new(tmp_path, model_dir, model)
    start = centre_start(model)
    live = Session.create(model, TEAM, [start, start])
    g = model.world.grid
    for t in range(4):
        frame = readings_at(model, live, float(t))
        cells = [int(live.waypoints[0])]
        lat_rows = _latent_rows(model, cells, _off_truth(model, cells) + 0.1 * t, 10.0 * t)
        live.tell(frame)
        live.tell_latent(lat_rows)
        live.ask()
        step_session(folder, frame, latent=[lat_rows])
    late = _latent_rows(model, [g.center_cell()], _off_truth(model, [g.center_cell()]), 99.0)
    live.tell_latent(late)  # lab results after the last readings: a step of their own
    live.ask()
    step_session(folder, latent=[late])
    expected = snapshot(folder)

    def same(sess: Session) -> None:
        a, b = sess.belief.mapped(), live.belief.mapped()
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.var, b.var)
        np.testing.assert_array_equal(sess.waypoints, live.waypoints)
        assert sess.n_latent == live.n_latent == 5 and sess.steps == live.steps == 5

    same(open_session(folder)[0])
    state = json.loads((folder / "state.json").read_text())
    (folder / state["checkpoint"]["file"]).unlink()
    same(open_session(folder)[0])  # from the logs
    (folder / "state.json").unlink()
    same(recover(folder))
    recovered = snapshot(folder)
    assert sorted(recovered) == sorted(expected)
    for name in expected:
        assert recovered[name] == expected[name], name


def test_next_geojson_says_where_a_latent_sample_pays_most(tmp_path, model_dir, model, capsys):
    """The ``kind: latent`` Point is the boats' cell (where each is, where each goes)
    whose reading :meth:`Discrepancy.value` rates best, and that value is the fall of
    δ's summed variance that a dense GP solve with one more reading there gives."""
    folder = _new(tmp_path, model_dir, model)
    step_session(folder, readings_at(model, open_session(folder)[0], 0.0))
    c = int(model.world.grid.center_cell())
    path = _write(_latent_rows(model, [c], _off_truth(model, [c])), tmp_path / "l.csv")
    capsys.readouterr()
    assert main(["session", "step", str(folder), "--latent-readings", str(path)]) == 0
    out = capsys.readouterr().out
    sess, _ = open_session(folder)
    doc = json.loads((folder / "next.geojson").read_text())
    latent = [f for f in doc["features"] if f["properties"]["kind"] == "latent"]
    assert len(latent) == 1 and len(doc["features"]) == 3
    p = latent[0]["properties"]
    d, g = sess.belief.discrepancy, sess.belief.latent().everywhere()
    cell = p["cell"]
    np.testing.assert_allclose(p["value"], d.value(0, np.array([cell]), g)[0], rtol=1e-12)
    candidates = np.r_[sess.position, sess.waypoints]
    assert p["value"] >= d.value(0, candidates, g).max() * (1 - 1e-12)
    here = sess.position if p["at"] == "position" else sess.waypoints
    assert here[p["robot"]] == cell
    lat, lon = model.cell_degrees([cell])
    assert latent[0]["geometry"]["coordinates"] == [lon[0], lat[0]]
    # independently: δ's posterior variance summed now, and after one more reading
    # there (δ's hyperparameters held, as the value assumes; its value plays no part)
    var0 = d.posterior(0, g)[1]
    more = copy.deepcopy(d)
    more.add(0, cell, 0.5, g)
    more.hyper[0] = d.hyper[0]
    var1 = more.posterior(0, g)[1]
    np.testing.assert_allclose(p["value"], var0.sum() - var1.sum(), rtol=1e-8)
    np.testing.assert_allclose(p["share"], p["value"] / var0.sum(), rtol=1e-8)
    assert 0 < p["share"] < 1
    where = "cell" if p["at"] == "position" else "next waypoint"
    line = [ln for ln in out.splitlines() if ln.startswith("latent: ")]
    assert line == [
        f"latent: a sample at {lat[0]:.7f},{lon[0]:.7f} (boat {p['robot']}'s {where}, cell "
        f"{cell}) would cut φ̂'s variance by {100 * p['share']:.3g} % of δ's"
    ]


# ---------------------------------------------------------------------- the options
def test_session_new_models_delta_by_default_and_records_it(tmp_path, model_dir, model):
    folder = _new(tmp_path, model_dir, model)
    meta = json.loads((folder / "session.json").read_text())
    assert meta["mission"]["discrepancy"] == "survey"
    assert DiscrepancyPrior.from_dict(meta["discrepancy_prior"]) == model.world.discrepancy_prior()
    assert (folder / "latent.csv").read_text() == "robot,time,lat,lon,value,cell,batch,step\n"
    off = _new(tmp_path, model_dir, model, "off", discrepancy="off")
    meta = json.loads((off / "session.json").read_text())
    assert meta["mission"]["discrepancy"] == "off" and "discrepancy_prior" not in meta
    assert not (off / "latent.csv").exists()
    state = json.loads((off / "state.json").read_text())
    assert "latent_rows" not in state
    sess, _ = open_session(off)
    assert sess.belief.discrepancy is None and sess.latent_sample() is None
    doc = json.loads((off / "next.geojson").read_text())
    assert [f["properties"]["kind"] for f in doc["features"]] == ["waypoint", "waypoint"]


def test_the_recorded_prior_is_the_one_used(tmp_path, model_dir, model):
    """An open session takes δ's prior from session.json, not from a new fit."""
    folder = _new(tmp_path, model_dir, model)
    meta = json.loads((folder / "session.json").read_text())
    meta["discrepancy_prior"]["variance"] *= 4.0
    (folder / "session.json").write_text(json.dumps(meta))
    sess, _ = open_session(folder)
    assert sess.belief.discrepancy.prior.variance == meta["discrepancy_prior"]["variance"]


def test_a_session_from_before_latent_readings_loads_as_off(tmp_path, model_dir, model, capsys):
    """session.json without ``discrepancy`` (an older aslap's): no δ, its files as
    they were; latent readings for it are refused."""
    folder = _new(tmp_path, model_dir, model, discrepancy="off")
    meta = json.loads((folder / "session.json").read_text())
    for key in ("discrepancy", "latent_samples", "latent_dwell", "latent_rule", "online_kernels"):
        meta["mission"].pop(key)
    (folder / "session.json").write_text(json.dumps(meta))
    sess, _, _ = step_session(folder, readings_at(model, open_session(folder)[0], 0.0))
    assert sess.config.discrepancy == "off" and not sess.models_discrepancy
    path = _write(_latent_rows(model, [sess.waypoints[0]], [1.0]), tmp_path / "l.csv")
    before = snapshot(folder)
    capsys.readouterr()
    code = main(["session", "step", str(folder), "--latent-readings", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith(f"error: {path}: ")
    assert "does not model g's error" in err[0] and "--discrepancy survey" in err[0]
    assert snapshot(folder) == before


# ---------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def stepped(tmp_path_factory, model_dir, model):
    """A session after one step of readings, and a readings file for its next."""
    root = tmp_path_factory.mktemp("latent")
    folder = _new(root, model_dir, model)
    sess, _, _ = step_session(folder, readings_at(model, open_session(folder)[0], 0.0))
    readings = _write(readings_at(model, sess, 1.0), root / "r.csv")
    return folder, readings


def _one_error(capsys, code: int) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def _refused(tmp_path, stepped, capsys, frame_or_text, with_readings: bool = True) -> str:
    """Run a step with the latent file (a table, or the file's text) and the next
    readings: one error line, and the folder exactly as it was."""
    source, readings = stepped
    folder = tmp_path / "s"
    shutil.copytree(source, folder)
    path = tmp_path / "bad.csv"
    if isinstance(frame_or_text, str):
        path.write_text(frame_or_text)
    else:
        _write(frame_or_text, path)
    before = snapshot(folder)
    capsys.readouterr()
    args = ["session", "step", str(folder), "--latent-readings", str(path)]
    msg = _one_error(capsys, main(args + (["--readings", str(readings)] if with_readings else [])))
    assert snapshot(folder) == before
    assert msg.startswith(f"error: {path}: "), msg
    return msg


def test_latent_readings_outside_the_area_are_skipped(tmp_path, stepped, model, capsys):
    source, _ = stepped
    folder = tmp_path / "s"
    shutil.copytree(source, folder)
    c = int(model.world.grid.center_cell())
    frame = _latent_rows(model, [c, c], _off_truth(model, [c, c]))
    frame.loc[1, ["lat", "lon"]] = [frame.lat[1] + 1.0, frame.lon[1]]  # 111 km north
    path = _write(frame, tmp_path / "l.csv")
    capsys.readouterr()
    assert main(["session", "step", str(folder), "--latent-readings", str(path)]) == 0
    err = capsys.readouterr().err
    assert "note: dropped 1 latent reading(s) with a fix outside the area" in err
    sess, _ = open_session(folder)
    assert sess.n_latent == 1 and sess.latent_log.cell.tolist() == [c]
    # every fix outside: refused whole, as readings are
    frame.loc[0, ["lat", "lon"]] = frame.loc[1, ["lat", "lon"]].to_numpy()
    msg = _refused(tmp_path / "all", stepped, capsys, frame)
    assert "all 2 fixes are outside the area" in msg


def test_a_nan_latent_value_is_refused(tmp_path, stepped, model, capsys):
    c = int(model.world.grid.center_cell())
    frame = _latent_rows(model, [c, c], [1.0, np.nan])
    msg = _refused(tmp_path, stepped, capsys, frame.to_csv(index=False, na_rep="NaN"))
    assert "line 3: value 'NaN' is not a finite number" in msg


def test_a_latent_value_in_other_units_is_refused(tmp_path, stepped, model, capsys):
    w = model.world
    col = w.survey.column(w.latent)
    mean, sd = float(np.mean(col)), float(np.std(col))
    c = int(w.grid.center_cell())
    frame = _latent_rows(model, [c, c], [mean, mean + 1.01 * UNIT_SDS * sd])
    msg = _refused(tmp_path, stepped, capsys, frame)
    assert f"line 3: {w.latent} " in msg and "more than 10 sd" in msg
    assert f"{mean - 10 * sd:.4g} to {mean + 10 * sd:.4g}" in msg
    assert f"the survey ranges {col.min():.4g} to {col.max():.4g}" in msg
    # just inside the bound is a reading like any other
    frame.loc[1, "value"] = mean - 0.99 * UNIT_SDS * sd
    source, _ = stepped
    shutil.copytree(source, tmp_path / "ok")
    _, report, _ = step_session(tmp_path / "ok", latent=[frame])
    assert report.latent.accepted == 2


def test_a_latent_file_of_another_sensor_is_refused(tmp_path, stepped, model, capsys):
    c = int(model.world.grid.center_cell())
    frame = _latent_rows(model, [c, c], _off_truth(model, [c, c]))
    named = frame.assign(sensor=[model.world.latent, "z1"])
    msg = _refused(tmp_path / "a", stepped, capsys, named)
    assert "line 3: sensor 'z1' is not the latent" in msg and "--readings" in msg
    observed = frame.rename(columns={"value": "z2"})
    msg = _refused(tmp_path / "b", stepped, capsys, observed)
    assert "a column z2 but none named value or" in msg and "--readings" in msg
    both = frame.assign(**{model.world.latent: frame.value})
    msg = _refused(tmp_path / "c", stepped, capsys, both)
    assert "both a value and a" in msg
    # named after the latent, as in the survey: taken
    source, _ = stepped
    shutil.copytree(source, tmp_path / "ok")
    own = frame.rename(columns={"value": model.world.latent}).assign(sensor=model.world.latent)
    _, report, _ = step_session(tmp_path / "ok", latent=[own])
    assert report.latent.accepted == 2


def test_a_step_with_nothing_to_take_is_refused(stepped, capsys):
    folder, _ = stepped
    before = snapshot(folder)
    capsys.readouterr()
    msg = _one_error(capsys, main(["session", "step", str(folder)]))
    assert "--readings FILE, --latent-readings FILE or both" in msg
    assert snapshot(folder) == before


def test_the_status_and_the_report_show_the_latent_readings(tmp_path, stepped, model, capsys):
    source, _ = stepped
    folder = tmp_path / "s"
    shutil.copytree(source, folder)
    c = int(model.world.grid.center_cell())
    step_session(folder, latent=[_latent_rows(model, [c], _off_truth(model, [c]))])
    capsys.readouterr()
    assert main(["session", "status", str(folder), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["discrepancy"] == "survey" and st["latent_readings"] == 1
    sess, _ = open_session(folder)
    assert st["latent_sample"] == sess.latent_sample().to_dict()
    _, sd = sess.latent()
    np.testing.assert_allclose(st["latent_sd_max"], sd.max())
    assert main(["report", str(folder)]) == 0
    page = (folder / "report.html").read_text(encoding="utf-8")
    assert "Latent readings" in page and "1 latent readings" in page
    samples = json.loads((folder / "maps" / "latent-samples.geojson").read_text())
    assert [f["properties"]["cell"] for f in samples["features"]] == [c]


def test_a_damaged_latent_log_is_refused_then_recovered(tmp_path, stepped, model, capsys):
    """latent.csv cut short of what state.json committed: reading or stepping the
    session is refused (naming recover), untouched; recover takes its whole lines."""
    source, readings = stepped
    folder = tmp_path / "s"
    shutil.copytree(source, folder)
    c = int(model.world.grid.center_cell())
    step_session(folder, latent=[_latent_rows(model, [c, c + 1], _off_truth(model, [c, c + 1]))])
    log = folder / "latent.csv"
    log.write_bytes(log.read_bytes()[:-5])  # the last line cut
    before = snapshot(folder)
    capsys.readouterr()
    for args in (["status", str(folder)], ["step", str(folder), "--readings", str(readings)]):
        msg = _one_error(capsys, main(["session", *args]))
        assert "latent.csv" in msg and f"aslap session recover {folder}" in msg, msg
        assert snapshot(folder) == before
    sess = recover(folder)
    assert sess.n_latent == 1 and sess.latent_log.cell.tolist() == [c]
    assert open_session(folder)[0].n_latent == 1


def test_session_recover_takes_in_a_flights_latent_journal(tmp_path, model_dir, model):
    """A latent reading a flight journaled but never told is in the session after
    `session recover`, and the journal starts afresh."""
    folder = _new(tmp_path, model_dir, model)
    cell = int(model.world.grid.center_cell())
    row = _latent_rows(model, [cell], [float(np.median(model.world.survey.column("phi")))])
    (folder / LATENT_JOURNAL).mkdir()
    j = Journal(folder / LATENT_JOURNAL)
    j.append([tuple(r) for r in row.itertuples(index=False)])
    j.close()
    assert open_session(folder)[0].n_latent == 0
    sess = recover(folder)
    assert sess.n_latent == 1
    assert float(sess.latent_log["value"].iloc[0]) == row["value"].iloc[0]
    assert read_journal(folder / LATENT_JOURNAL).empty
