"""Online kernels in a field session (issue 26, part A): readings far from the survey's
mean refit the fields, each refit is said and kept in the status, and the session opened
again (the log replayed) has the same belief bits."""

from __future__ import annotations

import numpy as np
import pandas as pd

from aslap.field.report import session_report
from aslap.field.store import new_session, open_session, step_session

from .conftest import centre_start

TEAM = "z1:1,z2:1"


def shifted_readings(model, session, t: float, shift: float):
    """Each robot's true reading at its waypoint, raised by ``shift`` field sds."""
    w = model.world
    cells = session.waypoints
    lat, lon = model.cell_degrees(cells)
    rows = []
    for r, (c, k) in enumerate(zip(cells, session.team.sensors, strict=True)):
        sc = w.scalers[w.observables[k]]
        sd = np.sqrt(sc.inverse_variance(w.spatial[k].kernel.amplitude))
        rows.append((r, t, lat[r], lon[r], float(sc.inverse(w.truth[c, k])) + shift * sd))
    return pd.DataFrame(rows, columns=["robot", "time", "lat", "lon", "value"])


def test_a_session_refits_its_kernels_and_reopens_with_the_same_bits(tmp_path, model_dir, model):
    start = centre_start(model)
    folder = tmp_path / "s"
    new_session(
        folder,
        model_dir,
        team=TEAM,
        starts=[start, start],
        online_kernels="map",
        discrepancy="off",
    )
    said = []
    sess, _ = open_session(folder)
    for t in range(30):
        sess, _, _ = step_session(folder, shifted_readings(model, sess, 10.0 * t, 2.0))
        said += sess.notes
    refits = sess.status()["refits"]
    assert refits, "readings 2 sds above the survey's mean must refit a field"
    assert any(line.startswith("refit: ") for line in said)
    first = refits[0]
    assert first["after"]["mean"] > first["before"]["mean"]
    again, _ = open_session(folder)
    for a, b in zip(sess.belief.fields, again.belief.fields, strict=True):
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.var, b.var)
    timeless = [{k: v for k, v in r.items() if k != "seconds"} for r in refits]
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in again.status()["refits"]] == (
        timeless
    )
    page = session_report(folder)
    assert "Online kernels" in page and page.count("→") >= 3 * len(refits)
