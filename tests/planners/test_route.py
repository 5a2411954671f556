"""The route path (nuPlan's breadth-first route plan) and the fast path projector."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.geometry import Polyline, box_polygons, resample_polyline
from dualad_cli.planners.parts.route import ExactProjector, PathProjector, plan_route
from dualad_cli.scenario.map_index import MapIndex
from tests.factories import intersection_scenario, straight_road_scenario


def plan(scene, route, center=(-40.0, 0.0), heading=0.0, min_length=0.0):
    mi = MapIndex(scene.map)
    footprint = box_polygons(center[0], center[1], heading, 5.0, 2.0)
    return plan_route(mi, route, np.array(center), heading, footprint, min_length)


@pytest.mark.parametrize(("goal", "lanes"), [("rb_out", ("in0", "c0", "out0")),
                                             ("rb_north", ("in0", "c1", "out1"))])
def test_the_search_follows_the_route_through_the_junction(goal, lanes):
    scene = intersection_scenario()
    r = plan(scene, ("rb_in", "rb_junction", goal))
    assert r.lane_ids == lanes


def test_the_path_is_the_concatenated_centrelines_with_lane_intervals():
    scene = intersection_scenario()
    r = plan(scene, ("rb_in", "rb_junction", "rb_out"))
    assert r.path.length == pytest.approx(220.0)
    assert np.allclose(r.lane_s, [[0.0, 100.0], [100.0, 120.0], [120.0, 220.0]])
    assert r.speed_limit == pytest.approx(13.4112)


def test_a_short_route_is_extended_along_the_straightest_successor():
    scene = intersection_scenario()
    r = plan(scene, ("rb_in",), min_length=100.0)
    assert r.lane_ids == ("in0", "c0", "out0")
    assert plan(scene, ("rb_in",), min_length=0.0).lane_ids == ("in0",)


def test_an_ego_off_every_lane_starts_from_the_nearest_lane():
    scene = straight_road_scenario(num_lanes=2)
    r = plan(scene, ("rb0",), center=(10.0, 9.0))
    assert r.lane_ids == ("lane1",)


def test_an_unreachable_goal_keeps_the_deepest_chain():
    scene = intersection_scenario()
    r = plan(scene, ("rb_in", "rb_junction", "rb_nowhere"))
    assert r.lane_ids[0] == "in0" and len(r.lane_ids) == 2


def test_projector_matches_exact_projection_near_a_curved_path():
    theta = np.linspace(0.0, 3.0, 400)
    path = Polyline.from_xy(resample_polyline(np.column_stack([25 * np.cos(theta),
                                                               25 * np.sin(theta)]), 1.0))
    proj = PathProjector(path, 1.0, band=8.0)
    rng = np.random.default_rng(7)
    pts = rng.uniform(-35.0, 35.0, (2000, 2))
    s, d, heading = proj.project(pts)
    s_ref, d_ref, k = path.project(pts)
    near = (np.abs(d_ref) < 7.5) & (s_ref > 0.0) & (s_ref < path.length)
    assert near.sum() > 100
    assert np.allclose(s[near], s_ref[near], atol=1e-9)
    assert np.allclose(d[near], d_ref[near], atol=1e-9)
    assert np.allclose(heading[near], path.heading[k[near]])
    # Points beyond the band are reported as far, never as near the path.
    far = np.abs(d_ref) > 8.5
    assert np.all(np.isinf(d[far])) and np.all(np.isnan(s[far]))


def test_left_of_the_path_is_positive():
    path = Polyline.from_xy(np.column_stack([np.arange(50.0), np.zeros(50)]))
    s, d, _ = PathProjector(path, 1.0, band=5.0).project(np.array([[10.3, 1.5], [20.0, -2.0]]))
    assert np.allclose(s, [10.3, 20.0]) and np.allclose(d, [1.5, -2.0])


def test_beyond_the_ends_coordinates_continue_along_the_end_segments():
    """A box behind the path's start must not straddle the corridor: behind the start s < 0
    and d is the perpendicular offset, not the (sign-flipping) distance to the end point."""
    path = Polyline.from_xy(np.column_stack([np.arange(50.0), np.zeros(50)]))
    pts = np.array([[-10.0, 0.8], [-10.0, -0.8], [55.0, 2.0]])
    for proj in (PathProjector(path, 1.0, band=15.0), ExactProjector(path)):
        s, d, _ = proj.project(pts)
        assert np.allclose(s, [-10.0, -10.0, 55.0]) and np.allclose(d, [0.8, -0.8, 2.0])


def _fork_map():
    """``in`` (R0) forks into connectors ``c_go`` (CGO) -> ``out`` (R1) and ``c_side`` (CSIDE)
    -> ``side`` (S)."""
    from dualad_cli.scenario.model import MapData
    from tests.factories import lane_from_centerline as lane

    def line(x0, x1, y0=0.0, y1=0.0):
        xs = np.linspace(x0, x1, 11)
        return np.stack([xs, np.linspace(y0, y1, 11)], -1)

    return MapIndex(MapData(lanes=(
        lane("in", line(-50, 0), "R0", successors=("c_go", "c_side")),
        lane("c_go", line(0, 20), "CGO", is_connector=True, predecessors=("in",), successors=("out",)),
        lane("c_side", line(0, 20, 0, -8), "CSIDE", is_connector=True, predecessors=("in",),
             successors=("side",)),
        lane("out", line(20, 200), "R1", predecessors=("c_go",)),
        lane("side", line(20, 100, -8, -72), "S", predecessors=("c_side",)),
    ), drivable_areas=()))


def test_routable_roadblocks_drop_side_branches_that_cannot_reach_the_route_end():
    from dualad_cli.planners.parts.route import routable_roadblocks

    mi = _fork_map()
    assert routable_roadblocks(mi, ("R0", "CSIDE", "CGO", "R1")) == ("R0", "CGO", "R1")
    # Unknown roadblocks are skipped; a route that is already clean is unchanged.
    assert routable_roadblocks(mi, ("R0", "nowhere", "CGO", "R1")) == ("R0", "CGO", "R1")


def test_routable_roadblocks_keep_a_broken_route_whole():
    """When the start cannot reach the end (a gap in the map), branches cannot be told from
    pieces of the route: nothing is dropped."""
    from dualad_cli.planners.parts.route import routable_roadblocks

    mi = _fork_map()
    assert routable_roadblocks(mi, ("R0", "CSIDE", "R1")) == ("R0", "CSIDE", "R1")
    assert routable_roadblocks(mi, ("R0",)) == ("R0",)
    assert routable_roadblocks(mi, ()) == ()


# ----------------------------------------------------------------------------- nuPlan's BFS
def _graph_map(edges: dict[str, tuple[str, tuple[str, ...]]]):
    """A MapIndex over straight 10 m lanes; ``edges``: lane id -> (roadblock id, successors)."""
    from dualad_cli.scenario.map_index import MapIndex
    from dualad_cli.scenario.model import Lane, MapData

    lanes = []
    for k, (lid, (rb, succ)) in enumerate(edges.items()):
        c = np.array([[10.0 * k, 0.0], [10.0 * k + 10.0, 0.0]])
        lanes.append(Lane(lid, c, c + [0.0, 1.75], c - [0.0, 1.75], rb, successors=succ))
    return MapIndex(MapData(lanes=tuple(lanes)))


def test_nuplan_bfs_finds_the_goal_only_at_the_route_depth():
    """Route A, B, C: the goal must be reached at depth 3. a1 -> c1 skips B (depth 2), so it is
    not a route; a1 -> b1 -> c2 is."""
    from dualad_cli.planners.parts.route import nuplan_bfs_chain

    mi = _graph_map({"a1": ("A", ("c1", "b1")), "b1": ("B", ("c2",)), "c1": ("C", ()), "c2": ("C", ())})
    chain, found = nuplan_bfs_chain(mi, mi.index_of["a1"], ("A", "B", "C"))
    assert found and [mi.lanes[i].id for i in chain] == ["a1", "b1", "c2"]


def test_nuplan_bfs_falls_back_to_the_last_edge_queued_and_later_parents_win():
    """No edge of C at depth 3: the chain ends at the last edge queued (x2, queued after x1 at
    depth 3), and x2's parent at depth 3 is the later of its two parents (b2)."""
    from dualad_cli.planners.parts.route import nuplan_bfs_chain

    mi = _graph_map({"a1": ("A", ("b1", "b2")), "b1": ("B", ("x1", "x2")), "b2": ("B", ("x2",)),
                     "x1": ("B", ()), "x2": ("B", ()), "c1": ("C", ())})
    chain, found = nuplan_bfs_chain(mi, mi.index_of["a1"], ("A", "B", "C"))
    assert not found and [mi.lanes[i].id for i in chain] == ["a1", "b2", "x2"]



@pytest.mark.parametrize("scenario_type", ["changing_lane", "starting_left_turn", "curve"])
def test_projector_raster_is_the_np_unique_construction(scenario_type, monkeypatch):
    """The raster's labelled cells come from ``distinct_cells`` (a mark per cell) instead of
    ``np.unique``: on IDM's own paths the two give the same values and the same raster."""
    from dualad_cli.planners.parts import route as route_mod

    if scenario_type == "curve":
        theta = np.linspace(0.0, 2.0, 400)  # a 300 m arc: the raster labels cells near it
        path = Polyline.from_xy(resample_polyline(np.column_stack([150 * np.cos(theta),
                                                                   150 * np.sin(theta)]), 1.0))
        band = 8.0
    else:
        from dualad_cli.planners.idm import IDMPlanner
        from dualad_cli.scenario.synth import generate_scenario

        sc = generate_scenario(scenario_type, seed=0, index=0)
        planner = IDMPlanner(sc, MapIndex(sc.map))
        agents, cfg = sc.agents, planner.cfg
        band = (sc.ego.params.width / 2 + float(np.hypot(agents.length, agents.width).max())
                + cfg.band_margin)
        path = planner._projector.path
    distinct = route_mod.distinct_cells
    calls = []

    def unique(flat, n_cells):
        want = np.unique(flat)
        got = distinct(flat, n_cells)
        assert np.array_equal(got, want) and got.dtype == want.dtype
        calls.append(len(want))
        return want

    new = PathProjector(path, 1.0, band)
    monkeypatch.setattr(route_mod, "distinct_cells", unique)
    old = PathProjector(path, 1.0, band)
    assert calls and calls[0] > 1000  # the labelled-cells branch ran
    assert np.array_equal(new._grid, old._grid) and new._shape == old._shape
