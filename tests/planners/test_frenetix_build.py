"""The Frenetix-style sampler's per-job road (``RoadCheck``) is built bitwise as before.

The oncoming-lane extent and the drivable raster are built once per job, before the first plan;
``direction_extent``'s lane directions come from a compiled copy of GEOS's linear referencing
(``frenetix_kernel.lane_chords``) and the raster's cells from squares marked per vertex instead
of ``np.unique`` over every candidate cell. The replaced code is kept below, verbatim, and
compared with ``==`` on the paths of every suite type and every shared real log (skipped when
absent), and the kernel against shapely itself on probes around every lane.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from dualad_cli.planners.frenetix import FrenetixPlanner
from dualad_cli.planners.parts import frenetix_kernel as kernel
from dualad_cli.planners.parts.frenetix_feasibility import (
    DrivableRaster,
    _contiguous_run,
    direction_extent,
)
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import SCENARIO_TYPES, generate_scenario
from tests.importers.conftest import real_inputs


def shapely_direction_extent(path, map_index, step, reach, max_deviation, max_connector_deviation):
    """``direction_extent`` as it was, with shapely's linear referencing."""
    offs = np.arange(-reach, reach + 1e-9, step)
    normal = np.stack([-np.sin(path.heading), np.cos(path.heading)], -1)
    pts = (path.xy[:, None, :] + offs[None, :, None] * normal[:, None, :]).reshape(-1, 2)
    hdg = np.repeat(path.heading, offs.size)
    points = shapely.points(pts)
    hit_pt, hit_lane = map_index.points_within_lanes(points)
    in_lane = np.zeros(len(pts), bool)
    agrees = np.zeros(len(pts), bool)
    if hit_pt.size:
        lines = np.array([b.linestring() for b in map_index.baselines], dtype=object)[hit_lane]
        at = shapely.line_locate_point(lines, points[hit_pt])
        length = shapely.length(lines)
        a = np.minimum(at, np.maximum(length - 0.5, 0.0))
        p0 = shapely.get_coordinates(shapely.line_interpolate_point(lines, a))
        p1 = shapely.get_coordinates(shapely.line_interpolate_point(lines, a + 0.5))
        lane_hd = np.arctan2(p1[:, 1] - p0[:, 1], p1[:, 0] - p0[:, 0])
        dev = np.abs(np.remainder(lane_hd - hdg[hit_pt] + math.pi, 2.0 * math.pi) - math.pi)
        conn = map_index.is_connector[hit_lane]
        against = np.where(conn, dev > max_connector_deviation, dev > max_deviation)
        in_lane[hit_pt[against]] = True
        agrees[hit_pt[dev <= max_deviation]] = True
    ok = (~in_lane | agrees).reshape(len(path.xy), offs.size)
    return _contiguous_run(ok, offs)


def unique_raster_grid(path, drivable, band, cell):
    """``DrivableRaster``'s grid as it was, with ``np.unique`` over every candidate cell."""
    xy = path.xy
    lo = xy.min(0) - band - cell
    hi = xy.max(0) + band + cell
    shape = np.ceil((hi - lo) / cell).astype(np.int64) + 1
    while np.prod(shape) > 16_000_000:
        cell *= 2.0
        shape = np.ceil((hi - lo) / cell).astype(np.int64) + 1
    spacing = float(np.max(np.diff(path.s))) if len(xy) > 1 else cell
    r = int(np.ceil(max(band, spacing) / cell))
    base = np.floor((xy - lo) / cell).astype(np.int64)
    off = np.arange(-r, r + 1)
    ix = (base[:, 0, None, None] + off[None, :, None]).clip(0, shape[0] - 1)
    iy = (base[:, 1, None, None] + off[None, None, :]).clip(0, shape[1] - 1)
    ix, iy = np.broadcast_arrays(ix, iy)
    flat = np.unique(ix.ravel() * shape[1] + iy.ravel())
    cx, cy = np.divmod(flat, shape[1])
    centres = lo + (np.column_stack([cx, cy]) + 0.5) * cell
    grid = np.zeros(tuple(shape), bool)
    grid[cx, cy] = shapely.contains_xy(drivable, centres[:, 0], centres[:, 1])
    return grid, lo, cell


def assert_road_as_before(scenario) -> None:
    mi = MapIndex(scenario.map)
    planner = FrenetixPlanner(scenario, mi)
    c, road, path = planner.cfg, planner._road, planner._path
    reach = max(abs(c.d_min), c.d_max) + c.direction_margin
    want = shapely_direction_extent(path, mi, c.direction_step, reach, c.max_direction_deviation,
                                    c.max_connector_deviation)
    assert np.array_equal(road.direction, want)
    assert np.array_equal(direction_extent(path, mi, c.direction_step, reach,
                                           c.max_direction_deviation, c.max_connector_deviation), want)
    band = math.hypot(max(planner._params.front_length, planner._params.rear_length),
                      planner._params.width / 2.0) + max(abs(c.d_min), c.d_max) + 1.0
    grid, origin, cell = unique_raster_grid(path, mi.drivable_area, band, c.drivable_cell)
    raster = DrivableRaster(path, mi.drivable_area, band, c.drivable_cell)
    assert raster._cell == cell and np.array_equal(raster._origin, origin)
    assert raster._grid.shape == grid.shape and np.array_equal(raster._grid, grid)
    assert grid.any()


@pytest.mark.parametrize("scenario_type", SCENARIO_TYPES)
def test_road_is_built_as_before_on_every_suite_type(scenario_type):
    assert_road_as_before(generate_scenario(scenario_type, seed=0, index=0))


REAL = real_inputs()


@pytest.mark.slow
@pytest.mark.skipif(not REAL, reason="shared real data (../shared/data) not found")
@pytest.mark.parametrize("fmt,path", REAL, ids=[p.name for _, p in REAL])
def test_road_is_built_as_before_on_real_logs(fmt, path):
    from dualad_cli.scenario.importers.batch import FORMATS
    from dualad_cli.scenario.importers.common import ImportConfig

    assert_road_as_before(FORMATS[fmt][1](path, ImportConfig(), None))


@pytest.mark.parametrize("scenario_type", ["starting_left_turn", "unprotected_left_turn_oncoming",
                                           "changing_lane", "traversing_pickup_dropoff"])
def test_lane_chords_equal_shapely_linear_referencing(scenario_type):
    """Probes near every lane's vertices (a tenth exactly on a vertex, so the special cases of
    GEOS's projection factor are hit), the chord's start moved back from the end as in
    ``direction_extent``; and beyond both ends."""
    mi = MapIndex(generate_scenario(scenario_type, seed=0, index=0).map)
    rng = np.random.default_rng(1)
    verts = [b.xy for b in mi.baselines]
    first = np.concatenate([[0], np.cumsum([len(v) for v in verts])]).astype(np.int64)
    vx = np.concatenate([v[:, 0] for v in verts])
    vy = np.concatenate([v[:, 1] for v in verts])
    n = 20_000
    lane = rng.integers(0, len(verts), n)
    vi = first[lane] + (rng.random(n) * (first[lane + 1] - first[lane])).astype(np.int64)
    jitter = rng.random(n) > 0.1
    px = vx[vi] + jitter * rng.normal(0.0, 2.0, n)
    py = vy[vi] + jitter * rng.normal(0.0, 2.0, n)
    # Beyond the ends: 5 m out along the first and last segments.
    for i in range(len(verts)):
        v = verts[i]
        for a, b in ((v[1], v[0]), (v[-2], v[-1])):
            lane = np.append(lane, i)
            px = np.append(px, b[0] + 5.0 * (b[0] - a[0]))
            py = np.append(py, b[1] + 5.0 * (b[1] - a[1]))
    chord = np.empty((px.size, 4))
    kernel.lane_chords(vx, vy, first, lane, px, py, 0.5, chord)
    lines = np.array([b.linestring() for b in mi.baselines], dtype=object)[lane]
    at = shapely.line_locate_point(lines, shapely.points(np.column_stack([px, py])))
    a = np.minimum(at, np.maximum(shapely.length(lines) - 0.5, 0.0))
    p0 = shapely.get_coordinates(shapely.line_interpolate_point(lines, a))
    p1 = shapely.get_coordinates(shapely.line_interpolate_point(lines, a + 0.5))
    assert np.array_equal(chord, np.column_stack([p0, p1]))


def test_lane_chords_on_a_line_with_a_repeated_vertex():
    """A zero-length segment (GEOS: the point's distance to it, its measure its start)."""
    x = np.array([0.0, 1.0, 1.0, 2.5, 2.5, 2.5, 4.0, 0.0, 3.0])
    y = np.array([0.0, 0.5, 0.5, 0.0, 0.0, 0.0, 1.0, 2.0, 2.0])
    first = np.array([0, 7, 9], np.int64)
    rng = np.random.default_rng(2)
    px = np.concatenate([x, rng.uniform(-1.0, 5.0, 2000)])
    py = np.concatenate([y, rng.uniform(-1.0, 3.0, 2000)])
    lane = (np.arange(px.size) % 2).astype(np.int64)
    chord = np.empty((px.size, 4))
    kernel.lane_chords(x, y, first, lane, px, py, 0.5, chord)
    lines = np.array([shapely.LineString(np.column_stack([x[:7], y[:7]])),
                      shapely.LineString(np.column_stack([x[7:], y[7:]]))], dtype=object)[lane]
    at = shapely.line_locate_point(lines, shapely.points(np.column_stack([px, py])))
    a = np.minimum(at, np.maximum(shapely.length(lines) - 0.5, 0.0))
    p0 = shapely.get_coordinates(shapely.line_interpolate_point(lines, a))
    p1 = shapely.get_coordinates(shapely.line_interpolate_point(lines, a + 0.5))
    assert np.array_equal(chord, np.column_stack([p0, p1]))
