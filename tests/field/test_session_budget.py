"""Budgets in a field session: the distance a boat covered comes from its fixes, the
waypoints keep the way home within the budget left less the reserve, and a boat that
covered more than planned is sent home with a warning."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from aslap.cli import main
from aslap.field.store import commit, new_session, open_session, step_session

from .conftest import centre_start, readings_at


def _write(df: pd.DataFrame, path):
    df.to_csv(path, index=False)
    return path


def _budget_session(tmp_path, model_dir, model, **kw):
    start = centre_start(model)
    return new_session(
        tmp_path / "s", model_dir, team={"z1": 1, "z2": 1}, starts=[start, start], **kw
    )


def _fly(tmp_path, model, sess, steps, t0=0.0):
    """Follow the waypoints for ``steps`` steps, each boat reading at its waypoint."""
    for i in range(steps):
        path = _write(readings_at(model, sess, t0 + i), tmp_path / f"r{t0 + i}.csv")
        sess, _, _ = step_session(tmp_path / "s", path)
    return sess


def test_boats_follow_the_budget_and_come_home(tmp_path, model_dir, model):
    cell = float(model.world.grid.cell[0])
    budget = 12 * cell
    sess = _budget_session(tmp_path, model_dir, model, budget=budget, reserve=0.0)
    home = sess.home.copy()
    sess = _fly(tmp_path, model, sess, 20)
    covered = sess.covered()
    assert (covered <= budget * (1 + 1e-9)).all()
    assert (sess.waypoints == home).all() and (sess.position == home).all()
    st = sess.budget_status()
    assert all(b["home_for_good"] for b in st)
    # The distance is the fixes' path, from the start cell's centre.
    log = sess.log.sort_values("time", kind="stable")
    x, y = model.to_metres(log.lat.to_numpy(), log.lon.to_numpy())
    r0 = (log.robot == 0).to_numpy()
    start = model.world.grid.centres[sess.start_cells[0]]
    px, py = np.r_[start[0], x[r0]], np.r_[start[1], y[r0]]
    assert covered[0] == pytest.approx(np.hypot(np.diff(px), np.diff(py)).sum(), rel=1e-12)


def test_a_boat_that_stops_short_gets_its_budget_left_from_its_fixes(tmp_path, model_dir, model):
    """Fixes that cover less than the waypoints planned: the budget left is the budget
    less what the fixes cover, not less the plan's moves."""
    cell = float(model.world.grid.cell[0])
    sess = _budget_session(tmp_path, model_dir, model, budget=30 * cell)
    g = model.world.grid
    c = sess.start_cells[0]
    half = g.centres[g.neighbours[c][2]] * 0.5 + g.centres[c] * 0.5  # half way east
    lat, lon = model.to_degrees(np.array([half[0]]), np.array([half[1]]))
    sess = _fly(tmp_path, model, sess, 1)
    rows = pd.DataFrame({"robot": [0], "time": [5.0], "lat": lat, "lon": lon, "value": [12.0]})
    sess, _, _ = step_session(tmp_path / "s", _write(rows, tmp_path / "short.csv"))
    b = sess.budget_status()[0]
    assert b["budget_left_m"] == pytest.approx(30 * cell - sess.covered()[0], rel=1e-12)
    assert sess.covered()[0] < 2 * cell  # not a whole planned move per step


def test_a_boat_beyond_its_budget_is_warned_and_sent_home(tmp_path, model_dir, model, capsys):
    cell = float(model.world.grid.cell[0])
    sess = _budget_session(tmp_path, model_dir, model, budget=6 * cell)
    g = model.world.grid
    c = sess.start_cells[0]
    d = g.path_metres_from([c])[0]
    far_cells = np.flatnonzero((d > 3 * cell) & (d < 5 * cell))  # 3–5 cells out
    far = int(far_cells[0])
    lat, lon = model.cell_degrees([c, far, c, far])
    rows = pd.DataFrame(  # robot 0 zigzags: more than 6 cells covered, 3–5 cells out
        {"robot": 0, "time": [1.0, 2.0, 3.0, 4.0], "lat": lat, "lon": lon, "value": 12.0}
    )
    step_session(tmp_path / "s", _write(rows, tmp_path / "zig.csv"))
    capsys.readouterr()
    assert main(["session", "status", str(tmp_path / "s"), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)["robots"][0]["budget"]
    assert st["budget_left_m"] < st["home_m"] and st["heading_home"]
    sess, _ = open_session(tmp_path / "s")
    way = g.path_metres_from([sess.home[0]])[0]
    assert way[sess.waypoints[0]] < way[sess.position[0]]  # one step nearer home
    path = _write(readings_at(model, sess, 10.0), tmp_path / "r10.csv")
    capsys.readouterr()
    assert main(["session", "step", str(tmp_path / "s"), "--readings", str(path)]) == 0
    err = capsys.readouterr().err
    assert "warning: robot 0 has covered more than planned" in err and "sent home" in err
    assert main(["session", "status", str(tmp_path / "s")]) == 0
    assert "heading home" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--budget", "-1"], "--budget must be a positive number of metres"),
        (["--budget", "100", "--reserve", "-3"], "--reserve must be a number of metres ≥ 0"),
        (["--budget", "100", "--budget-per-robot", "4=10"], "names robot 4"),
        (["--budget", "100", "--recover", "0,0"], "not in a water cell"),
        (["--budget", "1", "--recover", "FAR"], "budget 1 m is below the distance"),
        (["--reserve", "5"], "--reserve needs --budget"),
    ],
)
def test_bad_session_budgets_exit_2_and_write_nothing(
    tmp_path, model_dir, model, capsys, args, message
):
    lat, lon = centre_start(model)
    far = model.cell_degrees([0])
    args = [f"{far[0][0]},{far[1][0]}" if a == "FAR" else a for a in args]
    team = ["--model", str(model_dir), "--team", "z1:1,z2:1"]
    starts = ["--start", f"{lat},{lon}", "--start", f"{lat},{lon}"]
    code = main(["session", "new", *team, *starts, *args, "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0], err
    assert not (tmp_path / "s").exists()


def test_the_report_and_status_show_each_boats_budget(tmp_path, model_dir, model, capsys):
    from aslap.field.report import session_report

    cell = float(model.world.grid.cell[0])
    sess = _budget_session(tmp_path, model_dir, model, budget=20 * cell, reserve=cell)
    sess = _fly(tmp_path, model, sess, 2)
    page = session_report(tmp_path / "s")
    assert "budget left" in page and "way home" in page
    b = sess.budget_status()[0]
    assert f"{b['budget_left_m']:.0f} of {b['budget_m']:.0f} m" in page
    capsys.readouterr()
    assert main(["session", "status", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    assert f"budget {b['budget_left_m']:.0f} of {b['budget_m']:.0f} m left" in out
    assert b["reserve_m"] == pytest.approx(cell)


def test_a_rehearsal_with_a_budget_brings_the_boats_home(tmp_path, model_dir, model, capsys):
    cell = float(model.world.grid.cell[0])
    lat, lon = centre_start(model)
    team = ["--model", str(model_dir), "--team", "z1:1,z2:1"]
    starts = ["--start", f"{lat},{lon}", "--start", f"{lat},{lon}"]
    args = ["--budget", f"{10 * cell}", "--steps", "25", "--out", str(tmp_path / "s")]
    assert main(["session", "replay", *team, *starts, *args]) == 0, capsys.readouterr().err
    sess, _ = open_session(tmp_path / "s")
    assert (sess.position == sess.home).all()
    assert all(b["home_for_good"] for b in sess.budget_status())
    assert (sess.covered() <= 10 * cell * (1 + 1e-9)).all()


def test_the_streams_distance_is_charged_and_kept_across_commits(tmp_path, model_dir, model):
    """A live link's position stream covered more than the readings' fixes show (the
    boat moved without reading): the budgets charge it, state.json keeps it through the
    next commit and open, and a damaged value is refused."""
    cell = float(model.world.grid.cell[0])
    sess = _budget_session(tmp_path, model_dir, model, budget=40 * cell)
    sess = _fly(tmp_path, model, sess, 2)
    fixes = sess.covered().copy()
    folder = tmp_path / "s"
    sess, state = open_session(folder)
    sess.stream_m[:] = fixes + [5 * cell, 0.0]  # robot 0 went further than it read
    sess.tell(readings_at(model, sess, 9.0), "test")
    sess.ask()
    commit(folder, sess, state)
    again, saved = open_session(folder)
    np.testing.assert_array_equal(again.stream_m, sess.stream_m)
    assert saved["stream_m"] == sess.stream_m.tolist()
    charged = again.covered()
    assert charged[0] == again.stream_m[0] > fixes[0]  # the stream's, where it is more
    assert charged[1] >= fixes[1] and charged[1] > again.stream_m[1]  # else the fixes'
    left = again.budget_status()
    assert left[0]["budget_left_m"] == pytest.approx(40 * cell - charged[0])
    bad = dict(saved, stream_m=[-1.0, 0.0])
    (folder / "state.json").write_text(json.dumps(bad))
    with pytest.raises(Exception, match="stream_m"):
        open_session(folder)
