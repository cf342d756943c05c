"""The straightforward implementation of the paper's missions, kept as the baseline.

What a first implementation of Algorithm 1 does: at every step refit a scikit-learn GP
per observable field on all readings so far (kernel fixed to the fitted one, per-reading
noise as ``alpha``), predict Ẑ at every cell, and push Monte Carlo samples of every cell
through a scikit-learn GP of g. Same world, grid, g, h_s and planner as the engine.
"""

from __future__ import annotations

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from aslap.config import MissionConfig
from aslap.planning.objectives import CellScores
from aslap.planning.planners import MyopicPlanner
from aslap.sim.mission import team_sensors
from aslap.world.scenario import World


def sklearn_field_gp(model, X, y, noise):
    kernel = ConstantKernel(model.kernel.amplitude, "fixed") * RBF(
        model.kernel.length_scale, "fixed"
    )
    gp = GaussianProcessRegressor(kernel, alpha=noise, optimizer=None, normalize_y=False)
    return gp.fit(X, y - model.mean)


def sklearn_latent_map(world: World) -> GaussianProcessRegressor:
    g = world.latent_map
    k = g.model_.kernel
    kernel = ConstantKernel(k.amplitude, "fixed") * RBF(k.length_scale, "fixed") + WhiteKernel(
        g.model_.noise, "fixed"
    )
    gp = GaussianProcessRegressor(kernel, alpha=1e-10, optimizer=None)
    return gp.fit(g.X_, g.y_ - g.model_.mean)


class BaselineBelief:
    """Ẑ refitted from scratch and φ̂ by Monte Carlo, every time it is asked."""

    def __init__(self, world: World, g_gp: GaussianProcessRegressor, samples: int):
        self.world, self.g_gp, self.samples = world, g_gp, samples
        self.obs = [([], [], []) for _ in world.spatial]

    def observe(self, field, cell, value, noise):
        X, y, nz = self.obs[field]
        X.append(self.world.grid.centres[cell])
        y.append(value)
        nz.append(noise)

    def latent(self, rng):
        w = self.world
        centres = w.grid.centres
        means, sds = [], []
        for s, model in enumerate(w.spatial):
            X, y, nz = self.obs[s]
            gp = sklearn_field_gp(model, np.array(X), np.array(y), np.array(nz))
            m, sd = gp.predict(centres, return_std=True)
            means.append(m + model.mean)
            sds.append(sd)
        mu, sd = np.stack(means, 1), np.stack(sds, 1)
        n, S = mu.shape
        z = mu[:, None, :] + sd[:, None, :] * rng.standard_normal((n, self.samples, S))
        m, s = self.g_gp.predict(z.reshape(-1, S), return_std=True)
        m = m.reshape(n, -1) + w.latent_map.model_.mean
        v = (s**2).reshape(n, -1)
        epi = m.var(axis=1, ddof=1)
        return m.mean(axis=1), v.mean(axis=1) + epi, epi


def run_baseline_mission(world: World, config: MissionConfig, starts, rng, samples: int = 64):
    """Algorithm 1 with the baseline belief; returns the MSE per step and the paths."""
    S = world.n_sensors
    sensors = team_sensors(S, config.robots_per_sensor)
    g_gp = sklearn_latent_map(world)
    belief = BaselineBelief(world, g_gp, samples)
    noise = np.array([m.noise for m in world.spatial])
    h = list(world.correlations)
    pos = np.asarray(starts, dtype=np.int64).copy()
    mse, paths = [], [pos.copy()]

    def sense(p):
        return world.truth[p, sensors] + np.sqrt(noise[sensors]) * rng.standard_normal(len(p))

    seen = [{} for _ in range(S)]
    z = sense(pos)
    for r, s in enumerate(sensors):
        belief.observe(s, pos[r], z[r], noise[s])
        seen[s][int(pos[r])] = z[r]
    mean, var, epi = belief.latent(rng)
    mse.append(np.mean((mean - world.latent_truth) ** 2))
    use_h = config.correlation and S > 1
    for _ in range(config.horizon):
        score = var if config.objective == "total" else epi
        pos = MyopicPlanner(CellScores(score)).plan(None, None, pos[None], world.grid, [None])[0]
        z = sense(pos)
        pairs = [[] for _ in range(S)]
        for r, s in enumerate(sensors):
            c = int(pos[r])
            for s2 in range(S):
                if use_h and config.refine and s2 != s and c in seen[s2]:
                    pairs[s].append((z[r], s2, seen[s2][c]))
                    pairs[s2].append((seen[s2][c], s, z[r]))
            seen[s][c] = z[r]
        for s in range(S):
            if pairs[s]:
                h[s] = h[s].refine(pairs[s])
        for r, s in enumerate(sensors):
            if use_h:
                m, v = h[s].predict(z[r : r + 1])
                for j, s2 in enumerate(h[s].targets_):
                    belief.observe(s2, pos[r], m[0, j], v[0, j])
            belief.observe(s, pos[r], z[r], noise[s])
        mean, var, epi = belief.latent(rng)
        mse.append(np.mean((mean - world.latent_truth) ** 2))
        paths.append(pos.copy())
    return np.array(mse), np.array(paths)
