"""Equivalence, not identity: is a change that moves rounding (a faster order of the same
algebra) the same method as the exact path, on the same trials? (docs/decisions.md,
"Equivalence, not identity".)

Two runs of one setting share their trials (starts, sensor noise), so they are compared
trial by trial: at each checked step, the paired differences d = new − exact of the MSE.
The change is accepted when, for every setting, condition and step, the 90 % percentile
bootstrap interval of the mean of d lies inside ±``margin`` of the exact run's mean MSE
at that step: two one-sided tests at 5 % each (TOST), the interval form. The mean, not the
median: where most trials are unchanged the median is 0 whatever the changed ones did.

Verdicts: ``equivalent`` (every interval inside), ``different`` (some interval wholly
outside: a change of behaviour), ``inconclusive`` (some interval crosses a bound: run more
trials).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from aslap.errors import InputError

Array = NDArray[np.float64]

#: Bootstrap resamples of each interval.
RESAMPLES = 4000
#: Steps checked by default (issue 25).
STEPS = (25, 75, 150)


@dataclass(frozen=True)
class Row:
    """One setting, condition and step of a paired comparison."""

    setting: str
    condition: str
    step: int
    trials: int
    changed: int  # trials whose MSE differs at all at this step
    exact_mean: float
    mean: float  # mean of new − exact
    low: float
    high: float
    bound: float  # margin × exact_mean

    @property
    def verdict(self) -> str:
        if -self.bound <= self.low and self.high <= self.bound:
            return "equivalent"
        if self.low > self.bound or self.high < -self.bound:
            return "different"
        return "inconclusive"


def bootstrap_interval(
    d: Array, rng: np.random.Generator, level: float = 0.90, resamples: int = RESAMPLES
) -> tuple[float, float]:
    """The ``level`` percentile-bootstrap interval of the mean of ``d``."""
    d = np.asarray(d, dtype=np.float64)
    if not (d != 0).any():
        return 0.0, 0.0  # identical runs: every resample's mean is exactly 0
    means = d[rng.integers(0, len(d), size=(resamples, len(d)))].mean(axis=1)
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return float(lo), float(hi)


def _tables(frame: pd.DataFrame, what: str) -> dict[tuple[str, str], pd.DataFrame]:
    """(setting, condition) → trials × steps of the MSE of one run's results."""
    need = {"condition", "trial", "step", "mse"}
    if not need <= set(frame.columns):
        raise InputError(f"{what}: results lack the columns {sorted(need - set(frame.columns))}")
    if "name" not in frame.columns:
        frame = frame.assign(name="base")
    return {
        key: g.pivot(index="trial", columns="step", values="mse")
        for key, g in frame.groupby(["name", "condition"], sort=False)
    }


def paired_rows(
    exact: pd.DataFrame,
    new: pd.DataFrame,
    steps: tuple[int, ...] = STEPS,
    margin: float = 0.05,
    rng: np.random.Generator | None = None,
    level: float = 0.90,
) -> list[Row]:
    """Every setting, condition and step of two runs' results (``results.parquet``
    frames: setting ``name``, ``condition``, ``trial``, ``step``, ``mse``), paired by
    trial. The runs must hold the same settings, conditions, trials and steps."""
    if not 0 < margin < 1:
        raise InputError(f"the margin must be a share between 0 and 1, got {margin}")
    rng = rng if rng is not None else np.random.default_rng(0)
    a, b = _tables(exact, "the exact run"), _tables(new, "the new run")
    if set(a) != set(b):
        only = sorted(set(a) ^ set(b))
        raise InputError(f"the runs hold other settings or conditions: {only}")
    rows = []
    for (setting, condition), x in a.items():
        y = b[(setting, condition)]
        if not x.index.equals(y.index):
            raise InputError(f"{setting}/{condition}: the runs have other trials")
        for t in steps:
            if t not in x.columns or t not in y.columns:
                raise InputError(f"{setting}/{condition}: no step {t} in both runs")
            d = (y[t] - x[t]).to_numpy(dtype=np.float64)
            lo, hi = bootstrap_interval(d, rng, level)
            m = float(x[t].mean())
            rows.append(
                Row(
                    setting=setting,
                    condition=condition,
                    step=t,
                    trials=len(d),
                    changed=int((d != 0).sum()),
                    exact_mean=m,
                    mean=float(d.mean()),
                    low=lo,
                    high=hi,
                    bound=margin * m,
                )
            )
    return rows


def verdict(rows: list[Row]) -> str:
    """The verdict of a whole comparison: ``different`` if any row is, else
    ``inconclusive`` if any row is, else ``equivalent``."""
    found = {r.verdict for r in rows}
    for v in ("different", "inconclusive"):
        if v in found:
            return v
    return "equivalent"


def markdown(rows: list[Row], margin: float) -> str:
    """The rows as a Markdown table, the verdict last."""
    out = [
        "| setting | condition | step | trials changed | exact mean MSE | mean difference "
        "[90 % bootstrap] | share of the exact mean | bound | verdict |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        share = (
            f"{r.mean / r.exact_mean:+.2%} [{r.low / r.exact_mean:+.2%}, "
            f"{r.high / r.exact_mean:+.2%}]"
        )
        out.append(
            f"| {r.setting} | {r.condition} | {r.step} | {r.changed} of {r.trials} | "
            f"{r.exact_mean:.4g} | {r.mean:+.2e} [{r.low:+.2e}, {r.high:+.2e}] | {share} | "
            f"±{margin:.0%} | {r.verdict} |"
        )
    out.append(f"\nverdict: {verdict(rows)}")
    return "\n".join(out)
