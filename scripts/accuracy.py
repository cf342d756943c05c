"""The accuracy figures docs/decisions.md quotes, recomputed.

    python scripts/accuracy.py --data lac-hertel

1. The propagation tables (S = 2) against the exact Gaussian expectation of g's fine
   lattice interpolant (hat-function expectations, no table), over μ in the data range
   and σ from 0.002 to the prior: largest error in φ̂'s mean and in its epistemic
   variance, the latter also relative to φ̂'s total variance.
2. Plain Gauss–Hermite (5 nodes per field, through the exact g) against the tables at
   the prior σ: the share of φ̂'s epistemic variance it misses.
3. The lattice of g used by Monte Carlo propagation (``predict_fast``) against the
   exact GP prediction at random inputs in the data range.
4. Pooling the survey before the ground truth's dense solve, against no pooling.
5. The lattice-free moments for S = 5 (temperature, pH, conductance, turbidity, depth)
   against Monte Carlo through the exact g (20 000 draws per cell, 30 cells).
6. The error model of h_s's pseudo-readings learned from the survey (place fraction ρ
   and length scale per ordered pair of sensors).
"""

from __future__ import annotations

import argparse

import numpy as np

from aslap.config import ScenarioConfig
from aslap.gp.fit import dense_posterior_mean, pool_samples
from aslap.models.propagation import gauss_hermite, hat_expectations, monte_carlo
from aslap.world.scenario import build_world

FIVE = ("temp_c", "ph", "spcond_u", "turbidity_ntu", "depth_m")


def interpolant_moments(g, mu: np.ndarray, sd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact E[m̄(Z)] and Var[m̄(Z)] of g's fine-lattice interpolant m̄ (S = 2), by
    hat-function expectations: no table, O(L²) per cell."""
    E = g.expectations_
    L = E.n_nodes
    axes = [E.low[s] + E.step[s] * np.arange(L) for s in range(2)]
    mean = g.mean_on_lattice(axes) - g.model_.mean
    H = [hat_expectations(mu[:, s], sd[:, s], axes[s]) for s in range(2)]
    m1 = np.einsum("ni,ij,nj->n", H[0], mean, H[1])
    m2 = np.einsum("ni,ij,nj->n", H[0], mean * mean, H[1])
    return g.model_.mean + m1, m2 - m1 * m1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    world = build_world(ScenarioConfig(data=args.data))
    g = world.latent_map
    prior_sd = np.sqrt([m.kernel.amplitude for m in world.spatial])
    lo, hi = g.X_.min(axis=0), g.X_.max(axis=0)

    n = 400
    mu = rng.uniform(lo, hi, size=(n, 2))
    sd = np.exp(rng.uniform(np.log(0.002), np.log(prior_sd), size=(n, 2)))
    tab = g.latent_moments(mu.T, sd.T)
    exact_mean, exact_epi = interpolant_moments(g, mu, sd)
    total = tab.var
    print("1. tables vs the exact expectation of the interpolant (S = 2):")
    print(f"   mean: max |error| {np.abs(tab.mean - exact_mean).max():.1e}")
    err = np.abs(tab.epistemic - exact_epi)
    print(
        f"   epistemic variance: max |error| {err.max():.1e}, "
        f"max relative to φ̂'s total variance {(err / total).max():.1%}"
    )

    at_prior = np.tile(prior_sd, (n, 1))
    gh = gauss_hermite(mu, at_prior**2, g.predict, 5)
    full = g.latent_moments(mu.T, at_prior.T)
    missed = 1 - gh.epistemic / full.epistemic
    print("2. 5-node Gauss–Hermite at the prior σ, against the tables:")
    q = np.percentile(missed, [50, 90, 100])
    print(
        f"   share of the epistemic variance missed: median {q[0]:.0%}, 90th percentile "
        f"{q[1]:.0%}, largest {q[2]:.0%}"
    )

    z = rng.uniform(lo, hi, size=(2000, 2))
    fm, fv = g.predict_fast(z)
    em, ev = g.predict(z)
    print("3. predict_fast (161² lattice) against exact prediction:")
    print(f"   mean max |error| {np.abs(fm - em).max():.1e}, variance {np.abs(fv - ev).max():.1e}")

    k = world.latent
    model = world.latent_spatial
    y = world.scalers[k].transform(world.survey.column(k))
    xy = world.survey.xy
    pos, val, counts = pool_samples(xy, y, float(model.kernel.length_scale) / 32)
    pooled = dense_posterior_mean(model, pos, val[:, 0], world.grid.centres, model.noise / counts)
    unpooled = dense_posterior_mean(model, xy, y, world.grid.centres)
    d = pooled - unpooled
    print(f"4. pooling the survey ({len(xy)} → {len(pos)} points) before the truth's solve:")
    print(f"   rms change {np.sqrt(np.mean(d**2)):.1e}, max {np.abs(d).max():.1e} (normalised)")

    w5 = build_world(ScenarioConfig(data=args.data, observables=FIVE))
    g5 = w5.latent_map
    sd5 = np.sqrt([m.kernel.amplitude for m in w5.spatial])
    sep = g5.expectations_
    print(
        f"5. S = 5 without a lattice: Tucker ranks {sep.ranks}, core CP rank "
        f"{len(sep.cp_weights)} (relative error {sep.cp_error:.1e})"
    )
    cells = rng.integers(0, len(w5.truth), 30)
    for frac in (0.05, 0.3, 1.0):
        m = w5.truth[cells]
        s = np.tile(sd5 * frac, (len(cells), 1))
        ev5 = sep.evaluate(m.T, s.T)
        mc = monte_carlo(m, s**2, g5.predict, 20_000, np.random.default_rng(1))
        rel = np.abs(ev5.epistemic - mc.epistemic) / mc.epistemic
        mean_err = np.abs(g5.model_.mean + ev5.mean - mc.mean).max()
        print(
            f"   σ = {frac:.2f}·prior: mean max |error| {mean_err:.1e} (Monte Carlo s.e. "
            f"{np.sqrt(mc.epistemic / 20_000).max():.1e}); epistemic variance relative error "
            f"median {np.median(rel):.1%}, max {rel.max():.1%}"
        )

    print("6. the pseudo-readings' error model learned from the survey:")
    for (s, t), r in sorted(world.residuals.items()):
        print(
            f"   h_{world.observables[s]} → {world.observables[t]}: place fraction "
            f"{r.place_fraction:.2f}, length scale {r.length_scale:.1f} m"
        )


if __name__ == "__main__":
    main()
