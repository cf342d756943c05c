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
"""

from __future__ import annotations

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


def field_values(rng: np.random.Generator, xy: Array) -> dict[str, Array]:
    """Noise-free values of z1..z4 and the latent's smooth part at ``xy`` (m, 2)."""
    u = [_gp_draw(rng, ls)(xy) for ls in _LENGTH_SCALES]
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
    track = track[inside]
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
