"""The compiled chain projection of Lattice-IDM (``lattice_kernel.project_point``) is bitwise
``Polyline.project``, the compiled Bezier weights leave ``cubic_bezier`` as it was, and the
compiled connectors (``bezier.cubic_beziers_ragged``) are bitwise ``cubic_bezier``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.geometry import Polyline, resample_polyline
from dualad_cli.planners import lattice_idm
from dualad_cli.planners.lattice_idm import _IS_STATIC, LatticeIDMPlanner
from dualad_cli.planners.parts.bezier import cubic_bezier, cubic_beziers_ragged, discrete_curvature
from dualad_cli.planners.parts import lattice_kernel
from dualad_cli.planners.parts.lattice_kernel import project_point
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode


def lines():
    """The lane chains of a few suite scenes, a random walk and a polyline with repeated points."""
    out = []
    for kind in ("starting_left_turn", "changing_lane", "high_lateral_acceleration"):
        sc = generate_scenario(kind, seed=0, index=0)
        planner = LatticeIDMPlanner(sc, MapIndex(sc.map))
        out += [ch.line for chains in planner._chains.values() for ch in chains]
    rng = np.random.default_rng(0)
    out.append(Polyline.from_xy(np.cumsum(rng.normal(0.0, 1.0, (300, 2)), 0)))
    xy = resample_polyline(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), 0.25)
    out.append(Polyline.from_xy(np.vstack([xy[:20], xy[19:20], xy[20:]])))
    return out


@pytest.mark.parametrize("line", lines())
def test_project_point_is_polyline_project(line):
    rng = np.random.default_rng(1)
    pts = np.vstack([line.xy[rng.integers(0, len(line.xy), 300)] + rng.normal(0.0, 3.0, (300, 2)),
                     line.xy, 0.5 * (line.xy[1:] + line.xy[:-1]), line.xy[[0, -1]] + 50.0])
    s, d, k = line.project(pts)
    got = np.array([project_point(line.xy, line.s, float(x), float(y)) for x, y in pts])
    assert np.array_equal(got[:, 0], s) and np.array_equal(got[:, 1], d)
    assert np.array_equal(got[:, 2].astype(int), k)


def test_cubic_bezier_weights_are_cached_without_changing_the_points():
    start = np.array([1.0, 2.0, 0.3])
    end = np.array([[20.0, 5.0, 0.1], [15.0, -3.0, -0.2]])
    num = 21
    t = np.linspace(0.0, 1.0, num)[:, None]
    u = 1.0 - t
    b = [u ** 3, 3 * u * u * t, 3 * u * t * t, t ** 3]
    chord = np.hypot(end[:, 0] - start[0], end[:, 1] - start[1])[:, None] / 3.0
    p1 = start[:2] + chord * np.stack([np.cos(start[2]), np.sin(start[2])], -1)
    p2 = end[:, :2] - chord * np.stack([np.cos(end[:, 2]), np.sin(end[:, 2])], -1)
    want = (b[0] * start[None, None, :2] + b[1] * p1[:, None, :] + b[2] * p2[:, None, :]
            + b[3] * end[:, None, :2])
    for _ in range(2):
        assert np.array_equal(cubic_bezier(start, end, num), want)


def test_compiled_beziers_equal_cubic_bezier_on_random_poses():
    rng = np.random.default_rng(5)
    for num in (21, 41, 61, 81, 2):
        start = np.array([rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(-4, 4)])
        ends = np.column_stack([start[0] + rng.normal(0, 20, 50), start[1] + rng.normal(0, 20, 50),
                                rng.uniform(-4, 4, 50)])
        ends[0] = start  # zero chord
        got = cubic_beziers_ragged(start, ends, [num] * len(ends))
        assert np.array_equal(np.stack(got), cubic_bezier(start, ends, num))
    # Mixed counts in any order, repeated counts, one end, none.
    start = np.array([3.0, -7.0, 2.5])
    ends = np.column_stack([rng.normal(0, 30, 40), rng.normal(0, 30, 40), rng.uniform(-4, 4, 40)])
    for nums in ([81, 21, 41, 61] * 10, list(rng.choice([2, 21, 41, 61, 81, 7], 40)), [41]):
        got = cubic_beziers_ragged(start, ends[:len(nums)], nums)
        assert len(got) == len(nums)
        for g, e, n in zip(got, ends, nums):
            assert np.array_equal(g, cubic_bezier(start, e, n))
    assert cubic_beziers_ragged(start, ends[:0], []) == []


@pytest.mark.parametrize("scenario_type", ["changing_lane", "starting_left_turn", "near_multiple_vehicles"])
def test_compiled_beziers_equal_cubic_bezier_in_rollouts(scenario_type, monkeypatch):
    """Every lattice connector of a closed-loop rollout, against ``cubic_bezier``."""
    calls = []

    def checked(start, ends, nums):
        got = cubic_beziers_ragged(start, ends, nums)
        for g, e, n in zip(got, ends, nums, strict=True):
            assert np.array_equal(g, cubic_bezier(start, e, n))
        calls.append(len(ends))
        return got

    monkeypatch.setattr(lattice_idm, "cubic_beziers_ragged", checked)
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    rollout(sc, LatticeIDMPlanner(sc, mi), mode=Mode.NON_REACTIVE, map_index=mi)
    assert len(calls) >= sc.num_steps - 1 and sum(calls) > len(calls)


@pytest.mark.parametrize("scenario_type", ["stationary_in_traffic"])
def test_reused_smoothed_path_equals_a_fresh_spline(scenario_type):
    """A standing ego reuses the last call's smoothed poses; they equal a fresh spline of the
    chosen candidate at every step, and the reuse does happen."""
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    planner = LatticeIDMPlanner(sc, mi)
    smooth, hits = planner._smooth, []

    def checked(xy):
        last = planner._smoothed
        got = smooth(xy)
        hits.append(last is not None and got is last[1])
        assert np.array_equal(got, planner._spline_poses(xy))
        return got

    planner._smooth = checked
    rollout(sc, planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert len(hits) == sc.num_steps - 1 and any(hits) and not all(hits)


def numpy_costs(self, kept, cand_chain, cand_xy, agents, center, stay_in_lane):
    """``LatticeIDMPlanner._costs`` as numpy computed it (kept verbatim)."""
    cfg, p = self.cfg, self._params
    half_w = p.width / 2.0
    step = max(1, int(round(cfg.check_spacing / cfg.sample_spacing)))
    n_check = int(math.ceil((cfg.obstacle_range + p.length) / cfg.check_spacing)) + 1
    checks = [xy[::step][:n_check] for xy in cand_xy]
    sizes = [len(c) for c in checks]
    pts = np.vstack(checks)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    n = len(checks)

    # Obstacles in range: stopped vehicles and static objects (not pedestrians, cyclists).
    dist = np.hypot(agents.x - center[0], agents.y - center[1])
    kind = agents.kind
    speed = np.hypot(agents.vx, agents.vy)
    static = _IS_STATIC[kind]
    vehicle = kind == int(AgentKind.VEHICLE)
    in_range = dist < cfg.obstacle_range
    obst = np.flatnonzero(in_range & (static | (vehicle & (speed < cfg.stopped_speed))))
    hit = np.zeros(n, bool)
    if obst.size:
        rel_x = pts[:, None, 0] - agents.x[obst]
        rel_y = pts[:, None, 1] - agents.y[obst]
        c, s = np.cos(agents.heading[obst]), np.sin(agents.heading[obst])
        lon, lat = rel_x * c + rel_y * s, -rel_x * s + rel_y * c
        inside = ((np.abs(lon) <= agents.length[obst] / 2 + half_w)
                  & (np.abs(lat) <= agents.width[obst] / 2 + half_w)).any(1)
        hit = np.logical_or.reduceat(inside, starts)

    # Each candidate's points are one contiguous run of ``pts`` (every run is non-empty).
    off_road = np.logical_or.reduceat(~self._map.in_drivable_area(pts), starts)

    # Max curvature over each candidate's first points; candidates of equal length in one call.
    heads = [xy[::step][: max(3, cfg.curvature_points // step)] for xy in cand_xy]
    curvature = np.zeros(n)
    for size in {len(h) for h in heads}:
        same = [i for i, h in enumerate(heads) if len(h) == size]
        curvature[same] = discrete_curvature(np.stack([heads[i] for i in same])).max(-1, initial=0.0)

    # Target-lane bonus per kept chain: long enough, and no moving vehicle within 5 m.
    longest = max(k[0] for k in kept)
    moving = np.flatnonzero(in_range & vehicle & (speed >= cfg.stopped_speed))
    bonus = np.zeros(len(kept))
    for c, (remaining, _, _) in enumerate(kept):
        if abs(remaining - longest) > cfg.target_lane_length_tolerance:
            continue
        if moving.size:
            # The chain's own line: the candidate that follows it from the furthest target.
            lane_pts = checks[max(i for i, cc in enumerate(cand_chain) if cc == c)]
            gap = (np.hypot(lane_pts[:, None, 0] - agents.x[moving],
                            lane_pts[:, None, 1] - agents.y[moving]).min(0)
                   - agents.width[moving] / 2 - half_w)
            if gap.min() < cfg.target_lane_clearance:
                continue
        bonus[c] = 1.0

    offset = np.array([kept[c][1] for c in cand_chain])
    offset_w = cfg.w_lane_offset * (cfg.stay_in_lane_factor if stay_in_lane else 1.0)
    return (cfg.w_obstacle * hit + cfg.w_off_road * off_road + offset_w * offset
            + cfg.w_curvature * curvature - cfg.w_target_lane * bonus[np.array(cand_chain)])



@pytest.mark.parametrize("scenario_type", ["near_multiple_vehicles", "changing_lane", "blocked_lane",
                                           "pedestrian_behind_parked_vehicle", "starting_left_turn",
                                           "traversing_pickup_dropoff"])
def test_compiled_costs_equal_the_numpy_costs_in_rollouts(scenario_type, monkeypatch):
    """Every candidate cost of every planning step (obstacle hits, curvature, target-lane gaps)
    against the numpy code; the rollouts meet static obstacles and moving vehicles in range."""
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    planner = LatticeIDMPlanner(sc, mi)
    costs, seen, kernels = planner._costs, [], []
    for name in ("obstacle_hits", "min_gap"):
        def counted(*args, _fn=getattr(lattice_idm, name), _name=name):
            kernels.append(_name)
            return _fn(*args)
        monkeypatch.setattr(lattice_idm, name, counted)

    def checked(kept, cand_chain, cand_xy, agents, center, stay, sources):
        got = costs(kept, cand_chain, cand_xy, agents, center, stay, sources)
        # The drivable flags, point by point: the chains' cached ones and the tested heads.
        checks = [xy[::4][:40] for xy in cand_xy]
        pts, sizes = np.concatenate(checks), [len(c) for c in checks]
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        assert np.array_equal(planner._drivable(pts, starts, sizes, 4, sources), mi.in_drivable_area(pts))
        assert np.array_equal(got, numpy_costs(planner, kept, cand_chain, cand_xy, agents, center, stay))
        seen.append(got)
        return got

    planner._costs = checked
    rollout(sc, planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert len(seen) == sc.num_steps - 1
    assert kernels, "neither an obstacle nor a moving vehicle in range"


def test_drivable_flags_from_the_chain_cache_equal_testing_every_point():
    """Candidates whose heads and chain points leave the road: the check points' flags taken
    from the chain's cache (past the head) and tested (the head) equal testing every point."""
    sc = generate_scenario("changing_lane", seed=0, index=0)
    mi = MapIndex(sc.map)
    planner = LatticeIDMPlanner(sc, mi)
    lane = sc.map.lanes[0].centerline
    mid, tangent = lane[len(lane) // 2], lane[len(lane) // 2 + 1] - lane[len(lane) // 2]
    normal = np.array([-tangent[1], tangent[0]]) / np.hypot(*tangent)
    across = mid + np.linspace(-60.0, 60.0, 481)[:, None] * normal  # across the road, 0.25 m
    line = Polyline.from_xy(across)
    chain = lattice_idm.LaneChain((), line, mi.in_drivable_area(line.xy), None)
    rng = np.random.default_rng(7)
    cand_xy, sources = [], []
    for head_len in (1, 2, 3, 4, 5, 21, 41, 81):
        for offset in (0, 1, 7, 200, 470):
            head = mid + rng.normal(0.0, 30.0, (head_len, 2))
            cand_xy.append(np.concatenate((head, line.xy[offset:])))
            sources.append((chain, offset, head_len))
    cand_xy.append(mid + rng.normal(0.0, 30.0, (9, 2)))  # a stub not on any chain
    sources.append(None)
    checks = [xy[::4][:36] for xy in cand_xy]
    pts, sizes = np.concatenate(checks), [len(c) for c in checks]
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    want = mi.in_drivable_area(pts)
    assert want.any() and not want.all()
    assert np.array_equal(planner._drivable(pts, starts, sizes, 4, sources), want)


def test_agents_in_range_equal_the_numpy_masks():
    """Obstacles and moving vehicles in range, on random agents at the thresholds' edges."""
    rng = np.random.default_rng(11)
    kinds = np.array([int(k) for k in AgentKind])
    for _ in range(200):
        m = int(rng.integers(0, 60))
        x, y = rng.uniform(-40, 40, m), rng.uniform(-40, 40, m)
        ang = rng.uniform(-np.pi, np.pi, m)
        v = rng.choice([0.0, 0.005, 0.01, np.nextafter(0.01, 0.0), 0.02, 5.0], m)
        vx, vy = v * np.cos(ang), v * np.sin(ang)
        if m:
            x[0] = 30.0  # exactly at the range
            vx[-1] = np.nan
        kind = rng.choice(kinds, m)
        cx, cy = 0.0, 0.0
        dist = np.hypot(x - cx, y - cy)
        speed = np.hypot(vx, vy)
        static, vehicle = _IS_STATIC[kind], kind == int(AgentKind.VEHICLE)
        in_range = dist < 30.0
        obst = np.flatnonzero(in_range & (static | (vehicle & (speed < 0.01))))
        moving = np.flatnonzero(in_range & vehicle & (speed >= 0.01))
        got = lattice_kernel.agents_in_range(x, y, vx, vy, kind, _IS_STATIC, int(AgentKind.VEHICLE),
                                             cx, cy, 30.0, 0.01)
        assert np.array_equal(got[0], obst) and np.array_equal(got[1], moving)


def test_close_2d_is_allclose():
    rng = np.random.default_rng(12)
    a = rng.normal(0.0, 100.0, (5000, 2))
    b = a + rng.choice([0.0, 1e-9, 1e-8, 1e-6, 1e-3, 1.0], (5000, 2)) * rng.choice([-1, 1], (5000, 2))
    b[:50] = np.nan
    for p, q in zip(a, b):
        assert lattice_idm._close_2d(p, q) == lattice_idm._allclose(p, q)


def numpy_start_lanes(planner, rear):
    """``LatticeIDMPlanner._start_lanes`` as it measured every distance (kept verbatim)."""
    import shapely

    pt = shapely.Point(rear)
    rb = planner._route_rbs[int(np.argmin(shapely.distance(planner._rb_polys, pt)))]
    lanes = list(planner._map.roadblock_lanes[rb])
    dist = shapely.distance(planner._map.lane_polygons[lanes], pt)
    near = [l for l, d in zip(lanes, dist) if d <= planner.cfg.start_lane_radius]
    return (near or [lanes[int(np.argmin(dist))]]), len(lanes)


@pytest.mark.parametrize("scenario_type", ["changing_lane", "starting_left_turn", "near_multiple_vehicles",
                                           "give_way_vehicle_at_junction", "traversing_pickup_dropoff"])
def test_start_lanes_equal_measuring_every_lane(scenario_type):
    """Random points over the whole map, points at the lanes' vertices and at 4 m from them."""
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    planner = LatticeIDMPlanner(sc, mi)
    rng = np.random.default_rng(13)
    xy = np.vstack([lane.centerline for lane in sc.map.lanes])
    lo, hi = xy.min(0) - 20.0, xy.max(0) + 20.0
    import shapely

    verts = shapely.get_coordinates(mi.lane_polygons)
    ang = rng.uniform(-np.pi, np.pi, len(verts))
    pts = np.vstack([rng.uniform(lo, hi, (1500, 2)), xy[rng.integers(0, len(xy), 300)], verts[::7],
                     (verts + 4.0 * np.column_stack([np.cos(ang), np.sin(ang)]))[::3]])
    for rear in pts:
        assert planner._start_lanes(rear) == numpy_start_lanes(planner, rear)


def test_compiled_polyline_equals_polyline_from_xy():
    rng = np.random.default_rng(14)
    paths = [np.cumsum(rng.normal(0.0, 1.0, (n, 2)), 0) for n in (1, 2, 3, 10, 121)]
    xy = np.repeat(np.cumsum(rng.normal(0.0, 1.0, (40, 2)), 0), 3, axis=0)  # repeated points
    xy[5] += 1e-10  # a step under the threshold
    paths += [xy, np.zeros((4, 2)), np.cumsum(rng.normal(0.0, 1.0, (300, 2)), 0)[::10]]
    for xy in paths:
        got, want = lattice_idm._polyline(xy), Polyline.from_xy(xy)
        for a, b in zip((got.xy, got.s, got.heading), (want.xy, want.s, want.heading)):
            assert a.shape == b.shape and np.array_equal(a, b)


@pytest.mark.parametrize("scenario_type", ["changing_lane", "stopping_with_lead"])
def test_idm_path_of_every_step_equals_polyline_from_xy(scenario_type, monkeypatch):
    calls, compiled = [], lattice_idm._polyline

    def checked(xy):
        got, want = compiled(xy), Polyline.from_xy(xy)
        assert all(np.array_equal(a, b) for a, b in zip((got.xy, got.s, got.heading),
                                                         (want.xy, want.s, want.heading)))
        calls.append(len(xy))
        return got

    monkeypatch.setattr(lattice_idm, "_polyline", checked)
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    rollout(sc, LatticeIDMPlanner(sc, mi), mode=Mode.NON_REACTIVE, map_index=mi)
    assert len(calls) == sc.num_steps - 1
