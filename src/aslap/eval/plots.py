"""The paper's figures: one mission's maps and paths (Fig. 5), MSE curves (Fig. 6)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from aslap.planning.goals import Goal  # noqa: E402
from aslap.sim.mission import MissionResult  # noqa: E402
from aslap.world.scenario import World  # noqa: E402

_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")
_MARKERS = ("s", "o", "^", "D", "v", "P")


def plot_mission(
    world: World,
    result: MissionResult,
    path: Path,
    title: str = "",
    goal: Goal | None = None,
    extreme: dict | None = None,
) -> None:
    """Latent truth, belief mean, belief variance, and the robots' paths (later = darker);
    with a ``goal`` (not the map) a fourth panel, :func:`goal_panel`.

    Values are shown in the latent's physical units (variance in units squared).
    """
    grid = world.grid
    sc = world.scalers[world.latent]
    truth = sc.inverse(world.latent_truth)
    mean = sc.inverse(result.latent.mean)
    var = sc.inverse_variance(result.latent.var)
    lo, hi = float(np.nanmin(truth)), float(np.nanmax(truth))
    panels = [
        (f"latent truth φ ({world.latent})", truth, "viridis", (lo, hi)),
        ("belief mean φ̂", mean, "viridis", (lo, hi)),
        ("belief variance Var φ̂", var, "magma", (None, None)),
    ]
    if goal is not None and not goal.is_map:
        name, p = goal_panel(world, goal, result.latent.mean, result.latent.var, extreme)
        spread = goal.is_extreme and extreme is not None  # a distribution over the cells
        panels.append((name, p, "cividis", (0.0, None if spread else 1.0)))
    fig, axes = plt.subplots(
        1, len(panels), figsize=(5 * len(panels), 4.6), constrained_layout=True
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


def goal_panel(
    world: World, goal: Goal, mean: np.ndarray, var: np.ndarray, extreme: dict | None = None
) -> tuple[str, np.ndarray]:
    """A goal's map of the final belief φ̂ (normalised ``mean``, ``var`` (n,)) as its
    title and values in [0, 1] (n,): a level set's p; an extreme's argmax probability
    from ``extreme`` (:func:`~aslap.belief.extreme.extreme_summary`), or without it the
    probability of beating the mean's extreme (the level set the planners score)."""
    what = "maximum" if goal.upper else "minimum"
    if goal.is_extreme and extreme is not None:
        return f"P(the {what} of {world.latent} is here)", np.asarray(extreme["probability"])
    p = goal.probability(world, np.asarray(mean)[None], np.asarray(var)[None])[0]
    if goal.is_extreme:
        return f"P({goal.event} the mean's {what})", p
    sign = "<" if goal.event == "below" else ">"
    return f"P({world.latent} {sign} {goal.value:g})", p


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


GIF_FRAMES = 60  # enough to follow a 150-step mission, small enough to mail


def animate_mission(world: World, result: MissionResult, path: Path, title: str = "") -> int:
    """``mission.gif``: belief mean and sd with the robots' tracks, step by step (at most
    GIF_FRAMES frames, evenly spread, the last step included). ``result`` must be run with
    ``record=True``. Returns the number of frames."""
    from PIL import Image  # matplotlib's own dependency

    if result.history is None:
        raise ValueError("the mission was run without record=True")
    grid, sc = world.grid, world.scalers[world.latent]
    mean = sc.inverse(result.history["mean"])
    sd = np.sqrt(sc.inverse_variance(result.history["var"]))
    truth = sc.inverse(world.latent_truth)
    T1 = len(mean)
    at = np.unique(np.round(np.linspace(0, T1 - 1, min(T1, GIF_FRAMES))).astype(np.int64))
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.2), constrained_layout=True)
    lo, hi = float(np.nanmin(truth)), float(np.nanmax(truth))
    ext = grid.extent
    ims = [
        axes[0].imshow(grid.to_image(mean[0]), origin="lower", extent=ext, vmin=lo, vmax=hi),
        axes[1].imshow(
            grid.to_image(sd[0]),
            origin="lower",
            extent=ext,
            cmap="magma",
            vmin=0.0,
            vmax=float(sd.max()),
        ),
    ]
    for ax, im, name in zip(axes, ims, ("belief mean φ̂", "belief sd"), strict=True):
        fig.colorbar(im, ax=ax, shrink=0.8, label=world.latent)
        ax.set_title(name)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    lines = []
    for r, s in enumerate(result.sensors):
        colour = _COLOURS[r % len(_COLOURS)]
        for ax in axes:
            (line,) = ax.plot([], [], "-", color=colour, lw=1.2)
            (dot,) = ax.plot(
                [],
                [],
                _MARKERS[s % len(_MARKERS)],
                color=colour,
                mec="k",
                ms=7,
                label=f"robot {r} ({world.observables[s]})",
            )
            lines.append((r, line, dot))
    # Outside the axes: the still background is drawn once, the maps over it each frame.
    fig.legend(
        *axes[0].get_legend_handles_labels(),
        loc="outside lower center",
        ncol=len(result.sensors),
        fontsize=8,
    )
    head = fig.suptitle(title)

    def draw(k: int):
        t = int(at[k])
        ims[0].set_data(grid.to_image(mean[t]))
        ims[1].set_data(grid.to_image(sd[t]))
        for r, line, dot in lines:
            xy = grid.centres[result.paths[: t + 1, r]]
            line.set_data(xy[:, 0], xy[:, 1])
            dot.set_data(xy[-1:, 0], xy[-1:, 1])
        head.set_text(f"{title}  step {t}" if title else f"step {t}")
        return [*ims, *(a for _, line, dot in lines for a in (line, dot)), head]

    # Frames by blitting rather than through matplotlib.animation: its writers redraw the
    # whole figure (axes, ticks, colour bars, the constrained layout) twice per frame,
    # 50 s for 60 frames. Here the still parts are drawn once and each frame redraws only
    # the artists that move, onto a copy of that background.
    fig.set_dpi(80)
    moving = draw(len(at) - 1)
    for a in moving:
        a.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    fig.set_layout_engine("none")
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in range(len(at)):
        canvas.restore_region(background)
        for a in draw(k):
            fig.draw_artist(a)
        rgb = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba())
        images.append(rgb.convert("RGB").convert("P", palette=Image.Palette.ADAPTIVE))
    plt.close(fig)
    images[0].save(
        path, format="GIF", save_all=True, append_images=images[1:], duration=125, loop=0
    )
    return len(at)
