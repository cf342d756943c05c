"""A session folder that others damaged, or wrote to do harm, is data: ``session status``
and ``session step`` either work or are refused with one ``error:`` line (exit 2), a
refusal leaves the folder byte for byte as it was, a reader never writes, and nothing
that ``session.json`` or ``state.json`` names outside the folder is read, written or
created (issue 16)."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from aslap.cli import main
from aslap.field.store import new_session, step_session
from tests.hostile import json_mutations, mutated_text, targeted_mutations

from .conftest import centre_start, readings_at

# A name of the form a checkpoint has, linked to a file outside the folder.
LINKED = "belief-0123456789abcdef.npz"
# Counts and sizes: below, at and far beyond what fits (no horizon of 10⁸ to 10¹²,
# which a machine may try to allocate).
NUMBERS = [-1, 0, 1, 3, 10**6, 2**63, -(2**63), 10**30, 1e308, 0.5, float("nan"), True, "3"]
LISTS = [[], [0], [0, 0, 0], [-1, 5], [10**6, 0], [0.5, 1.5], ["1", "2"], [None, None], {}]
TEAMS = [[["z1", 1]], [["z1", -1], ["z2", 1]], [["nope", 1], ["z2", 1]], [["z1", 10**6]]]
TEAMS += [[["z1", 0], ["z2", 2]], [["z2", 1], ["z1", 1]], [[], []], "z1:1,z2:1", None]
RNGS = [
    None,
    [],
    {"bit_generator": "MT19937"},
    {"bit_generator": "PCG64", "state": {"state": -1, "inc": 1}},
    {"bit_generator": "PCG64", "state": {"state": 2**200, "inc": 1}},
    {"bit_generator": "PCG64", "state": {"state": 1.5, "inc": "x"}, "has_uint32": 0},
    {"bit_generator": "PCG64", "state": [], "has_uint32": 0, "uinteger": 0},
]
ZONES = ["../../etc/localtime", "/etc/localtime", "Europe/../../../etc/passwd", "UTC", 5]
OBJECTS = [[], "x", {}, None, {"horizon": 5}, {"covariance_ratio": 1.0, "extra": 1}]


def targets(name: str, escapes: list) -> list[tuple[list[tuple[str, ...]], list]]:
    """The places in ``name`` that a reader trusts most, each with values meant for it
    (``escapes``: names and paths that point out of the session)."""
    if name == "state.json":
        counts = [("step",), ("log_rows",), ("log_bytes",), ("history_rows",)]
        counts += [("latent_rows",), ("latent_bytes",)]
        rng = [("plan_rng", "state", "state"), ("plan_rng", "state", "inc")]
        rng += [("plan_rng", "has_uint32"), ("plan_rng", "uinteger"), ("plan_rng", "bit_generator")]
        return [
            ([("checkpoint", "file")], escapes),
            ([("checkpoint", "sha256"), ("checkpoint",)], ["", "00" * 32, 5, None, {}]),
            (counts, NUMBERS),
            ([("waypoints",), ("gains",)], LISTS),
            ([("plan_rng",)], RNGS),
            (rng, [*NUMBERS, "PCG64", "MT19937"]),
        ]
    numbers = [("seed",), ("mission", "horizon"), ("mission", "lookahead_depth")]
    numbers += [("form_rule", k) for k in ("covariance_ratio", "covariance_bytes")]
    numbers += [("form_rule", "sparse_from_cells"), ("mission", "quadrature_points")]
    numbers += [("discrepancy_prior", k) for k in ("variance", "length_scale", "white")]
    return [
        ([("team",)], TEAMS),
        ([("start_cells",)], LISTS),
        (numbers, [*NUMBERS, None, "x"]),
        ([("mission",), ("form_rule",)], OBJECTS),
        ([("mission", "planner"), ("timezone",), ("model_source",)], [*ZONES, *escapes]),
        ([("mission", "discrepancy"), ("discrepancy_prior",)], ["off", "survey", None, *OBJECTS]),
    ]


def tree(root: Path) -> dict[str, bytes]:
    """Every path under ``root``: a file's content, a link's target, a folder's mark."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(root))] = b"-> " + str(p.readlink()).encode()
        elif p.is_dir():
            out[str(p.relative_to(root)) + "/"] = b""
        else:
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


def outside(root: Path) -> dict[str, bytes]:
    """:func:`tree` of ``root`` but the session ``root/s``."""
    return {k: v for k, v in tree(root).items() if not k.startswith("s/")}


@pytest.fixture(scope="module")
def session_source(tmp_path_factory, model_dir, model):
    """A session folder after one step, and two readings files: those of its next step
    and those it has taken already (a step that takes nothing)."""
    root = tmp_path_factory.mktemp("hostile-session")
    start = centre_start(model)
    sess = new_session(root / "s", model_dir, team="z1:1,z2:1", starts=[start, start])
    taken = readings_at(model, sess, 0.0)
    step_session(root / "s", taken)
    readings = {"r.csv": readings_at(model, sess, 1.0), "taken.csv": taken}
    for name, frame in readings.items():
        frame.to_csv(root / name, index=False)
    return root / "s", [root / name for name in readings]


def hostile_tree(root: Path, source: Path, readings: list[Path]) -> tuple[Path, list]:
    """``root/s`` (a copy of the session, plus a checkpoint-named link out of it),
    ``root/sibling`` (a copy of the checkpoint, which would load, of ``state.json`` and
    a sentinel) and copies of the ``readings`` files; returns the session and the names
    and paths that point out of it."""
    folder = root / "s"
    shutil.copytree(source, folder)
    for path in readings:
        shutil.copyfile(path, root / path.name)
    real = json.loads((folder / "state.json").read_text())["checkpoint"]["file"]
    sibling = root / "sibling"
    sibling.mkdir()
    shutil.copyfile(folder / real, sibling / real)
    shutil.copyfile(folder / "state.json", sibling / "state.json")
    (sibling / "sentinel.txt").write_text("untouched")
    (folder / LINKED).symlink_to(sibling / real)
    escapes = [f"../sibling/{real}", str(sibling / real), str((folder / real).resolve())]
    escapes += [LINKED, f"../s/{real}", str(sibling), str(root / "r.csv"), "../r.csv"]
    escapes += [f"./{real}", f"{real}/../{real}", str(sibling / "state.json"), "/dev/zero"]
    return folder, escapes


def run(args: list[str]) -> tuple[int, list[str]]:
    """``aslap ARGS``: the exit status and stderr's lines (an exception fails the test)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(args)
    return code, err.getvalue().splitlines()


def assert_reported(code: int, err: list[str], what: str) -> None:
    """Exit 0 with notes at most, or exit 2 with one ``error:`` line."""
    assert "Traceback" not in "\n".join(err), (what, err)
    if code == 0:
        assert all(line.startswith("note: ") for line in err), (what, err)
    else:
        assert code == 2, (what, code, err)
        assert len(err) == 1 and err[0].startswith("error: "), (what, err)


def brief(code: int, err: list[str], root: Path) -> str:
    return err[0].removeprefix("error: ").replace(str(root), "")[:40] if code else "works"


def check_commands(root: Path, folder: Path, csv: Path) -> tuple[str, str]:
    """Run ``session status`` and ``session step`` on the damaged ``folder`` and check
    what the module notes promise; returns what each did, briefly."""
    before, around = tree(folder), outside(root)
    code, err = run(["session", "status", str(folder)])
    assert_reported(code, err, "status")
    assert tree(folder) == before, "a reader wrote to the session"
    status = brief(code, err, root)

    code, err = run(["session", "step", str(folder), "--readings", str(csv)])
    assert_reported(code, err, "step")
    if code:
        assert tree(folder) == before, "a refused step changed the session"
    else:  # a step commits a session that opens again
        again, err = run(["session", "status", str(folder)])
        assert again == 0, err
    assert outside(root) == around, "something outside the session changed"
    return status, brief(code, err, root)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_a_damaged_session_works_or_is_refused_untouched(session_source, data):
    source, readings = session_source
    name = data.draw(st.sampled_from(["session.json", "state.json"]), label="file")
    csv = data.draw(st.sampled_from([p.name for p in readings]), label="readings")
    doc = json.loads((source / name).read_text())
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        folder, escapes = hostile_tree(root, source, readings)
        # One trusted place always, then anything anywhere (kind and schema included).
        aimed = st.one_of(*(targeted_mutations(p, v) for p, v in targets(name, escapes)))
        anywhere = st.one_of(json_mutations(extra=[*escapes, *NUMBERS, *LISTS, *RNGS]), aimed)
        mutations = [data.draw(aimed, label="aimed")]
        mutations += data.draw(st.lists(anywhere, max_size=2), label="more")
        (folder / name).write_text(mutated_text(doc, mutations))
        status, step = check_commands(root, folder, root / csv)
        event(f"status: {status}")
        event(f"step: {step}")


# Damage the property test found (each once made a step raise, or cut or padded the log
# or the history before the commit), kept as plain cases.
FOUND = {
    "log_bytes beyond the log": ("state.json", ("log_bytes",), 10**30),
    "log_bytes padding the log": ("state.json", ("log_bytes",), 10**6),
    "log_bytes inside the header": ("state.json", ("log_bytes",), 2),
    "history_rows beyond the history": ("state.json", ("history_rows",), 10**30),
    "history_rows padding the history": ("state.json", ("history_rows",), 1000),
    "step too big for the log": ("state.json", ("step",), 2**63),
    "step without a checkpoint": ("state.json", ("checkpoint",), None, ("step",), 10**30),
    "no log and no checkpoint": ("state.json", ("checkpoint",), None, "readings.csv"),
    "a start cell off the grid": ("session.json", ("start_cells",), [10**6, 5]),
    "a form rule of words": ("session.json", ("form_rule", "covariance_bytes"), "x"),
    "a horizon beyond memory": ("session.json", ("mission", "horizon"), 2**40),
}
# Damage a session survives (the log is the truth), which once made a step that
# accepts nothing raise; it must not remove the checkpoints either.
DELETE = object()
SURVIVED = {
    "a checkpoint with no file": ("state.json", ("checkpoint", "file"), DELETE),
    "a checkpoint named outside": ("state.json", ("checkpoint", "file"), "../sibling/x.npz"),
    "a checkpoint named by a link": ("state.json", ("checkpoint", "file"), LINKED),
}


def damage(folder: Path, name: str, changes: list) -> None:
    """Apply ``changes`` to ``folder/name``: a key path and its new value (or DELETE),
    or the name of a file to remove."""
    doc = json.loads((folder / name).read_text())
    while changes:
        if isinstance(changes[0], str):  # a file to remove
            (folder / changes.pop(0)).unlink()
            continue
        (*keys, last), value, *changes = changes
        node = doc
        for key in keys:
            node = node[key]
        if value is DELETE:
            del node[last]
        else:
            node[last] = value
    (folder / name).write_text(json.dumps(doc))


@pytest.mark.parametrize("case", sorted(FOUND))
def test_damage_found_before_is_refused_untouched(session_source, tmp_path, case):
    source, readings = session_source
    name, *changes = FOUND[case]
    folder, _ = hostile_tree(tmp_path, source, readings)
    damage(folder, name, changes)
    status, step = check_commands(tmp_path, folder, tmp_path / readings[0].name)
    assert status != "works" and step != "works", (status, step)


@pytest.mark.parametrize("case", sorted(SURVIVED))
def test_damage_survived_keeps_the_checkpoints(session_source, tmp_path, case):
    source, readings = session_source
    name, *changes = SURVIVED[case]
    folder, _ = hostile_tree(tmp_path, source, readings)
    damage(folder, name, changes)
    kept = sorted(p.name for p in folder.glob("belief-*.npz"))
    status, step = check_commands(tmp_path, folder, tmp_path / "taken.csv")
    assert (status, step) == ("works", "works")
    assert sorted(p.name for p in folder.glob("belief-*.npz")) == kept
