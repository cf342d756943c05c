"""The unit store: one checksummed JSON file per finished (setting, trial), written
atomically, read back only if intact."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from aslap.io import digest_of, write_json
from aslap.sweep.spec import Setting


def _unit_path(out: Path, setting: Setting, trial: int) -> Path:
    return out / "units" / setting.key[:16] / f"trial-{trial:05d}.json"


def world_path(out: Path, setting: Setting) -> Path:
    """Where a setting's world description and oracle floor are kept."""
    return out / "units" / setting.key[:16] / "world.json"


def write_unit(out: Path, setting: Setting, trial: int, result: dict[str, Any]) -> None:
    """One finished unit: its results per condition, with a checksum, atomically."""
    payload = {"setting": setting.key, "trial": trial, "result": result}
    path = _unit_path(out, setting, trial)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, {**payload, "sha256": digest_of(payload)})


def read_unit(out: Path, setting: Setting, trial: int) -> dict[str, Any] | None:
    """A finished unit's result, or None if it is missing or damaged (then recomputed)."""
    path = _unit_path(out, setting, trial)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        digest = data.pop("sha256")
        if digest != digest_of(data) or data["setting"] != setting.key or data["trial"] != trial:
            return None
        return data["result"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
