"""The survey region discretised into square (or rows×cols) cells with a water mask.

Cells are indexed 0..n-1 over the water cells only, row-major from the south-west
corner; everything downstream (beliefs, truth, paths) uses that flat index.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra, shortest_path

from aslap.errors import InputError

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# The 8-neighbourhood in a fixed order (N, NE, E, SE, S, SW, W, NW); ties in the planner
# are broken by this order, so it is part of the planner's deterministic behaviour.
OFFSETS = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))


def survey_region(xy: Array, ratio: float = 0.3) -> shapely.Polygon:
    """The surveyed water: the concave hull of the track (shapely), as a polygon."""
    hull = shapely.concave_hull(shapely.MultiPoint(xy), ratio=ratio)
    if not isinstance(hull, shapely.Polygon) or hull.area <= 0:
        raise InputError(
            "the survey track is too small or too collinear to outline a region "
            f"({len(xy)} positions span {np.ptp(xy[:, 0]):.1f} m × {np.ptp(xy[:, 1]):.1f} m)"
        )
    return hull


#: Memory for the rows of :meth:`Grid.distances_from` a grid keeps.
DISTANCE_CACHE_BYTES = 32 * 2**20


@dataclass(frozen=True)
class Grid:
    """A regular grid over a bounding box, with the cells inside the region marked water.

    Attributes
    ----------
    origin : (x0, y0)
        South-west corner in metres.
    cell : (dx, dy)
        Cell width and height in metres.
    shape : (rows, cols)
    water : ndarray of bool, shape (rows, cols)
    """

    origin: tuple[float, float]
    cell: tuple[float, float]
    shape: tuple[int, int]
    water: NDArray[np.bool_]
    rowcol: IntArray = field(init=False, repr=False)
    index: IntArray = field(init=False, repr=False)
    centres: Array = field(init=False, repr=False)
    neighbours: IntArray = field(init=False, repr=False)
    step_metres: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rows, cols = self.shape
        if self.water.shape != (rows, cols):
            raise ValueError(f"water mask must have shape {self.shape}, got {self.water.shape}")
        rc = np.argwhere(self.water).astype(np.int64)
        index = np.full((rows, cols), -1, dtype=np.int64)
        index[rc[:, 0], rc[:, 1]] = np.arange(len(rc))
        x0, y0 = self.origin
        dx, dy = self.cell
        centres = np.c_[x0 + (rc[:, 1] + 0.5) * dx, y0 + (rc[:, 0] + 0.5) * dy]
        nb = np.full((len(rc), 8), -1, dtype=np.int64)
        for k, (dr, dc) in enumerate(OFFSETS):
            r, c = rc[:, 0] + dr, rc[:, 1] + dc
            ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
            nb[ok, k] = index[r[ok], c[ok]]
        object.__setattr__(self, "rowcol", rc)
        object.__setattr__(self, "index", index)
        object.__setattr__(self, "centres", centres)
        object.__setattr__(self, "neighbours", nb)
        # The length of each move: a cell's side for a side step, its diagonal for a
        # diagonal one (centre to centre); inf where there is no water neighbour.
        lengths = np.array([np.hypot(dr * dy, dc * dx) for dr, dc in OFFSETS])
        object.__setattr__(self, "step_metres", np.where(nb >= 0, lengths, np.inf))
        # Rows of distances_from already computed (the grid never changes): a lookahead's
        # exhausted robots ask for the same few target cells step after step.
        object.__setattr__(self, "_move_rows", {})

    def axes(self) -> tuple[Array, Array]:
        """The cell centres' coordinates along the columns (x, shape (cols,)) and the
        rows (y, shape (rows,), row 0 the southern one)."""
        rows, cols = self.shape
        x = self.origin[0] + (np.arange(cols) + 0.5) * self.cell[0]
        y = self.origin[1] + (np.arange(rows) + 0.5) * self.cell[1]
        return x, y

    @property
    def n_cells(self) -> int:
        """n, the number of water cells."""
        return len(self.rowcol)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) for plotting."""
        x0, y0 = self.origin
        return (x0, x0 + self.shape[1] * self.cell[0], y0, y0 + self.shape[0] * self.cell[1])

    def to_image(self, values: Array) -> Array:
        """Per-cell values of shape (n,) as a (rows, cols) image, NaN off the water."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (self.n_cells,):
            raise ValueError(f"expected values of shape ({self.n_cells},), got {values.shape}")
        img = np.full(self.shape, np.nan)
        img[self.rowcol[:, 0], self.rowcol[:, 1]] = values
        return img

    def _graph(self, weights: Array) -> csr_array:
        """The 8-neighbour water graph with these edge weights (n, 8)."""
        nb = self.neighbours
        rows, cols = np.nonzero(nb >= 0)
        return csr_array(
            (weights[rows, cols], (rows, nb[rows, cols])), shape=(self.n_cells, self.n_cells)
        )

    def distances_from(self, cells: IntArray) -> NDArray[np.float64]:
        """Moves (8-neighbour steps over water) from each of ``cells`` (k,) to every
        water cell: (k, n), inf where unreachable. Rows are kept once computed (up to
        :data:`DISTANCE_CACHE_BYTES`): the same bits as computing them again."""
        cells = np.asarray(cells, dtype=np.int64).reshape(-1)
        rows = self._move_rows
        todo = sorted({c for c in cells.tolist() if c not in rows})
        fresh = {}
        if todo:
            graph = self._graph(np.ones(self.neighbours.shape))
            new = shortest_path(graph, unweighted=True, indices=np.array(todo, dtype=np.int64))
            fresh = dict(zip(todo, new, strict=True))
        out = np.array([fresh[c] if c in fresh else rows[c] for c in cells.tolist()])
        out = out.reshape(len(cells), self.n_cells)
        if (len(rows) + len(fresh)) * self.n_cells * 8 > DISTANCE_CACHE_BYTES:
            rows.clear()
        if len(fresh) * self.n_cells * 8 <= DISTANCE_CACHE_BYTES:
            rows.update(fresh)
        return out

    def path_metres_from(self, cells: IntArray) -> NDArray[np.float64]:
        """The shortest water path from each of ``cells`` (k,) to every water cell, in
        metres (moves of :attr:`step_metres`; land and exclusions are not water): (k, n),
        inf where unreachable. The graph is symmetric, so it is also the way back."""
        graph = self._graph(np.where(np.isfinite(self.step_metres), self.step_metres, 0.0))
        return dijkstra(graph, directed=True, indices=np.asarray(cells, dtype=np.int64))

    def move_metres(self, a: IntArray, b: IntArray) -> Array:
        """The length of moves from cells ``a`` to cells ``b`` (same shape): 0 for
        staying, a step's length for a neighbour, else the shortest water path."""
        a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
        out = np.zeros(a.shape)
        match = self.neighbours[a] == b[..., None]  # (…, 8)
        near = match.any(axis=-1)
        out[near] = self.step_metres[a[near], match[near].argmax(axis=-1)]
        far = (a != b) & ~near
        if far.any():
            src, inv = np.unique(a[far], return_inverse=True)
            out[far] = self.path_metres_from(src)[inv.reshape(-1), b[far]]
        return out

    def center_cell(self) -> int:
        """The water cell nearest the centroid of the water cells."""
        c = self.centres.mean(axis=0)
        return int(np.argmin(((self.centres - c) ** 2).sum(axis=1)))


def make_grid(
    region: shapely.Polygon,
    grid: tuple[int, int] | None = None,
    cell_size: float | None = None,
    cells_long_side: int = 25,
    exclusions: shapely.Geometry | None = None,
) -> Grid:
    """Lay a grid over ``region``'s bounding box; cells whose centre is inside are water.

    Give ``grid`` (rows, cols), or ``cell_size`` in metres, or neither (the longer side
    of the box gets ``cells_long_side`` square cells). A cell that touches
    ``exclusions`` anywhere is not water, so that a boat going from cell centre to cell
    centre (a straight line inside the two cells) never enters them.
    """
    minx, miny, maxx, maxy = region.bounds
    width, height = maxx - minx, maxy - miny
    if grid is not None:
        rows, cols = grid
        dx, dy = width / cols, height / rows
        origin = (minx, miny)
    else:
        size = cell_size if cell_size is not None else max(width, height) / cells_long_side
        cols, rows = max(1, int(np.ceil(width / size))), max(1, int(np.ceil(height / size)))
        dx = dy = float(size)
        # Centre the (slightly larger) grid on the box.
        origin = (minx - (cols * size - width) / 2, miny - (rows * size - height) / 2)
    rr, cc = np.mgrid[0:rows, 0:cols]
    cx = origin[0] + (cc + 0.5) * dx
    cy = origin[1] + (rr + 0.5) * dy
    water = shapely.contains_xy(region, cx.ravel(), cy.ravel()).reshape(rows, cols)
    if exclusions is not None:
        x0, y0 = origin[0] + cc * dx, origin[1] + rr * dy
        boxes = shapely.box(x0.ravel(), y0.ravel(), x0.ravel() + dx, y0.ravel() + dy)
        water &= ~shapely.intersects(boxes, exclusions).reshape(rows, cols)
    n = int(water.sum())
    if n < 2:
        what = f"--grid {rows}x{cols}" if grid is not None else f"cell size {dx:.3g} m"
        raise InputError(
            f"{what} gives {n} water cell(s) over a {width:.0f} m × {height:.0f} m region; "
            "use more, smaller cells"
        )
    return Grid((float(origin[0]), float(origin[1])), (float(dx), float(dy)), (rows, cols), water)
