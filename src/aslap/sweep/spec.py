"""Sweep specifications: a TOML file's settings, resolved, each with its results key."""

from __future__ import annotations

import dataclasses
import itertools
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aslap.config import (
    ExperimentConfig,
    MissionConfig,
    ScenarioConfig,
    parse_budget_per_robot,
    parse_grid,
    to_dict,
)
from aslap.errors import InputError
from aslap.io import digest_of

_SECTIONS = {"scenario": ScenarioConfig, "mission": MissionConfig}
_EXPERIMENT_KEYS = ("trials", "conditions")


@dataclass(frozen=True)
class Setting:
    """One resolved experiment setting of a sweep.

    Attributes
    ----------
    name : str
        A label from the swept parameters (``"base"`` when nothing is swept).
    params : dict
        The swept parameters, dotted keys (``"mission.objective"``) to values.
    config : ExperimentConfig
    key : str
        Hex digest identifying the setting's results.
    """

    name: str
    params: dict[str, Any]
    config: ExperimentConfig
    key: str


def setting_key(config: ExperimentConfig) -> str:
    """SHA-256 of the canonical JSON of everything that determines a trial's result."""
    resolved = to_dict(config)
    resolved.pop("trials")
    resolved.pop("workers")
    resolved["mission"].pop("correlation")  # set per condition by the experiment
    # Options added later enter the key only when set, so the settings of before keep
    # their keys (and their finished units).
    unset_budget = (("budget", None), ("budget_per_robot", []), ("recover", []))
    unset_latent = (
        ("latent_samples", 0),
        ("latent_dwell", 2),
        ("latent_rule", "plan"),
        ("discrepancy", "off"),
        ("online_kernels", "off"),
        ("goal", "map"),
        ("plan_for", "goal"),
    )
    later = (*unset_budget, ("reserve", None), ("budget_rule", "plan"), *unset_latent)
    for name, unset in later:
        if resolved["mission"].get(name) == unset:
            resolved["mission"].pop(name)
    if resolved["scenario"].get("mission_day") == 0.0:
        resolved["scenario"].pop("mission_day")
    return digest_of(resolved)


def make_setting(config: ExperimentConfig, params: dict[str, Any] | None = None) -> Setting:
    params = dict(params or {})
    name = "_".join(f"{k.split('.')[-1]}-{label(v)}" for k, v in params.items()) or "base"
    # A folder name: letters, digits and . + - _ only.
    name = re.sub(r"[^A-Za-z0-9.+_-]", "-", name)
    return Setting(name, params, config, setting_key(config))


def label(v: Any) -> str:
    if isinstance(v, list | tuple):
        return "+".join(map(str, v))
    return str(v)


def _coerce(section: str, key: str, value: Any) -> Any:
    """TOML values to the configuration's types (grids and observable lists)."""
    if section == "scenario" and key == "grid" and isinstance(value, str):
        return parse_grid(value)
    if section == "scenario" and key in ("grid", "observables") and isinstance(value, list):
        return tuple(value)
    if section == "scenario" and key == "observables" and isinstance(value, str):
        return tuple(p.strip() for p in value.split(",") if p.strip())
    if section == "mission" and key == "budget_per_robot":
        if isinstance(value, str):  # "0=800,1=600", as on the command line
            return parse_budget_per_robot(value)
        if isinstance(value, dict):  # a TOML table {0 = 800, 1 = 600} (keys are strings)
            return parse_budget_per_robot(",".join(f"{k}={v}" for k, v in value.items()))
    if section == "mission" and key == "recover":
        return (value,) if isinstance(value, str) else tuple(value)
    return value


def _fields(section: str) -> tuple[str, ...]:
    names = tuple(f.name for f in dataclasses.fields(_SECTIONS[section]))
    return tuple(n for n in names if n != "correlation")


def load_sweep(path: Path) -> list[Setting]:
    """The settings a sweep file names, in a fixed order (the sweep lists' product in the
    order the lists are written)."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise InputError(f"--config {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--config {path}: cannot read it ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"--config {path}: not valid TOML ({exc})") from None
    where = f"--config {path}"
    valid_sections = (*_SECTIONS, "experiment", "sweep")
    for section in doc:
        if section not in valid_sections:
            raise InputError(
                f"{where}: unknown section [{section}]; valid: {', '.join(valid_sections)}"
            )
    base: dict[str, dict[str, Any]] = {s: {} for s in _SECTIONS}
    for section in _SECTIONS:
        for key, value in doc.get(section, {}).items():
            if key not in _fields(section):
                raise InputError(
                    f"{where}: unknown key {key!r} in [{section}]; valid: "
                    f"{', '.join(_fields(section))}"
                )
            base[section][key] = _coerce(section, key, value)
    experiment = dict(doc.get("experiment", {}))
    for key in experiment:
        if key not in _EXPERIMENT_KEYS:
            raise InputError(
                f"{where}: unknown key {key!r} in [experiment]; valid: "
                f"{', '.join(_EXPERIMENT_KEYS)}"
            )
    if "conditions" in experiment:
        experiment["conditions"] = tuple(experiment["conditions"])
    lists: list[tuple[str, str, list[Any]]] = []
    for dotted, values in doc.get("sweep", {}).items():
        section, _, key = dotted.partition(".")
        if section not in _SECTIONS or key not in _fields(section):
            valid = [f"{s}.{k}" for s in _SECTIONS for k in _fields(s)]
            raise InputError(f"{where}: unknown sweep key {dotted!r}; valid: {', '.join(valid)}")
        if not isinstance(values, list) or not values:
            raise InputError(f"{where}: sweep key {dotted!r} needs a non-empty list of values")
        lists.append((section, key, values))
    settings = []
    for combo in itertools.product(*(v for _, _, v in lists)) if lists else [()]:
        sections = {s: dict(base[s]) for s in _SECTIONS}
        params = {}
        for (section, key, _), value in zip(lists, combo, strict=True):
            sections[section][key] = _coerce(section, key, value)
            params[f"{section}.{key}"] = value
        try:
            config = ExperimentConfig(
                scenario=ScenarioConfig(**sections["scenario"]),
                mission=MissionConfig(**sections["mission"]),
                **experiment,
            )
        except TypeError as exc:
            raise InputError(f"{where}: {exc}") from None
        settings.append(make_setting(config, params))
    keys = [s.key for s in settings]
    if len(set(keys)) != len(keys):
        raise InputError(f"{where}: two swept settings resolve to the same configuration")
    return settings
