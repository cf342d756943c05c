"""Flying a session with distance budgets: the boats come home on their own, the way
home goes up as one mission with ``--command mission`` (cell by cell as position targets
with guided), and a boat home for good is no longer commanded."""

from __future__ import annotations

import pytest

from aslap.field.store import new_session, open_session
from aslap.live.link import mavlink
from aslap.live.track import distance_m
from tests.field.conftest import centre_start

from .conftest import Boats, fly, free_ports
from .test_fly_modes import received

#: Each test flies: ``aslap boats`` and ``aslap fly`` processes (tests/conftest.py).
pytestmark = pytest.mark.flight


@pytest.mark.parametrize("mode", ["guided", "mission"])
def test_boats_with_budgets_come_home_and_stop(tmp_path, model_dir, model, mode):
    cell = float(model.world.grid.cell[0])
    start = centre_start(model)
    folder = tmp_path / "s"
    new_session(folder, model_dir, team="z1:1,z2:1", starts=[start, start], budget=8 * cell)
    port = free_ports(2)
    hold = "HOLD"
    boats = Boats(tmp_path, model_dir, port, "--mode", hold, start=start)
    try:
        res = fly(
            folder,
            [f"0=udpin:127.0.0.1:{port}", f"1=udpin:127.0.0.1:{port + 1}"],
            "--command",
            mode,
            "--take-control",
            "--fence-policy",
            "keep",
            "--steps",
            "60",
        )
    finally:
        boats.stop()
    assert res.returncode == 0, res.stderr + res.stdout
    sess, _ = open_session(folder)
    status = sess.budget_status()
    covered = sess.covered()
    for r in (0, 1):
        assert f"robot {r} (udpin:127.0.0.1:{port + r}): home for good" in res.stdout
        assert status[r]["home_for_good"] and sess.position[r] == sess.home[r]
        # Within its budget: the plan kept the reserve (a tenth of it) in hand.
        assert 0.0 <= status[r]["budget_left_m"] <= status[r]["budget_m"]
        # Charged what its position stream covered (issue 24, 9): the boat's own path,
        # as the places it read at trace it (once a simulated second; no GPS noise).
        # Fixes and readings sample the path at other moments, and a loaded machine
        # steps the boats in longer jumps, so corners are cut differently: within 10 %
        # (the jitter filter is checked exactly in tests/live/test_contact.py).
        read = [d for d in boats.lines() if d.get("robot") == r and d.get("event") == "reading"]
        places = [(start[0], start[1])] + [(d["lat"], d["lon"]) for d in read]
        path = sum(distance_m(*a, *b) for a, b in zip(places, places[1:], strict=False))
        assert sess.stream_m[r] > 0
        assert 0.9 * path - 5.0 <= covered[r] <= 1.02 * path + 5.0, (covered[r], path)
    if mode == "mission":
        counts = [
            d["fields"]["count"]
            for r in (0, 1)
            for d in received(boats, "MISSION_COUNT", r)
            if d["fields"]["mission_type"] == mavlink.MAV_MISSION_TYPE_MISSION
        ]
        assert max(counts) >= 3  # a way home of two cells or more went up as one mission
    else:
        assert not any(
            d["fields"]["mission_type"] == mavlink.MAV_MISSION_TYPE_MISSION
            for r in (0, 1)
            for d in received(boats, "MISSION_COUNT", r)
        )
