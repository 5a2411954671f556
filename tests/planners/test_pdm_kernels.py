"""PDM-Closed's compiled kernels give bit for bit what the numpy code they replace gives.

A different float could flip the choice of a lead or a proposal where two candidates tie, so
each kernel is compared with ``==`` (never a tolerance) against the reference copy's numpy code
(``tests/planners/reference``), on inputs where rounding could tell them apart: touching and
overlapping boxes, boxes on an integer grid (exact ties), degenerate boxes, progress exactly on
path vertices, before the start and beyond the end.
"""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.geometry import Polyline, box_corners
from dualad_cli.planners.parts.pdm_kernels import path_pose, quad_distance, quad_distance_table
from dualad_cli.planners.parts.pdm_scorer import boxes_intersect
from dualad_cli.planners.pdm_closed import quad_distances
from tests.planners.reference.pdm_closed_v1 import quad_distances as reference_quad_distances


def _boxes(rng, n, grid=False):
    x, y = rng.uniform(-8.0, 8.0, (2, n))
    heading = rng.uniform(-np.pi, np.pi, n)
    length, width = rng.uniform(0.5, 6.0, n), rng.uniform(0.5, 2.5, n)
    if grid:  # axis-aligned boxes on a grid: edges that touch, coincide or tie exactly
        x, y = np.round(x), np.round(y)
        heading = rng.integers(0, 4, n) * (np.pi / 2.0)
        length, width = np.round(length), np.round(width) + 1.0
    return box_corners(x, y, heading, length, width)


@pytest.mark.parametrize("grid", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_quad_distance_is_the_numpy_polygon_distance_bit_for_bit(seed, grid):
    rng = np.random.default_rng(seed)
    a, b = _boxes(rng, 40, grid), _boxes(rng, 60, grid)
    b[0] = a[0]  # identical boxes
    b[1] = a[1][[1, 2, 3, 0]]  # the same box, corners rotated
    b[2, :, 0] = a[2, :, 0] + (a[2, :, 0].max() - a[2, :, 0].min())  # shifted by its own width
    b[3] = np.repeat(a[3][:1], 4, 0)  # a degenerate box: one point
    want = reference_quad_distances(a, b)
    assert np.array_equal(quad_distances(a, b), want)
    assert (want == 0.0).any() and (want > 0.0).any()
    out = np.empty(want.shape)
    quad_distance_table(a, b, out)
    assert np.array_equal(out, want)
    assert quad_distance(a[5], b[7]) == want[5, 7]


def test_quad_distance_meets_as_the_separating_axis_test():
    rng = np.random.default_rng(7)
    a, b = _boxes(rng, 300, True), _boxes(rng, 300, True)
    meet = boxes_intersect(a, b)
    got = np.array([quad_distance(a[k], b[k]) for k in range(len(a))])
    assert np.array_equal(got == 0.0, meet)
    assert meet.any() and (~meet).any()


def _paths(rng):
    th = np.linspace(0.0, 2.0, 40)
    yield Polyline.from_xy(np.column_stack([30.0 * np.cos(th), 30.0 * np.sin(th)]))
    yield Polyline.from_xy(np.column_stack([np.arange(20.0), np.zeros(20)]))
    for _ in range(5):
        yield Polyline.from_xy(np.cumsum(rng.normal(size=(int(rng.integers(2, 30)), 2)) * 3.0, 0))


def test_path_pose_is_interpolate_and_np_interp_bit_for_bit():
    rng = np.random.default_rng(3)
    for pa in _paths(rng):
        hd = np.unwrap(pa.heading)
        x = np.concatenate([rng.uniform(-5.0, pa.length + 5.0, 300), pa.s, [0.0, pa.length],
                            0.5 * (pa.s[1:] + pa.s[:-1]), np.nextafter(pa.s, np.inf)])
        c = np.clip(x, 0.0, pa.length)
        want = pa.interpolate(x)
        want[:, 2] = np.interp(c, pa.s, hd)
        got = np.empty((len(x), 3))
        for i, xi in enumerate(x):
            path_pose(xi, pa.s, pa.xy, hd, pa.length, got[i])
        assert np.array_equal(got, want)


@pytest.mark.parametrize("seed", [0, 1])
def test_simulate_proposals_is_the_numpy_batch_lqr_bit_for_bit(seed):
    from dualad_cli.planners.pdm_closed import simulate_proposals
    from dualad_cli.scenario.model import VehicleParams
    from dualad_cli.sim.controller import ControllerConfig
    from dualad_cli.sim.state import EgoState
    from tests.planners.reference.pdm_closed_v1 import simulate_proposals as reference

    rng = np.random.default_rng(seed)
    num_p, num_k, dt = 15, 41, 0.1
    # Proposals along arcs at different speeds, some stopping (the LQR's stopping branch).
    speed = rng.uniform(0.0, 15.0, num_p)
    speed[:3] = [0.0, 0.1, 0.15]
    kappa = rng.uniform(-0.05, 0.05, num_p)
    s = speed[:, None] * dt * np.arange(num_k)
    hd = 0.3 + kappa[:, None] * s + rng.normal(size=(num_p, num_k)) * 1e-3
    xy = np.cumsum(np.stack([np.cos(hd), np.sin(hd)], -1) * (speed[:, None, None] * dt), 1)
    poses = np.concatenate([xy, hd[..., None]], -1)
    ego = EgoState(t=0.0, x=float(poses[0, 0, 0]) + 0.2, y=float(poses[0, 0, 1]) - 0.1, heading=0.31,
                   vx=3.0, ax=0.2, steering=0.02)
    params, cfg = VehicleParams(), ControllerConfig()
    got = simulate_proposals(ego, poses, dt, params, cfg)
    want = reference(ego, poses, dt, params, cfg)
    for f in ("x", "y", "heading", "v", "ax"):
        assert np.array_equal(getattr(got, f), getattr(want, f)), f


@pytest.mark.parametrize("window, poly, deriv, delta", [(41, 2, 0, 1.0), (8, 2, 0, 1.0), (41, 2, 1, 0.1),
                                                         (5, 2, 1, 0.1), (5, 3, 2, 0.1)])
def test_scorer_savgol_is_scipys_savgol_filter_bit_for_bit(window, poly, deriv, delta):
    from scipy.signal import savgol_filter

    from dualad_cli.planners.parts.pdm_scorer import _savgol

    rng = np.random.default_rng(window + 10 * deriv)
    for num_t in (41, 12, 5):
        w = min(window, num_t)
        if w <= poly:
            continue
        y = np.cumsum(rng.normal(size=(15, num_t)), 1) * rng.uniform(0.1, 10.0)
        y[3] = 0.0  # a constant row
        want = savgol_filter(y, w, poly, deriv=deriv, delta=delta, axis=-1, mode="interp")
        assert np.array_equal(_savgol(y, window, poly, deriv, delta), want)


def test_circle_pairs_are_the_numpy_prefilter_pairs():
    from dualad_cli.planners.parts.pdm_kernels import circle_pairs

    rng = np.random.default_rng(5)
    ego = np.round(rng.uniform(-20.0, 20.0, (15, 41, 2)), 1)
    obj = np.round(rng.uniform(-20.0, 20.0, (41, 30, 2)), 1)
    obj_r = np.round(rng.uniform(0.5, 3.0, 30), 1)
    ego_r = 2.5
    diff = ego[:, :, None, :] - obj[None]
    close = np.einsum("ptmd,ptmd->ptm", diff, diff) <= (ego_r + obj_r[None, None]) ** 2
    want = np.nonzero(close)
    got = circle_pairs(ego, ego_r, obj, obj_r)
    assert len(want[0]) > 100
    for g, w in zip(got, want):
        assert np.array_equal(g, w)


def test_locate_on_path_is_shapelys_line_locate_point_bit_for_bit():
    import shapely

    from dualad_cli.planners.parts.pdm_kernels import locate_on_path

    rng = np.random.default_rng(11)
    lines = [np.column_stack([np.linspace(0.0, 100.0, 41), np.zeros(41)])]
    for _ in range(20):
        lines.append(np.cumsum(rng.normal(size=(int(rng.integers(2, 60)), 2)) * 3.0, 0))
    for _ in range(20):  # integer grid: exact ties; a repeated vertex: a zero-length segment
        g = np.round(rng.uniform(-10.0, 10.0, (int(rng.integers(3, 30)), 2)))
        lines.append(np.insert(g, 1, g[1], axis=0))
    for line in lines:
        lo, hi = line.min(0) - 5.0, line.max(0) + 5.0
        pts = np.vstack([rng.uniform(lo, hi, (100, 2)), np.round(rng.uniform(lo, hi, (100, 2))),
                         line, 0.5 * (line[:-1] + line[1:])])
        want = shapely.line_locate_point(shapely.LineString(line), shapely.points(pts))
        got = np.empty(len(pts))
        locate_on_path(line, pts, got)
        assert np.array_equal(got, want)


@pytest.mark.parametrize("grid", [False, True])
def test_boxes_intersect_is_the_numpy_separating_axis_test_bit_for_bit(grid):
    from tests.planners.reference.pdm_scorer_v1 import boxes_intersect as reference

    rng = np.random.default_rng(13)
    a, b = _boxes(rng, 2000, grid), _boxes(rng, 2000, grid)
    want = reference(a, b)
    assert want.any() and (~want).any()
    assert np.array_equal(boxes_intersect(a, b), want)


def test_boxes_intersect_takes_a_broadcast_box():
    """The planner tests the ego box against many boxes through ``np.broadcast_to`` (read-only)."""
    rng = np.random.default_rng(17)
    b = _boxes(rng, 50, True)
    got = boxes_intersect(np.broadcast_to(b[0], b.shape), b)
    assert np.array_equal(got, boxes_intersect(np.repeat(b[:1], len(b), 0), b)) and got[0]
