"""Goals in field sessions (issue 27): ``session new --goal`` is kept in session.json, the
steps plan for it, and status reports a level set's areas or an extreme's place."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from aslap.cli import main
from aslap.config import MissionConfig
from aslap.field.replay import replay
from aslap.field.store import new_session, open_session, step_session
from aslap.planning.goals import Goal
from aslap.planning.registry import make_planner
from aslap.sim.mission import run_mission
from aslap.sim.streams import default_plan_rng, trial_rng

from .conftest import centre_start, readings_at
from .test_session_store import snapshot

#: A level inside the synthetic survey's range of φ (−2.49 to 1.73), below its median.
LEVEL = -1.0


def _new(folder, model_dir, model, **kw):
    start = centre_start(model)
    return new_session(folder, model_dir, team="z1:1,z2:1", starts=[start, start], **kw)


def _first_plan(model, sess, goal: str) -> np.ndarray:
    """The cells the planner built for ``goal`` (an independent MissionConfig) picks on
    the session's belief, from its robots' latest fixes, with a fresh stream as the
    session's first ask has."""
    planner = make_planner(MissionConfig(goal=goal))
    rng = default_plan_rng(trial_rng(sess.seed, 0))
    pos = sess.position[None, :]
    return planner.plan(sess.belief, sess.team, pos, model.world.grid, [rng], None, None)[0]


def test_a_session_plans_for_its_goal(tmp_path, model_dir, model):
    """The first waypoints are the goal's planner's on the same belief, and not the map's."""
    goal = f"below:{LEVEL}"
    sess = _new(tmp_path / "s", model_dir, model, goal=goal)
    frame = readings_at(model, sess, 0.0)
    # The belief of the first ask: the same readings told to a session opened afresh.
    fresh, _ = open_session(tmp_path / "s")
    fresh.tell(frame)
    want_goal = _first_plan(model, fresh, goal)
    want_map = _first_plan(model, fresh, "map")
    sess, _, _ = step_session(tmp_path / "s", frame)
    np.testing.assert_array_equal(sess.waypoints, want_goal)
    assert not np.array_equal(want_goal, want_map)  # the goal changes the plan here
    again, _ = open_session(tmp_path / "s")  # the goal round-trips through session.json
    assert again.goal == Goal("below", LEVEL) and again.planner.goal == Goal("below", LEVEL)
    meta = json.loads((tmp_path / "s" / "session.json").read_text())
    assert meta["mission"]["goal"] == Goal("below", LEVEL).text
    assert meta["mission"]["plan_for"] == "goal"


def test_a_rehearsal_with_a_goal_is_the_simulation_with_it(tmp_path, model_dir, model):
    """session replay --goal moves the boats as aslap simulate --goal moves the robots."""
    start = centre_start(model)
    T, goal = 6, f"above:{-LEVEL}"
    paths = {}
    for g in (goal, "map"):
        folder = tmp_path / g.replace(":", "_")
        replay(model_dir, folder, team="z1:1,z2:1", starts=[start, start], steps=T,
               planner="lookahead", seed=4, goal=g)  # fmt: skip
        log = pd.read_csv(folder / "readings.csv")
        paths[g] = np.stack([log[log.robot == r]["cell"].to_numpy() for r in range(2)], axis=1)
    c = model.world.grid.center_cell()
    sim = run_mission(
        model.world, MissionConfig(horizon=T, goal=goal), np.array([c, c]), trial_rng(4, 0)
    )
    np.testing.assert_array_equal(paths[goal], sim.paths)
    assert not np.array_equal(paths[goal], paths["map"])


def test_plan_for_map_plans_as_the_map_and_keeps_the_goal(tmp_path, model_dir, model):
    """--plan-for map: the map's waypoints, the goal's areas all the same."""
    folders = {}
    for name, kw in {"map": {}, "for-map": {"goal": f"below:{LEVEL}", "plan_for": "map"}}.items():
        sess = _new(tmp_path / name, model_dir, model, **kw)
        for t in range(2):
            sess, _, _ = step_session(tmp_path / name, readings_at(model, sess, float(t)))
        folders[name] = sess
    np.testing.assert_array_equal(folders["map"].waypoints, folders["for-map"].waypoints)
    st = folders["for-map"].status()["goal"]
    assert st["goal"] == Goal("below", LEVEL).text and st["plan_for"] == "map"
    assert "areas_m2" in st and "areas_m2" not in folders["map"].status()["goal"]


def test_status_areas_are_the_level_sets_and_sum_to_the_water(tmp_path, model_dir, model):
    """Each region's area is its cells' (p from φ̂'s mean and sd in physical units) times
    a cell's area; the three sum to the water's. (Without δ, whose prior keeps φ̂'s
    variance up, five steps already put some water confidently below 0.)"""
    sess = _new(tmp_path / "s", model_dir, model, goal="below:0", discrepancy="off")
    for t in range(5):
        sess, _, _ = step_session(tmp_path / "s", readings_at(model, sess, float(t)))
    st = open_session(tmp_path / "s")[0].status()["goal"]
    mean, sd = sess.latent()
    p = norm.cdf((0.0 - mean) / sd)  # P(φ < 0), physical units
    dx, dy = model.world.grid.cell
    water = model.world.grid.n_cells * dx * dy
    want = {
        "in": (p >= 0.95).sum() * dx * dy,
        "out": (p <= 0.05).sum() * dx * dy,
        "uncertain": ((p > 0.05) & (p < 0.95)).sum() * dx * dy,
    }
    assert st["areas_m2"] == pytest.approx(want, rel=1e-12)
    assert sum(st["areas_m2"].values()) == pytest.approx(water, rel=1e-12)
    assert st["water_m2"] == pytest.approx(water, rel=1e-12)
    assert want["in"] > 0 and want["out"] > 0 and want["uncertain"] > 0  # a real split
    assert st["regions"] == {"in": "below 0", "out": "above 0", "uncertain": "uncertain"}


def test_status_prints_the_areas_in_text_and_json(tmp_path, model_dir, model, capsys):
    """session new and step say the goal; status prints its areas, --json the same."""
    start = ",".join(repr(v) for v in centre_start(model))
    new = ["session", "new", "--model", str(model_dir), "--team", "z1:1,z2:1"]
    new += ["--start", start, "--start", start, "--goal", f"below:{LEVEL:g}"]
    capsys.readouterr()
    assert main([*new, "--out", str(tmp_path / "s")]) == 0
    assert ", sampling for goal below:-1.0;" in capsys.readouterr().out
    sess, _ = open_session(tmp_path / "s")
    readings_at(model, sess, 0.0).to_csv(tmp_path / "r.csv", index=False)
    assert (
        main(["session", "step", str(tmp_path / "s"), "--readings", str(tmp_path / "r.csv")]) == 0
    )
    stepped = [s for s in capsys.readouterr().out.splitlines() if s.startswith("goal ")]
    assert main(["session", "status", str(tmp_path / "s"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["goal"]
    assert main(["session", "status", str(tmp_path / "s")]) == 0
    line = [s for s in capsys.readouterr().out.splitlines() if s.startswith("goal ")]
    a = {k: f"{v:,.0f}".replace(",", " ") for k, v in doc["areas_m2"].items()}
    water = f"{doc['water_m2']:,.0f}".replace(",", " ")
    assert line == [
        f"goal below:-1.0: below -1 units of phi: {a['in']} m² confident, above -1 units of "
        f"phi: {a['out']} m² confident, uncertain: {a['uncertain']} m² (of {water} m² of water)"
    ]
    assert stepped == line


def test_a_session_from_before_goals_loads_as_the_map_unchanged(tmp_path, model_dir, model):
    """session.json without goal or plan_for: the map, and the same plans as before."""
    sess = _new(tmp_path / "s", model_dir, model)
    sess, _, _ = step_session(tmp_path / "s", readings_at(model, sess, 0.0))
    path = tmp_path / "s" / "session.json"
    meta = json.loads(path.read_text())
    del meta["mission"]["goal"], meta["mission"]["plan_for"]
    path.write_text(json.dumps(meta))
    old, _ = open_session(tmp_path / "s")
    assert old.config.goal == "map" and old.config.plan_for == "goal" and old.goal.is_map
    assert old.status()["goal"] == {**old.status()["goal"], "goal": "map", "kind": "map"}
    frame = readings_at(model, sess, 1.0)
    after, _, _ = step_session(tmp_path / "s", frame)
    ref = _new(tmp_path / "ref", model_dir, model)
    ref, _, _ = step_session(tmp_path / "ref", readings_at(model, ref, 0.0))
    ref, _, _ = step_session(tmp_path / "ref", frame)
    np.testing.assert_array_equal(after.waypoints, ref.waypoints)
    np.testing.assert_array_equal(after.gains, ref.gains)


@pytest.mark.parametrize(
    "goal, message",
    [
        ("below:", "--goal below: needs a value in the latent's units"),
        ("below:abc", "--goal below: the value must be a finite number"),
        ("foo", "unknown goal 'foo'"),
        ("below:99", "--goal below:99.0: 99 is above the survey's range of phi"),
        ("above:-99", "--goal above:-99.0: -99 is below the survey's range of phi"),
    ],
)
def test_a_bad_goal_is_one_error_and_no_folder(tmp_path, model_dir, model, goal, message, capsys):
    start = ",".join(repr(v) for v in centre_start(model))
    capsys.readouterr()
    code = main(
        ["session", "new", "--model", str(model_dir), "--team", "z1:1,z2:1", "--start", start,
         "--start", start, "--goal", goal, "--out", str(tmp_path / "s")]
    )  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: "), err
    assert message in err[0], err
    assert list(tmp_path.iterdir()) == []  # nothing made, not even a hidden sibling


def test_a_damaged_goal_in_session_json_is_one_error(tmp_path, model_dir, model, capsys):
    _new(tmp_path / "s", model_dir, model, goal=f"below:{LEVEL}")
    path = tmp_path / "s" / "session.json"
    meta = json.loads(path.read_text())
    meta["mission"]["goal"] = "below:99"  # outside the survey's range
    path.write_text(json.dumps(meta))
    before = snapshot(tmp_path / "s")
    capsys.readouterr()
    assert main(["session", "status", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damaged session.json" in err[0] and "below:99" in err[0], err
    assert snapshot(tmp_path / "s") == before


@pytest.fixture(scope="module")
def goal_sessions(tmp_path_factory, model_dir, model):
    """A level set's session and a max's, three steps each."""
    root = tmp_path_factory.mktemp("goals")
    out = {}
    for goal in (f"below:{LEVEL}", "max"):
        folder = root / goal.replace(":", "_")
        sess = _new(folder, model_dir, model, goal=goal)
        for t in range(3):
            sess, _, _ = step_session(folder, readings_at(model, sess, float(t)))
        out[goal] = folder
    return out


def _raster(path, grid) -> np.ndarray:
    import rasterio

    rr = grid.shape[0] - 1 - grid.rowcol[:, 0]
    with rasterio.open(path) as src:
        return src.read(1)[rr, grid.rowcol[:, 1]]


def test_the_maps_hold_a_level_sets_p_and_regions(goal_sessions, model):
    folder = goal_sessions[f"below:{LEVEL}"]
    sess, _ = open_session(folder)
    mean, sd = sess.latent()
    p = _raster(folder / "maps" / "p-below-m1.tif", model.world.grid)
    np.testing.assert_allclose(p, norm.cdf((LEVEL - mean) / sd), rtol=1e-9, atol=1e-12)
    regions = json.loads((folder / "maps" / "regions.geojson").read_text())["features"]
    areas = sess.status()["goal"]["areas_m2"]
    got = {f["properties"]["kind"]: f["properties"]["area_m2"] for f in regions}
    assert got == pytest.approx(areas, rel=1e-9)


def test_status_and_maps_place_a_max(goal_sessions, model, capsys):
    """The estimate is where φ̂'s mean is highest; the region is whole cells, the value's
    interval ordered; every reader of the step draws the same."""
    folder = goal_sessions["max"]
    sess, _ = open_session(folder)
    e = sess.status()["goal"]["extreme"]
    mean, _ = sess.latent()
    assert e["cell"] == int(np.argmax(mean))
    lat, lon = model.cell_degrees([e["cell"]])
    assert (e["lat"], e["lon"]) == (float(lat[0]), float(lon[0]))
    dx, dy = model.world.grid.cell
    assert e["region_m2"] == pytest.approx(e["region_cells"] * dx * dy, rel=1e-12)
    assert e["region_mass"] >= 0.9 and e["mass"] == 0.9 and e["draws"] == 1000
    assert e["value_low"] < e["value_median"] < e["value_high"]
    assert open_session(folder)[0].status()["goal"]["extreme"] == e  # the same draws
    p = _raster(folder / "maps" / "p-extreme.tif", model.world.grid)
    assert p.sum() == pytest.approx(1.0, abs=1e-12) and p.max() == e["mode_probability"]
    doc = json.loads((folder / "maps" / "extreme.geojson").read_text())["features"]
    loc = next(f for f in doc if f["properties"]["feature"] == "location")
    assert loc["properties"]["cell"] == e["cell"]
    np.testing.assert_allclose(loc["geometry"]["coordinates"], [e["lon"], e["lat"]], atol=1e-9)
    capsys.readouterr()
    assert main(["session", "status", str(folder)]) == 0
    line = [s for s in capsys.readouterr().out.splitlines() if s.startswith("goal max: ")]
    region = f"{e['region_m2']:,.0f}".replace(",", " ")
    assert line == [
        f"goal max: estimated at {e['lat']:.7f}, {e['lon']:.7f} (cell {e['cell']}); 90 % "
        f"credible region {region} m²; the max {e['value_low']:.4g} to "
        f"{e['value_high']:.4g} units of phi (90 % interval)"
    ]


def _typed(a) -> np.ndarray:
    """A plotly base64 typed array ({dtype, bdata, shape}) as numpy."""
    import base64

    out = np.frombuffer(base64.b64decode(a["bdata"]), dtype=a["dtype"])
    return out.reshape([int(k) for k in str(a["shape"]).split(",")]).astype(float)


def test_the_report_shows_the_goal(goal_sessions, model):
    from aslap.eval.report.page import packed_figures
    from aslap.field.report import session_report

    g = model.world.grid
    for goal, folder in goal_sessions.items():
        sess, _ = open_session(folder)
        st = sess.status()["goal"]
        page = session_report(folder)
        assert f"Goal: {st['goal']}" in page
        fig = packed_figures(page)["fig-goal"]
        heat = next(t for t in fig["data"] if t.get("meta", {}).get("layer") == "goal")
        z = _typed(heat["z"])[g.rowcol[:, 0], g.rowcol[:, 1]]
        if goal == "max":
            want = _raster(folder / "maps" / "p-extreme.tif", g)
            e = st["extreme"]
            assert f"{e['lat']:.6f}, {e['lon']:.6f} (cell {e['cell']})" in page
            assert f"{e['region_m2']:,.0f} m²".replace(",", " ") in page
        else:
            want = _raster(folder / "maps" / "p-below-m1.tif", g)
            for a in st["areas_m2"].values():
                assert f"<td>{a:,.0f}</td>".replace(",", " ") in page
        np.testing.assert_allclose(z, want, rtol=1e-6)  # the figure's float32
