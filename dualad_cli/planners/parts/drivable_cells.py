"""Exact "strictly inside the drivable area" tests for many points, with a lazily filled raster.

``MapIndex.in_drivable_area`` asks GEOS about every point (a Point object each, then the
prepared polygon's ``contains_properly``): ~2 us a point. Lattice-IDM asks it for its connectors'
check points at every step, ~150 points that move little from one step to the next. Here the
plane is cut into square cells, and a cell the query points fall into is classified once, with
two GEOS calls on its box (slightly enlarged): *inside* (``contains_properly(area, box)``: every
point of the box is an interior point), *outside* (``not intersects(area, box)``: no point of
the box is in the area) or *edge* (neither). A point in an inside or outside cell takes its cell's
answer; only points in edge cells (and the points of the cells met for the first time) still go
to GEOS, point by point as before.

Exactness: both cell predicates are exact in GEOS (robust orientation and point-in-ring tests on
the box's exact coordinates), so a point of an inside (outside) box is inside (not inside) the
area, which is what GEOS answers for the point alone. A point is looked up in the cell of
floor((x - x0) / size); the rounding of that division moves a point at a cell border by far
less than the box's enlargement ``MARGIN``, so the point lies in the box that decided for it.
Points outside the area's bounding box, or on it, are outside (an interior point lies strictly
inside the bounds). NaN coordinates go to GEOS. ``tests/planners/test_drivable_cells.py``
compares every answer with ``in_drivable_area``.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numba import njit

#: Cell states.
UNKNOWN, OUTSIDE, INSIDE, EDGE = 0, 1, 2, 3
#: Enlargement (m) of a cell's box on every side before it is classified.
MARGIN = 1e-6


@njit(cache=True, nogil=True)
def cell_states(xy, x0, y0, size, bounds, grid, state, cell):
    """The state of the cell of every point ``xy`` (M, 2), written to ``state`` (M,) int8, and
    the cell's flat index to ``cell`` (M,) int64 (-1 where no cell decides: outside the bounds,
    or NaN). ``grid`` (nx, ny) int8: the states known so far, indexed from (``x0``, ``y0``)
    by cells of ``size`` m; ``bounds``: (minx, miny, maxx, maxy) of the area. A point outside or
    on the bounds is OUTSIDE; a NaN point is EDGE (GEOS decides). Returns the number of points
    whose cell is UNKNOWN."""
    nx, ny = grid.shape
    unknown = 0
    for m in range(xy.shape[0]):
        x, y = xy[m, 0], xy[m, 1]
        if x != x or y != y:
            state[m], cell[m] = EDGE, -1
            continue
        if not (bounds[0] < x < bounds[2] and bounds[1] < y < bounds[3]):
            state[m], cell[m] = OUTSIDE, -1
            continue
        ix = min(int(math.floor((x - x0) / size)), nx - 1)
        iy = min(int(math.floor((y - y0) / size)), ny - 1)
        ix, iy = max(ix, 0), max(iy, 0)
        state[m] = grid[ix, iy]
        cell[m] = ix * ny + iy
        if state[m] == UNKNOWN:
            unknown += 1
    return unknown


class DrivableCells:
    """``in_drivable_area`` (strictly inside the prepared polygon ``area``) for points (M, 2),
    bit for bit, with cells of ``size`` m classified as they are met (module docstring).
    Built per planner: the raster covers the area's bounding box (int8 a cell)."""

    def __init__(self, area: shapely.Geometry, size: float = 2.0):
        self._area = area
        self._bounds = np.asarray(shapely.bounds(area), float)
        minx, miny, maxx, maxy = self._bounds.tolist()
        if not all(math.isfinite(v) for v in (minx, miny, maxx, maxy)):  # an empty area
            minx = miny = maxx = maxy = 0.0
        self._x0, self._y0, self._size = minx, miny, float(size)
        nx = max(1, int(math.ceil((maxx - minx) / size)) + 1)
        ny = max(1, int(math.ceil((maxy - miny) / size)) + 1)
        self._grid = np.zeros((nx, ny), np.int8)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether each point (M, 2) lies strictly inside the area: ``contains_properly``."""
        xy = np.ascontiguousarray(xy, float).reshape(-1, 2)
        state = np.empty(len(xy), np.int8)
        cell = np.empty(len(xy), np.int64)
        args = (self._x0, self._y0, self._size, self._bounds, self._grid, state, cell)
        if cell_states(xy, *args):
            self._classify(np.unique(cell[state == UNKNOWN]))
            cell_states(xy, *args)
        out = state == INSIDE
        edge = np.flatnonzero(state == EDGE)
        if edge.size:
            out[edge] = shapely.contains_properly(self._area, shapely.points(xy[edge]))
        return out

    def _classify(self, cells: np.ndarray) -> None:
        """Classify the cells (flat indices) with two GEOS calls on their enlarged boxes."""
        ix, iy = np.divmod(cells, self._grid.shape[1])
        x = self._x0 + ix * self._size
        y = self._y0 + iy * self._size
        boxes = shapely.box(x - MARGIN, y - MARGIN, x + self._size + MARGIN, y + self._size + MARGIN)
        inside = shapely.contains_properly(self._area, boxes)
        meets = shapely.intersects(self._area, boxes)
        self._grid[ix, iy] = np.where(inside, INSIDE, np.where(meets, EDGE, OUTSIDE))
