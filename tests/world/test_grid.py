import numpy as np
import pytest
import shapely

from aslap.errors import InputError
from aslap.world.grid import make_grid, survey_region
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
