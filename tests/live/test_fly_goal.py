"""``aslap fly`` on a session with a goal (issue 27): the flight plans for the goal the
session was made with; ``--goal`` and ``--plan-for`` on fly are checks that it is the
session's, and anything else is refused before a boat is touched."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from aslap.config import MissionConfig
from aslap.field.folder import session_of
from aslap.field.store import new_session
from aslap.planning.registry import make_planner
from aslap.sim.streams import default_plan_rng, trial_rng
from tests.field.conftest import centre_start

from .conftest import Boats, fly, free_ports
from .test_fly_errors import refused

#: Each test flies: ``aslap boats`` and ``aslap fly`` processes (tests/conftest.py).
pytestmark = pytest.mark.flight

GOAL = "below:-1.0"  # inside the synthetic survey's range of φ (−2.49 to 1.73)
DECIDED = re.compile(r"step 1: robot (\d) → \([-\d.]+, [-\d.]+\) cell (\d+)")


@pytest.fixture
def goal_session(tmp_path, model_dir, model):
    start = centre_start(model)
    folder = tmp_path / "s"
    new_session(folder, model_dir, team="z1:1,z2:1", starts=[start, start], goal=GOAL)
    return folder


@pytest.mark.parametrize(
    "args, message",
    [
        (["--goal", "above:-1"], f"--goal above:-1: this session plans for {GOAL}"),
        (["--goal", "map"], f"--goal map: this session plans for {GOAL}"),
        (["--plan-for", "map"], "--plan-for map: this session plans for its goal"),
        (["--goal", "below:abc"], "--goal below: the value must be a finite number"),
    ],
)
def test_a_goal_other_than_the_sessions_is_refused_untouched(goal_session, args, message):
    """The refusal names the session's goal; the session is byte for byte as it was."""
    p = free_ports(2)
    vehicles = ["--vehicle", f"0=udpin:127.0.0.1:{p}", "--vehicle", f"1=udpin:127.0.0.1:{p + 1}"]
    line = refused(goal_session, [*vehicles, *args])
    assert message in line, line


def test_a_flight_plans_for_the_sessions_goal(tmp_path, model_dir, model, goal_session):
    """The first decision's waypoints are those of the goal's planner (an independent
    MissionConfig) on the belief of the flight's first readings, not the map's."""
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, start=centre_start(model))
    try:
        res = fly(
            goal_session,
            [f"0=udpin:127.0.0.1:{port}", f"1=udpin:127.0.0.1:{port + 1}"],
            "--dry-run",
            "--steps",
            "1",
            "--goal",
            "below:-1",  # the session's, written another way: accepted
            "--plan-for",
            "goal",
        )
    finally:
        boats.stop()
    assert res.returncode == 0, res.stderr + res.stdout
    decided = {int(r): int(c) for r, c in DECIDED.findall(res.stdout)}
    assert decided, res.stdout
    # The belief of the first decision: the flight's first batch of readings, told to the
    # session as session.json describes it, with the planner's stream as it began.
    log = pd.read_csv(goal_session / "readings.csv")
    first = session_of(goal_session)
    first.replay_log(log[log["batch"] == 0])
    picks = {}
    for goal in (GOAL, "map"):
        planner = make_planner(MissionConfig(goal=goal))
        rng = default_plan_rng(trial_rng(first.seed, 0))
        pos = first.position[None, :]
        picks[goal] = planner.plan(first.belief, first.team, pos, model.world.grid, [rng])[0]
    robots = sorted(decided)
    np.testing.assert_array_equal([decided[r] for r in robots], picks[GOAL][robots])
    assert not np.array_equal(picks[GOAL], picks["map"])  # the goal changed the plan
    goal_lines = [s for s in res.stdout.splitlines() if s.startswith(f"fly: goal {GOAL}: ")]
    assert len(goal_lines) == 1 and "m² confident" in goal_lines[0], res.stdout
