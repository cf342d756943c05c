import numpy as np
import pytest
import shapely

from aslap.errors import InputError
from aslap.world.grid import Grid, make_grid, survey_region
from aslap.world.scaler import MinMaxScaler


def test_grid_over_square_region_and_neighbours():
    region = shapely.box(0, 0, 100, 50)
    grid = make_grid(region, cell_size=10)
    assert grid.shape == (5, 10) and grid.n_cells == 50
    np.testing.assert_allclose(grid.centres[0], [5, 5])
    # Interior cells have 8 neighbours, corners 3; the relation is symmetric.
    counts = (grid.neighbours >= 0).sum(1)
    assert counts.max() == 8 and counts.min() == 3
    for a in range(grid.n_cells):
        for b in grid.neighbours[a][grid.neighbours[a] >= 0]:
            assert a in grid.neighbours[b]


def test_mask_follows_region():
    region = shapely.Polygon([(0, 0), (100, 0), (0, 100)])  # a triangle
    grid = make_grid(region, grid=(10, 10))
    inside = shapely.contains_xy(region, grid.centres[:, 0], grid.centres[:, 1])
    assert inside.all()
    assert 40 <= grid.n_cells <= 55  # about half the box
    img = grid.to_image(np.arange(grid.n_cells, dtype=float))
    assert np.isnan(img).sum() == 100 - grid.n_cells


def test_grid_without_water_is_an_error():
    with pytest.raises(InputError, match="water cell"):
        make_grid(shapely.box(0, 0, 10, 10), grid=(1, 1))


def test_collinear_track_has_no_region():
    xy = np.c_[np.arange(50.0), 2 * np.arange(50.0)]
    with pytest.raises(InputError, match="collinear"):
        survey_region(xy)


def test_scaler_round_trip():
    s = MinMaxScaler.fit(np.array([2.0, 4.0, 3.0]))
    np.testing.assert_allclose(s.transform([2.0, 3.0, 4.0]), [0.0, 0.5, 1.0])
    np.testing.assert_allclose(s.inverse(s.transform([2.5])), [2.5])
    assert s.inverse_variance(0.25) == pytest.approx(1.0)


def test_distances_are_moves_and_kept_rows_have_the_bits_of_new_ones(monkeypatch):
    """distances_from against a breadth-first search by hand, and its kept rows (also
    past the memory limit, which empties them) against computing them afresh."""
    import aslap.world.grid as grid_module

    rng = np.random.default_rng(4)
    water = rng.uniform(size=(9, 12)) < 0.75
    g = Grid((0.0, 0.0), (1.0, 1.0), (9, 12), water)

    def bfs(start):
        d = np.full(g.n_cells, np.inf)
        d[start], frontier = 0, [start]
        while frontier:
            nxt = []
            for c in frontier:
                for nb in g.neighbours[c]:
                    if nb >= 0 and not np.isfinite(d[nb]):
                        d[nb] = d[c] + 1
                        nxt.append(nb)
            frontier = nxt
        return d

    first = g.distances_from(np.array([3, 7, 3]))
    np.testing.assert_array_equal(first, np.stack([bfs(3), bfs(7), bfs(3)]))
    monkeypatch.setattr(grid_module, "DISTANCE_CACHE_BYTES", 3 * g.n_cells * 8)
    for _ in range(6):
        cells = rng.integers(0, g.n_cells, size=2)
        np.testing.assert_array_equal(g.distances_from(cells), np.stack([bfs(c) for c in cells]))
    assert len(g._move_rows) <= 3
    assert g.distances_from(np.zeros(0, dtype=np.int64)).shape == (0, g.n_cells)
