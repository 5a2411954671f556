"""The compiled point-in-polygon test of the PDM scorer's area flags is GEOS's contains.

``pdm_area_kernel`` decides "the point lies in the polygon's interior" with GEOS's ray-crossing
counter and an exact orientation sign. Compared with ``==`` against shapely on the points where
a rounding or a convention could tell them apart: polygon vertices, points on edges (integer
grids and exactly representable midpoints), on horizontal and vertical edges, inside holes,
on the shared edges of multipolygon parts, and random points; and against the scorer's shapely
flags on every planning call of real rollouts (``test_pdm_kernels.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from dualad_cli.planners.parts.pdm_area_kernel import AreaTable, _orientation, contains_any


def _geometries(rng):
    geoms = [shapely.box(0.0, 0.0, 4.0, 2.0), shapely.box(4.0, 0.0, 8.0, 2.0),  # touching
             shapely.Polygon([(0, 0), (3, 1), (6, 0), (5, 4), (1, 3)]),  # concave
             shapely.Polygon([(0, 0), (10, 0), (10, 10), (0, 10)], [[(2, 2), (2, 6), (6, 6), (6, 2)]]),
             shapely.MultiPolygon([shapely.box(0, 0, 2, 2), shapely.box(3, 0, 5, 2)]),
             shapely.Polygon(), shapely.Point(0, 0).buffer(5.0, 16)]
    for _ in range(6):  # star-shaped polygons on an integer grid: many edges, exact vertices
        k = int(rng.integers(5, 40))
        ang = np.sort(rng.uniform(0.0, 2 * np.pi, k))
        r = rng.integers(2, 12, k)
        geoms.append(shapely.Polygon(np.column_stack([np.round(r * np.cos(ang)), np.round(r * np.sin(ang))])))
    # A long thin lane-like strip with hundreds of vertices (many y bands).
    x = np.linspace(0.0, 300.0, 301)
    y = 5.0 * np.sin(x / 40.0)
    geoms.append(shapely.Polygon(np.vstack([np.column_stack([x, y + 1.75]), np.column_stack([x, y - 1.75])[::-1]])))
    # Repaired polygons keep their polygon parts (as ``geometry.ring_polygon`` does).
    return [g if g.is_empty or g.is_valid else
            shapely.union_all([p for p in shapely.get_parts(shapely.make_valid(g)) if p.geom_type == "Polygon"])
            for g in geoms]


def _probe_points(geom, rng):
    coords = shapely.get_coordinates(geom)
    if len(coords) == 0:
        return rng.uniform(-5, 5, (50, 2))
    lo, hi = coords.min(0) - 1.0, coords.max(0) + 1.0
    mid = 0.5 * (coords[:-1] + coords[1:])
    quarter = 0.25 * coords[:-1] + 0.75 * coords[1:]
    return np.vstack([coords, mid, quarter, rng.uniform(lo, hi, (300, 2)),
                      np.round(rng.uniform(lo, hi, (300, 2))), np.round(rng.uniform(lo, hi, (200, 2)) * 2) / 2])


@pytest.mark.parametrize("seed", [0, 1])
def test_contains_is_geos_contains_on_boundaries_vertices_and_holes(seed):
    rng = np.random.default_rng(seed)
    geoms = _geometries(rng)
    table = AreaTable(geoms)
    for g, geom in enumerate(geoms):
        pts = _probe_points(geom, rng)
        want = shapely.contains_xy(geom, pts[:, 0], pts[:, 1]) if not geom.is_empty else np.zeros(len(pts), bool)
        got = np.zeros(len(pts), bool)
        contains_any(pts, np.array([g]), *table.args(), got)
        assert np.array_equal(got, want), (g, pts[got != want][:5])
        assert geom.is_empty or (want.any() and (~want).any())


def test_orientation_is_the_exact_sign():
    from fractions import Fraction

    rng = np.random.default_rng(3)
    base = rng.uniform(-1e3, 1e3, (2000, 2))
    d = rng.uniform(-1.0, 1.0, (2000, 2))
    t = rng.uniform(-2.0, 2.0, 2000)
    # Points within a rounding of the line through p1, p2: the filter cannot decide them.
    q = base + t[:, None] * d
    q = q + rng.integers(-2, 3, q.shape) * np.spacing(q)
    for p1, dd, qq in zip(base, d, q):
        p2 = p1 + dd
        f = [Fraction(float(v)) for v in (*p1, *p2, *qq)]
        det = (f[2] - f[0]) * (f[5] - f[3]) - (f[3] - f[1]) * (f[4] - f[2])
        assert _orientation(*p1, *p2, *qq) == (det > 0) - (det < 0)


def test_candidates_are_the_numpy_bounding_box_test():
    """``AreaTable.candidates`` (compiled bounds) against numpy's ``pts.min(0)`` / ``max(0)`` and
    the four comparisons: points touching box edges, a NaN point (no candidate), infinite
    points, the empty geometry's infinite box."""
    rng = np.random.default_rng(3)
    table = AreaTable(_geometries(rng))
    ids = np.arange(len(table.bbox))
    for t in range(300):
        pts = np.round(rng.uniform(-8.0, 14.0, (int(rng.integers(1, 40)), 2)))
        if t % 10 == 1:
            pts[int(rng.integers(len(pts))), int(rng.integers(2))] = np.nan
        if t % 10 == 2:
            pts[0, 0] = -np.inf
        sub = rng.permutation(ids)[:int(rng.integers(1, len(ids) + 1))]
        lo, hi = pts.min(0), pts.max(0)
        b = table.bbox[sub]
        want = sub[(b[:, 0] <= hi[0]) & (b[:, 2] >= lo[0]) & (b[:, 1] <= hi[1]) & (b[:, 3] >= lo[1])]
        assert np.array_equal(table.candidates(sub, pts), want)
        if t % 10 == 1:
            assert want.size == 0


def test_a_table_with_a_line_part_is_not_polygonal():
    """A collection's line part has interior points of its own (GEOS contains a point on it):
    such a table is flagged, and the scorer then asks shapely."""
    line_part = shapely.GeometryCollection([shapely.box(0, 0, 1, 1), shapely.LineString([(2, 0), (3, 0)])])
    assert not AreaTable([shapely.box(0, 0, 1, 1), line_part]).polygonal
    assert AreaTable([shapely.box(0, 0, 1, 1), shapely.Polygon(), shapely.MultiPolygon([shapely.box(0, 0, 1, 1)])]).polygonal


def _probe_boxes(geom, rng, n=3000):
    """Boxes around a geometry: random poses and sizes, and integer-grid boxes whose edges and
    corners fall on its integer vertices and edges (touching, collinear), degenerate ones too."""
    from dualad_cli.geometry import box_corners

    x0, y0, x1, y1 = geom.bounds
    cx, cy = rng.uniform(x0 - 3, x1 + 3, n), rng.uniform(y0 - 3, y1 + 3, n)
    rand = box_corners(cx, cy, rng.uniform(-3, 3, n), rng.uniform(0.3, 6, n), rng.uniform(0.3, 3, n))
    gx = rng.integers(int(x0) - 2, int(x1) + 3, n).astype(float)
    gy = rng.integers(int(y0) - 2, int(y1) + 3, n).astype(float)
    grid = np.round(box_corners(gx, gy, rng.integers(0, 4, n) * np.pi / 2,
                                rng.integers(0, 5, n).astype(float), rng.integers(0, 3, n).astype(float)))
    big = box_corners(np.array([(x0 + x1) / 2]), np.array([(y0 + y1) / 2]), np.array([0.2]),
                      np.array([3 * (x1 - x0) + 10]), np.array([3 * (y1 - y0) + 10]))
    return np.ascontiguousarray(np.concatenate([rand, grid, big]))


@pytest.mark.parametrize("seed", [0, 1])
def test_polygon_meets_boxes_is_shapelys_intersects(seed):
    from dualad_cli.planners.parts.pdm_area_kernel import polygon_meets_boxes, ring_segments

    rng = np.random.default_rng(seed)
    line = shapely.LineString(np.column_stack([np.linspace(0, 120, 121), 3 * np.sin(np.linspace(0, 3, 121))]))
    hairpin = shapely.LineString([(0, 0), (30, 0), (30, 8), (0, 8), (0, 2)])  # its buffer has a hole
    corridors = [line.buffer(1.15, cap_style="square"), hairpin.buffer(1.0, cap_style="square"),
                 shapely.LineString([(0, 0), (0, 1)]).buffer(1.15, cap_style="square")]
    assert shapely.get_num_interior_rings(corridors[1]) == 1
    for geom in [g for g in _geometries(rng) if not g.is_empty] + corridors:
        boxes = _probe_boxes(geom, rng)
        got = np.empty(len(boxes), bool)
        polygon_meets_boxes(ring_segments(geom), boxes, got)
        want = shapely.intersects(geom, shapely.polygons(boxes))
        assert np.array_equal(got, want), (geom.wkt[:60], np.flatnonzero(got != want)[:5])
        assert want.any() and (~want).any() and want[-1]
