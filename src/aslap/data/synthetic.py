"""The built-in synthetic scenario: a seeded lake, correlated fields and a survey track.

It produces a :class:`~aslap.data.survey.Survey`, exactly what a loaded CSV produces, so
it goes through the same pipeline (gridding, ground truth, learned models) as real data.

Fields are drawn from Gaussian processes (random Fourier features of a squared-
exponential kernel, so they can be evaluated anywhere) and mixed to make them
cross-correlated:

    z1 = u1                         ("temperature-like")
    z2 = -0.8 u1 + 0.6 u2           (correlated with z1, ρ = -0.8)
    z3 = 0.5 u2 + 0.866 u3
    z4 = u4
    phi = tanh(1.2 z1) - 0.5 z2 + 0.3 z1 z2 + 0.2 z3 + 0.15 u5 + ε,  ε ~ N(0, 0.05²)

so φ is a nonlinear function of z1 and z2 with aleatoric uncertainty from the part of z3
that z1, z2 do not explain, the unobserved driver u5 and the white noise ε.

**The mission day** (:func:`mission_day_fields`, ``--mission-day SHIFT``): the lake on
the day of a mission, which the team's models (learned on the survey) have not seen.
The survey's drivers u = (u1..u5) become u' = ū + ρ (u − ū) + √(1 − ρ²) v with
ρ = 1 / (1 + SHIFT) (:func:`day_correlation`) and v fresh GP draws of the drivers'
length scales from their own seeded stream, made (over the survey's track) uncorrelated
with u, of mean zero and of u's covariance (ū: u's mean on the track). So on the track
every mix of the u' (z1..z4 above) keeps its mean and spread and correlates with the
survey's at exactly ρ. The mix above is applied to the u'; then each of z1..z4 is
raised by SHIFT times its survey spread (the standard deviation of its noise-free
values along the track), a level the latent does not follow, and φ changes smoothly in
space: φ' = (the formula applied to the u') + SHIFT · A · w(x), w a GP draw of length
scale 250 m standardised over the track (mean 0, sd 1) and A = 0.5 · (φ's survey
spread), so that at SHIFT = 2 the change is as large as φ's own spread. SHIFT = 0
gives the survey's noise-free fields.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
import shapely
from numpy.typing import NDArray

from aslap.data.survey import Survey
from aslap.errors import InputError

Array = NDArray[np.float64]

COLUMNS = ("z1", "z2", "z3", "z4", "phi")
DEFAULT_OBSERVABLES = ("z1", "z2")
DEFAULT_LATENT = "phi"
# The synthetic lake's positions are metres about its centre; so that sessions and GIS
# files can place it on a map it is anchored, by a local transverse Mercator projection,
# at a fictitious spot in southern Québec (no real lake is implied).
CRS = "+proj=tmerc +lat_0=45.6 +lon_0=-73.2 +k=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"

_RADIUS = 300.0  # m, mean radius of the lake
_LENGTH_SCALES = (140.0, 170.0, 120.0, 200.0, 90.0)  # m, of u1..u5
_TRANSECT_SPACING = 20.0  # m between lawnmower lines
_SAMPLE_SPACING = 4.0  # m between samples along a line
_SENSOR_NOISE = 0.02  # standard deviation of every logged value (field units)
_DAY_STREAM = 0xDA7  # the mission day's fresh draws: SeedSequence([seed, _DAY_STREAM])
_DAY_LENGTH_SCALE = 250.0  # m, of w, the smooth change of φ on the mission day
_DAY_CHANGE = 0.5  # A / (φ's survey spread)


def _gp_draw(rng: np.random.Generator, length_scale: float, n_features: int = 300):
    """A unit-variance GP sample path with an SE kernel, as a callable (random Fourier
    features, Rahimi & Recht 2007)."""
    omega = rng.normal(0.0, 1.0 / length_scale, size=(n_features, 2))
    phase = rng.uniform(0.0, 2 * np.pi, size=n_features)
    weights = rng.normal(0.0, 1.0, size=n_features)
    scale = np.sqrt(2.0 / n_features)

    def f(xy: Array) -> Array:
        return scale * np.cos(xy @ omega.T + phase) @ weights

    return f


def lake_polygon(rng: np.random.Generator) -> shapely.Polygon:
    """An irregular, star-shaped lake outline centred in the positive quadrant."""
    theta = np.linspace(0.0, 2 * np.pi, 96, endpoint=False)
    r = np.ones_like(theta)
    for k, amp in zip((2, 3, 5), (0.18, 0.12, 0.06), strict=True):
        r += amp * rng.uniform(0.5, 1.0) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
    r *= _RADIUS
    pts = np.c_[r * np.cos(theta), r * np.sin(theta)] + 1.6 * _RADIUS
    return shapely.Polygon(pts)


def _drivers(rng: np.random.Generator) -> list[Callable[[Array], Array]]:
    """The latent drivers u1..u5, as callables of positions (m, 2) → (m,)."""
    return [_gp_draw(rng, ls) for ls in _LENGTH_SCALES]


def field_values(rng: np.random.Generator, xy: Array) -> dict[str, Array]:
    """Noise-free values of z1..z4 and the latent's smooth part at ``xy`` (m, 2)."""
    return _mix([f(xy) for f in _drivers(rng)])


def _mix(u: list[Array]) -> dict[str, Array]:
    """z1..z4 and φ's smooth part from the drivers' values u1..u5 (the module's formula)."""
    z1 = u[0]
    z2 = -0.8 * u[0] + 0.6 * u[1]
    z3 = 0.5 * u[1] + 0.866 * u[2]
    z4 = u[3]
    phi = np.tanh(1.2 * z1) - 0.5 * z2 + 0.3 * z1 * z2 + 0.2 * z3 + 0.15 * u[4]
    return {"z1": z1, "z2": z2, "z3": z3, "z4": z4, "phi": phi}


def synthetic_survey(
    seed: int, observables: tuple[str, ...] | None = None, latent: str | None = None
) -> Survey:
    """A seeded synthetic lake survey (lawnmower track of co-located samples).

    Parameters
    ----------
    seed : int
        Same seed, same lake, fields and track.
    observables, latent : optional
        Columns to keep (defaults ``z1, z2`` → ``phi``); any of ``z1..z4, phi``.
    """
    observables = tuple(observables) if observables is not None else DEFAULT_OBSERVABLES
    latent = latent if latent is not None else DEFAULT_LATENT
    for name in (*observables, latent):
        if name not in COLUMNS:
            raise InputError(
                f"synthetic scenario: no column {name!r}; columns are: {', '.join(COLUMNS)}"
            )
    track, rng = _survey_track(seed)
    clean = field_values(rng, track)
    clean["phi"] = clean["phi"] + rng.normal(0.0, 0.05, size=len(track))
    noisy = {k: v + rng.normal(0.0, _SENSOR_NOISE, size=len(track)) for k, v in clean.items()}
    chosen = [*observables, latent]
    if len(set(chosen)) != len(chosen):
        raise InputError(
            f"synthetic scenario: a column is chosen twice among {', '.join(chosen)}; "
            "the latent must not be an observable"
        )
    values = pd.DataFrame({k: noisy[k] for k in chosen})
    return Survey(track, values, observables, latent, CRS, "synthetic", {})


def _survey_track(seed: int) -> tuple[Array, np.random.Generator]:
    """The survey's track (m, 2) and its generator in the state the fields are drawn
    from (after the lake and the track: so the drivers can be drawn again, anywhere)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5CE7]))
    lake = lake_polygon(rng)
    minx, miny, maxx, maxy = lake.bounds
    lines = []
    for k, x in enumerate(np.arange(minx + _TRANSECT_SPACING / 2, maxx, _TRANSECT_SPACING)):
        ys = np.arange(miny, maxy, _SAMPLE_SPACING)
        lines.append(np.c_[np.full_like(ys, x), ys if k % 2 == 0 else ys[::-1]])
    track = np.vstack(lines)
    # The boat's GPS wanders a little around the planned line.
    track = track + rng.normal(0.0, 1.0, size=track.shape)
    inside = shapely.contains_xy(lake, track[:, 0], track[:, 1])
    return track[inside], rng


def day_correlation(shift: float) -> float:
    """ρ = 1 / (1 + SHIFT): the correlation of each mission-day driver with the survey's
    (1 with no shift, ½ at SHIFT = 1)."""
    return 1.0 / (1.0 + shift)


def mission_day_fields(seed: int, shift: float, xy: Array) -> dict[str, Array]:
    """Noise-free z1..z4 and φ of the lake of ``seed`` on a mission day, at ``xy``.

    The day's variant of :func:`synthetic_survey`'s fields (the module's docstring):
    the survey's drivers mixed with fresh ones at correlation :func:`day_correlation`,
    z1..z4 raised by ``shift`` times their survey spread, φ changed by a smooth field.

    Parameters
    ----------
    seed : int
        The survey's seed (the same lake and drivers as ``synthetic_survey(seed)``).
    shift : float
        SHIFT ≥ 0; 0 gives the survey's noise-free fields.
    xy : ndarray of shape (m, 2)
        Positions in metres (the synthetic CRS).

    Returns
    -------
    dict of str to ndarray of shape (m,)
        One entry per column of :data:`COLUMNS`, in physical (field) units.
    """
    if not (np.isfinite(shift) and shift >= 0):
        raise ValueError(f"shift must be a finite number ≥ 0, got {shift!r}")
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must have shape (m, 2), got {xy.shape}")
    track, rng = _survey_track(seed)
    drivers = _drivers(rng)
    if shift == 0:
        return _mix([f(xy) for f in drivers])
    day_rng = np.random.default_rng(np.random.SeedSequence([seed, _DAY_STREAM]))
    fresh = _drivers(day_rng)
    change = _gp_draw(day_rng, _DAY_LENGTH_SCALE)
    rho = day_correlation(shift)
    u_track = [f(track) for f in drivers]
    U = np.stack(u_track, axis=1)
    V = np.stack([f(track) for f in fresh], axis=1)
    u_mean, v_mean = U.mean(axis=0), V.mean(axis=0)
    # Over the track, the fresh draws less their regression on the survey's drivers,
    # coloured (Cholesky factors L) to the drivers' covariance: so that on the track
    # every mix of the day's drivers keeps its mean and spread and correlates with the
    # survey's at exactly ρ.
    B = np.linalg.lstsq(U - u_mean, V - v_mean, rcond=None)[0]
    R = (V - v_mean) - (U - u_mean) @ B
    L_r = np.linalg.cholesky(R.T @ R / len(R))
    L_u = np.linalg.cholesky((U - u_mean).T @ (U - u_mean) / len(U))
    colour = np.linalg.solve(L_r.T, L_u.T)  # R @ colour has the drivers' covariance
    Ux = np.stack([f(xy) for f in drivers], axis=1)
    Vx = np.stack([f(xy) for f in fresh], axis=1)
    Rx = ((Vx - v_mean) - (Ux - u_mean) @ B) @ colour
    U_day = u_mean + rho * (Ux - u_mean) + np.sqrt(1 - rho**2) * Rx
    u_day = list(U_day.T)
    survey = _mix(u_track)
    day = _mix(u_day)
    for k in ("z1", "z2", "z3", "z4"):
        day[k] = day[k] + shift * survey[k].std()
    wt = change(track)
    w = (change(xy) - wt.mean()) / wt.std()
    day["phi"] = day["phi"] + shift * _DAY_CHANGE * survey["phi"].std() * w
    return day
