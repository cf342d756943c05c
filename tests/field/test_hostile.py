"""A model folder that others damaged, or wrote to do harm, is data: it loads or is
refused with one line naming it, and nothing it names outside the folder is read,
written or created (issue 16)."""

import json
import shutil
import tempfile
from pathlib import Path

import shapely
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from aslap.cli import main
from aslap.errors import InputError
from aslap.field.model import MANIFEST, Model
from tests.hostile import json_mutations, mutated_text, targeted_mutations

from .conftest import centre_start

LINE = shapely.to_wkb(shapely.LineString([(0, 0), (1, 1)]), hex=True)
POINT = shapely.to_wkb(shapely.Point(0, 0), hex=True)
# A name of the form the model writes, linked to a file outside the folder.
LINKED = "arrays-0123456789abcdef.npz"
TRUSTED = [("arrays", "file"), ("arrays", "sha256"), ("area", "region_wkb")]
TRUSTED += [("area", "exclusions_wkb"), ("grid", "shape"), ("survey", "crs")]


def files(root: Path) -> dict[str, bytes]:
    """Every file and link under ``root``, with its content (a link: its target)."""
    return {
        str(p.relative_to(root)): str(p.readlink()).encode() if p.is_symlink() else p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_symlink() or p.is_file()
    }


def hostile_tree(root: Path, model_dir: Path) -> tuple[Path, list]:
    """``root/model`` (a copy of the model in ``model_dir``, plus a link out of it) and
    ``root/sibling`` (a copy of the arrays file, which would load, and a sentinel);
    returns the model folder and the names and paths that point out of it."""
    folder = root / "model"
    shutil.copytree(model_dir, folder)
    real = json.loads((folder / MANIFEST).read_text())["arrays"]["file"]
    sibling = root / "sibling"
    sibling.mkdir()
    shutil.copyfile(folder / real, sibling / real)
    (sibling / "sentinel.txt").write_text("untouched")
    (folder / LINKED).symlink_to(sibling / real)
    escapes = [f"../sibling/{real}", str(sibling / real), str((folder / real).resolve())]
    escapes += [LINKED, f"../model/{real}", str(sibling), LINE, POINT, "zz", "00"]
    return folder, escapes


def assert_one_line_naming(exc: InputError, folder: Path) -> None:
    message = str(exc)
    assert type(exc) is InputError
    assert "\n" not in message and message.startswith(f"model {folder}: "), message


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_a_damaged_manifest_loads_or_is_refused_in_one_line(model_dir, data):
    doc = json.loads((model_dir / MANIFEST).read_text())
    real = doc["arrays"]["file"]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        folder, escapes = hostile_tree(root, model_dir)
        mutation = st.one_of(json_mutations(extra=escapes), targeted_mutations(TRUSTED, escapes))
        mutations = data.draw(st.lists(mutation, min_size=1, max_size=3), label="mutations")
        text = mutated_text(doc, mutations)
        (folder / MANIFEST).write_text(text)
        before = files(root)
        try:
            Model.load(folder)
        except InputError as exc:
            assert_one_line_naming(exc, folder)
            event(str(exc).removeprefix(f"model {folder}: ")[:24])
        else:
            event("loads")
            # Only the real arrays file, in the folder, loads: no name led elsewhere.
            assert json.loads(text)["arrays"]["file"] == real
        assert files(root) == before


def test_the_cli_refuses_a_hostile_model_in_one_line(tmp_path, model_dir, model, capsys):
    lat, lon = centre_start(model)
    folder, _ = hostile_tree(tmp_path, model_dir)
    doc = json.loads((folder / MANIFEST).read_text())
    real = doc["arrays"]["file"]
    cases = [
        (("arrays", "file"), f"../sibling/{real}", "names the arrays file '../sibling/"),
        (("arrays", "file"), str((folder / real).resolve()), "expected arrays-<16 hex digits>"),
        (("arrays", "file"), LINKED, "points outside"),
        (("area", "region_wkb"), LINE, "is a LineString, not a polygon"),
        (("grid", "shape"), [10**30, 1], "the water mask"),
    ]
    for (section, key), value, message in cases:
        bad = dict(doc, **{section: dict(doc[section], **{key: value})})
        (folder / MANIFEST).write_text(json.dumps(bad))
        before = files(tmp_path)
        out = tmp_path / "dest"
        args = ["session", "new", "--model", str(folder), "--team", "z1:1"]
        capsys.readouterr()
        assert main(args + ["--start", f"{lat},{lon}", "--out", str(out)]) == 2, value
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"error: model {folder}: "), err
        assert message in err[0], err
        assert not out.exists() and files(tmp_path) == before
