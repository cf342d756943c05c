"""The house's structure: layers import downward only, no import hides in a function to
dodge a cycle, and the names the configuration accepts are the registry's."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from aslap import config
from aslap.planning.registry import OBJECTIVES, PLANNERS

SRC = Path(__file__).resolve().parents[1] / "src" / "aslap"
ROOT = SRC.parents[1]


def test_configuration_names_are_the_registrys():
    assert tuple(PLANNERS) == tuple(config.PLANNERS)
    for name, cls in PLANNERS.items():
        assert tuple(cls.options) == config.PLANNERS[name], name
    assert tuple(OBJECTIVES) == config.OBJECTIVES
    assert PLANNERS["lookahead"].default_depth == config.DEFAULT_LOOKAHEAD


def function_level_imports() -> list[str]:
    """aslap imports inside functions, outside the entry points (the package's
    ``__init__`` and ``cli/``, where lazy imports keep start-up fast)."""
    found = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC)
        if rel.parts[0] == "cli" or rel == Path("__init__.py"):
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom):
                    names = [node.module or ""] if not node.level else ["." * node.level]
                elif isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                else:
                    continue
                if any(n == "aslap" or n.startswith(("aslap.", ".")) for n in names):
                    found.append(f"{rel}:{node.lineno}")
    return found


def test_no_aslap_import_inside_a_function():
    assert function_level_imports() == []


def test_the_scan_sees_a_function_level_import(tmp_path, monkeypatch):
    # The scan above must be able to fail: a planted module with a lazy import is found.
    pkg = tmp_path / "aslap"
    pkg.mkdir()
    (pkg / "mod.py").write_text("def f():\n    from aslap.config import PLANNERS\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", pkg)
    assert function_level_imports() == ["mod.py:2"]


def test_import_contracts_hold():
    exe = Path(sys.executable).parent / "lint-imports"
    exe = exe if exe.exists() else shutil.which("lint-imports")
    if exe is None:
        pytest.fail("lint-imports (import-linter, in the test extra) is not installed")
    proc = subprocess.run(
        [str(exe), "--config", str(ROOT / "pyproject.toml")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
