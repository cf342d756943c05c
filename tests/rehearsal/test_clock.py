"""The rehearsal's clock under load and its record of what went out: a late tick steps
the boats through the times it missed (their streams keep their times and their tracks
their shape), and a boat records the first message that went out with a new mode, fix
or target (what tests order fly's commands against)."""

from __future__ import annotations

import math

import pytest

from aslap.live.link import mavlink
from aslap.rehearsal.boats import TICK_S, Fleet, parse_mode_switch
from aslap.rehearsal.options import Window

from .test_boats import Wire, fleet_of, target

SPEEDUP = 20.0


class Quiet(Wire):
    """A boat's link that brings it nothing (what the ground says goes through Ground)."""

    def recv_msg(self):
        return None


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def fly_north(model, walls: list[float]):
    """One boat (1.5 m/s) sent 100 m north at time 0, its fleet ticked at the wall times
    ``walls`` (s) at ×20: the GLOBAL_POSITION_INT it sent, as (boot s, metres north)."""
    (boat,), (g,), _ = fleet_of(model, speedup=SPEEDUP)
    wire = Quiet()
    boat._gate.link = wire  # what the boat sends from here on
    target(g, *boat.to_latlon(0.0, 100.0))
    g.deliver(0.0)
    clock = FakeClock()
    fleet = Fleet([boat], [wire], SPEEDUP, clock=clock)
    for t in walls:
        clock.t = t
        fleet.tick()
    lat0 = boat.spec.start[0]
    north = 6378137.0 * math.pi / 180  # metres per degree of latitude (the boat's frame)
    return [
        (m.time_boot_ms / 1e3, (m.lat / 1e7 - lat0) * north)
        for m in wire.take()
        if m.get_type() == "GLOBAL_POSITION_INT"
    ]


def test_a_late_tick_keeps_the_streams_times_and_the_track_straight(model):
    """Ticks every 10 ms but for one 0.5 s stall (10 simulated s at ×20): the 1 Hz
    positions still come every simulated second, each at 1.5 m/s × its own time; without
    the catch-up they would jump 10 s and the track would have a hole there."""
    walls = [k * TICK_S for k in range(1, 50)] + [0.5 + 0.49 + k * TICK_S for k in range(50)]
    fixes = fly_north(model, walls)
    times = [t for t, _ in fixes]
    assert times[-1] >= 25.0
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert max(gaps) <= 1.0 + SPEEDUP * TICK_S + 1e-9, gaps
    for t, y in fixes:
        assert y == pytest.approx(1.5 * t, abs=0.02), (t, y)


def test_ticks_on_time_step_the_boats_as_before(model):
    """No tick late by more than two waits: no catch-up, the positions those of the
    ticks themselves."""
    fixes = fly_north(model, [k * TICK_S for k in range(1, 120)])
    ticks = {round(k * TICK_S * SPEEDUP, 6) for k in range(1, 120)}
    assert fixes and all(round(t, 6) in ticks for t, _ in fixes)


def test_a_boat_records_the_first_message_that_went_out_with_news(model):
    """The crew takes the boat at 5 s while it is silent (an outage 4–8 s) and its fix
    goes at 12 s for 3 s: the MANUAL heartbeat is recorded when the first one goes out
    after the outage (8 s, heartbeats at 1 Hz), the lost fix at the first GPS_RAW_INT
    after 12 s and the fix back at 15 s; nothing is recorded twice."""
    (boat,), (g,), events = fleet_of(
        model,
        mode_switches=(parse_mode_switch("0:5:MANUAL"),),
        outages=(Window(0, 4.0, 4.0),),
        gps_losses=(Window(0, 12.0, 3.0),),
    )
    g.run(0.0, 20.0)
    reports = [
        (e["sim_time"], e["message"], {k: v for k, v in e.items() if k not in BASE})
        for e in events
        if e.get("event") == "report"
    ]
    beats = [(t, s["mode"]) for t, m, s in reports if m == "HEARTBEAT"]
    assert beats == [(0.0, "GUIDED"), (8.0, "MANUAL")]
    fixes = [(t, s["fix_type"]) for t, m, s in reports if m == "GPS_RAW_INT"]
    assert fixes == [(0.0, 3), (12.0, 1), (15.0, 3)]
    heard = [m.custom_mode for t, m in g.heard if m.get_type() == "HEARTBEAT" and t < 8.0]
    assert mavlink.ROVER_MODE_MANUAL not in heard  # fly could not have known before 8 s


BASE = {"robot", "sim_time", "event", "message"}
