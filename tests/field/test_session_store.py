"""Sessions under a live feed: one writer at a time, durable commits, recovery, the
checkpoint, readings aggregated per cell, the GP form that follows the readings."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import aslap.io as aio
from aslap.belief.fields import FormRule, make_form, settle
from aslap.cli import main
from aslap.field import store
from aslap.field.session import Session
from aslap.field.store import new_session, open_session, recover, step_session
from aslap.gp.batch import BatchCovarianceGP, BatchGP

from .conftest import centre_start, readings_at
from .test_session import _interrupted_step

TEAM = "z1:1,z2:1"


def snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def _new(tmp_path: Path, model_dir: Path, model, name: str = "s", **kw) -> Path:
    start = centre_start(model)
    new_session(tmp_path / name, model_dir, team=TEAM, starts=[start, start], **kw)
    return tmp_path / name


def _leg(model, folder: Path, t: float, per: int = 3) -> pd.DataFrame:
    """``per`` readings per boat at its waypoint (the truth), one second apart."""
    sess, _ = open_session(folder)
    frame = readings_at(model, sess, t)
    return pd.concat(
        [frame.assign(time=t + j, value=frame.value + 0.01 * j) for j in range(per)],
        ignore_index=True,
    )


def _run(model, folder: Path, steps: int, per: int = 3) -> None:
    for t in range(steps):
        step_session(folder, _leg(model, folder, 100.0 * t, per))


# ---------------------------------------------------------------------- the lock
def _holder(folder: Path, seconds: float) -> subprocess.Popen:
    """A process that holds the writers' lock for ``seconds`` (prints once it has it)."""
    code = (
        "import sys, time\n"
        "from aslap.field.lock import writer_lock\n"
        "with writer_lock(sys.argv[1], 'aslap session step'):\n"
        "    print('held', flush=True)\n"
        "    time.sleep(float(sys.argv[2]))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(folder), str(seconds)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_is_refused_and_touches_nothing(tmp_path, model_dir, model, capsys):
    folder = _new(tmp_path, model_dir, model)
    readings = tmp_path / "r.csv"
    _leg(model, folder, 0.0).to_csv(readings, index=False)
    proc = _holder(folder, 30)
    try:
        before = snapshot(folder)
        capsys.readouterr()
        code = main(["session", "step", str(folder), "--readings", str(readings)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2
        assert len(err) == 1
        assert err[0].startswith(
            f"error: {folder} is in use by pid {proc.pid} (aslap session step since "
        )
        assert snapshot(folder) == before
    finally:
        proc.kill()
        proc.wait()
    # the killed holder's lock blocks nobody
    assert main(["session", "step", str(folder), "--readings", str(readings)]) == 0
    assert not (folder / ".lock").exists()


def test_a_writer_waits_for_the_lock(tmp_path, model_dir, model):
    folder = _new(tmp_path, model_dir, model)
    frame = _leg(model, folder, 0.0)
    proc = _holder(folder, 1.0)
    tic = time.monotonic()
    step_session(folder, frame, wait=20)
    assert time.monotonic() - tic > 0.5  # it waited for the holder
    proc.wait()
    assert open_session(folder)[0].steps == 1


def test_two_concurrent_steps_lose_nothing(tmp_path, model_dir, model):
    """Both commands either step (each one's readings kept) or one is refused: never
    both saying "step 2" with one's readings lost."""
    folder = _new(tmp_path, model_dir, model)
    step_session(folder, _leg(model, folder, 0.0))
    paths = []
    for i, t in enumerate((100.0, 200.0)):
        paths.append(tmp_path / f"r{i}.csv")
        _leg(model, folder, t, per=2 + 38 * i).to_csv(paths[-1], index=False)
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "aslap", "session", "step", str(folder), "--readings", str(p)]
            + ["--wait", "60"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for p in paths
    ]
    outs = [p.communicate() for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    steps = sorted(int(o.split(":")[0].split()[-1]) for o, _ in outs)
    assert steps == [2, 3]
    sess, _ = open_session(folder)
    assert sess.steps == 3 and sess.n_readings == 6 + 4 + 80


# ---------------------------------------------------------------------- durability
def test_atomic_write_syncs_in_order_and_follows_the_umask(tmp_path, monkeypatch):
    calls = []
    fsync, replace = os.fsync, os.replace

    def record_fsync(fd):
        calls.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        fsync(fd)

    def record_replace(a, b):
        calls.append(("replace", str(a), str(b)))
        replace(a, b)

    monkeypatch.setattr(os, "fsync", record_fsync)
    monkeypatch.setattr(os, "replace", record_replace)
    target = tmp_path / "x.json"
    old = os.umask(0o027)
    try:
        aio.atomic_write(target, lambda p: p.write_text("{}"))
    finally:
        os.umask(old)
    tmp = calls[0][1]
    assert Path(tmp).parent == tmp_path and Path(tmp).name.startswith(".x.json.")
    assert calls == [
        ("fsync", tmp),  # the data
        ("fsync", str(tmp_path)),  # the temporary name
        ("replace", tmp, str(target)),
        ("fsync", str(tmp_path)),  # the new name
    ]
    assert target.stat().st_mode & 0o777 == 0o640


def test_a_step_syncs_the_log_before_the_state_names_it(tmp_path, model_dir, model, monkeypatch):
    folder = _new(tmp_path, model_dir, model)
    frame = _leg(model, folder, 0.0)
    calls = []
    fsync, replace = os.fsync, os.replace
    monkeypatch.setattr(
        os,
        "fsync",
        lambda fd: (
            calls.append(("fsync", Path(os.readlink(f"/proc/self/fd/{fd}")).name)),
            fsync(fd),
        ),
    )
    monkeypatch.setattr(
        os, "replace", lambda a, b: (calls.append(("replace", Path(b).name)), replace(a, b))
    )
    step_session(folder, frame)
    log = calls.index(("fsync", "readings.csv"))
    history = calls.index(("fsync", "history.f64"))
    checkpoint = next(
        i for i, c in enumerate(calls) if c[0] == "replace" and c[1].startswith("belief-")
    )
    state = calls.index(("replace", "state.json"))
    assert log < history < checkpoint < state
    assert calls[state - 1] == ("fsync", folder.name)  # the folder, before the rename
    assert calls[state + 1] == ("fsync", folder.name)  # and after


def test_written_files_follow_the_umask(tmp_path, model_dir, model):
    old = os.umask(0o002)
    try:
        folder = _new(tmp_path, model_dir, model)
        step_session(folder, _leg(model, folder, 0.0))
    finally:
        os.umask(old)
    assert folder.stat().st_mode & 0o777 == 0o775
    for p in folder.rglob("*"):
        if p.is_file():
            assert p.stat().st_mode & 0o777 == 0o664, p


# ---------------------------------------------------------------------- recovery
@pytest.mark.parametrize("damage", ["missing", "empty", "half", "garbage"])
def test_recover_rebuilds_the_uninterrupted_session(tmp_path, model_dir, model, damage, capsys):
    folder = _new(tmp_path, model_dir, model)
    _run(model, folder, 12)
    expected = snapshot(folder)
    state = folder / "state.json"
    text = state.read_bytes()
    if damage == "missing":
        state.unlink()
    else:
        state.write_bytes(
            {"empty": b"", "half": text[: len(text) // 2], "garbage": b"[1, 2]"}[damage]
        )
    damaged = snapshot(folder)
    capsys.readouterr()
    code = main(["session", "status", str(folder)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert f"aslap session recover {folder}" in err[0]
    assert snapshot(folder) == damaged
    assert main(["session", "recover", str(folder)]) == 0
    assert snapshot(folder) == expected


def test_recover_takes_a_log_whose_last_step_was_not_committed(tmp_path, model_dir, model):
    """A step killed after its log append and before its commit: recovery counts it,
    as the rerun of that step would have; a line cut in half is no reading."""
    folder = _new(tmp_path, model_dir, model)
    _run(model, folder, 3)
    other = tmp_path / "other"
    shutil.copytree(folder, other)
    step_session(other, _leg(model, other, 300.0))
    log = (other / "readings.csv").read_bytes()
    (folder / "readings.csv").write_bytes(log + b"1,12345.0,45.")
    (folder / "state.json").unlink()
    recover(folder)
    assert snapshot(folder) == snapshot(other)


# ---------------------------------------------------------------------- the checkpoint
def test_the_checkpoint_is_bit_identical_to_a_replay(tmp_path, model_dir, model):
    folder = _new(tmp_path, model_dir, model)
    _run(model, folder, 8)
    a, _ = open_session(folder)
    for p in folder.glob("belief-*.npz"):
        p.unlink()
    b, _ = open_session(folder)  # rebuilt from the log
    for fa, fb in zip(a.belief.fields, b.belief.fields, strict=True):
        assert type(fa) is type(fb)
        for k, v in fa.state_arrays().items():
            np.testing.assert_array_equal(v, fb.state_arrays()[k], err_msg=k)
    ma, aa = a.state()
    mb, ab = b.state()
    assert ma == mb and aa.keys() == ab.keys()
    for k in aa:
        np.testing.assert_array_equal(aa[k], ab[k], err_msg=k)
    for x, y in zip(a.history, b.history, strict=True):
        assert x[0] == y[0]
        np.testing.assert_array_equal(x[1], y[1])
        np.testing.assert_array_equal(x[2], y[2])


def test_a_damaged_checkpoint_is_rebuilt_from_the_log(tmp_path, model_dir, model):
    folder = _new(tmp_path, model_dir, model)
    _run(model, folder, 4)
    other = tmp_path / "other"
    shutil.copytree(folder, other)
    (ck,) = folder.glob("belief-*.npz")
    ck.write_bytes(ck.read_bytes()[:100])
    frame = _leg(model, other, 400.0)
    step_session(folder, frame)
    step_session(other, frame)
    assert snapshot(folder) == snapshot(other)


# ---------------------------------------------------------------------- session new
def test_a_failed_session_new_leaves_nothing(tmp_path, model_dir, model, monkeypatch):
    def boom(folder, session, source):
        (folder / "half").write_text("x")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store, "_build", boom)
    with pytest.raises(OSError):
        _new(tmp_path, model_dir, model)
    assert sorted(os.listdir(tmp_path)) == []
    monkeypatch.undo()
    folder = _new(tmp_path, model_dir, model)  # the rerun is not refused
    assert (folder / "state.json").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["s"]


# ---------------------------------------------------------------------- readings
def test_readings_in_one_cell_are_one_exact_observation(tmp_path, model_dir, model):
    """k readings of a sensor in one cell, told at once, are one observation of their
    mean with noise σ²/k: the same posterior as the k readings one by one (a dense
    solve, R&W eq. 2.22–2.24)."""
    w = model.world
    start = centre_start(model)
    sess = Session.create(model, {"z1": 1, "z2": 1}, [start, start], correlation=False)
    rng = np.random.default_rng(5)
    cells = np.array([w.grid.center_cell(), 0, 0, 0, 0, 7])
    lat, lon = model.cell_degrees(cells)
    values = w.scalers["z1"].inverse(0.5 + 0.1 * rng.standard_normal(len(cells)))
    frame = pd.DataFrame(
        {"robot": 0, "time": np.arange(6.0), "lat": lat, "lon": lon, "value": values}
    )
    sess.tell(frame)
    field = sess.belief.fields[0]
    assert field.n_observations == 3  # three cells
    m = w.spatial[0]
    X = w.grid.centres[cells]
    y = w.scalers["z1"].transform(values)
    K = m.kernel(X, X) + m.noise * np.eye(len(cells))
    Ks = m.kernel(w.grid.centres, X)
    mean = m.mean + Ks @ np.linalg.solve(K, y - m.mean)
    var = m.kernel.diag(w.grid.centres) - np.einsum("ij,ji->i", Ks, np.linalg.solve(K, Ks.T))
    np.testing.assert_allclose(field.mean[0], mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(field.var[0], var, rtol=0, atol=1e-10)


def test_older_readings_count_without_moving_the_robot(tmp_path, model_dir, model, capsys):
    folder = _new(tmp_path, model_dir, model)
    step_session(folder, _leg(model, folder, 1000.0))
    sess, _ = open_session(folder)
    frame = readings_at(model, sess, 10.0)  # a clock reset
    path = tmp_path / "old.csv"
    frame.to_csv(path, index=False)
    capsys.readouterr()
    assert main(["session", "step", str(folder), "--readings", str(path)]) == 0
    err = capsys.readouterr().err
    assert "note: took 2 reading(s) older than their robot's latest one" in err
    after, _ = open_session(folder)
    assert after.n_readings == sess.n_readings + 2
    np.testing.assert_array_equal(after.position, sess.position)


def test_zone_less_times_need_a_zone(tmp_path, model_dir, model, capsys):
    folder = _new(tmp_path, model_dir, model)
    sess, _ = open_session(folder)
    frame = readings_at(model, sess, 0.0)
    frame["time"] = ["2026-06-01T10:00:00", "2026-06-01T10:00:01"]
    path = tmp_path / "r.csv"
    frame.to_csv(path, index=False)
    before = snapshot(folder)
    capsys.readouterr()
    assert main(["session", "step", str(folder), "--readings", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no zone" in err[0] and "--timezone" in err[0]
    assert snapshot(folder) == before
    args = ["session", "step", str(folder), "--readings", str(path)]
    assert main([*args, "--timezone", "America/Toronto"]) == 0
    log = pd.read_csv(folder / "readings.csv")
    # 10:00 EDT is 14:00 UTC
    assert log.time.tolist() == [1780322400.0, 1780322401.0]
    # a zone recorded at session new does the same
    zoned = _new(tmp_path, model_dir, model, "z", timezone="America/Toronto")
    assert json.loads((zoned / "session.json").read_text())["timezone"] == "America/Toronto"
    assert main(["session", "step", str(zoned), "--readings", str(path)]) == 0
    assert pd.read_csv(zoned / "readings.csv").time.tolist() == log.time.tolist()


def test_nanosecond_epochs_are_seconds(tmp_path, model_dir, model):
    folder = _new(tmp_path, model_dir, model)
    sess, _ = open_session(folder)
    frame = readings_at(model, sess, 0.0)
    frame["time"] = np.array([1780322587_000000000, 1780322588_500000000], dtype=np.int64)
    path = tmp_path / "r.csv"
    frame.to_csv(path, index=False)
    step_session(folder, path)
    assert pd.read_csv(folder / "readings.csv").time.tolist() == [1780322587.0, 1780322588.5]


def test_hours_of_readings_in_one_file(tmp_path, model_dir, model):
    """29 000 readings (a 1 Hz sonde on four boats for two hours) in one tell: taken,
    as one observation per sensor and cell."""
    start = centre_start(model)
    folder = tmp_path / "s"
    new_session(folder, model_dir, team="z1:2,z2:2", starts=[start] * 4)
    w = model.world
    rng = np.random.default_rng(1)
    n = 29_000
    robot = np.repeat(np.arange(4), n // 4 + 1)[:n]
    cells = rng.integers(0, w.grid.n_cells, n)
    lat, lon = model.cell_degrees(cells)
    kinds = np.array([0, 0, 1, 1])[robot]
    z = w.truth[cells, kinds] + 0.01 * rng.standard_normal(n)
    value = np.where(kinds == 0, w.scalers["z1"].inverse(z), w.scalers["z2"].inverse(z))
    frame = pd.DataFrame(
        {"robot": robot, "time": 1e9 + np.arange(n) / 4, "lat": lat, "lon": lon, "value": value}
    )
    path = tmp_path / "big.csv"
    frame.to_csv(path, index=False)
    sess, report, _ = step_session(folder, path)
    assert report.accepted == n
    m = sess.belief.fields[0].n_observations
    assert m <= 2 * w.grid.n_cells  # its cells and the other sensor's pseudo-readings
    again, _ = open_session(folder)
    assert again.n_readings == n


# ---------------------------------------------------------------------- GP forms
def test_the_whitened_form_turns_into_the_covariance_form(model):
    w = model.world
    rng = np.random.default_rng(2)
    a = make_form(w, 0, 2, 4, (), "whitened")
    b = make_form(w, 0, 2, 4, (), "covariance")
    n = w.grid.n_cells
    for _ in range(3):
        cells = rng.integers(0, n, (2, 5))
        y = rng.standard_normal((2, 5))
        noise = np.full((2, 5), 0.01)
        a.add(cells, y, noise.copy())
        b.add(cells, y, noise.copy())
    c = a.to_covariance()
    assert isinstance(c, BatchCovarianceGP)
    probe = rng.integers(0, n, (2, 4))
    for x in (c, b):
        np.testing.assert_allclose(x.mean, a.mean, atol=1e-10)
        np.testing.assert_allclose(x.var, a.var, atol=1e-10)
        np.testing.assert_allclose(x.cross_covariance(probe), a.cross_covariance(probe), atol=1e-10)
    cells, y = rng.integers(0, n, (2, 3)), rng.standard_normal((2, 3))
    c.add(cells, y, np.full((2, 3), 0.02))
    b.add(cells, y, np.full((2, 3), 0.02))
    np.testing.assert_allclose(c.mean, b.mean, atol=1e-10)
    np.testing.assert_allclose(c.var, b.var, atol=1e-10)
    # the rule: V until the observations outnumber ratio × size
    rule = FormRule(covariance_ratio=0.01)
    assert isinstance(settle(make_form(w, 0, 1, 4, (), "whitened"), rule), BatchGP)
    assert isinstance(settle(a, rule), BatchCovarianceGP)


def test_a_long_session_grows_into_the_covariance_form(tmp_path, model_dir, model):
    rule = FormRule(covariance_ratio=0.25)  # sooner than by default, for a short test
    folder = _new(tmp_path, model_dir, model, rule=rule, horizon=1)
    sess, _ = open_session(folder)
    assert isinstance(sess.belief.fields[0], BatchGP)
    size = sess.belief.fields[0].prior.size
    rng = np.random.default_rng(3)
    w = model.world
    n = 3 * size
    cells = rng.choice(w.grid.n_cells, n)
    lat, lon = model.cell_degrees(cells)
    frame = pd.DataFrame(
        {"robot": 0, "time": np.arange(n, dtype=float), "lat": lat, "lon": lon, "value": 0.5}
    )
    live = Session.create(
        model, {"z1": 1, "z2": 1}, [centre_start(model)] * 2, rule=rule, horizon=1
    )
    for part in np.array_split(np.arange(n), 6):
        step_session(folder, frame.iloc[part])
        live.tell(frame.iloc[part])
        live.ask()
    sess, _ = open_session(folder)
    assert isinstance(sess.belief.fields[0], BatchCovarianceGP)
    np.testing.assert_array_equal(sess.latent()[0], live.latent()[0])
    np.testing.assert_array_equal(sess.waypoints, live.waypoints)


def test_kill_9_mid_step_then_recover(tmp_path, model_dir, model):
    """A step killed at a random moment, state.json then lost: recover gives a session
    that steps on."""
    folder = _new(tmp_path, model_dir, model)
    _run(model, folder, 2)
    readings = tmp_path / "r.csv"
    _leg(model, folder, 500.0).to_csv(readings, index=False)
    _interrupted_step(folder, readings, 1.5)
    (folder / "state.json").unlink(missing_ok=True)
    sess = recover(folder)
    assert sess.steps in (2, 3)
    step_session(folder, readings)


def test_a_session_from_before_checkpoints_is_brought_up_to_date(
    tmp_path, model_dir, model, capsys
):
    """A folder as the previous aslap wrote it (no schema in state.json, no checkpoint,
    no history.f64): one line naming recover, which brings it up to date."""
    folder = _new(tmp_path, model_dir, model)
    _run(model, folder, 3)
    expected = snapshot(folder)
    state = json.loads((folder / "state.json").read_text())
    for key in ("schema", "checkpoint", "history_rows"):
        del state[key]
    (folder / "state.json").write_text(json.dumps(state))
    for p in [*folder.glob("belief-*.npz"), folder / "history.f64"]:
        p.unlink()
    capsys.readouterr()
    assert main(["session", "status", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "older aslap" in err[0] and "aslap session recover" in err[0]
    assert main(["session", "recover", str(folder)]) == 0
    assert snapshot(folder) == expected
