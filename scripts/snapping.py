"""What snapping a reading to its cell costs, against placing it exactly.

    python scripts/snapping.py [--data lac-hertel] [--grid 20x25] [--transits 20]

A field session conditions Ẑ on each reading at its cell's centre (aslap.field.session).
Here boats run random transits of 30 moves from cell centre to cell centre, logging one
reading every 2 m along the straight legs (a boat at 1 m/s logging at 0.5 Hz), each the
field's true value there (the survey's GP regression, as the truth is made) plus sensor
noise. Each observable's posterior at the cell centres is computed exactly (a dense GP
solve) with the readings where they were taken, and with the readings snapped to their
cells' centres. Printed per field: the RMS difference of the two posterior means over
the water cells and the largest, as a fraction of the field's prior sd; the mean
posterior variances; and each one's MSE against the truth at the cell centres.
"""

from __future__ import annotations

import argparse

import numpy as np

from aslap.config import ScenarioConfig, parse_grid
from aslap.gp.fit import dense_posterior_mean, pool_samples
from aslap.world.scenario import build_world


def posterior(model, X, y, noise, at):
    """Mean and variance at ``at`` of the GP ``model`` given readings (X, y)."""
    K = model.kernel(X, X) + noise * np.eye(len(X))
    Ks = model.kernel(at, X)
    L = np.linalg.cholesky(K)
    a = np.linalg.solve(L, Ks.T)
    mean = model.mean + a.T @ np.linalg.solve(L, y - model.mean)
    var = model.kernel.amplitude - (a * a).sum(axis=0)
    return mean, var


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--grid", default=None)
    ap.add_argument("--transits", type=int, default=20)
    ap.add_argument("--moves", type=int, default=30)
    ap.add_argument("--spacing", type=float, default=2.0, help="metres between readings")
    args = ap.parse_args()
    grid = parse_grid(args.grid) if args.grid else None
    world = build_world(ScenarioConfig(data=args.data, grid=grid))
    g, survey = world.grid, world.survey
    rng = np.random.default_rng(7)
    print(
        f"{args.data}: {g.n_cells} cells of {g.cell[0]:.2f} m; {args.transits} transits of "
        f"{args.moves} moves, a reading every {args.spacing} m"
    )
    for s, name in enumerate(world.observables):
        model = world.spatial[s]
        z = world.scalers[name].transform(survey.column(name))
        pos, val, counts = pool_samples(survey.xy, z, float(model.kernel.length_scale) / 32)
        prior_sd = np.sqrt(model.kernel.amplitude)
        rms, worst, var_e, var_s, mse_e, mse_s = [], [], [], [], [], []
        for _ in range(args.transits):
            cells = [int(rng.integers(g.n_cells))]
            for _ in range(args.moves):
                nb = g.neighbours[cells[-1]]
                cells.append(int(rng.choice(nb[nb >= 0])))
            pts = []
            for a, b in zip(cells[:-1], cells[1:], strict=True):
                pa, pb = g.centres[a], g.centres[b]
                k = max(int(np.hypot(*(pb - pa)) / args.spacing), 1)
                pts.append(pa + (pb - pa) * (np.arange(k) / k)[:, None])
            X = np.concatenate(pts)
            truth_x = dense_posterior_mean(model, pos, val[:, 0], X, model.noise / counts)
            y = truth_x + np.sqrt(model.noise) * rng.standard_normal(len(X))
            col = np.floor((X[:, 0] - g.origin[0]) / g.cell[0]).astype(int)
            row = np.floor((X[:, 1] - g.origin[1]) / g.cell[1]).astype(int)
            snapped = g.index[np.clip(row, 0, g.shape[0] - 1), np.clip(col, 0, g.shape[1] - 1)]
            ok = snapped >= 0
            me, ve = posterior(model, X[ok], y[ok], model.noise, g.centres)
            ms, vs = posterior(model, g.centres[snapped[ok]], y[ok], model.noise, g.centres)
            d = (me - ms) / prior_sd
            rms.append(np.sqrt(np.mean(d * d)))
            worst.append(np.abs(d).max())
            var_e.append(ve.mean() / prior_sd**2)
            var_s.append(vs.mean() / prior_sd**2)
            mse_e.append(np.mean((me - world.truth[:, s]) ** 2))
            mse_s.append(np.mean((ms - world.truth[:, s]) ** 2))
        print(
            f"  {name}: mean difference RMS {np.median(rms):.4f}, max {np.median(worst):.3f} "
            f"prior sd (medians over transits); posterior var / prior exact "
            f"{np.median(var_e):.4f}, snapped {np.median(var_s):.4f}; MSE vs truth exact "
            f"{np.median(mse_e):.2e}, snapped {np.median(mse_s):.2e} "
            f"(length scale {float(model.kernel.length_scale):.1f} m)"
        )


if __name__ == "__main__":
    main()
