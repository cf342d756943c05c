"""Issue 27's tables and figure: each goal planned for by its own planner (``plan_for =
goal``) against the map planner with the goal's metrics scored (``plan_for = map``), on
the same trials, paired trial by trial.

    python scripts/goals.py RUN [RUN …] [--steps 25,75,100] [--out FILE.md] [--figure PNG]

RUN is a sweep's output folder (docs/sweeps/goals-*.toml). Its goal settings are paired
by everything but ``mission.plan_for``: the same goal, trials and conditions. Printed as
Markdown (and written to ``--out``):

* **Targets**: at step 75 (``--target-step``) the mean of the goal's headline metric
  (``misclassified_share`` for a level set, ``location_error_m`` for max and min) of the
  goal's planner over the map planner's, with a 95 % percentile-bootstrap interval of
  that ratio of means, and the verdict against ≤ 0.7 (on the ratio of means; the
  interval says whether the trials settle it). The issue sets the target for the level
  sets and max; min is reported the same way.
* **Goal metrics** at every ``--steps``: each metric's median and mean under both
  planners, the ratio of means and the mean paired difference (goal − map), each with its
  95 % interval.
* **Reliability of p** for the level sets (summary.json's table over all cells and
  trials, at the kept steps among ``--steps``): per decile of p the observed frequency
  minus the mean p, and whether every decile is within 0.05, over all bins and over the
  bins of at least 400 cells only (fewer are sparse; the rule is printed with the table).
* **What a goal costs the map**: the mean MSE of φ̂ at the target step, goal's planner
  over map planner, with its interval.

Intervals resample trials, both planners' values of a trial together (so they stay
paired): 2 000 resamples from a ``numpy.random.Generator`` seeded with ``--seed``.
``--figure``: the median and 25–75 % band of each goal's headline metric over steps under
both planners, the first condition, one panel per goal and lake. A folder without goal
settings, a missing file or step, or trials only one planner ran: one ``error:`` line on
stderr, exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from aslap.errors import InputError  # noqa: E402
from aslap.eval.paired import bootstrap_interval  # noqa: E402
from aslap.world.metrics import EXTREME_METRICS, LEVEL_METRICS  # noqa: E402

RESAMPLES = 2000
STEPS = (25, 75, 100)
TARGET_STEP = 75
#: Goal's planner over map planner, at most (issue 27).
TARGET_RATIO = 0.7
#: The goals the issue sets the ratio target for (min is reported alike).
TARGETED = ("below", "above", "max")
#: Each decile's observed frequency within this of its mean p (issue 27).
CALIBRATION = 0.05
#: A decile with fewer cells is sparse: at p = 0.5, 400 independent cells give the
#: observed share a standard error of 0.025, so even a calibrated decile strays past 0.05
#: one time in twenty (and one trial's cells are not independent: fewer would say less).
MIN_CELLS = 400


@dataclass(frozen=True)
class Pair:
    """One goal's two settings of a sweep: planned for by the goal and by the map."""

    lake: str
    goal: str  # canonical goal text (``below:134.2225``, ``max``)
    label: str  # the goal and any other swept parameter
    goal_folder: Path  # the setting planned for the goal
    map_folder: Path  # the setting planned for the map
    conditions: tuple[str, ...]

    @property
    def planners(self) -> dict[str, Path]:
        """plan_for ("goal", "map") → the setting's folder."""
        return {"goal": self.goal_folder, "map": self.map_folder}

    @property
    def kind(self) -> str:
        return self.goal.partition(":")[0]

    @property
    def metrics(self) -> tuple[str, ...]:
        return LEVEL_METRICS if self.kind in ("below", "above") else EXTREME_METRICS


def read_json(path: Path) -> dict:
    if not path.is_file():
        raise InputError(f"{path}: no such file (not a finished aslap experiment folder)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: not JSON ({err})") from None


def read_csv(path: Path, columns: tuple[str, ...]) -> pd.DataFrame:
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        raise InputError(f"{path}: not a CSV table ({err})") from None
    need = ("condition", "trial", "step", *columns)
    missing = [c for c in need if c not in df.columns or df[c].isna().all()]
    if missing:
        raise InputError(f"{path}: no column {', '.join(missing)}")
    return df


def find_pairs(runs: list[Path]) -> list[Pair]:
    """Every goal's pair of settings in the runs, in each sweep's order. A lake is named
    by its data, with the run's folder where two runs share it."""
    found = [pair for run in runs for pair in run_pairs(run)]
    runs_of: dict[str, set[Path]] = {}
    for p in found:
        runs_of.setdefault(p.lake, set()).add(p.goal_folder.parent)
    return [
        p if len(runs_of[p.lake]) == 1 else replace(p, lake=f"{p.lake} ({p.goal_folder.parent})")
        for p in found
    ]


def run_pairs(run: Path) -> list[Pair]:
    """One run's goal settings, paired by everything but ``mission.plan_for``."""
    doc = read_json(run / "summary.json")
    groups: dict[str, dict] = {}
    for s in doc.get("settings", []):
        cfg = s.get("summary", {}).get("config", {})
        mission = dict(cfg.get("mission", {}))
        if mission.get("goal", "map") == "map":
            continue
        plan_for = mission.pop("plan_for", "goal")
        key = json.dumps({**cfg, "mission": mission}, sort_keys=True)
        g = groups.setdefault(key, {"cfg": cfg, "params": s.get("params", {})})
        g[plan_for] = run / s["name"]
    if not groups:
        raise InputError(f"{run}: no goal settings (every setting's mission.goal is map)")
    out = []
    for g in groups.values():
        cfg, goal = g["cfg"], g["cfg"]["mission"]["goal"]
        for need, other in (("goal", "map"), ("map", "goal")):
            if need not in g:
                raise InputError(
                    f"{g[other]}: goal {goal} has no setting with plan_for = {need} and the "
                    "same trials (the pair the comparison needs)"
                )
        skip = ("mission.goal", "mission.plan_for")
        rest = [f"{k.split('.')[-1]}={v}" for k, v in g["params"].items() if k not in skip]
        label = ", ".join([goal, *rest])
        conditions = tuple(cfg.get("conditions", ()))
        out.append(Pair(cfg["scenario"]["data"], goal, label, g["goal"], g["map"], conditions))
    return out


def tables(pair: Pair, file: str, columns: tuple[str, ...], steps: tuple[int, ...]) -> dict:
    """(condition, column) → (goal, map) frames trials × steps, the same trials in both."""
    out = {}
    for k, folder in pair.planners.items():
        path = folder / file
        df = read_csv(path, columns)
        for cond in pair.conditions:
            rows = df[df.condition == cond]
            if rows.empty:
                raise InputError(f"{path}: no trials under {cond}")
            if rows.duplicated(["trial", "step"]).any():
                raise InputError(f"{path}: a trial and step twice under {cond}")
            absent = [t for t in steps if t not in set(rows.step)]
            if absent:
                raise InputError(
                    f"{path}: no step {absent[0]} (steps {rows.step.min()}–{rows.step.max()});"
                    " pass --steps and --target-step within them"
                )
            for col in columns:
                t = rows.pivot(index="trial", columns="step", values=col)
                if t[list(steps)].isna().any().any():
                    raise InputError(f"{path}: {col} missing for some trial under {cond}")
                out.setdefault((cond, col), {})[k] = t
    for (cond, _), two in out.items():
        a, b = two["goal"], two["map"]
        if not a.index.equals(b.index):
            odd = sorted(set(a.index) ^ set(b.index))
            raise InputError(
                f"{pair.goal_folder} and {pair.map_folder}: unpaired trials under {cond} "
                f"(in only one: {', '.join(map(str, odd[:5]))})"
            )
    return {key: (two["goal"], two["map"]) for key, two in out.items()}


@dataclass(frozen=True)
class Paired:
    """One metric at one step, goal's planner (a) against map planner (b), paired."""

    trials: int
    median_a: float
    median_b: float
    mean_a: float
    mean_b: float
    ratio: float  # mean a / mean b (NaN: both 0)
    ratio_low: float
    ratio_high: float
    diff: float  # mean of a − b
    diff_low: float
    diff_high: float

    @property
    def verdict(self) -> str:
        if np.isnan(self.ratio):
            return "meets (both 0)"
        v = "meets" if self.ratio <= TARGET_RATIO else "misses"
        if self.ratio_low <= TARGET_RATIO <= self.ratio_high:
            v += f" (interval crosses {TARGET_RATIO})"
        return v


def paired(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> Paired:
    """Means, medians, the ratio of means and the mean difference of paired trials a, b
    (n,), with 95 % percentile-bootstrap intervals (trials resampled together)."""
    idx = rng.integers(0, len(a), size=(RESAMPLES, len(a)))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = a.mean() / b.mean()
        ratios = a[idx].mean(axis=1) / b[idx].mean(axis=1)
    ratios = ratios[~np.isnan(ratios)]  # a resample with both means 0 has no ratio
    # Order statistics, not interpolation: a resample whose map mean is 0 gives ∞.
    q = np.percentile(ratios, [2.5, 97.5], method="inverted_cdf") if len(ratios) else None
    lo, hi = q if q is not None else (np.nan, np.nan)
    dlo, dhi = bootstrap_interval(a - b, rng, level=0.95, resamples=RESAMPLES)
    return Paired(
        trials=len(a),
        median_a=float(np.median(a)),
        median_b=float(np.median(b)),
        mean_a=float(a.mean()),
        mean_b=float(b.mean()),
        ratio=float(ratio),
        ratio_low=float(lo),
        ratio_high=float(hi),
        diff=float((a - b).mean()),
        diff_low=dlo,
        diff_high=dhi,
    )


def ratio_text(p: Paired) -> str:
    if np.isnan(p.ratio):
        return "— (both 0)"
    return f"{p.ratio:.3f} [{p.ratio_low:.3f}, {p.ratio_high:.3f}]"


def diff_text(p: Paired) -> str:
    return f"{p.diff:+.4g} [{p.diff_low:+.4g}, {p.diff_high:+.4g}]"


def reliability(pair: Pair, steps: tuple[int, ...]) -> list[tuple]:
    """(planner, condition, step, cells, observed − mean p) per kept step among
    ``steps``, each (10,) over p's deciles (NaN: an empty decile)."""
    rows = []
    for k, folder in pair.planners.items():
        doc = read_json(folder / "summary.json")
        for cond in pair.conditions:
            table = doc.get(cond, {}).get("goal", {}).get("reliability")
            if table is None:
                raise InputError(
                    f"{folder / 'summary.json'}: no reliability table of p under {cond}"
                )
            for t in (t for t in steps if str(t) in table):
                try:  # an empty decile's mean p and observed share are NaN (or null)
                    cells = np.asarray(table[str(t)]["cells"], dtype=np.int64)
                    obs, p = (np.asarray(table[str(t)][c], float) for c in ("observed", "mean_p"))
                    off = np.where(cells > 0, obs - p, np.nan)
                except (KeyError, TypeError, ValueError):
                    raise InputError(
                        f"{folder / 'summary.json'}: the reliability table at step {t} under "
                        f"{cond} needs lists cells, mean_p and observed of one length"
                    ) from None
                rows.append((k, cond, t, cells, off))
    return rows


def decile(i: int, n: int) -> str:
    return f"{i / n:.1f}–{(i + 1) / n:.1f}"


def calibration_cells(cells: np.ndarray, off: np.ndarray) -> list[str]:
    """Max |observed − mean p|, the failing deciles, over all and over dense bins."""
    out = []
    for keep in (cells > 0, cells >= MIN_CELLS):
        bad = np.flatnonzero(keep & (np.abs(off) > CALIBRATION))
        worst = np.max(np.abs(off[keep]), initial=0.0)
        fails = ", ".join(f"{decile(i, len(off))} ({off[i]:+.3f})" for i in bad)
        if not keep.any():
            out += ["—", "no such decile"]
        else:
            out += [f"{worst:.3f}", f"fails: {fails}" if len(bad) else "holds"]
    return out


def report(pairs: list[Pair], steps: tuple[int, ...], target: int, seed: int) -> list[str]:
    """The Markdown lines of every section, in order."""
    rng = np.random.default_rng(seed)
    want = tuple(sorted({*steps, target}))
    goal = [tables(p, "goal.csv", p.metrics, want) for p in pairs]
    mse = [tables(p, "mse.csv", ("mse",), want) for p in pairs]
    how = f"95 % percentile bootstrap, {RESAMPLES} resamples of the trials, seed {seed}"
    levels = [p for p in pairs if p.kind in ("below", "above")]
    return [
        *targets(pairs, goal, target, how, rng),
        *metrics(pairs, goal, steps, how, rng),
        *calibration(levels, [reliability(p, steps) for p in levels], steps),
        *cost(pairs, mse, target, rng),
    ]


def targets(pairs, goal, target, how, rng) -> list[str]:
    out = [
        f"## Targets at step {target}: goal's planner / map planner ≤ {TARGET_RATIO}",
        "",
        f"Ratio of the means over the same trials ({how}); the issue sets the target for "
        f"{', '.join(TARGETED)}.",
        "",
        "| lake | goal | condition | metric | trials | mean, goal's planner | mean, map "
        "planner | ratio [95 %] | verdict |",
        "|---|---|---|---|---:|---:|---:|---:|---|",
    ]
    for p, tabs in zip(pairs, goal, strict=True):
        for cond in p.conditions:
            a, b = tabs[cond, p.metrics[0]]
            r = paired(a[target].to_numpy(float), b[target].to_numpy(float), rng)
            v = r.verdict if p.kind in TARGETED else f"({r.verdict}; not a target)"
            out.append(
                f"| {p.lake} | {p.label} | {cond} | {p.metrics[0]} | {r.trials} | "
                f"{r.mean_a:.4g} | {r.mean_b:.4g} | {ratio_text(r)} | {v} |"
            )
    return out


def metrics(pairs, goal, steps, how, rng) -> list[str]:
    out = [
        "",
        f"## Goal metrics at steps {', '.join(map(str, steps))}",
        "",
        f"Goal's planner (goal) against map planner (map), paired ({how}).",
        "",
        "| lake | goal | condition | metric | step | median goal / map | mean goal / map | "
        "ratio of means [95 %] | mean difference goal − map [95 %] |",
        "|---|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for p, tabs in zip(pairs, goal, strict=True):
        for cond in p.conditions:
            for m in p.metrics:
                a, b = tabs[cond, m]
                for t in steps:
                    r = paired(a[t].to_numpy(float), b[t].to_numpy(float), rng)
                    out.append(
                        f"| {p.lake} | {p.label} | {cond} | {m} | {t} | {r.median_a:.4g} / "
                        f"{r.median_b:.4g} | {r.mean_a:.4g} / {r.mean_b:.4g} | "
                        f"{ratio_text(r)} | {diff_text(r)} |"
                    )
    return out


def calibration(levels, rel, steps) -> list[str]:
    bins = next((len(rows[0][3]) for rows in rel if rows), 10)
    out = [
        "",
        "## Reliability of p",
        "",
        f"Over all cells and trials, per decile of p: observed frequency − mean p. The target:"
        f" every decile within {CALIBRATION}. A decile of fewer than {MIN_CELLS} cells is "
        f"sparse (at p = 0.5, {MIN_CELLS} independent cells give the observed share a "
        f"standard error of 0.025); the check is made over all non-empty deciles and again "
        f"over the deciles of at least {MIN_CELLS} cells. Steps: those among "
        f"{', '.join(map(str, steps))} the sweep kept a table at.",
        "",
        "| lake | goal | planner | condition | step | cells | max abs. off, all | all "
        f"deciles | max abs. off, ≥ {MIN_CELLS} cells | deciles of ≥ {MIN_CELLS} cells | "
        "sparse deciles (cells) |",
        "|---|---|---|---|---:|---:|---:|---|---:|---|---|",
    ]
    detail = [
        "",
        "Per decile: observed − mean p (cells).",
        "",
        "| lake | goal | planner | condition | step | "
        + " | ".join(decile(i, bins) for i in range(bins))
        + " |",
        "|---|---|---|---|---:|" + "---:|" * bins,
    ]
    for p, rows in zip(levels, rel, strict=True):
        for k, cond, t, cells, off in rows:
            head = f"| {p.lake} | {p.label} | {k} | {cond} | {t} | "
            sparse = [f"{decile(i, bins)} ({c})" for i, c in enumerate(cells) if 0 < c < MIN_CELLS]
            out.append(
                f"{head}{cells.sum()} | "
                + " | ".join(calibration_cells(cells, off))
                + f" | {', '.join(sparse) or '—'} |"
            )
            cols = [f"{o:+.3f} ({c})" if c else "— (0)" for o, c in zip(off, cells, strict=True)]
            detail.append(head + " | ".join(cols) + " |")
    return out + detail


def cost(pairs, mse, target, rng) -> list[str]:
    out = [
        "",
        f"## What a goal costs the map: MSE of φ̂ at step {target}",
        "",
        "| lake | goal | condition | trials | mean MSE, goal's planner | mean MSE, map planner "
        "| ratio [95 %] | mean difference [95 %] |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for p, tabs in zip(pairs, mse, strict=True):
        for cond in p.conditions:
            a, b = tabs[cond, "mse"]
            r = paired(a[target].to_numpy(float), b[target].to_numpy(float), rng)
            out.append(
                f"| {p.lake} | {p.label} | {cond} | {r.trials} | {r.mean_a:.5f} | "
                f"{r.mean_b:.5f} | {ratio_text(r)} | {diff_text(r)} |"
            )
    return out


def figure(pairs: list[Pair], path: Path) -> None:
    lakes = list(dict.fromkeys(p.lake for p in pairs))
    cols = max(sum(p.lake == lake for p in pairs) for lake in lakes)
    fig, axes = plt.subplots(
        len(lakes), cols, figsize=(3.6 * cols, 3.0 * len(lakes)), squeeze=False
    )
    for ax in axes.flat:
        ax.set_visible(False)
    for i, lake in enumerate(lakes):
        for j, p in enumerate(q for q in pairs if q.lake == lake):
            ax, cond, m = axes[i, j], p.conditions[0], p.metrics[0]
            ax.set_visible(True)
            for k, colour in (("goal", "C1"), ("map", "C0")):
                df = pd.read_csv(p.planners[k] / "goal.csv")
                t = df[df.condition == cond].pivot(index="trial", columns="step", values=m)
                q25, q50, q75 = np.quantile(t.to_numpy(float), [0.25, 0.5, 0.75], axis=0)
                ax.fill_between(t.columns, q25, q75, color=colour, alpha=0.2, lw=0)
                ax.plot(t.columns, q50, color=colour, label=f"planned for the {k}")
            ax.set(title=f"{lake}: {p.label} ({cond})", xlabel="step", ylabel=m)
            ax.title.set_fontsize(8)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_steps(text: str) -> tuple[int, ...]:
    try:
        steps = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise InputError(f"--steps must be whole numbers such as 25,75,100, got {text!r}") from None
    if not steps or min(steps) < 0:
        raise InputError(f"--steps must be steps ≥ 0 such as 25,75,100, got {text!r}")
    return steps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--steps", default=",".join(map(str, STEPS)))
    ap.add_argument("--target-step", type=int, default=TARGET_STEP)
    ap.add_argument("--out", type=Path, default=None, help="also write the tables here")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        pairs = find_pairs(args.runs)
        lines = report(pairs, parse_steps(args.steps), args.target_step, args.seed)
        if args.figure is not None:
            figure(pairs, args.figure)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out is not None:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
