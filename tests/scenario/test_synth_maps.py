"""Procedural road networks of the built-in suite."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import LightStatus
from dualad_cli.scenario.synth_maps import (
    MAP_CFG, build_corridor, build_intersection, lane_by_id, two_phase_plan,
)


def corridor(**kw):
    args = dict(num_lanes=3, lane_width=3.5, speed_limit=13.9, length_in=100.3, radius=60.0,
                angle=0.9, length_out=150.0, oncoming_lanes=2)
    return build_corridor(**{**args, **kw})


def test_corridor_lanes_join_end_to_start_and_are_one_lane_width_apart():
    net = corridor()
    by_id = lane_by_id(net.map)
    for chain in net.lanes:
        for a, b in zip(chain[:-1], chain[1:]):
            assert np.allclose(by_id[a].centerline[-1], by_id[b].centerline[0], atol=1e-9)
            assert by_id[a].successors == (b,) and by_id[b].predecessors == (a,)
    lane0, lane1 = by_id[net.lanes[0][1]], by_id[net.lanes[1][1]]  # on the arc
    gap = np.min(np.hypot(*(lane1.centerline[:, None] - lane0.centerline[None]).transpose(2, 0, 1)), 1)
    assert np.allclose(gap, 3.5, atol=0.05)
    assert by_id[net.lanes[0][0]].left_neighbor == net.lanes[1][0]


def test_corridor_arc_has_the_requested_radius_and_the_road_is_drivable_end_to_end():
    net = corridor()
    ref = lane_by_id(net.map)[net.lanes[0][1]].centerline
    # Points of the arc lie at the radius from its centre (length_in, radius).
    assert np.allclose(np.hypot(ref[:, 0] - 100.3, ref[:, 1] - 60.0), 60.0, atol=1e-6)
    mi = MapIndex(net.map)
    path = net.lane_path(0)
    assert mi.in_drivable_area(path.interpolate(np.linspace(1, path.length - 1, 400))[:, :2]).all()


def test_oncoming_lanes_run_the_other_way():
    net = corridor()
    fwd = net.lane_path(0)
    onc = net.oncoming_path(0)
    h_f = fwd.interpolate(10.0)[2]
    s, _, _ = fwd.project(onc.interpolate(np.array([onc.length - 10.0]))[:, :2])
    assert abs(np.angle(np.exp(1j * (onc.interpolate(onc.length - 10.0)[2] - h_f))) - np.pi) < 0.05
    assert s[0] < 20.0


@pytest.mark.parametrize("lanes", [1, 2])
def test_intersection_has_connectors_for_every_movement_with_their_own_roadblocks(lanes):
    net = build_intersection(num_lanes=lanes, lane_width=3.5, arm_length=80.0,
                             speed_limit=13.9, turn_speed=8.0)
    conns = [l for l in net.map.lanes if l.is_connector]
    # Per arm: every lane straight, one right turn, one left turn.
    assert len(conns) == 4 * (lanes + 2)
    assert {l.roadblock_id for l in conns}.isdisjoint({l.roadblock_id for l in net.map.lanes
                                                       if not l.is_connector})
    by_id = lane_by_id(net.map)
    for c in conns:
        (src,), (dst,) = c.predecessors, c.successors
        assert np.allclose(by_id[src].centerline[-1], c.centerline[0])
        assert np.allclose(c.centerline[-1], by_id[dst].centerline[0])
    assert len(net.map.stop_lines) == 4 * lanes and len(net.map.crosswalks) == 4


def test_right_turn_from_the_curb_lane_is_a_near_circular_arc_of_about_nine_metres():
    net = build_intersection(num_lanes=2, lane_width=3.5, arm_length=80.0, speed_limit=13.9,
                             turn_speed=8.0)
    c = lane_by_id(net.map)[net.connector[(3, 0, 0)]].centerline  # south -> east
    corner = np.array([net.half, -net.half])
    r = np.hypot(*(c - corner).T)
    expected = net.half - 1.5 * 3.5
    assert expected > 8.0
    assert np.allclose(r, expected, rtol=0.03)


def test_two_phase_plan_never_gives_both_directions_green_and_has_yellow_and_all_red():
    t = np.arange(151) * 0.1
    ns, ew = two_phase_plan(151, 0.1, (5.0, 10.0))
    assert not np.any((ns == LightStatus.GREEN) & (ew == LightStatus.GREEN))
    assert np.all(ns[(t >= 5.0) & (t < 10.0)] == LightStatus.GREEN)
    assert np.all(ns[(t >= 10.0) & (t < 10.0 + MAP_CFG.yellow_duration)] == LightStatus.YELLOW)
    # All-red clearance after the north-south yellow, then east-west green.
    k = (t >= 13.05) & (t < 13.95)
    assert np.all((ns[k] == LightStatus.RED) & (ew[k] == LightStatus.RED))
    assert ew[t >= 14.05][0] == LightStatus.GREEN and ew[0] == LightStatus.GREEN
