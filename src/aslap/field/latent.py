"""Direct readings of the latent in the field (an ORP probe left to settle for minutes, a
lab's result for a water sample): their files, and where the next one would pay most.

The latent is φ(x) = g(Z(x)) + δ(x), δ a spatial GP of g's error
(:mod:`aslap.belief.discrepancy`). A session that models δ (``session new
--discrepancy survey``, the default) conditions δ on each latent reading at the water
cell of its fix, in normalised units, so the maps and the report show φ̂ corrected
near the samples; the observable planners still read g's part, which only the
observables change.

A latent-readings file has the readings' columns, ``robot,time,lat,lon,value``
(:mod:`aslap.field.readings`; the robot is the boat that took the sample), with
``value`` in the latent's own physical units; the value column may also be named after
the latent (as in the survey). Besides the readings' checks, a file is refused whole
when it is not the latent's: a ``sensor`` column naming another quantity, observables'
columns and no latent value, or a value more than :data:`UNIT_SDS` survey standard
deviations from the survey's mean (another unit: mV for V, % for mg/L).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from aslap.data.tables import read_table
from aslap.errors import InputError
from aslap.field.journal import read_journal
from aslap.field.readings import COLUMNS, to_arrays

#: A latent reading further than this many survey sds from the survey's mean is taken
#: for a unit mismatch.
UNIT_SDS = 10.0
#: The folder of a live flight's second journal, of the latent readings it received and
#: has not yet told (``aslap fly``; its ``journal.csv`` is :mod:`aslap.field.journal`'s
#: format, robot,time,lat,lon,value).
LATENT_JOURNAL = "latent-journal"


def read_latent_readings(
    path: str | Path, n_robots: int, world, timezone: str | None = None
) -> tuple[pd.DataFrame, tuple[str, ...]]:
    """A latent-readings CSV (delimiter, decimal mark and encoding detected), checked
    against ``world``'s latent (see the module notes), as ``robot,time,lat,lon,value``;
    and the notes on how it was read."""
    label = str(path)
    table = read_table(path)
    cols = latent_arrays(table.frame, n_robots, label, world, timezone)
    return pd.DataFrame(cols), table.notes


def latent_arrays(
    raw: pd.DataFrame, n_robots: int, label: str, world, timezone: str | None = None
) -> dict[str, np.ndarray]:
    """The columns of a table of latent readings as arrays (robot, time, lat, lon, value
    in the latent's physical units), checked: the readings' checks
    (:func:`~aslap.field.readings.to_arrays`), then that the table is ``world``'s latent
    in its units (an :class:`~aslap.errors.InputError` naming the line otherwise)."""
    latent = world.latent
    names = {str(c).strip().lower(): c for c in raw.columns}
    own = latent.strip().lower()
    if "value" in names and own in names and own != "value":
        raise InputError(
            f"{label}: both a value and a {latent} column; keep the one with the readings"
        )
    if "value" not in names:
        if own in names:
            raw = raw.rename(columns={names[own]: "value"})
        else:
            observed = [n for n in world.observables if n.strip().lower() in names]
            if observed:
                raise InputError(
                    f"{label}: a column {observed[0]} but none named value or {latent}: "
                    f"readings of {observed[0]} go in --readings; latent readings need "
                    f"{','.join(COLUMNS)} with value in {latent}'s units"
                )
    if "sensor" in names and len(raw):
        sensor = raw[names["sensor"]].astype(str).str.strip()
        bad = sensor.str.lower().to_numpy() != own
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"{label}: line {i + 2}: sensor {sensor.iloc[i]!r} is not the latent "
                f"{latent!r} (readings of the observables go in --readings)"
            )
    cols = to_arrays(raw, n_robots, label, timezone)
    check_units(cols["value"], world, label)
    return cols


def unit_bounds(world) -> tuple[float, float, float, float]:
    """The survey's latent mean and sd, and the range of values taken as its units:
    mean ± :data:`UNIT_SDS` sd (physical units)."""
    survey = world.survey.column(world.latent)
    mean, sd = float(np.mean(survey)), float(np.std(survey))
    sd = max(sd, 1e-12 * max(abs(mean), 1.0))  # a constant survey: any other value is off
    return mean, sd, mean - UNIT_SDS * sd, mean + UNIT_SDS * sd


def check_units(values: np.ndarray, world, label: str) -> None:
    """Refuse latent readings (physical units) further than :data:`UNIT_SDS` sds from
    the survey's mean, naming the first line and the survey's range."""
    survey = world.survey.column(world.latent)
    mean, sd, _, _ = unit_bounds(world)
    far = np.abs(values - mean) > UNIT_SDS * sd
    if far.any():
        i = int(np.flatnonzero(far)[0])
        low, high = mean - UNIT_SDS * sd, mean + UNIT_SDS * sd
        raise InputError(
            f"{label}: line {i + 2}: {world.latent} {values[i]:.6g} is more than "
            f"{UNIT_SDS:g} sd from the survey's (mean {mean:.4g}, sd {sd:.4g}: {low:.4g} to "
            f"{high:.4g}; the survey ranges {float(survey.min()):.4g} to "
            f"{float(survey.max()):.4g}); is it in the survey's units?"
        )


@dataclass(frozen=True)
class LatentSample:
    """Where the next latent sample would pay most, among the cells the boats are at
    and are going to.

    Attributes
    ----------
    robot : int
        The boat whose cell it is.
    at : str
        ``"position"`` (the cell of its latest fix) or ``"waypoint"`` (its next one).
    cell : int
        The water cell.
    lat, lon : float
        Its centre, WGS 84 degrees.
    value : float
        The fall of δ's variance, summed over the water cells, from one latent reading
        there (normalised units²; :meth:`Discrepancy.value`): φ̂'s variance falls by
        as much.
    share : float
        ``value`` as a fraction of δ's variance summed over the water cells now.
    expected_gain : float
        ``value`` averaged over the water cells in the latent's physical units², as the
        waypoints' expected gains are.
    """

    robot: int
    at: str
    cell: int
    lat: float
    lon: float
    value: float
    share: float
    expected_gain: float

    def to_dict(self) -> dict:
        """JSON-ready."""
        return {
            "robot": self.robot,
            "at": self.at,
            "cell": self.cell,
            "lat": self.lat,
            "lon": self.lon,
            "value": self.value,
            "share": self.share,
            "expected_gain": self.expected_gain,
        }


def next_sample(belief, model, position: np.ndarray, waypoints: np.ndarray) -> LatentSample | None:
    """The best latent sample at the boats' cells, ``position`` then ``waypoints``
    (each (N,)), by :meth:`~aslap.belief.discrepancy.Discrepancy.value` on mission 0
    (the first of equals), on ``model``'s grid; None if ``belief`` does not model δ."""
    d = belief.discrepancy
    if d is None:
        return None
    world = model.world
    g = belief.latent().everywhere()
    N = len(position)
    cells = np.r_[position, waypoints].astype(np.int64)
    value = d.value(0, cells, g)
    i = int(np.argmax(value))
    best = float(value[i])
    total = float(d.posterior(0, g)[1].sum())
    lat, lon = model.cell_degrees(cells[i : i + 1])
    gain = world.scalers[world.latent].inverse_variance(best / world.grid.n_cells)
    return LatentSample(
        robot=i % N,
        at="position" if i < N else "waypoint",
        cell=int(cells[i]),
        lat=float(lat[0]),
        lon=float(lon[0]),
        value=best,
        share=best / total if total > 0 else 0.0,
        expected_gain=float(gain),
    )


def unlogged_latent(folder: str | Path, session) -> pd.DataFrame:
    """The rows of a flight's latent journal (``folder``/:data:`LATENT_JOURNAL`) that
    ``session`` has not taken (whole readings; robots the session has), as
    robot,time,lat,lon,value; empty when there is none."""
    rows = read_journal(Path(folder) / LATENT_JOURNAL)
    rows = rows[rows["robot"] < session.team.n_robots]
    key = ["robot", "time", "lat", "lon", "value"]
    log = session.latent_log
    seen = set(zip(*(log[c].tolist() for c in key), strict=True))
    keys = zip(*(rows[c].tolist() for c in key), strict=True)
    fresh = [k not in seen for k in keys]
    return rows[fresh].reset_index(drop=True)
