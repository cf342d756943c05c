import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import pytest

from aslap.cli import main
from aslap.config import MissionConfig
from aslap.errors import InputError
from aslap.field.formats import read_wpl
from aslap.field.replay import replay
from aslap.field.session import Session
from aslap.field.store import new_session, open_session, step_session
from aslap.sim.mission import run_mission
from aslap.sim.streams import trial_rng

from .conftest import centre_start, readings_at

HERE = Path(__file__).parent


def snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@pytest.mark.parametrize("planner", ["lookahead", "paper"])
def test_replay_equals_simulate(tmp_path, model_dir, model, planner):
    start = centre_start(model)
    T = 12
    table = replay(
        model_dir,
        tmp_path / "s",
        team="z1:1,z2:1",
        starts=[start, start],
        steps=T,
        planner=planner,
        seed=4,
    )
    c = model.world.grid.center_cell()
    sim = run_mission(
        model.world, MissionConfig(horizon=T, planner=planner), np.array([c, c]), trial_rng(4, 0)
    )
    np.testing.assert_allclose(table["mse"].to_numpy(), sim.mse, rtol=1e-12)
    log = pd.read_csv(tmp_path / "s" / "readings.csv")
    for r in range(2):
        np.testing.assert_array_equal(log[log.robot == r]["cell"].to_numpy(), sim.paths[:, r])


def test_the_cli_rehearsal_is_the_simulation(tmp_path, model_dir, model, capsys):
    start = ",".join(repr(v) for v in centre_start(model))
    args = [
        "session",
        "replay",
        "--model",
        str(model_dir),
        "--team",
        "z1:1,z2:1",
        "--start",
        start,
        "--start",
        start,
        "--steps",
        "6",
        "--seed",
        "2",
        "--out",
        str(tmp_path / "s"),
    ]
    assert main(args) == 0
    c = model.world.grid.center_cell()
    sim = run_mission(model.world, MissionConfig(horizon=6), np.array([c, c]), trial_rng(2, 0))
    got = pd.read_csv(tmp_path / "s" / "replay.csv")["mse"].to_numpy()
    np.testing.assert_allclose(got, sim.mse, rtol=1e-9)  # written with 10 digits


def test_nearest_sample_reads_the_survey(tmp_path, model_dir, model):
    start = centre_start(model)
    replay(
        model_dir,
        tmp_path / "s",
        team="z1:1,z2:1",
        starts=[start, start],
        steps=3,
        planner="lookahead",
        nearest_sample=True,
    )
    log = pd.read_csv(tmp_path / "s" / "readings.csv")
    s = model.world.survey
    for row in log.itertuples():
        x, y = model.world.grid.centres[row.cell]
        i = np.argmin(np.hypot(s.xy[:, 0] - x, s.xy[:, 1] - y))
        name = model.world.observables[row.robot]
        assert row.value == s.column(name)[i]


def _session(tmp_path, model_dir, model, **kw):
    start = centre_start(model)
    return new_session(
        tmp_path / "s", model_dir, team={"z1": 1, "z2": 1}, starts=[start, start], **kw
    )


def _write(df: pd.DataFrame, path: Path) -> Path:
    df.to_csv(path, index=False)
    return path


def test_plan_files_follow_the_qgc_format_and_round_trip(tmp_path, model_dir, model):
    sess = _session(tmp_path, model_dir, model)
    _write(readings_at(model, sess, 0.0), tmp_path / "r0.csv")
    sess, _, _ = step_session(tmp_path / "s", tmp_path / "r0.csv")
    schema = json.loads((HERE / "qgc-plan.schema.json").read_text())
    wp = sess.waypoint_table()
    geo = json.loads((tmp_path / "s" / "next.geojson").read_text())
    assert geo["type"] == "FeatureCollection" and len(geo["features"]) == 3
    kinds = [f["properties"]["kind"] for f in geo["features"]]
    assert kinds == ["waypoint", "waypoint", "latent"]  # δ's best sample last
    for r in range(2):
        plan = json.loads((tmp_path / "s" / "plans" / f"robot-{r}.plan").read_text())
        jsonschema.validate(plan, schema)
        item = plan["mission"]["items"][0]
        assert item["command"] == 16 and plan["mission"]["vehicleType"] == 11
        lat, lon = item["params"][4], item["params"][5]
        assert (lat, lon) == (wp.lat[r], wp.lon[r])  # Plan: [lat, lon], exactly
        f = geo["features"][r]
        assert f["properties"] == {**f["properties"], "robot": r, "sensor": wp.sensor[r]}
        assert f["geometry"]["coordinates"] == [wp.lon[r], wp.lat[r]]  # GeoJSON: [lon, lat]
        home, target = read_wpl((tmp_path / "s" / "plans" / f"robot-{r}.waypoints").read_text())
        assert target == pytest.approx((wp.lat[r], wp.lon[r]), abs=1e-8)
        # The waypoint is its cell's centre, and a neighbour of (or at) the robot's cell.
        cell = model.cells_of(np.array([lat]), np.array([lon]))[0][0]
        assert cell == wp.cell[r]
        here = sess.position[r]
        assert cell == here or cell in model.world.grid.neighbours[here]


def test_feeding_the_same_readings_twice_changes_nothing(tmp_path, model_dir, model):
    sess = _session(tmp_path, model_dir, model)
    path = _write(readings_at(model, sess, 0.0), tmp_path / "r0.csv")
    step_session(tmp_path / "s", path)
    before = snapshot(tmp_path / "s")
    sess, report, _ = step_session(tmp_path / "s", path)
    assert report.accepted == 0 and report.duplicates == 2
    assert snapshot(tmp_path / "s") == before


def test_several_readings_per_robot_all_count_and_the_latest_fix_places_the_boat(
    tmp_path, model_dir, model
):
    sess = _session(tmp_path, model_dir, model)
    g = model.world.grid
    c = g.center_cell()
    path_cells = [c, g.neighbours[c][2], g.neighbours[g.neighbours[c][2]][2]]
    lat, lon = model.cell_degrees(path_cells)
    rows = [(0, 10.0 + i, lat[i], lon[i], 12.0 + i) for i in range(3)]
    rows += [(1, 5.0, lat[0], lon[0], 7.0)]
    df = pd.DataFrame(rows[::-1], columns=["robot", "time", "lat", "lon", "value"])
    sess, report, _ = step_session(tmp_path / "s", _write(df, tmp_path / "r.csv"))
    assert report.accepted == 4
    own = sess.belief.fields[0].observations(0)
    assert len(own[1]) == 3  # robot 0's three readings condition field z1 (no h_s at step 0)
    assert sess.position[0] == path_cells[2]  # its latest fix
    # Planned from there: one neighbour step at most.
    assert sess.waypoints[0] in [path_cells[2], *g.neighbours[path_cells[2]]]


def test_a_reopened_session_is_the_same_session(tmp_path, model_dir, model):
    sess = _session(tmp_path, model_dir, model)
    live = Session.create(model, {"z1": 1, "z2": 1}, [centre_start(model)] * 2)
    for t in range(4):
        frame = readings_at(model, live, float(t))
        live.tell(frame)
        live.ask()
        sess, _, _ = step_session(tmp_path / "s", _write(frame, tmp_path / f"r{t}.csv"))
        reopened, _ = open_session(tmp_path / "s")
        np.testing.assert_array_equal(reopened.waypoints, live.waypoints)
        for a, b in zip(reopened.latent(), live.latent(), strict=True):
            np.testing.assert_array_equal(a, b)
        assert reopened.plan_rng.bit_generator.state == live.plan_rng.bit_generator.state


KILL_AT = """
import os, signal, sys
import aslap.field.store as st
point, folder, readings = sys.argv[1:]
die = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
if point == "after-log":
    st._commit = die
elif point == "after-state":
    st.write_outputs = die
else:
    write = st.write_json
    def once(path, doc, *args, **kwargs):
        write(path, doc, *args, **kwargs)
        if path.name == "next.geojson":
            die()
    st.write_json = once
st.step_session(folder, readings)
"""


def _interrupted_step(folder: Path, readings: Path, delay: float) -> int:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "aslap",
            "session",
            "step",
            str(folder),
            "--readings",
            str(readings),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    return proc.wait()


def test_kill_9_during_a_step_leaves_the_previous_state_and_the_rerun_matches(
    tmp_path, model_dir, model
):
    start = centre_start(model)
    frames = []
    live = Session.create(model, {"z1": 1, "z2": 1}, [start, start])
    for t in range(3):
        frames.append(_write(readings_at(model, live, float(t)), tmp_path / f"r{t}.csv"))
        live.tell(pd.read_csv(frames[-1]))
        live.ask()
    # The uninterrupted run.
    ref = tmp_path / "ref"
    new_session(ref, model_dir, team="z1:1,z2:1", starts=[start, start])
    for f in frames:
        step_session(ref, f)
    expected = snapshot(ref)
    # Interrupted runs: kill -9 at several moments of the last step, then rerun it.
    for i, delay in enumerate((0.5, 1.0, 1.5)):
        folder = tmp_path / f"k{i}"
        new_session(folder, model_dir, team="z1:1,z2:1", starts=[start, start])
        for f in frames[:-1]:
            step_session(folder, f)
        previous = snapshot(folder)
        _interrupted_step(folder, frames[-1], delay)
        now = snapshot(folder)
        state_kept = now["state.json"] == previous["state.json"]
        if state_kept:  # the step did not commit: the previous state stands
            assert open_session(folder)[0].steps == 2
        else:  # it committed: the state is the finished step's
            assert now["state.json"] == expected["state.json"]
        step_session(folder, frames[-1])
        assert snapshot(folder) == expected
    # kill -9 at exact points of the step: the process sends SIGKILL to itself right after
    # the log is appended (before the state), after the state (before the outputs), and
    # after the first output file.
    for point in ("after-log", "after-state", "mid-outputs"):
        folder = tmp_path / point
        new_session(folder, model_dir, team="z1:1,z2:1", starts=[start, start])
        for f in frames[:-1]:
            step_session(folder, f)
        previous = snapshot(folder)
        code = subprocess.run(
            [sys.executable, "-c", KILL_AT, point, str(folder), str(frames[-1])],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        ).returncode
        assert code == -signal.SIGKILL
        now = snapshot(folder)
        if point == "after-log":
            assert len(now["readings.csv"]) > len(previous["readings.csv"])
            assert now["state.json"] == previous["state.json"]
            assert open_session(folder)[0].steps == 2
        else:
            assert now["state.json"] == expected["state.json"]
            assert now != expected
        step_session(folder, frames[-1])
        assert snapshot(folder) == expected
    # An uncommitted tail in the log (killed between the append and the state) is cut.
    folder = tmp_path / "tail"
    new_session(folder, model_dir, team="z1:1,z2:1", starts=[start, start])
    for f in frames[:-1]:
        step_session(folder, f)
    with open(folder / "readings.csv", "a") as fh:
        fh.write("0,99.0,45.6,-73.2,1.0,3,7,7\n1,99.0,45.6")
    # So are the half-written temporaries of writes killed part way, named as
    # atomic_write names them.
    for target in ("state.json", "plans/robot-0.plan", "maps/phi-mean.tif", "maps/belief.nc"):
        where = folder / target
        fd, tmp = tempfile.mkstemp(dir=where.parent, prefix=f".{where.name}.", suffix=where.suffix)
        os.write(fd, b"half")
        os.close(fd)
    assert open_session(folder)[0].steps == 2
    step_session(folder, frames[-1])
    assert snapshot(folder) == expected


def _bad_cases(model):
    lat, lon = (repr(v) for v in centre_start(model))
    good = f"0,1.0,{lat},{lon},0.5\n"
    return {
        "unknown robot": (f"robot,time,lat,lon,value\n7,1.0,{lat},{lon},0.5\n", "unknown robot 7"),
        "missing column": (f"robot,time,lat,lon\n0,1.0,{lat},{lon}\n", "no column value"),
        "NaN value": (
            f"robot,time,lat,lon,value\n{good}1,2.0,{lat},{lon},nan\n",
            "line 3: value 'nan' is not a finite number",
        ),
        "inf value": (f"robot,time,lat,lon,value\n0,2.0,{lat},{lon},inf\n", "not a finite"),
        "all outside": (
            "robot,time,lat,lon,value\n0,1.0,10.0,10.0,0.5\n1,2.0,10.0,10.0,0.5\n",
            "all 2 fixes are outside the area",
        ),
        "malformed time": (
            f"robot,time,lat,lon,value\n0,yesterday,{lat},{lon},0.5\n",
            "malformed time 'yesterday'",
        ),
        "not a CSV": (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "not a text file"),
        "JSON": ('{"robot": 0, "time": 1}\n', "not a CSV|no column"),
        "header only": ("robot,time,lat,lon,value\n", "no readings"),
    }


def test_bad_readings_touch_nothing(tmp_path, model_dir, model, capsys):
    sess = _session(tmp_path, model_dir, model)
    step_session(tmp_path / "s", _write(readings_at(model, sess, 0.0), tmp_path / "r0.csv"))
    before = snapshot(tmp_path / "s")
    for name, (content, message) in _bad_cases(model).items():
        path = tmp_path / "bad.csv"
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        capsys.readouterr()
        code = main(["session", "step", str(tmp_path / "s"), "--readings", str(path)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2, name
        assert len(err) == 1 and err[0].startswith("error: "), (name, err)
        assert pd.Series(err[0]).str.contains(message).all(), (name, err[0])
        assert snapshot(tmp_path / "s") == before, name


def test_a_session_from_a_newer_aslap_is_refused_untouched(tmp_path, model_dir, model, capsys):
    _session(tmp_path, model_dir, model)
    meta = json.loads((tmp_path / "s" / "session.json").read_text())
    meta["schema"] = 5
    (tmp_path / "s" / "session.json").write_text(json.dumps(meta))
    before = snapshot(tmp_path / "s")
    lat, lon = centre_start(model)
    path = _write(
        pd.DataFrame([(0, 1.0, lat, lon, 0.1)], columns=["robot", "time", "lat", "lon", "value"]),
        tmp_path / "r.csv",
    )
    assert main(["session", "step", str(tmp_path / "s"), "--readings", str(path)]) == 2
    assert "newer aslap (session schema 5" in capsys.readouterr().err
    assert snapshot(tmp_path / "s") == before


def test_soft_faults_are_dropped_counted_and_noted(tmp_path, model_dir, model, capsys):
    sess = _session(tmp_path, model_dir, model)
    frame = readings_at(model, sess, 0.0)
    # outside the area; the very same reading again (dropped); another reading in the
    # same second (a fast sonde: kept)
    extra = pd.DataFrame(
        [
            (0, 5.0, 10.0, 10.0, 0.3),
            tuple(frame.iloc[1]),
            (1, 0.0, frame.lat[1], frame.lon[1], 0.2),
        ],
        columns=frame.columns,
    )
    path = _write(pd.concat([frame, extra]), tmp_path / "r.csv")
    capsys.readouterr()
    assert main(["session", "step", str(tmp_path / "s"), "--readings", str(path)]) == 0
    err = capsys.readouterr().err
    assert "note: dropped 1 reading(s) with a fix outside the area" in err
    assert "note: dropped 1 duplicate reading(s)" in err
    assert len(pd.read_csv(tmp_path / "s" / "readings.csv")) == 3


def test_excel_exports_are_read(tmp_path, model_dir, model, capsys):
    """Semicolons with decimal commas (French/German Excel), cp1252, ISO 8601 times."""
    sess = _session(tmp_path, model_dir, model)
    frame = readings_at(model, sess, 0.0)
    lines = ["robot;time;lat;lon;value;Temp °C"]
    for r in frame.itertuples():
        lines.append(
            f"{r.robot};2026-06-01T14:03:0{r.robot}Z;{r.lat!r};{r.lon!r};{r.value!r};x".replace(
                ".", ","
            )
        )
    path = tmp_path / "excel.csv"
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode("cp1252"))
    capsys.readouterr()
    assert main(["session", "step", str(tmp_path / "s"), "--readings", str(path)]) == 0
    err = capsys.readouterr().err
    assert "read as cp1252" in err and "semicolon-delimited with decimal commas" in err
    log = pd.read_csv(tmp_path / "s" / "readings.csv")
    np.testing.assert_array_equal(log["value"].to_numpy(), frame["value"].to_numpy())
    t0 = datetime(2026, 6, 1, 14, 3, tzinfo=UTC).timestamp()
    assert log["time"].tolist() == [t0, t0 + 1.0]


def test_bad_team_and_starts(model):
    start = centre_start(model)
    with pytest.raises(InputError, match="unknown sensor 'ph'"):
        Session.create(model, "ph:1", [start])
    with pytest.raises(InputError, match="give one start each"):
        Session.create(model, "z1:2", [start])
    with pytest.raises(InputError, match="outside the area"):
        Session.create(model, "z1:1", [(10.0, 10.0)])
    with pytest.raises(InputError, match="not an option of planner 'lookahead'"):
        Session.create(model, "z1:1", [start], objective="total")


def test_status_reports_readings_waypoints_and_latent_sd(tmp_path, model_dir, model, capsys):
    sess = _session(tmp_path, model_dir, model)
    step_session(tmp_path / "s", _write(readings_at(model, sess, 0.0), tmp_path / "r.csv"))
    capsys.readouterr()
    assert main(["session", "status", str(tmp_path / "s"), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    live, _ = open_session(tmp_path / "s")
    _, sd = live.latent()
    assert st["latent_sd_max"] == sd.max() and st["latent_sd_mean"] == pytest.approx(sd.mean())
    assert [r["readings"] for r in st["robots"]] == [1, 1]
    assert [r["waypoint"]["cell"] for r in st["robots"]] == live.waypoints.tolist()
    assert main(["session", "status", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("step 1, 2 reading(s)") and "robot 1 (z2)" in out


def test_bad_session_and_fit_options_exit_2_and_write_nothing(tmp_path, model_dir, model, capsys):
    lat, lon = centre_start(model)
    base = ["session", "new", "--model", str(model_dir), "--out", str(tmp_path / "s")]
    cases = [
        (["--team", "z1:1", "--start", "45.6"], "--start must be LAT,LON"),
        (["--team", "z1:1", "--start", "95,10"], "within ±90°"),
        (["--team", "ph:1", "--start", f"{lat},{lon}"], "unknown sensor 'ph'"),
        (["--team", "z1:x", "--start", f"{lat},{lon}"], "must be an integer"),
        (["--team", "z1:1,z2:1", "--start", f"{lat},{lon}"], "give one start each"),
        (["--team", "z1:1", "--start", f"{lat},{lon}", "--planner", "nope"], "unknown planner"),
        (["--team", "z1:1", "--start", f"{lat},{lon}", "--lookahead-depth", "0"], "depth"),
    ]
    for extra, message in cases:
        capsys.readouterr()
        assert main(base + extra) == 2, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
        assert not (tmp_path / "s").exists()
    missing = ["--team", "z1:1", "--start", f"{lat},{lon}"]
    capsys.readouterr()
    assert (
        main(
            [
                "session",
                "new",
                "--model",
                str(tmp_path / "nope"),
                "--out",
                str(tmp_path / "s"),
                *missing,
            ]
        )
        == 2
    )
    assert "no such folder" in capsys.readouterr().err
    assert (
        main(["fit", "--area", str(tmp_path / "none.geojson"), "--out", str(tmp_path / "m")]) == 2
    )
    assert "no such file" in capsys.readouterr().err and not (tmp_path / "m").exists()
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "keep.txt").write_text("mine")
    assert main(base + missing) == 2
    assert "not an empty folder" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["keep.txt"]
    assert main(["session", "status", str(tmp_path / "nowhere")]) == 2


def test_asking_for_some_robots_keeps_the_others_waypoints(model):
    """A live team's boats arrive one at a time (aslap fly): ``ask(robots=[1])`` gives
    robot 1 the waypoint the whole team's plan gives it, and robot 0 keeps its own."""
    start = centre_start(model)
    both = Session.create(model, team="z1:1,z2:1", starts=[start, start], planner="paper")
    one = Session.create(model, team="z1:1,z2:1", starts=[start, start], planner="paper")
    for s in (both, one):
        s.tell(readings_at(model, s, 0.0))
        s.ask()
        s.tell(readings_at(model, s, 1.0))
    before = one.waypoints.copy()
    table = one.ask(robots=[1])
    both.ask()
    assert one.waypoints[0] == before[0]
    assert one.waypoints[1] == both.waypoints[1]
    assert list(table["cell"]) == list(one.waypoints)
    assert one.steps == both.steps
