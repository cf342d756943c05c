"""The paper's figures: one mission's maps and paths (Fig. 5), MSE curves (Fig. 6)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from aslap.sim.mission import MissionResult  # noqa: E402
from aslap.world.scenario import World  # noqa: E402

_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")
_MARKERS = ("s", "o", "^", "D", "v", "P")


def plot_mission(world: World, result: MissionResult, path: Path, title: str = "") -> None:
    """Latent truth, belief mean, belief variance, and the robots' paths (later = darker).

    Values are shown in the latent's physical units (variance in units squared).
    """
    grid = world.grid
    sc = world.scalers[world.latent]
    truth = sc.inverse(world.latent_truth)
    mean = sc.inverse(result.latent.mean)
    var = sc.inverse_variance(result.latent.var)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    lo, hi = float(np.nanmin(truth)), float(np.nanmax(truth))
    panels = (
        (f"latent truth φ ({world.latent})", truth, "viridis", (lo, hi)),
        ("belief mean φ̂", mean, "viridis", (lo, hi)),
        ("belief variance Var φ̂", var, "magma", (None, None)),
    )
    ext = grid.extent
    T = len(result.paths) - 1
    for ax, (name, values, cmap, (vmin, vmax)) in zip(axes, panels, strict=True):
        im = ax.imshow(
            grid.to_image(values), origin="lower", extent=ext, cmap=cmap, vmin=vmin, vmax=vmax
        )
        fig.colorbar(im, ax=ax, shrink=0.85)
        ax.set_title(name)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
        if name.startswith("latent truth"):
            continue
        for r, s in enumerate(result.sensors):
            xy = grid.centres[result.paths[:, r]]
            # Later steps darker: the robot's colour mixed with white, 70 % white at step 0.
            rgb = np.array(matplotlib.colors.to_rgb(_COLOURS[r % len(_COLOURS)]))
            f = np.linspace(0.3, 1.0, T + 1)[:, None]
            shades = (1 - f) + f * rgb
            ax.plot(xy[:, 0], xy[:, 1], "-", color=rgb, lw=1.0, alpha=0.7)
            ax.scatter(
                xy[:, 0],
                xy[:, 1],
                c=shades,
                s=20,
                marker=_MARKERS[s % len(_MARKERS)],
                edgecolors="k",
                linewidths=0.3,
                label=f"robot {r} ({world.observables[s]})",
            )
    axes[1].legend(loc="upper right", fontsize=7)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_mse(summary: dict[str, Any], path: Path, title: str = "") -> None:
    """Left: median MSE over trials per step with the 25–75 % band, per condition, and
    the oracle floor. Right: the median 95 % coverage of φ̂'s intervals (0.95 for a
    calibrated belief)."""
    fig, (ax, cal) = plt.subplots(
        1, 2, figsize=(11, 4.2), constrained_layout=True, gridspec_kw={"width_ratios": [3, 2]}
    )
    styles = {
        "independent": ("-", "tab:blue", "without h_s (independent)"),
        "correlation": ("--", "tab:red", "with h_s (correlation)"),
    }
    for cond, (ls, color, label) in styles.items():
        if cond not in summary:
            continue
        med = np.asarray(summary[cond]["median"])
        steps = np.arange(len(med))
        ax.plot(steps, med, ls, color=color, label=label)
        ax.fill_between(
            steps, summary[cond]["q25"], summary[cond]["q75"], color=color, alpha=0.2, lw=0
        )
        if "coverage95_median" in summary[cond]:
            cal.plot(steps, summary[cond]["coverage95_median"], ls, color=color, label=label)
    ax.axhline(summary["oracle_floor"], color="k", ls=":", lw=1, label="oracle floor (g of true Z)")
    ax.set_xlabel("time step t")
    ax.set_ylabel("MSE of φ̂ (normalised units²)")
    ax.set_ylim(bottom=0)
    ax.legend()
    cal.axhline(0.95, color="k", ls=":", lw=1, label="calibrated (0.95)")
    cal.set_xlabel("time step t")
    cal.set_ylabel("cells inside φ̂'s 95 % interval (median)")
    cal.set_ylim(0.5, 1.0)
    cal.legend(loc="lower right", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)
