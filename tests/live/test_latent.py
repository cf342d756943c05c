"""Latent readings as fly takes them (issue 26), without sockets: a boat's latent
NAMED_VALUE_FLOATs told apart from its sensor's, a repeated packet counted once, a value
beyond ±10 survey sds dropped with a warning naming the boat, placed on the track at
their time; the crew's latent log followed; a flight's latent journal read back; the
hold of a boat for a sample, its release and its dwell."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from aslap.errors import InputError
from aslap.field.journal import Journal
from aslap.field.latent import LATENT_JOURNAL, LatentSample, unlogged_latent
from aslap.live.fleet import build_fleet
from aslap.live.hold import Holds
from aslap.live.latent import OFF, LatentIntake
from aslap.live.link import parse_connection
from aslap.live.tail import LatentTail

from .test_contact import contact, fix, value


def latent_contact():
    c = contact()
    c.latent = LatentIntake("orp", "orp", (-100.0, 500.0))
    c.clock.system_time(1_700_000_000_000_000, 0)
    return c


def test_latent_packets_go_to_the_latent_and_a_repeat_counts_once():
    c = latent_contact()
    c.position(fix(1000, 45.0, -73.0), 0.0)
    for msg in (value(1500, 212.5, b"orp"), value(1500, 212.5, b"orp"), value(1600, 20.0)):
        assert c.named_value(msg, 0.0) is None
    assert c.latent.pending == [("boot", 1.5, 212.5)]  # once, and not the sensor's
    assert c.pending == [("boot", 1.6, 20.0)]
    c.position(fix(2000, 45.0002, -73.0004), 0.0)
    c.latent.place(c, lambda lat, lon: np.full(len(lat), 84))
    (row,) = c.latent.ready
    assert row[0] == 0 and row[1] == 1_700_000_001.5 and row[4] == 212.5 and row[6] == 84
    assert math.isclose(row[2], 45.0001) and math.isclose(row[3], -73.0002)
    assert c.readings == 0  # a latent reading is not a sensor reading


def test_a_latent_value_beyond_ten_sds_is_a_warning_naming_the_boat():
    c = latent_contact()
    why = c.named_value(value(1500, 212000.0, b"orp"), 0.0)
    assert why[0] == "latent-range" and why[1].startswith("warning: robot 0: ")
    assert "212000" in why[1] and "-100..500" in why[1]
    assert c.named_value(value(1600, float("nan"), b"orp"), 0.0)[0] == "latent-nan"
    assert c.latent.pending == [] and c.latent.dropped == {"latent-range": 1, "latent-nan": 1}


def test_a_session_without_delta_ignores_latent_packets_with_one_note_for_all_boats():
    c = contact()
    c.latent = LatentIntake("orp", "orp", (-100.0, 500.0), off="ignored: no δ")
    why = c.named_value(value(1500, 212.5, b"orp"), 0.0)
    assert why == ("latent-off", "ignored: no δ", OFF)  # OFF: one key for every boat
    assert c.latent.pending == [] and c.pending == []


def test_the_latent_log_is_followed_with_the_latents_name_as_its_value_column(tmp_path):
    path = tmp_path / "lab.csv"
    path.write_text(
        "Robot,time,lat,lon,ORP\n"
        "1,2026-12-16T10:00:00Z,45.6,-73.19,212.5\n"
        "2,2026-12-16T10:00:01Z,45.6,-73.19,200\n"
        "0,not a time,45.6,-73.19,200\n"
        "0,2026-12-16T10:00:02Z,,-73.19,200\n"
        "0,2026-12-16T10:00:03Z,45.6,-73.19,2"
    )
    tail = LatentTail(path, "orp", 2, None)
    rows, notes = tail.poll()
    assert rows == [(1, 1_797_415_200.0, 45.6, -73.19, 212.5)]
    assert len(notes) == 3 and all("skipped" in n for n in notes)
    assert "robot '2'" in notes[0] and "line 4" in notes[1] and "line 5" in notes[2]
    with open(path, "a") as fh:
        fh.write("05\n")
    assert tail.poll() == ([(0, 1_797_415_203.0, 45.6, -73.19, 205.0)], [])


def test_the_latent_journal_holds_what_the_session_has_not_taken(tmp_path):
    folder = tmp_path / LATENT_JOURNAL
    folder.mkdir()
    j = Journal(folder)
    rows = [(0, 1.7e9 + 0.1, 45.6, -73.19, 212.5), (1, 1.7e9 + 2.0, 45.61, -73.18, 200.25)]
    j.append(rows)
    j.close()
    log = pd.DataFrame([rows[0]], columns=["robot", "time", "lat", "lon", "value"])
    session = SimpleNamespace(team=SimpleNamespace(n_robots=2), latent_log=log)
    fresh = unlogged_latent(tmp_path, session)
    assert fresh.to_records(index=False).tolist() == [rows[1]]


# ---------------------------------------------------------------------- holds
def flight_with(sample, cell_of_fix=84):
    said: list[str] = []
    boats = [contact(), contact()]
    for r, c in enumerate(boats):
        c.robot, c.commanding = r, True
        c.position(fix(1000 * (r + 1), 45.6, -73.19), 0.0)
    session = SimpleNamespace(
        latent_sample=lambda: sample, model=SimpleNamespace(world=SimpleNamespace(latent="orp"))
    )
    flight = SimpleNamespace(
        session=session,
        contacts=boats,
        cells_of=lambda lat, lon: np.full(len(lat), cell_of_fix),
        say=said.append,
    )
    return flight, boats, said


def sample_at(robot, at="position", cell=84):
    return LatentSample(robot, at, cell, 45.6043002, -73.1938458, 1.0, 0.06, 0.01)


def test_the_boat_whose_cell_the_sample_names_is_held_and_released_by_its_reading():
    flight, (c0, c1), said = flight_with(sample_at(1))
    holds = Holds(2, 120.0)
    assert holds.choose(flight, [c0, c1]) == [c1]
    assert said == ["latent: hold boat 1 at 45.6043002,-73.1938458 for a latent sample (2 left)"]
    assert holds.holding(c1) and not holds.holding(c0)
    t0 = holds.held[1].since
    holds.tick(flight, [(0, 1.7e9, 45.6, -73.19, 200.0, 84)], t0 + 1)  # another boat's
    holds.tick(flight, [(1, 1.7e9, 45.6, -73.19, 200.0, 85)], t0 + 1)  # another cell
    assert holds.holding(c1) and holds.left == 2
    holds.tick(flight, [(1, 1.7e9, 45.6, -73.19, 212.5, 84)], t0 + 2)
    assert not holds.holding(c1) and holds.left == 1
    assert c1.need_boot == 2.0  # decided for again on its readings since the hold
    assert said[-1] == (
        "latent: boat 1's latent reading at 45.6043002,-73.1938458 is in (orp 212.5): "
        "released (1 left)"
    )


def test_a_hold_ends_after_the_dwell_and_counts_the_sample():
    flight, (c0, c1), said = flight_with(sample_at(0))
    holds = Holds(1, 2.0)
    assert holds.choose(flight, [c0, c1]) == [c0]
    t0 = holds.held[0].since
    holds.tick(flight, [], t0 + 1.99)
    assert holds.holding(c0)
    holds.tick(flight, [], t0 + 2.0)
    assert not holds.holding(c0) and holds.left == 0 and c0.need_boot == 1.0
    assert "no latent reading from boat 0" in said[-1] and "(0 left)" in said[-1]
    assert holds.choose(flight, [c0, c1]) == []  # none left


def test_no_hold_where_the_sample_is_not_a_deciding_boats_cell():
    for sample, deciding, cell in (
        (sample_at(0, at="waypoint"), [0, 1], 84),  # where a boat goes next
        (sample_at(1), [0], 84),  # a boat on its way: not decided for now
        (sample_at(0), [0, 1], 85),  # its fix lies in another cell
        (None, [0, 1], 84),  # no δ
    ):
        flight, boats, said = flight_with(sample, cell)
        holds = Holds(1, 120.0)
        assert holds.choose(flight, [boats[r] for r in deciding]) == [] and said == []


def test_a_held_boat_the_crew_takes_ends_its_hold_without_a_sample():
    flight, (c0, c1), said = flight_with(sample_at(0))
    holds = Holds(1, 120.0)
    holds.choose(flight, [c0, c1])
    holds.drop(flight, c0)
    assert not holds.holding(c0) and holds.left == 1
    assert said[-1] == "latent: boat 0 is no longer commanded: its hold ends (1 left)"


def test_a_boat_whose_readings_would_take_the_latents_name_is_refused():
    """NAMED_VALUE_FLOAT names are 10 bytes: ``temperature_surface`` and the latent
    ``temperature_bottom`` are both ``temperatur``."""
    entry = {"robot": 0, "connection": parse_connection("udpin:127.0.0.1:14551"), "sysid": None}
    with pytest.raises(InputError, match="'temperatur' is the latent temperature_bottom's"):
        build_fleet([entry], ["temperature_surface"], None, {}, {}, latent="temperature_bottom")
    (boat,) = build_fleet(
        [entry], ["temperature_surface"], None, {0: "t_surf"}, {}, latent="temperature_bottom"
    )
    assert boat.value_name == "t_surf"
