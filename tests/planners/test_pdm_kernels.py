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

from dualad_cli.fp_kernels import svml_exact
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


def test_poses_along_walk_is_path_pose_bit_for_bit():
    """The walking vertex search of ``poses_along`` against ``path_pose``'s bisection: progress
    that steps forward, back, onto vertices, onto a junction's coinciding vertices (equal arc
    lengths), before the start, beyond the end, NaN."""
    from dualad_cli.planners.parts.pdm_kernels import poses_along

    rng = np.random.default_rng(11)
    paths = list(_paths(rng))
    # A lane join as baseline_path keeps it: two coinciding vertices, the same arc length twice.
    xy = np.column_stack([np.arange(12.0), 0.1 * np.arange(12.0) ** 2])
    xy = np.vstack([xy[:6], xy[5:]])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    paths.append(Polyline(xy, s, np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0]))))
    off = np.cumsum([0] + [len(pa.s) for pa in paths])
    packed = (off, np.concatenate([pa.s for pa in paths]), np.vstack([pa.xy for pa in paths]),
              np.concatenate([np.unwrap(pa.heading) for pa in paths]),
              np.array([pa.length for pa in paths]))
    rows = []
    for j, pa in enumerate(paths):
        for _ in range(4):
            walk = np.cumsum(rng.uniform(-0.5, 3.0, 60)) - 5.0
            walk[rng.integers(0, 60, 10)] = rng.choice(pa.s, 10)  # on vertices, jumping back
            walk[rng.integers(0, 60, 3)] = rng.uniform(-3.0, pa.length + 3.0, 3)
            rows.append((j, walk))
        rows.append((j, np.resize(np.concatenate([[np.nan, 1.0, np.nan, pa.length + 1.0], pa.s[::-1],
                                                  pa.s]), 60)))
    path_of = np.array([j for j, _ in rows])
    progress = np.array([w for _, w in rows])
    got = np.empty(progress.shape + (3,))
    poses_along(progress, path_of, *packed, got)
    want = np.empty_like(got)
    for p, (j, w) in enumerate(rows):
        a, b = off[j], off[j + 1]
        for k, x in enumerate(w):
            path_pose(x, packed[1][a:b], packed[2][a:b], packed[3][a:b], packed[4][j], want[p, k])
    assert np.array_equal(got, want, equal_nan=True)
    assert np.isnan(progress).any()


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
                                                         (5, 2, 1, 0.1), (5, 3, 2, 0.1), (7, 3, 1, 0.1),
                                                         (6, 2, 1, 0.1), (9, 4, 3, 0.1), (8, 2, 2, 1.0)])
def test_scorer_savgol_is_scipys_savgol_filter_bit_for_bit(window, poly, deriv, delta):
    from scipy.signal import savgol_filter

    from dualad_cli.planners.parts.pdm_scorer import _savgol

    rng = np.random.default_rng(window + 10 * deriv)
    for num_t in (41, 41, 41, 12, 5):
        w = min(window, num_t)
        if w <= poly:
            continue
        y = np.cumsum(rng.normal(size=(15, num_t)), 1) * rng.uniform(0.1, 10.0)
        y[3] = 0.0  # a constant row
        y[4] = np.round(y[4], 8)  # rounded as the comfort's chained filters
        want = savgol_filter(y, w, poly, deriv=deriv, delta=delta, axis=-1, mode="interp")
        assert np.array_equal(_savgol(y, window, poly, deriv, delta), want)


@pytest.mark.parametrize("grid", [False, True])
def test_first_hits_are_the_numpy_pairs_first_contacts(grid):
    """``first_hits`` against the reference's steps: the numpy circle prefilter, a mask, the
    numpy separating-axis test, the sort by (p, m, n) and the first of each (p, m)."""
    from dualad_cli.planners.parts.pdm_kernels import first_hits
    from tests.planners.reference.pdm_scorer_v1 import _candidate_pairs
    from tests.planners.reference.pdm_scorer_v1 import boxes_intersect as reference_meet

    rng = np.random.default_rng(5 + grid)
    num_p, num_n, m = 15, 41, 30
    x, y = rng.uniform(-8.0, 8.0, (2, num_p, num_n))
    heading = rng.uniform(-np.pi, np.pi, (num_p, num_n))
    if grid:  # axis-aligned boxes on a grid: edges that touch, coincide or tie exactly
        x, y, heading = np.round(x), np.round(y), rng.integers(0, 4, (num_p, num_n)) * (np.pi / 2.0)
    length, width = 4.0, 2.0
    ego_box = box_corners(x, y, heading, length, width)
    obj_box = _boxes(rng, num_n * m, grid).reshape(num_n, m, 4, 2)
    ego_xy, obj_xy = np.stack([x, y], -1), obj_box.mean(2)
    ego_r = 2.5
    obj_r = np.round(rng.uniform(0.5, 3.0, m), 1)
    ok = rng.uniform(size=(num_p, num_n)) < 0.8
    pi, ni, mi = _candidate_pairs(ego_xy, ego_r, obj_xy, obj_r)
    keep = ok[pi, ni]
    pi, ni, mi = pi[keep], ni[keep], mi[keep]
    hit = reference_meet(ego_box[pi, ni], obj_box[ni, mi])
    pi, ni, mi = pi[hit], ni[hit], mi[hit]
    order = np.lexsort((ni, mi, pi))
    pi, ni, mi = pi[order], ni[order], mi[order]
    first = np.ones(pi.size, bool)
    first[1:] = (pi[1:] != pi[:-1]) | (mi[1:] != mi[:-1])
    want = pi[first], ni[first], mi[first]
    # Objects at step n in row n (the collision check) or gathered from fewer maps (TTC).
    got = first_hits(x, y, heading, length, width, ego_r, obj_xy, obj_r, obj_box, np.arange(num_n), ok)
    for g, w in zip(got, want):
        assert np.array_equal(g, w)
    rows = np.minimum(np.arange(num_n) // 2, 12)
    pi, ni, mi = _candidate_pairs(ego_xy, ego_r, obj_xy[rows], obj_r)
    keep = ok[pi, ni]
    pi, ni, mi = pi[keep], ni[keep], mi[keep]
    hit = reference_meet(ego_box[pi, ni], obj_box[rows][ni, mi])
    pi, ni, mi = pi[hit], ni[hit], mi[hit]
    order = np.lexsort((ni, mi, pi))
    pi, ni, mi = pi[order], ni[order], mi[order]
    first = np.ones(pi.size, bool)
    first[1:] = (pi[1:] != pi[:-1]) | (mi[1:] != mi[:-1])
    want = pi[first], ni[first], mi[first]
    got = first_hits(x, y, heading, length, width, ego_r, obj_xy, obj_r, obj_box, rows, ok)
    assert len(want[0]) > 50 and (want[1] > 0).any()
    for g, w in zip(got, want):
        assert np.array_equal(g, w)


def test_locate_on_path_is_shapelys_line_locate_point_bit_for_bit():
    import shapely

    from dualad_cli.planners.parts.pdm_kernels import locate_on_path, locate_tables

    rng = np.random.default_rng(11)
    lines = [np.column_stack([np.linspace(0.0, 100.0, 41), np.zeros(41)]),
             np.column_stack([np.linspace(0.0, 400.0, 401), np.zeros(401)])]
    for _ in range(5):  # long winding paths: many blocks of segments, most of them skipped
        lines.append(np.cumsum(rng.normal(size=(int(rng.integers(200, 500)), 2)), 0))
    for _ in range(20):
        lines.append(np.cumsum(rng.normal(size=(int(rng.integers(2, 60)), 2)) * 3.0, 0))
    for _ in range(20):  # integer grid: exact ties; a repeated vertex: a zero-length segment
        g = np.round(rng.uniform(-10.0, 10.0, (int(rng.integers(3, 30)), 2)))
        lines.append(np.insert(g, 1, g[1], axis=0))
        # A repeated first vertex: the degenerate segment is the first smallest for the points
        # behind the start (0 / 0 there, GEOS's NaN, the segment's end).
        lines.append(np.insert(g, 0, g[0], axis=0))
    for line in lines:
        lo, hi = line.min(0) - 5.0, line.max(0) + 5.0
        pts = np.vstack([rng.uniform(lo, hi, (100, 2)), np.round(rng.uniform(lo, hi, (100, 2))),
                         line, 0.5 * (line[:-1] + line[1:])])
        want = shapely.line_locate_point(shapely.LineString(line), shapely.points(pts))
        got = np.empty(len(pts))
        locate_on_path(line, *locate_tables(line), pts, got)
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


def test_idm_update_is_the_numpy_idm_step_bit_for_bit():
    from dualad_cli.planners.parts.pdm_kernels import idm_update

    rng = np.random.default_rng(19)
    num_p, s0, hw_t, a, b, dt = 15, 1.0, 1.5, 1.5, 3.0, 0.1
    ab2 = 2.0 * np.sqrt(a * b)
    for cap, nonneg in ((np.inf, False), (7.5, False), (np.inf, True)):
        for _ in range(200):
            v = rng.uniform(-0.5, 15.0, num_p)
            v[:2] = 0.0, 1e-300
            pos = rng.uniform(0.0, 100.0, num_p)
            lead_p = pos + rng.uniform(-2.0, 60.0, num_p)
            lead_v, lead_rear = rng.uniform(-2.0, 15.0, num_p), rng.choice([0.0, 2.4], num_p)
            v_des = np.maximum(rng.uniform(0.0, 15.0, num_p), 1e-6)
            pw = np.minimum(v / v_des, 10.0) ** 10.0
            # The reference's array step (pdm_closed_v1._unroll_tuplan).
            s_star = s0 + v * hw_t + v * (v - lead_v) / ab2
            s_alpha = np.maximum(lead_p - pos - lead_rear, s0)
            dv = np.clip(a * (1.0 - pw - (s_star / s_alpha) ** 2), -b, a)
            want_pos, want_v = pos + dt * v, np.minimum(v + dt * dv, cap)
            if nonneg:
                want_v = np.maximum(want_v, 0.0)
            state = np.stack([pos, v, lead_p, lead_v, lead_rear])
            prog, vel = np.zeros((num_p, 3)), np.zeros((num_p, 3))
            idm_update(2, pw, state, np.array([s0, hw_t, ab2, a, b, dt, cap]), nonneg, prog, vel)
            assert np.array_equal(state[0], want_pos) and np.array_equal(state[1], want_v)
            assert np.array_equal(prog[:, 2], want_pos) and np.array_equal(vel[:, 2], want_v)


@pytest.fixture(scope="module")
def checked_rollouts():
    """PDM-Closed rollouts of suite scenes in which every compiled step is checked against the
    numpy / shapely code it replaces, at every planning call: the corridor prefilter
    (``_strip_extents``), the exact projection (shapely's ``line_locate_point``), the area
    flags (``area_flags_shapely``), the collision and TTC scores (the reference scorer's).
    Returns the number of values compared (or hits seen) per check."""
    import shapely

    from dualad_cli.planners.parts.pdm_scorer import PDMScorer
    from dualad_cli.planners.pdm_closed import PDMClosedPlanner
    from dualad_cli.scenario.map_index import MapIndex
    from dualad_cli.scenario.synth import generate_scenario
    from dualad_cli.sim.engine import rollout
    from dualad_cli.sim.state import Mode

    counts = {"near": 0, "near_true": 0, "locate": 0, "area": 0, "area_true": 0}
    mp = pytest.MonkeyPatch()
    near, exact, area = PDMClosedPlanner._corridor_near, PDMClosedPlanner._exact_s, PDMScorer.area_flags

    def check_near(self, j, corners, diag, start, end, hw):
        got = near(self, j, corners, diag, start, end, hw)
        lo, hi = self._strip_extents(j, corners, hw)
        want = np.isfinite(lo) & (hi >= start - hw - diag - 1.0) & (lo <= end + hw + diag + 1.0)
        assert np.array_equal(got, want)
        counts["near"] += len(want)
        counts["near_true"] += int(want.sum())
        return got

    def check_exact(self, j, pts):
        got = exact(self, j, pts)
        line = shapely.LineString(self._paths.paths[j].xy)
        assert np.array_equal(got, shapely.line_locate_point(line, shapely.points(np.reshape(pts, (-1, 2)))))
        counts["locate"] += len(got)
        return got

    def check_area(self, corners, center, rear):
        got = area(self, corners, center, rear)
        want = self.area_flags_shapely(corners, center, rear)
        for g, w in zip(got, want):
            assert np.array_equal(g, w)
        counts["area"] += sum(w.size for w in want)
        counts["area_true"] += sum(int(w.sum()) for w in want)
        return got

    from tests.planners.reference.pdm_scorer_v1 import PDMScorer as ReferenceScorer

    collisions, ttc = PDMScorer._collisions, PDMScorer._ttc
    counts["collisions"] = counts["ttc"] = 0

    def check_collisions(self, states, corners, center, fc, loose):
        got = collisions(self, states, corners, center, fc, loose)
        want = ReferenceScorer._collisions(self, states, corners, center, fc, loose)
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
        counts["collisions"] += int((want[0] < 1.0).sum())
        return got

    def check_ttc(self, states, fc, loose):
        got = ttc(self, states, fc, loose)
        want = ReferenceScorer._ttc(self, states, fc, loose)
        assert np.array_equal(got, want)
        counts["ttc"] += int((want < 1.0).sum())
        return got

    # The compiled comfort (LAPACK's own fits) against the numpy chain, signal by signal.
    from dualad_cli.planners.parts import pdm_scorer as scorer_module

    comfort = PDMScorer._comfort
    counts["comfort"] = 0

    def check_comfort(self, states):
        got = comfort(self, states)
        fast = scorer_module.comfort_compiled(states, self.cfg)
        assert fast is not None
        for g, w in zip(fast[1], scorer_module.comfort_signals(states)):
            assert np.array_equal(g, w)
        assert np.array_equal(got, ReferenceScorer._comfort(self, states))
        counts["comfort"] += 1
        return got

    mp.setattr(PDMScorer, "_comfort", check_comfort)
    direction = PDMScorer._direction
    counts["direction"] = 0

    def check_direction(self, center, oncoming):
        got = direction(self, center, oncoming)
        assert np.array_equal(got, ReferenceScorer._direction(self, center, oncoming))
        counts["direction"] += 1
        return got

    mp.setattr(PDMScorer, "_direction", check_direction)
    # The whole-loop kernels (numpy's own SVML pow / tan inside) against the per-step loops.
    import dualad_cli.planners.pdm_closed as pdm_module

    unroll, simulate = PDMClosedPlanner._unroll_tuplan, pdm_module.simulate_proposals
    counts["unroll"] = counts["simulate"] = 0

    def per_step(fn, *args):
        with pytest.MonkeyPatch.context() as m:
            m.setattr(pdm_module, "svml_exact", lambda: False)
            return fn(*args)

    def check_unroll(self, *args):
        got = unroll(self, *args)
        want = per_step(unroll, self, *args)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        counts["unroll"] += 1
        return got

    def check_simulate(*args):
        got = simulate(*args)
        want = per_step(simulate, *args)
        assert all(np.array_equal(getattr(got, f), getattr(want, f)) for f in ("x", "y", "heading", "v", "ax"))
        counts["simulate"] += 1
        return got

    # The corridor's exact box test against shapely's intersects, on every box it is asked about.
    meets = pdm_module.polygon_meets_boxes
    counts["meet"] = counts["meet_true"] = 0

    def check_meet(seg, boxes, out):
        meets(seg, boxes, out)
        chain = np.array_equal(seg[1:, :2], seg[:-1, 2:]) and np.array_equal(seg[0, :2], seg[-1, 2:])
        if chain:  # one ring (a hole-free corridor): the polygon is the chain of segments
            want = shapely.intersects(shapely.Polygon(seg[:, :2]), shapely.polygons(boxes))
            assert np.array_equal(out, want)
            counts["meet"] += len(want)
            counts["meet_true"] += int(want.sum())

    # The distance band's decisions against shapely's intersects with the corridor polygon.
    band = pdm_module.corridor_band
    counts["band_in"] = counts["band_out"] = counts["band_asked"] = 0

    def check_band(line, blocks, i0, i1, hw, corners, rows, state):
        band(line, blocks, i0, i1, hw, corners, rows, state)
        polygon = shapely.LineString(line[i0:i1]).buffer(hw, cap_style="square")
        want = shapely.intersects(polygon, shapely.polygons(corners[rows]))
        decided = state != 2
        assert np.array_equal(state[decided] == 1, want[decided])
        counts["band_in"] += int((state == 1).sum())
        counts["band_out"] += int((state == 0).sum())
        counts["band_asked"] += int((~decided).sum())

    mp.setattr(pdm_module, "corridor_band", check_band)

    # The compiled forecast boxes and collided-object test against the reference's numpy code.
    from tests.planners.reference import pdm_closed_v1 as reference

    forecast, collided = pdm_module.constant_velocity_forecast, PDMClosedPlanner._update_collided
    counts["forecast"] = counts["collided"] = 0

    def check_forecast(agents, rows, times):
        got = forecast(agents, rows, times)
        want = reference.constant_velocity_forecast(agents, rows, times)
        for name in ("corners", "center", "heading", "speed", "is_agent"):
            assert np.array_equal(getattr(got, name), getattr(want, name))
        counts["forecast"] += want.corners.size
        return got

    def check_collided(self, obs, center):
        before, before_red = set(self._collided), set(self._collided_red)
        reference.PDMClosedPlanner._update_collided(self, obs, center)
        want, want_red = set(self._collided), set(self._collided_red)
        self._collided, self._collided_red = before, before_red
        collided(self, obs, center)
        assert self._collided == want and self._collided_red == want_red
        counts["collided"] += 1

    mp.setattr(pdm_module, "constant_velocity_forecast", check_forecast)
    mp.setattr(PDMClosedPlanner, "_update_collided", check_collided)
    mp.setattr(pdm_module, "polygon_meets_boxes", check_meet)
    if svml_exact():
        mp.setattr(PDMClosedPlanner, "_unroll_tuplan", check_unroll)
        mp.setattr(pdm_module, "simulate_proposals", check_simulate)
    mp.setattr(PDMScorer, "_collisions", check_collisions)
    mp.setattr(PDMScorer, "_ttc", check_ttc)
    mp.setattr(PDMClosedPlanner, "_corridor_near", check_near)
    mp.setattr(PDMClosedPlanner, "_exact_s", check_exact)
    mp.setattr(PDMScorer, "area_flags", check_area)
    try:
        for scenario_type in ("starting_left_turn", "near_multiple_vehicles",
                              "starting_straight_traffic_light_intersection_traversal"):
            sc = generate_scenario(scenario_type, seed=0, index=0)
            mi = MapIndex(sc.map)
            rollout(sc, PDMClosedPlanner(sc, mi), mode=Mode.NON_REACTIVE, map_index=mi)
    finally:
        mp.undo()
    return counts


def test_corridor_box_test_is_shapelys_intersects_on_rollouts(checked_rollouts):
    # The exact test sees the boxes the distance band leaves (those within a tenth of the half
    # width of the corridor's edge).
    assert checked_rollouts["meet"] == checked_rollouts["band_asked"] > 500
    assert 0 < checked_rollouts["meet_true"] < checked_rollouts["meet"]


def test_corridor_band_decides_as_shapelys_intersects_on_rollouts(checked_rollouts):
    assert checked_rollouts["band_in"] > 10_000 and checked_rollouts["band_out"] > 100
    assert checked_rollouts["band_asked"] < 0.2 * (checked_rollouts["band_in"] + checked_rollouts["band_out"])


def test_forecast_and_collided_kernels_are_the_references_on_rollouts(checked_rollouts):
    assert checked_rollouts["forecast"] > 100_000 and checked_rollouts["collided"] > 300


@pytest.mark.parametrize("grid", [False, True])
def test_boxes_touch_box_is_box_corners_and_boxes_intersect(grid):
    from dualad_cli.planners.parts.pdm_kernels import boxes_touch_box

    rng = np.random.default_rng(13)
    n = 400
    x, y = rng.uniform(-6.0, 6.0, (2, n))
    heading = rng.uniform(-np.pi, np.pi, n)
    length, width = rng.uniform(0.5, 6.0, n), rng.uniform(0.5, 2.5, n)
    if grid:  # touching edges and exact ties
        x, y, heading = np.round(x), np.round(y), rng.integers(0, 4, n) * (np.pi / 2.0)
        length, width = np.round(length) + 1.0, np.round(width) + 1.0
    for ego in (box_corners(0.0, 0.0, 0.0, 4.0, 2.0), box_corners(0.3, -0.2, 0.7, 5.2, 2.3)):
        rows = np.flatnonzero(rng.random(n) < 0.7)
        got = np.empty(rows.size, bool)
        boxes_touch_box(ego, x, y, np.cos(heading), np.sin(heading), length, width, rows, got)
        boxes = box_corners(x[rows], y[rows], heading[rows], length[rows], width[rows])
        want = boxes_intersect(np.broadcast_to(ego, boxes.shape), boxes)
        assert np.array_equal(got, want)
        assert want.any() and (~want).any()


def _band_lines():
    """Corridor lines: straight, an arc, a hairpin, a zigzag of short segments, one starting on
    two coinciding vertices and one with a tiny first segment (whose start cap falls back to
    the disc), one shorter than the half width."""
    th = np.linspace(0.0, 3.0, 30)
    yield np.column_stack([np.arange(30.0), np.zeros(30)])
    yield np.column_stack([12.0 * np.cos(th), 12.0 * np.sin(th)])
    yield np.vstack([np.column_stack([np.arange(10.0), np.zeros(10)]),
                     np.column_stack([np.arange(9.0, -1.0, -1.0), np.full(10, 1.5)])])
    yield np.column_stack([0.3 * np.arange(40.0), 0.2 * (np.arange(40) % 2)])
    arc = np.column_stack([8.0 * np.cos(th), 8.0 * np.sin(th)])
    yield np.vstack([arc[:1], arc])
    yield np.vstack([arc[:1], arc[:1] + [1e-4, 0.0], arc[1:]])
    yield np.array([[0.0, 0.0], [0.3, 0.1], [0.6, 0.0]])


def test_corridor_band_decides_as_shapelys_intersects():
    """Boxes around corridor lines, many in the band around the buffer's edge and caps: every
    box the band decides is decided as shapely's ``intersects`` with the GEOS buffer; the others
    are left to the exact test (state 2)."""
    import shapely

    from dualad_cli.planners.parts.pdm_kernels import corridor_band, locate_tables

    rng = np.random.default_rng(5)
    hw = 1.1485
    seen = {0: 0, 1: 0, 2: 0}
    for line in _band_lines():
        line = np.ascontiguousarray(line, dtype=float)
        blocks, _ = locate_tables(line)
        for i0, i1 in ((0, len(line)), (1, len(line) - 1), (0, 2), (len(line) // 3, len(line))):
            if i1 - i0 < 2:
                continue
            polygon = shapely.LineString(line[i0:i1]).buffer(hw, cap_style="square")
            lo, hi = line[i0:i1].min(0) - 4.0, line[i0:i1].max(0) + 4.0
            n = 3000
            x, y = rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n)
            heading, length, width = rng.uniform(-np.pi, np.pi, n), rng.uniform(0.2, 5.0, n), rng.uniform(0.2, 2.5, n)
            grid = rng.random(n) < 0.3  # axis-aligned on a grid: edges collinear with the line
            x[grid], y[grid] = np.round(2.0 * x[grid]) / 2.0, np.round(2.0 * y[grid]) / 2.0
            heading[grid] = 0.0
            length[grid], width[grid] = np.round(length[grid]) + 1.0, 2.0 * np.round(width[grid] / 2.0) + 2.0
            corners = box_corners(x, y, heading, length, width)
            if np.all(line[:, 1] == 0.0):  # boxes with an edge on the line's own, just beyond its ends
                a, b = line[i0, 0], line[i1 - 1, 0]
                # and across the start cap's far edge, hw beyond the first vertex
                gaps = np.concatenate([[1.0, 1.05, 1.1, 1.2, 1.25, 1.3], hw * np.array([0.99, 0.998, 1.002, 1.01])])
                cx = np.concatenate([a - gaps - 2.0, b + gaps + 2.0])
                extra = np.concatenate([box_corners(cx, side, 0.0, 4.0, 2.0) for side in (1.0, -1.0, 0.0, 2.0)])
                corners = np.concatenate([corners, extra])
                n = len(corners)
            rows = np.arange(n)
            state = np.full(n, 7, np.int8)
            corridor_band(line, blocks, i0, i1, hw, corners, rows, state)
            assert set(np.unique(state)) <= {0, 1, 2}
            want = shapely.intersects(polygon, shapely.polygons(corners))
            decided = state != 2
            assert np.array_equal(state[decided] == 1, want[decided])
            for v in (0, 1, 2):
                seen[v] += int((state == v).sum())
    assert min(seen.values()) > 1000


@pytest.mark.skipif(not svml_exact(), reason="numpy does not run its AVX-512 SVML loops here")
def test_whole_loop_kernels_are_the_per_step_loops_on_rollouts(checked_rollouts):
    assert checked_rollouts["unroll"] > 300 and checked_rollouts["simulate"] > 300


@pytest.mark.skipif(not svml_exact(), reason="numpy does not run its AVX-512 SVML loops here")
def test_svml_kernels_are_numpys_power_and_tan_bit_for_bit():
    from numba import njit

    from dualad_cli.fp_kernels import svml_pow8, svml_tan8

    @njit
    def run(x, y, pw, tn):
        for i in range(0, x.size, 8):
            svml_pow8(x, y, pw, i)
            svml_tan8(x, tn, i)

    rng = np.random.default_rng(7)
    n = 8 * 50_000
    # IDM speed ratios (the exponent 10 and others), steering angles and wide ranges.
    x = np.concatenate([rng.uniform(0.0, 10.0, n // 2), rng.uniform(0.0, 1.2, n // 4),
                        rng.uniform(-0.7, 0.7, n // 8), rng.uniform(-50, 50, n // 8)])
    y = np.where(np.arange(n) % 2 == 0, 10.0, rng.uniform(-4.0, 12.0, n))
    pw, tn = np.empty(n), np.empty(n)
    run(x, y, pw, tn)
    ok = x >= 0  # negative bases with a non-integer exponent are NaN in both
    assert np.array_equal(pw[ok], x[ok] ** y[ok])
    assert np.array_equal(pw[::2], x[::2] ** 10.0)
    assert np.array_equal(tn, np.tan(x))


def test_corridor_prefilter_kernel_is_the_numpy_strip_test_on_rollouts(checked_rollouts):
    assert checked_rollouts["near"] > 10_000
    assert 0 < checked_rollouts["near_true"] < checked_rollouts["near"]


def test_exact_projection_is_shapelys_on_rollouts(checked_rollouts):
    assert checked_rollouts["locate"] > 10_000


def test_collision_and_ttc_contacts_are_the_references_on_rollouts(checked_rollouts):
    assert checked_rollouts["collisions"] > 0 and checked_rollouts["ttc"] > 0


def test_area_flags_kernel_is_shapelys_on_rollouts(checked_rollouts):
    assert checked_rollouts["area"] > 100_000
    assert 0 < checked_rollouts["area_true"] < checked_rollouts["area"]


def test_corridor_prefilter_kernel_hands_path_ends_to_numpy():
    """Corners projecting onto a path end are moved by ``extend_ends``: the kernel reports them
    and the planner's numpy code decides, so boxes at and beyond the ends get its answer."""
    from dualad_cli.planners.pdm_closed import PDMClosedPlanner
    from dualad_cli.scenario.map_index import MapIndex
    from dualad_cli.scenario.synth import generate_scenario

    sc = generate_scenario("starting_left_turn", seed=0, index=0)
    pl = PDMClosedPlanner(sc, MapIndex(sc.map))
    pa = pl._paths.paths[0]
    rng = np.random.default_rng(23)
    ends = np.vstack([pa.xy[:1], pa.xy[-1:]])
    x = np.concatenate([rng.uniform(pa.xy[:, 0].min(), pa.xy[:, 0].max(), 200), ends[:, 0] + 1.0])
    y = np.concatenate([rng.uniform(pa.xy[:, 1].min(), pa.xy[:, 1].max(), 200), ends[:, 1]])
    corners = box_corners(x, y, rng.uniform(-np.pi, np.pi, len(x)), 4.0, 2.0)
    diag = np.hypot(np.ptp(corners[..., 0], -1), np.ptp(corners[..., 1], -1))
    hw = 1.15
    from dualad_cli.planners.parts.pdm_kernels import corridor_near

    pts = corners[-2:].reshape(-1, 2)
    out = np.empty(2, bool)
    assert not corridor_near(pts[:, 0] + 1j * pts[:, 1], *pl._paths.projectors[0].kernel_args(), True,
                             *pl._paths.s_map[0], hw, diag[-2:], -hw, pa.length + hw, out)
    for start, end in ((0.0, 40.0), (5.0, pa.length), (0.0, pa.length)):
        lo, hi = pl._strip_extents(0, corners, hw)
        want = np.isfinite(lo) & (hi >= start - hw - diag - 1.0) & (lo <= end + hw + diag + 1.0)
        assert np.array_equal(pl._corridor_near(0, corners, diag, start, end, hw), want)
        for k in range(len(x)):  # one box at a time: the kernel alone, or the numpy fallback
            assert pl._corridor_near(0, corners[k:k + 1], diag[k:k + 1], start, end, hw)[0] == want[k]


def test_comfort_is_the_references_bit_for_bit():
    """The scorer's comfort (cached Savitzky-Golay fits, rows unwrapped at once) against the
    reference scorer's, on proposals near the bounds and with headings across +-pi."""
    from dualad_cli.planners.parts.pdm_scorer import PDMScorerConfig, ProposalStates, _unwrap_rows, comfort_tuplan
    from dualad_cli.geometry import unwrap_angle
    from tests.planners.reference.pdm_scorer_v1 import comfort_tuplan as reference

    rng = np.random.default_rng(29)
    cfg = PDMScorerConfig()
    seen = []
    for _ in range(30):
        ax = np.cumsum(rng.normal(size=(15, 41)), 1) * rng.uniform(0.01, 0.4)
        heading = np.pi - 0.05 + np.cumsum(rng.normal(size=(15, 41)) * rng.uniform(0.001, 0.05), 1)
        heading = (heading + np.pi) % (2 * np.pi) - np.pi
        states = ProposalStates(x=np.zeros((15, 41)), y=np.zeros((15, 41)), heading=heading,
                                v=np.ones((15, 41)), ax=ax, dt=0.1, ay0=float(rng.normal()))
        assert np.array_equal(_unwrap_rows(heading), np.apply_along_axis(unwrap_angle, 1, heading))
        want = reference(states, cfg)
        assert np.array_equal(comfort_tuplan(states, cfg), want)
        seen.append(want)
    assert 0.0 in np.concatenate(seen) and 1.0 in np.concatenate(seen)


def test_comfort_kernel_is_the_numpy_chain_on_rollouts(checked_rollouts):
    # Every call's six signals were compared; these suite scenes' proposals are all comfortable,
    # the random test below has both outcomes.
    assert checked_rollouts["comfort"] > 300 and checked_rollouts["direction"] > 300


def test_comfort_kernel_signals_are_the_numpy_chain_bit_for_bit():
    """``comfort_compiled`` (one kernel, scipy's LAPACK gelsd called from it) against the numpy
    chain of ``_savgol`` calls, signal by signal, for proposal counts, horizons and steps other
    than the planner's, magnitudes from 1e-3 to 1e3, zero rows and rounded rows; non-finite
    input goes the numpy way (lstsq raises)."""
    from dualad_cli.planners.parts.pdm_scorer import (PDMScorerConfig, ProposalStates, comfort_compiled,
                                                      comfort_signals, comfort_tuplan, comfort_tuplan_numpy)

    cfg = PDMScorerConfig()
    rng = np.random.default_rng(31)
    seen = []
    for it in range(400):
        num_p = int(rng.choice([15, 15, 1, 3, 7]))
        num_t = int(rng.choice([41, 41, 5, 6, 9, 12, 40]))
        ax = np.cumsum(rng.normal(size=(num_p, num_t)), 1) * rng.uniform(0.01, 0.4)
        if it % 5 == 0:
            ax *= 10.0 ** rng.uniform(-3.0, 3.0)
        if it % 7 == 0:
            ax[0] = 0.0
        if it % 11 == 0:
            ax = np.round(ax, 1)
        heading = np.pi - 0.05 + np.cumsum(rng.normal(size=(num_p, num_t)) * rng.uniform(0.001, 0.05), 1)
        heading = (heading + np.pi) % (2 * np.pi) - np.pi
        states = ProposalStates(x=np.zeros((num_p, num_t)), y=np.zeros((num_p, num_t)), heading=heading,
                                v=np.ones((num_p, num_t)), ax=ax, dt=float(rng.choice([0.1, 0.1, 0.05, 0.2])),
                                ay0=float(rng.normal()) if it % 3 else 0.0)
        got = comfort_compiled(states, cfg)
        assert got is not None
        for g, w in zip(got[1], comfort_signals(states)):
            assert np.array_equal(g, w)
        assert np.array_equal(got[0], comfort_tuplan_numpy(states, cfg))
        seen.append(got[0])
    assert 0.0 in np.concatenate(seen) and 1.0 in np.concatenate(seen)
    bad = ProposalStates(x=np.zeros((3, 41)), y=np.zeros((3, 41)), heading=np.zeros((3, 41)),
                         v=np.ones((3, 41)), ax=np.where(np.arange(41) == 7, np.nan, 1.0) * np.ones((3, 1)), dt=0.1)
    assert comfort_compiled(bad, cfg) is None
    with pytest.raises(ValueError):
        comfort_tuplan(bad, cfg)


def test_ego_boxes_kernel_is_box_corners_bit_for_bit():
    """``PDMScorer.ego_boxes`` (``pdm_score_kernel.ego_boxes``) against the numpy centres,
    ``box_corners`` and stacks it replaces, on proposals far from the origin, at headings on
    the axes and the diagonals, and with a degenerate box."""
    from dualad_cli.planners.parts.pdm_scorer import PDMScorer, ProposalStates
    from dualad_cli.scenario.model import VehicleParams

    rng = np.random.default_rng(37)
    for t in range(40):
        shape = (int(rng.integers(1, 16)), int(rng.integers(1, 42)))
        x, y = rng.uniform(-1e4, 1e4, shape) * (t % 2), rng.uniform(-50.0, 50.0, shape)
        heading = rng.uniform(-4.0, 4.0, shape)
        if t % 4 == 1:
            heading = rng.integers(-8, 9, shape) * (np.pi / 4.0)
        states = ProposalStates(x=x, y=y, heading=heading, v=np.ones(shape), ax=np.zeros(shape), dt=0.1)
        params = VehicleParams() if t % 10 else VehicleParams(width=0.0, front_length=0.0, rear_length=0.0, rear_axle_to_center=0.0)
        scorer = object.__new__(PDMScorer)
        scorer.params = params
        center, corners, rear = scorer.ego_boxes(states)
        cx = x + params.rear_axle_to_center * np.cos(heading)
        cy = y + params.rear_axle_to_center * np.sin(heading)
        assert np.array_equal(center, np.stack([cx, cy], -1))
        assert np.array_equal(corners, box_corners(cx, cy, heading, params.length, params.width))
        assert np.array_equal(rear, np.stack([x, y], -1))


def test_ttc_centres_kernel_is_the_numpy_projection_bit_for_bit():
    """``pdm_score_kernel.ttc_centres`` against ``_ttc``'s broadcast numpy projection of the
    rear axles by tau v along the heading, then to the box centre."""
    from dualad_cli.planners.parts.pdm_score_kernel import ttc_centres

    rng = np.random.default_rng(41)
    for t in range(30):
        shape = (int(rng.integers(1, 16)), int(rng.integers(1, 42)))
        x, y = rng.uniform(-1e4, 1e4, shape), rng.uniform(-50.0, 50.0, shape)
        v = rng.uniform(-1.0, 20.0, shape)
        heading = rng.uniform(-4.0, 4.0, shape) if t % 3 else rng.integers(-8, 9, shape) * (np.pi / 4.0)
        dt = float(rng.choice([0.1, 0.05, 0.2]))
        tau = np.rint(np.array([0.0, 0.3, 0.6, 0.9]) / dt).astype(int) * dt
        d = 1.461
        c, s = np.cos(heading), np.sin(heading)
        px = x[..., None] + tau * v[..., None] * c[..., None]
        py = y[..., None] + tau * v[..., None] * s[..., None]
        hd = np.broadcast_to(heading[..., None], px.shape)
        want = px + d * np.cos(hd), py + d * np.sin(hd), hd
        got = np.empty((3, shape[0], shape[1] * len(tau)))
        ttc_centres(x, y, v, c, s, tau, d, heading, got[0], got[1], got[2])
        for g, w in zip(got, want):
            assert np.array_equal(g, w.reshape(shape[0], -1))


def test_direction_kernel_is_the_numpy_runs_bit_for_bit():
    """``PDMScorer._direction`` (``pdm_score_kernel.oncoming_runs``) against the reference's
    numpy runs: random flags, long runs across the thresholds, a NaN centre, one state."""
    from tests.planners.reference.pdm_scorer_v1 import PDMScorer as ReferenceScorer

    from dualad_cli.planners.parts.pdm_scorer import PDMScorer, PDMScorerConfig
    from dualad_cli.planners.parts.pdm_score_kernel import oncoming_runs

    scorer = object.__new__(PDMScorer)
    scorer.cfg = PDMScorerConfig()
    rng = np.random.default_rng(43)
    seen = []
    for t in range(300):
        shape = (int(rng.integers(1, 16)), int(rng.choice([1, 2, 5, 41, 41])))
        center = np.cumsum(rng.normal(size=shape + (2,)) * rng.uniform(0.05, 1.5), 1)
        if t % 3 == 0:
            center = np.round(center, 1)
        on = rng.uniform(size=shape) < rng.uniform(0.0, 1.0)
        if t % 17 == 0:
            center[0, min(3, shape[1] - 1), 1] = np.nan
        want = ReferenceScorer._direction(scorer, center, on)
        assert np.array_equal(scorer._direction(center, on), want)
        step = np.hypot(*np.moveaxis(np.diff(center, axis=1), -1, 0))
        cs = np.cumsum(np.where(on[:, 1:], step, 0.0), 1)
        base = np.maximum.accumulate(np.where(on[:, 1:], 0.0, cs), 1)
        longest = np.empty(shape[0])
        oncoming_runs(center, on, longest)
        assert np.array_equal(longest, (cs - base).max(1) if cs.shape[1] else np.zeros(shape[0]), equal_nan=True)
        seen.append(want)
    seen = np.concatenate(seen)
    assert (seen == 0.0).any() and (seen == 0.5).any() and (seen == 1.0).any()


def test_box_bounds_are_numpys_min_and_max():
    from dualad_cli.planners.parts.pdm_kernels import box_bounds

    rng = np.random.default_rng(3)
    corners = box_corners(rng.uniform(-50, 50, (41, 30)), rng.uniform(-50, 50, (41, 30)),
                          rng.uniform(-4, 4, (41, 30)), rng.uniform(0, 6, (41, 30)), rng.uniform(0, 3, (41, 30)))
    corners[3, 4, 2, 0] = np.nan  # a NaN corner propagates, as numpy's
    lo, hi = np.empty((41, 30, 2)), np.empty((41, 30, 2))
    box_bounds(corners, lo, hi)
    assert np.array_equal(lo, corners.min(2), equal_nan=True)
    assert np.array_equal(hi, corners.max(2), equal_nan=True)
    assert np.array_equal(np.hypot(hi[..., 0] - lo[..., 0], hi[..., 1] - lo[..., 1]),
                          np.hypot(np.ptp(corners[..., 0], -1), np.ptp(corners[..., 1], -1)), equal_nan=True)


def test_tridiagonal_kernel_is_lapacks_dgtsv_bit_for_bit():
    from scipy.linalg.lapack import dgtsv

    from dualad_cli.planners.parts.pdm_tracker_fit import _dgtsv

    rng = np.random.default_rng(11)
    for t in range(3000):
        n = int(rng.integers(2, 45))
        if t % 3 == 0:  # the curvature fit's systems: w^2 + 2 mu on the diagonal, -mu beside it
            w, mu = rng.uniform(0, 1.5, n), rng.uniform(0.01, 50)
            d = w * w + 2 * mu
            d[0] += rng.uniform(0, 5) - mu
            d[-1] -= mu
            dl = du = np.full(n - 1, -mu)
        else:  # general systems: row interchanges
            d, dl, du = rng.normal(size=n), rng.normal(size=n - 1), rng.normal(size=n - 1)
        if t % 50 == 7:
            d[int(rng.integers(0, n))] = 0.0  # zero pivots, LAPACK's early returns
        b = rng.normal(size=n)
        want = dgtsv(dl, d, du, b)[3]
        got = b.copy()
        _dgtsv(dl.copy(), d.copy(), du.copy(), got)
        assert np.array_equal(got, want, equal_nan=True), t


def test_curvature_profiles_kernel_is_the_per_proposal_fit():
    from dualad_cli.planners.parts.pdm_tracker_fit import _curvature_profile, curvature_profiles

    rng = np.random.default_rng(12)
    dpsi, velocity = rng.normal(size=(15, 40)) * 0.02, rng.uniform(-0.5, 15.0, (15, 40))
    velocity[2] = 0.0
    got = np.empty((15, 40))
    curvature_profiles(dpsi, velocity, 0.1, 1e-2, 1e-10, got)
    want = np.stack([_curvature_profile(dpsi[i], velocity[i], 0.1, 1e-2, 1e-10) for i in range(15)])
    assert np.array_equal(got, want)


@pytest.mark.parametrize("grid", [False, True])
def test_lead_search_keeps_the_exact_least_gap_and_its_first_column(grid):
    """``lead_candidates`` computes exact gaps only for boxes near a row's least one; the row's
    least gap and its first column (what ``lead_update`` reads) are those of every exact gap,
    ties on integer grids included."""
    from dualad_cli.planners.parts.pdm_kernels import lead_candidates

    rng = np.random.default_rng(21 + grid)
    # Three straight paths 1 m apart (lateral-major, 5 proposals each), boxes around them.
    paths = [Polyline.from_xy(np.column_stack([np.arange(0.0, 200.0, 2.0), np.full(100, y)])) for y in (0.0, -1.0, 1.0)]
    off = np.cumsum([0] + [len(pa.s) for pa in paths])
    s, xy = np.concatenate([pa.s for pa in paths]), np.vstack([pa.xy for pa in paths])
    hd, plen = np.concatenate([np.unwrap(pa.heading) for pa in paths]), np.array([pa.length for pa in paths])
    path_of = np.repeat(np.arange(3), 5)
    for _ in range(60):
        m = int(rng.integers(1, 40))
        if grid:
            corners = np.round(box_corners(rng.integers(0, 60, m).astype(float), rng.integers(-3, 4, m).astype(float),
                                           rng.integers(0, 2, m) * np.pi / 2, np.full(m, 4.0), np.full(m, 2.0)))
            pos = rng.integers(0, 40, 15).astype(float)
        else:
            corners = box_corners(rng.uniform(0, 80, m), rng.uniform(-4, 4, m), rng.uniform(-0.3, 0.3, m),
                                  rng.uniform(0.5, 5, m), rng.uniform(0.5, 2.5, m))
            pos = rng.uniform(0, 40, 15)
        corners = np.ascontiguousarray(corners)
        meet = rng.random((3, m)) < 0.8
        s_c = corners.mean(1)[:, 0][None].repeat(3, 0)
        pose, ego_box, gap = np.zeros((15, 3)), np.zeros((15, 4, 2)), np.empty((15, m))
        red = np.zeros((3, 0), bool)
        if not lead_candidates(pos, path_of, meet, s_c, corners, red, np.zeros((3, 0)), off, s, xy, hd, plen,
                               1.5, 4.8, 1.9, pose, ego_box, gap, np.zeros((15, 0), bool)):
            continue
        exact = np.full((15, m), np.inf)
        for p in range(15):
            for q in range(m):
                if meet[path_of[p], q] and s_c[path_of[p], q] > pos[p]:
                    exact[p, q] = quad_distance(ego_box[p], corners[q])
        assert np.array_equal(gap.argmin(1), exact.argmin(1))
        assert np.array_equal(gap.min(1), exact.min(1))
        assert np.all((gap == exact) | (gap > exact.min(1)[:, None]))
