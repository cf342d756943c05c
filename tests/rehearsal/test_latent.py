"""A rehearsal boat's latent samples (``aslap boats --latent-after``, issue 26): one per
stop, once it has stood still that long, the latent's truth at its cell plus the survey's
latent noise from its own seeded stream, under the latent's NAMED_VALUE_FLOAT name."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aslap.errors import InputError
from aslap.live.link import value_name
from aslap.rehearsal.boats import BoatsConfig

from .test_boats import fleet_of, target

TICK = 0.05


def latent_packets(g, name: str) -> list:
    return [
        (t, m)
        for t, m in g.heard
        if m.get_type() == "NAMED_VALUE_FLOAT" and m.name.rstrip("\x00") == name
    ]


def test_a_boat_standing_still_sends_one_latent_reading_of_the_truth_plus_noise(model):
    """Both boats stand at the start: each sends one latent reading at 30 s, not again
    while it stays; its value is φ's truth at the cell plus sd·z, z the first draw of the
    boat's latent stream (SeedSequence(seed).spawn(2N)[N + r])."""
    w = model.world
    boats, grounds, events = fleet_of(model, team="z1:1,z2:1", seed=7, latent_after=30.0)
    for g in grounds:
        g.run(0.0, 80.0)
    name = value_name(w.latent)
    cells, _ = model.cells_of(*map(np.array, zip(*[b.position for b in boats], strict=True)))
    seeds = np.random.SeedSequence(7).spawn(4)
    sd = math.sqrt(w.latent_spatial.noise)
    for r, g in enumerate(grounds):
        got = latent_packets(g, name)
        assert len(got) == 1
        t, msg = got[0]
        assert 30.0 <= t < 30.0 + 2 * TICK  # the first tick after standing 30 s
        assert msg.time_boot_ms == pytest.approx(t * 1000, abs=1)
        z = np.random.default_rng(seeds[2 + r]).standard_normal()
        expect = np.float32(w.scalers[w.latent].inverse(w.latent_truth[cells[r]] + sd * z))
        assert msg.value == expect
        logged = [e for e in events if e.get("event") == "latent-reading" and e["robot"] == r]
        assert [e["value"] for e in logged] == [float(expect)]


def test_a_boat_that_moves_and_stops_again_sends_another_and_readings_are_unchanged(model):
    """Moved 40 m and stopped, the boat samples again 20 s after it stopped; its
    observable readings are the same draws as a boat without latent samples."""
    (boat,), (g,), events = fleet_of(model, seed=3, latent_after=20.0, speed=2.0)
    (plain,), (gp,), plain_events = fleet_of(model, seed=3, speed=2.0)
    for ground in (g, gp):
        ground.run(0.0, 25.0)
        lat, lon = ground.boat.to_latlon(0.0, 40.0)
        target(ground, lat, lon)
        ground.run(25.0, 90.0)
    got = latent_packets(g, value_name(model.world.latent))
    # stopped at 25 + 38/2 + 2/1 = 46 s: at 2 m/s to 2 m out, then slowing at 1 m/s²
    assert [round(t, 1) for t, _ in got] == [20.0, 66.0]
    assert not latent_packets(gp, value_name(model.world.latent))
    readings = [e["value"] for e in events if e.get("event") == "reading"]
    assert readings == [e["value"] for e in plain_events if e.get("event") == "reading"]


def test_latent_after_must_be_positive():
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(InputError, match="--latent-after"):
            BoatsConfig(latent_after=bad)
