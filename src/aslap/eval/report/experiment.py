"""The report of an experiment or a sweep, from the files it wrote."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

from aslap.errors import InputError
from aslap.eval.report.figures import cells_figure, coverage_figure, map_figure, mse_figure
from aslap.eval.report.goals import goal_section
from aslap.eval.report.page import Section, figure_html, grid_table, kv_table, pre_json, render
from aslap.eval.report.runs import (
    DAMAGE,
    Setting,
    damaged,
    maps_folder,
    read_map,
    read_settings,
)
from aslap.gis import units_of
from aslap.io import inside
from aslap.version import __version__


def _steps_table(settings: list[Setting]) -> str:
    T = max(len(s.summary[c]["median"]) for s in settings for c in s.conditions) - 1
    steps = [t for t in (0, 10, 25, 50, 75, 100, 150) if t <= T]
    if T not in steps:
        steps.append(T)
    rows = []
    for s in settings:
        floor = float(s.summary["oracle_floor"])
        for cond in s.conditions:
            med = s.summary[cond]["median"]
            cov = s.summary[cond].get("coverage95_median") or [math.nan]
            cells = [f"{med[t]:.5f}" if t < len(med) else "" for t in steps]
            rows.append(
                [
                    s.name,
                    cond,
                    *cells,
                    f"{med[-1] / floor:.2f}×" if floor > 0 else "",
                    f"{cov[-1]:.2f}",
                    f"{s.summary[cond].get('distinct_cells_median', float('nan')):.0f}",
                ]
            )
    head = [
        "setting",
        "condition",
        *[f"step {t}" for t in steps],
        "final / floor",
        "coverage (final)",
        "distinct cells",
    ]
    return grid_table(head, rows)


def _world_rows(world: dict[str, Any]) -> list[tuple[str, Any]]:
    g = world.get("grid", {})
    cell = g.get("cell_m", [math.nan, math.nan])
    return [
        ("data source", world.get("source", "?")),
        ("source SHA-256", world.get("source_sha256", "not recorded (older aslap)")),
        ("CRS", world.get("crs", "?")),
        ("grid (rows × cols)", " × ".join(str(v) for v in g.get("shape", []))),
        ("cell size (m)", " × ".join(f"{v:.2f}" for v in cell)),
        ("grid origin (m)", ", ".join(f"{v:.2f}" for v in g.get("origin_m", []))),
        ("water cells", g.get("water_cells", "?")),
        ("samples", world.get("samples", "?")),
        (
            "observables → latent",
            f"{', '.join(world.get('observables', []))} → {world.get('latent', '?')}",
        ),
    ]


def experiment_report(folder: Path, maps: str = "auto") -> str:
    """The HTML report of the experiment or sweep whose results are in ``folder``.

    summary.json is checked where the report needs a shape (:func:`read_settings`);
    whatever else a damaged one makes the report's code raise (:data:`DAMAGE`) is turned
    here, once, into one InputError naming the file."""
    try:
        return _experiment_report(folder, maps)
    except InputError:
        raise
    except DAMAGE as exc:
        raise damaged(folder / "summary.json", f"{type(exc).__name__}: {exc}") from None


def _experiment_report(folder: Path, maps: str) -> str:
    settings, top = read_settings(folder)
    settings = [s for s in settings if s.conditions]
    latent = settings[0].summary["world"]["latent"]
    kind = "sweep" if "settings" in top else "experiment"
    trials = ", ".join(f"{s.name}: {s.summary['trials_done']}" for s in settings)
    sections = [
        Section(
            "Error",
            "error",
            [
                "<p class='note'>Median MSE of φ̂'s mean against the truth over all water "
                "cells, with the 25–75 % band over trials; the oracle floor is g applied to "
                "the true observables, the error no sampling removes. Trials done: "
                f"{html.escape(trials)}.</p>",
                figure_html(mse_figure(settings), "fig-mse"),
                _steps_table(settings),
            ],
        ),
        Section(
            "Calibration and coverage",
            "calibration",
            [
                "<p class='note'>Median over trials of the share of water cells whose truth "
                "lies inside φ̂'s 95 % interval (calibrated: near 0.95), and the median "
                "number of distinct cells the team visited.</p>",
                figure_html(coverage_figure(settings), "fig-coverage"),
                figure_html(cells_figure(settings), "fig-cells"),
            ],
        ),
    ]
    goal = goal_section(settings)
    if goal is not None:
        sections.append(goal)
    if maps != "none":
        sections.append(_maps_section(folder, settings, latent, maps))
    config = Section("Configuration and world", "config")
    for s in settings:
        sm = s.summary
        config.parts += [
            f"<h3>{html.escape(s.name)}</h3>",
            kv_table(
                [
                    ("swept parameters", json.dumps(s.params) if s.params else "none"),
                    ("trials done", sm["trials_done"]),
                    ("oracle floor (normalised MSE)", f"{float(sm['oracle_floor']):.6f}"),
                    ("results written by aslap", sm.get("aslap_version", "?")),
                ]
                + _world_rows(sm["world"])
            ),
            "<details><summary>resolved configuration</summary>",
            pre_json(sm["config"]),
            "</details>",
        ]
    sections.append(config)
    manifest = folder / "manifest.json"
    revision = ""
    if manifest.is_file():
        try:
            revision = json.loads(manifest.read_text(encoding="utf-8")).get("source_revision", "")
        except (ValueError, OSError, AttributeError):
            revision = ""
    subtitle = (
        f"{kind} in {folder.resolve().name}: {len(settings)} setting(s), "
        f"{' / '.join(settings[0].conditions)}; results by aslap "
        f"{top.get('aslap_version', '?')}{f' ({revision[:12]})' if revision else ''}; "
        f"report by aslap {__version__}"
    )
    return render(f"aslap {kind}: {folder.resolve().name}", subtitle, sections)


def _maps_section(folder: Path, settings: list[Setting], latent: str, maps: str) -> Section:
    sec = Section("Maps", "maps")
    sec.parts.append(
        "<p class='note'>One representative trial per setting (drawn from its seed), "
        "each condition on the same starts. Drag the slider or press play to follow the "
        f"mission; hover for values in {html.escape(units_of(latent))}.</p>"
    )
    missing = [s.name for s in settings if not isinstance(s.summary.get("maps"), dict)]
    if missing and maps == "require":
        raise InputError(
            f"{folder}: no maps for setting(s) {', '.join(missing)} (the run predates aslap's "
            "maps); run the experiment again into a new folder, or use --maps auto"
        )
    k = 0
    for s in settings:
        info = s.summary.get("maps")
        if not isinstance(info, dict):
            sec.parts.append(
                f"<h3>{html.escape(s.name)}</h3><p class='note'>This run has no map for this "
                "setting (it predates aslap's maps).</p>"
            )
            continue
        try:
            recorded = info["folder"]
            trial = int(info["trial"])
            conds = [str(c) for c in info["conditions"]]
        except (KeyError, TypeError, ValueError, OverflowError):
            raise damaged(
                folder / "summary.json", f"setting {s.name!r}: its 'maps' entry"
            ) from None
        base = maps_folder(folder, s.name, recorded)
        own = str(s.summary["world"]["latent"])  # a sweep may change the latent
        for cond in conds:
            what = f"{folder / 'summary.json'}: setting {s.name!r}, maps condition"
            m = read_map(inside(base, cond, what) / "belief.nc", own, cond)
            title = f"{s.name} · {cond} · trial {trial}"
            sec.parts.append(figure_html(map_figure(m, own, title), f"fig-map-{k}"))
            k += 1
    return sec
