"""Bad input to a session: one ``error:`` line, exit status 2, and every folder involved
byte for byte as it was (issue 16's table)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import shapely

from aslap.cli import main
from aslap.field.store import new_session, step_session

from .conftest import centre_start, readings_at
from .test_session_store import snapshot


def _state_cut(folder: Path) -> None:
    text = (folder / "state.json").read_bytes()
    (folder / "state.json").write_bytes(text[: len(text) // 2])


def _state_newer(folder: Path) -> None:
    doc = json.loads((folder / "state.json").read_text())
    doc["schema"] = 99
    (folder / "state.json").write_text(json.dumps(doc))


def _model_json(change):
    def damage(folder: Path) -> None:
        path = folder / "model" / "model.json"
        doc = json.loads(path.read_text())
        change(doc, folder)
        path.write_text(json.dumps(doc))

    return damage


def _arrays(name):
    def change(doc, folder):
        doc["arrays"]["file"] = name(folder) if callable(name) else name

    return change


def _region(value):
    def change(doc, folder):
        doc["area"]["region_wkb"] = value

    return change


SESSION_CASES = {
    "state.json missing": lambda f: (f / "state.json").unlink(),
    "state.json empty": lambda f: (f / "state.json").write_bytes(b""),
    "state.json cut in half": _state_cut,
    "state.json from a newer schema": _state_newer,
    "arrays name ../x.npz": _model_json(_arrays("../x.npz")),
    "arrays name absolute": _model_json(
        _arrays(lambda f: str(next((f / "model").glob("arrays-*.npz")).resolve()))
    ),
    "arrays name arrays-zz.npz": _model_json(_arrays("arrays-zz.npz")),
    "region_wkb not WKB": _model_json(_region("zz")),
    "region_wkb a point": _model_json(_region(shapely.to_wkb(shapely.Point(0, 0), hex=True))),
}


@pytest.fixture(scope="module")
def stepped(tmp_path_factory, model_dir, model):
    """A session folder after one step, and the readings of its next step."""
    root = tmp_path_factory.mktemp("bad")
    start = centre_start(model)
    sess = new_session(root / "s", model_dir, team="z1:1,z2:1", starts=[start, start])
    step_session(root / "s", readings_at(model, sess, 0.0))
    readings = root / "r.csv"
    readings_at(model, sess, 1.0).to_csv(readings, index=False)
    return root / "s", readings


def _one_error(capsys, code: int) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


@pytest.mark.parametrize("case", sorted(SESSION_CASES))
def test_a_damaged_session_is_refused_untouched(tmp_path, stepped, case, capsys):
    source, readings = stepped
    folder = tmp_path / "s"
    shutil.copytree(source, folder)
    SESSION_CASES[case](folder)
    before, around = snapshot(folder), snapshot(tmp_path)
    capsys.readouterr()
    for args in (["step", str(folder), "--readings", str(readings)], ["status", str(folder)]):
        msg = _one_error(capsys, main(["session", *args]))
        assert snapshot(folder) == before
        if case.startswith("state"):
            assert ("aslap session recover" in msg) != case.endswith("newer schema"), msg
    assert snapshot(tmp_path) == around


@pytest.mark.parametrize("case", [c for c in sorted(SESSION_CASES) if "state" not in c])
def test_session_new_on_a_damaged_model_leaves_nothing(tmp_path, model_dir, model, case, capsys):
    bad = tmp_path / "holder"
    shutil.copytree(model_dir, bad / "model")
    SESSION_CASES[case](bad)
    before = snapshot(tmp_path)
    start = centre_start(model)
    args = ["session", "new", "--model", str(bad / "model"), "--team", "z1:1,z2:1"]
    args += ["--start", f"{start[0]},{start[1]}", "--start", f"{start[0]},{start[1]}"]
    capsys.readouterr()
    _one_error(capsys, main([*args, "--out", str(tmp_path / "new")]))
    assert snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["holder"]


def test_a_second_writer_while_a_step_runs(tmp_path, stepped, capsys):
    source, readings = stepped
    folder = tmp_path / "s"
    shutil.copytree(source, folder)
    code = (
        "import sys, time\n"
        "from aslap.field.lock import writer_lock\n"
        "with writer_lock(sys.argv[1], 'aslap session step'):\n"
        "    print('held', flush=True)\n"
        "    time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE)
    try:
        assert proc.stdout.readline().strip() == b"held"
        before = snapshot(folder)
        capsys.readouterr()
        args = ["session", "step", str(folder), "--readings", str(readings)]
        msg = _one_error(capsys, main([*args, "--wait", "0.3"]))
        assert f"is in use by pid {proc.pid} (aslap session step since" in msg
        msg = _one_error(capsys, main(["session", "recover", str(folder)]))
        assert "is in use by" in msg
        assert snapshot(folder) == before
        assert main(["session", "status", str(folder)]) == 0  # readers never wait
        assert snapshot(folder) == before
    finally:
        proc.kill()
        proc.wait()


def test_a_zone_less_time_without_a_timezone(tmp_path, stepped, capsys):
    source, readings = stepped
    folder = tmp_path / "s"
    shutil.copytree(source, folder)
    text = readings.read_text().splitlines()
    cols = text[0].split(",")
    i = cols.index("time")
    rows = [r.split(",") for r in text[1:]]
    for k, r in enumerate(rows):
        r[i] = f"2026-06-01T10:00:0{k}"
    path = tmp_path / "zoneless.csv"
    path.write_text("\n".join([text[0], *(",".join(r) for r in rows)]) + "\n")
    before = snapshot(folder)
    capsys.readouterr()
    msg = _one_error(capsys, main(["session", "step", str(folder), "--readings", str(path)]))
    assert "has no zone" in msg and "line 2" in msg
    assert snapshot(folder) == before
    msg = _one_error(
        capsys,
        main(["session", "step", str(folder), "--readings", str(path), "--timezone", "Mars/Base"]),
    )
    assert "unknown time zone" in msg
    assert snapshot(folder) == before
