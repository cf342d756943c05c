"""Distance budgets and recovery cells: no mission exceeds its budget, every robot ends
on its recovery cell, distances are what the moves measure, and bad budgets are refused
before anything runs."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pyproj import Transformer

from aslap.cli import main
from aslap.config import MissionConfig, parse_budget_per_robot
from aslap.errors import InputError
from aslap.planning.budget import Budget
from aslap.sim.mission import check_team, run_missions
from aslap.world.grid import OFFSETS, Grid


def oracle_distances(grid: Grid) -> np.ndarray:
    """All-pairs shortest water paths by Floyd–Warshall over the 8-neighbour graph,
    moves measured between cell centres (an independent oracle for scipy's Dijkstra)."""
    n = grid.n_cells
    D = np.full((n, n), np.inf)
    np.fill_diagonal(D, 0.0)
    dx, dy = grid.cell
    where = {tuple(rc): i for i, rc in enumerate(np.argwhere(grid.water).tolist())}
    for (r, c), a in where.items():
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                b = where.get((r + dr, c + dc))
                if b is not None and b != a:
                    D[a, b] = np.hypot(dr * dy, dc * dx)
    for k in range(n):
        D = np.minimum(D, D[:, k, None] + D[None, k, :])
    return D


def random_grid(seed: int, rows: int = 7, cols: int = 9, p: float = 0.7) -> Grid:
    rng = np.random.default_rng(seed)
    water = rng.uniform(size=(rows, cols)) < p
    water[0, 0] = True
    return Grid((10.0, -5.0), (3.0, 4.5), (rows, cols), water)


@pytest.mark.parametrize("seed", range(6))
def test_shortest_water_paths_equal_an_independent_solve(seed):
    grid = random_grid(seed)  # rectangular cells: diagonals are √(dx² + dy²)
    D = oracle_distances(grid)
    np.testing.assert_allclose(grid.path_metres_from(np.arange(grid.n_cells)), D, rtol=1e-12)
    a = np.arange(grid.n_cells)
    for k in range(8):
        b = grid.neighbours[:, k]
        ok = b >= 0
        np.testing.assert_allclose(grid.move_metres(a[ok], b[ok]), D[a[ok], b[ok]], rtol=1e-15)
    assert (grid.move_metres(a, a) == 0).all()
    # A move over more than one cell is charged its shortest water path.
    far = np.flatnonzero(np.isfinite(D[0]) & (D[0] > 10))
    if len(far):
        assert grid.move_metres(np.zeros(len(far), int), far) == pytest.approx(D[0, far])


def test_side_and_diagonal_moves_are_a_cell_and_its_diagonal():
    g = Grid((0.0, 0.0), (2.0, 3.0), (3, 3), np.ones((3, 3), bool))
    c = g.index[1, 1]
    lengths = dict(zip(OFFSETS, g.step_metres[c], strict=True))
    assert lengths[(1, 0)] == 3.0 and lengths[(0, 1)] == 2.0
    assert lengths[(1, 1)] == pytest.approx(np.sqrt(13.0), rel=1e-15)


def test_moves_allowed_are_exactly_those_that_leave_the_way_home():
    g = Grid((0.0, 0.0), (1.0, 1.0), (1, 6), np.ones((1, 6), bool))  # a channel
    budget = Budget(g, np.array([[3.0]]), np.array([[0]]), moves=100)
    here = np.array([[1]])
    allowed = budget.allowed(here, np.array([0]))[0, 0]
    east, west = OFFSETS.index((0, 1)), OFFSETS.index((0, -1))
    # At cell 1 with 3 m left: east to 2 (1 m, 2 m home: 3 ≤ 3) and west home.
    assert allowed[east] and allowed[west] and allowed.sum() == 2
    budget.travelled[:] = 0.5  # 2.5 m left: east no longer leaves the way home
    assert not budget.allowed(here, np.array([0]))[0, 0, east]
    budget.moves_left = 1  # one move left: only home
    assert np.flatnonzero(budget.allowed(here, np.array([0]))[0, 0]).tolist() == [west]


@pytest.fixture(scope="module")
def lakes(synthetic_world):
    return synthetic_world


def cut_lake(world, seed: int, land: float):
    """The world on a random lake: a random share of its water cells made land (islands,
    exclusions), the largest connected part kept."""
    from scipy.sparse.csgraph import connected_components

    g = world.grid
    rng = np.random.default_rng(seed)
    keep = rng.uniform(size=g.n_cells) >= land
    water = np.zeros(g.shape, bool)
    water[g.rowcol[keep, 0], g.rowcol[keep, 1]] = True
    small = Grid(g.origin, g.cell, g.shape, water)
    _, label = connected_components(small._graph(np.ones(small.neighbours.shape)))
    main = label == np.bincount(label).argmax()
    water[:] = False
    rc = small.rowcol[main]
    water[rc[:, 0], rc[:, 1]] = True
    lake = Grid(g.origin, g.cell, g.shape, water)
    cells = g.index[lake.rowcol[:, 0], lake.rowcol[:, 1]]
    return dataclasses.replace(
        world, grid=lake, truth=world.truth[cells], latent_truth=world.latent_truth[cells]
    )


@settings(
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    seed=st.integers(0, 10_000),
    land=st.sampled_from([0.0, 0.15, 0.3]),
    planner=st.sampled_from(["paper", "info-gain", "lookahead"]),
    budgets=st.lists(st.floats(60.0, 700.0), min_size=2, max_size=2),
    horizon=st.integers(5, 40),
    correlation=st.booleans(),
    rule=st.sampled_from(["plan", "turn-home"]),
)
def test_no_mission_exceeds_its_budget_and_every_robot_ends_home(
    lakes, seed, land, planner, budgets, horizon, correlation, rule
):
    world = cut_lake(lakes, seed, land)
    n = world.grid.n_cells
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n, size=(3, 2))
    cfg = MissionConfig(
        planner=planner,
        horizon=horizon,
        correlation=correlation,
        budget_per_robot=((0, budgets[0]), (1, budgets[1])),
        budget_rule=rule,
    )
    res = run_missions(
        world,
        cfg,
        starts,
        [np.random.default_rng([seed, b]) for b in range(3)],
        [np.random.default_rng([seed, 9, b]) for b in range(3)],
    )
    home = world.grid.path_metres_from(np.arange(n))
    for b, r in enumerate(res):
        assert (r.home == starts[b]).all()
        assert r.ended_home.all()  # by the last step every robot is home
        assert (r.distance[-1] <= np.array(budgets) * (1 + 1e-9)).all()
        # At every step the way home still fits in what is left.
        for t in range(horizon + 1):
            left = np.array(budgets) - r.distance[t]
            assert (home[r.paths[t], r.home] <= left + 1e-6).all()
        # Every move is a move to a water neighbour (or none), charged its length.
        step = world.grid.move_metres(r.paths[:-1], r.paths[1:])
        near = (world.grid.neighbours[r.paths[:-1]] == r.paths[1:, :, None]).any(axis=-1)
        assert (near | (r.paths[:-1] == r.paths[1:])).all()
        np.testing.assert_allclose(np.diff(r.distance, axis=0), step, rtol=1e-12)
        # A robot whose mission has ended stays and reads nothing more.
        for i in range(2):
            if r.ended[:, i].any():
                t0 = int(np.argmax(r.ended[:, i]))
                assert (r.paths[t0:, i] == r.home[i]).all()
        taken = sum(len(obs[1]) for obs in r.observations)
        assert taken <= (horizon + 1) * 2 * (2 if correlation else 1)


def test_without_a_budget_nothing_is_built_and_no_check_bites(synthetic_world):
    cfg = MissionConfig(horizon=3)
    assert not cfg.has_budget
    starts = np.zeros((1, 2), dtype=np.int64)
    check_team(synthetic_world, cfg, starts)  # no budget: nothing to refuse
    res = run_missions(synthetic_world, cfg, starts, [np.random.default_rng(0)])
    assert res[0].budget is None and res[0].ended is None and res[0].ended_home is None
    assert res[0].distance.shape == (4, 2)


def degrees(world, cell):
    x, y = world.grid.centres[cell]
    lon, lat = Transformer.from_crs(world.survey.crs, "EPSG:4326", always_xy=True).transform(x, y)
    return f"{lat!r},{lon!r}"


def test_bad_budgets_are_refused_with_one_line(synthetic_world):
    w = synthetic_world
    starts = np.zeros((1, 2), dtype=np.int64)
    far = int(np.argmax(w.grid.path_metres_from([0])[0]))
    cfg = MissionConfig(budget=50.0, recover=(degrees(w, far),))
    with pytest.raises(InputError, match=r"budget 50 m is below the distance from its start"):
        check_team(w, cfg, starts)
    with pytest.raises(InputError, match="names robot 5; the team has robots 0..1"):
        check_team(w, MissionConfig(budget_per_robot=((5, 100.0),)), starts)
    with pytest.raises(InputError, match="not in a water cell"):
        check_team(w, MissionConfig(budget=100.0, recover=("0.0,0.0",)), starts)
    with pytest.raises(InputError, match="once per robot"):
        check_team(w, MissionConfig(budget=100.0, recover=("start",) * 3), starts)
    for bad in (-1.0, 0.0, float("nan"), float("inf"), "300", True):
        with pytest.raises(InputError, match="positive number of metres"):
            MissionConfig(budget=bad)
    with pytest.raises(InputError, match="ROBOT=METRES"):
        parse_budget_per_robot("0:800")
    assert parse_budget_per_robot("1=600, 0=800") == ((0, 800.0), (1, 600.0))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--budget", "-5"], "--budget must be a positive number of metres, got '-5'"),
        (["--budget", "nan"], "positive number of metres, got 'nan'"),
        (["--budget", "lots"], "positive number of metres, got 'lots'"),
        (["--budget", "0"], "positive number of metres, got '0'"),
        (["--budget", "300", "--budget-per-robot", "7=100"], "names robot 7"),
        (["--budget", "300", "--recover", "10,10"], "not in a water cell"),
        (["--recover", "start"], "--recover needs --budget"),
    ],
)
@pytest.mark.parametrize("command", ["simulate", "experiment"])
def test_cli_refuses_bad_budgets_and_writes_nothing(tmp_path, capsys, args, message, command):
    out = tmp_path / "out"
    extra = ["--trials", "2"] if command == "experiment" else []
    small = ["--grid", "14x16", "--seed", "3", "--horizon", "5"]
    code = main([command, *small, *extra, *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]
    assert not out.exists() or not any(out.iterdir())


def test_simulate_with_a_budget_reports_each_robot(tmp_path, capsys):
    out = tmp_path / "sim"
    small = ["--grid", "14x16", "--seed", "3", "--horizon", "30", "--planner", "paper"]
    code = main(
        ["simulate", *small, "--budget", "400", "--budget-per-robot", "1=250", "--out", str(out)]
    )
    assert code == 0, capsys.readouterr().err
    assert "budgets: 2 of 2 robot(s) ended on their recovery cells" in capsys.readouterr().out
    robots = json.loads((out / "mission.json").read_text())["robots"]
    assert [x["budget_m"] for x in robots] == [400.0, 250.0]
    for x in robots:
        assert x["ended_home"] and x["distance_m"] <= x["budget_m"] * (1 + 1e-9)
        assert x["cells"][-1] == x["recovery_cell"] == x["cells"][0]


def test_at_the_last_move_every_lookahead_robot_steps_home_alone(synthetic_world):
    """Horizon 2: the first move is an out-and-back path's, and at the last every robot
    that left takes the one move home (no path of two moves fits): many such robots in
    one batch, each choosing among its own allowed neighbours."""
    w = synthetic_world
    inner = [c for c in range(w.grid.n_cells) if (w.grid.neighbours[c] >= 0).all()]
    starts = np.array([[inner[3 * b], inner[3 * b + 40]] for b in range(3)])  # 6 robots
    cfg = MissionConfig(
        planner="lookahead", horizon=2, budget_per_robot=((0, 10_000.0), (1, 10_000.0))
    )
    res = run_missions(
        w,
        cfg,
        starts,
        [np.random.default_rng([3, b]) for b in range(3)],
        [np.random.default_rng([4, b]) for b in range(3)],
    )
    left = [(r.paths[1] != r.paths[0]).sum() for r in res]
    assert sum(left) >= 4  # robots did leave, and came back together
    for b, r in enumerate(res):
        assert (r.paths[2] == starts[b]).all()
