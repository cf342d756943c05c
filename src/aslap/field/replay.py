"""Rehearsal: drive a session from a world's truth before going out.

Each step every robot "reads" at its waypoint: the true value of its field there plus
sensor noise (the noise stream `aslap simulate` draws for the same seed), or, with
``nearest_sample``, the survey's real reading nearest to the waypoint. The readings go
through the same path as a live crew's (physical units, lat/lon fixes, the session
folder), so with the model's own survey as truth the MSE curve is `aslap simulate`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from aslap.data.survey import Survey, load_survey
from aslap.errors import InputError
from aslap.field.lock import writer_lock
from aslap.field.model import Model
from aslap.field.session import Session
from aslap.field.store import advance, new_session, open_session
from aslap.gp.fit import dense_posterior_mean, pool_samples
from aslap.io import write_json
from aslap.sim.streams import trial_rng
from aslap.world.metrics import calibration, mse_per_row


def truth_from_survey(model: Model, survey: Survey) -> tuple[np.ndarray, np.ndarray]:
    """Another survey of the same area on the model's grid: each quantity's GP regression
    (the model's kernels and scalers), as the model's own truth was made."""
    w = model.world
    if survey.crs != model.crs:
        raise InputError(
            f"{survey.source}: its positions project to {survey.crs}, the model's to "
            f"{model.crs}; is it the same lake?"
        )
    out = []
    models = [*w.spatial, w.latent_spatial]
    for name, m in zip([*w.observables, w.latent], models, strict=True):
        z = w.scalers[name].transform(survey.column(name))
        pos, val, counts = pool_samples(survey.xy, z, float(m.kernel.length_scale) / 32)
        out.append(dense_posterior_mean(m, pos, val[:, 0], w.grid.centres, m.noise / counts))
    return np.stack(out[:-1], axis=1), out[-1]


def _rehearsal_truth(
    model: Model, truth: str | Path | None
) -> tuple[np.ndarray, np.ndarray, Survey]:
    """The truth a rehearsal reads (observables, latent) and its survey: the model's own,
    or that of the survey file ``truth`` on the model's grid."""
    w = model.world
    if truth is None:
        return w.truth, w.latent_truth, w.survey
    survey = load_survey(truth, w.observables, w.latent)
    Z, phi = truth_from_survey(model, survey)
    return Z, phi, survey


def _reader(
    model: Model,
    session: Session,
    Z: np.ndarray,
    survey: Survey,
    tree: cKDTree | None,
    rng: np.random.Generator,
) -> Callable[[int], pd.DataFrame]:
    """The readings of step t, as a function of t: each robot's true value at its waypoint
    plus sensor noise, or with a ``tree`` (of the survey's positions) the survey's reading
    nearest to it."""
    w = model.world
    noise_sd = np.sqrt(session.team.noise)
    kinds = session.team.sensors

    def readings(t: int) -> pd.DataFrame:
        cells = session.waypoints
        if tree is not None:
            _, idx = tree.query(w.grid.centres[cells])
            values = [survey.column(w.observables[k])[i] for k, i in zip(kinds, idx, strict=True)]
        else:
            z = Z[cells, kinds] + noise_sd[kinds] * rng.standard_normal(len(kinds))
            values = [w.scalers[w.observables[k]].inverse(v) for k, v in zip(kinds, z, strict=True)]
        lat, lon = model.cell_degrees(cells)
        return pd.DataFrame(
            {
                "robot": np.arange(len(kinds)),
                "time": float(t),
                "lat": lat,
                "lon": lon,
                "value": np.asarray(values, dtype=np.float64),
            }
        )

    return readings


def _score(t: int, phi: np.ndarray, s: Session) -> tuple[int, float, float, float]:
    """Step t's row of the replay table: the MSE, 95 % coverage and z² of φ̂ (as it is
    mapped: with δ where the session models it) against phi."""
    now = s.belief.mapped()
    cov, z2 = calibration(phi, now.mean, now.var)
    return (t, float(mse_per_row(phi, now.mean)[0]), float(cov[0]), float(z2[0]))


def _write_replay(folder: Path, rows: list, about: dict) -> pd.DataFrame:
    """The replay table from its rows, written as ``replay.csv``, and ``replay.json``
    (``about`` then the MSE curve)."""
    table = pd.DataFrame(rows, columns=["step", "mse", "coverage95", "z2"])
    table.to_csv(folder / "replay.csv", index=False, float_format="%.10g")
    write_json(folder / "replay.json", {**about, "mse": table["mse"].tolist()})
    return table


def replay(
    model_dir: str | Path,
    folder: str | Path,
    *,
    team,
    starts,
    steps: int,
    planner: str,
    seed: int = 0,
    truth: str | Path | None = None,
    nearest_sample: bool = False,
    lookahead_depth: int | None = None,
    objective: str | None = None,
    timezone: str | None = None,
    budget: float | None = None,
    budget_per_robot: tuple[tuple[int, float], ...] = (),
    recover: tuple[str, ...] = (),
    reserve: float | None = None,
    discrepancy: str = "survey",
    online_kernels: str = "off",
    goal: str = "map",
    plan_for: str = "goal",
) -> pd.DataFrame:
    """Run a rehearsal into a new session folder; returns (and writes ``replay.csv``)
    the MSE and calibration of φ̂ against the truth at steps 0..``steps``. The budget
    options are :meth:`Session.create`'s: the rehearsed boats come home; so is
    ``discrepancy`` (the rehearsal takes no latent readings: with δ, φ̂'s variance holds
    δ's prior, and its mean is g's part's), ``online_kernels``, ``goal`` and
    ``plan_for`` (the boats plan for the goal; the table scores the map all the same)."""
    if steps < 1:
        raise InputError(f"--steps must be at least 1, got {steps}")
    folder = Path(folder)
    session = new_session(
        folder,
        model_dir,
        team=team,
        starts=starts,
        planner=planner,
        seed=seed,
        horizon=steps,
        lookahead_depth=lookahead_depth,
        objective=objective,
        timezone=timezone,
        budget=budget,
        budget_per_robot=budget_per_robot,
        recover=recover,
        reserve=reserve,
        discrepancy=discrepancy,
        online_kernels=online_kernels,
        goal=goal,
        plan_for=plan_for,
    )
    model = session.model
    Z, phi, survey = _rehearsal_truth(model, truth)
    tree = cKDTree(survey.xy) if nearest_sample else None
    session, state = open_session(folder)
    readings = _reader(model, session, Z, survey, tree, trial_rng(seed, 0))
    rows = []
    with writer_lock(folder, "aslap session replay"):
        for t in range(steps + 1):
            advance(folder, session, state, readings(t), f"replay step {t}")
            rows.append(_score(t, phi, session))
    about = {
        "truth": str(truth) if truth is not None else model.world.survey.source,
        "readings": "nearest survey sample" if nearest_sample else "truth + sensor noise",
        "steps": steps,
        "seed": seed,
    }
    return _write_replay(folder, rows, about)
