"""Derivations shared by the importers: kinematics, box defaults, lane graph, roadblocks, route."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dualad_cli.scenario.importers.common import (
    BOX_DEFAULTS,
    ImportConfig,
    derive_neighbours,
    derive_roadblocks,
    derive_successors,
    ego_params,
    ego_track_from_center,
    fill_box_defaults,
    finite_difference_velocity,
    fit_connectors,
    half_widths_in_polygon,
    lane_from_centerline,
    route_from_ego_path,
    truncate,
)
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, MapData, VehicleParams
from tests.factories import straight_lane, straight_road_scenario

CFG = ImportConfig()


def _line(x0, x1, y=0.0, n=20):
    xs = np.linspace(x0, x1, n)
    return np.stack([xs, np.full_like(xs, y)], -1)


def test_centre_poses_become_rear_axle_poses_1461_mm_behind():
    t = np.arange(101) * 0.1
    x, y, h = 10.0 * t, np.zeros_like(t), np.zeros_like(t)
    ego = ego_track_from_center(x, y, h, t, CFG)  # nuPlan Pacifica: 1.461 m rear axle -> centre
    assert np.allclose(ego.x, x - 1.461, atol=1e-6)
    assert np.allclose(ego.center_xy[:, 0], x, atol=1e-6)
    assert np.allclose(ego.vx, 10.0, atol=1e-6) and np.allclose(ego.ax, 0.0, atol=1e-6)
    assert np.allclose(ego.vy, 0.0, atol=1e-9)


def test_rear_axle_speed_and_acceleration_come_from_the_logged_motion():
    t = np.arange(151) * 0.1
    heading = np.full_like(t, np.pi / 3)  # constant acceleration 1.5 m/s^2 at 60 deg
    s = 2.0 * t + 0.75 * t**2
    ego = ego_track_from_center(s * np.cos(heading), s * np.sin(heading), heading, t, CFG)
    assert np.allclose(ego.vx, 2.0 + 1.5 * t, atol=1e-6)
    assert np.allclose(ego.ax, 1.5, atol=1e-6)


def test_ego_geometry_takes_the_source_size_with_scaled_axles():
    params, (key, note) = ego_params(4.08, 1.73)
    assert key == "ego.params" and "4.08 x 1.73" in note
    assert params.length == pytest.approx(4.08) and params.width == 1.73
    ref = VehicleParams()
    # Scaled from the Pacifica to within the file's millimetre.
    assert params.rear_axle_to_center == pytest.approx(
        ref.rear_axle_to_center * params.length / ref.length, abs=1e-3)
    assert ego_params()[0] == ref


@pytest.mark.parametrize("length", [4.08, 4.877, 4.5, 3.999, 5.1234, 12.0])
def test_the_rear_axle_offset_is_derived_from_the_stored_lengths(tmp_path, length):
    """The box centre is half a length ahead of the rear bumper, exactly, as written to a file."""
    from dataclasses import replace

    from dualad_cli.scenario.io import load_scenario, save_scenario
    from tests.factories import straight_road_scenario

    params, _ = ego_params(length, 1.9)
    sc = straight_road_scenario(num_steps=3)
    back = load_scenario(save_scenario(replace(sc, ego=replace(sc.ego, params=params)),
                                       tmp_path / "s.json")).ego.params
    assert back == params
    assert back.rear_axle_to_center == pytest.approx((back.front_length - back.rear_length) / 2,
                                                     abs=1e-12)
    assert back.length == pytest.approx(round(length, 3), abs=1e-12)


def test_finite_difference_velocity_uses_only_valid_neighbours():
    t = np.arange(6) * 0.1
    x = np.array([0.0, 1.0, 2.0, 99.0, 4.0, 5.0])[:, None]
    valid = np.array([True, True, True, False, True, True])[:, None]
    vx, vy = finite_difference_velocity(x, np.zeros_like(x), valid, t)
    assert vx[:, 0] == pytest.approx([10.0, 10.0, 10.0, 0.0, 10.0, 10.0])
    assert np.all(vy == 0)


def test_missing_box_sizes_get_per_kind_defaults_and_are_reported():
    kind = np.array([AgentKind.VEHICLE, AgentKind.PEDESTRIAN, AgentKind.VEHICLE], np.int8)
    length, width, filled = fill_box_defaults(kind, [np.nan, 0.0, 4.0], [np.nan, 0.0, 1.8])
    assert filled.tolist() == [True, True, False]
    assert (length[0], width[0]) == BOX_DEFAULTS[AgentKind.VEHICLE]
    assert (length[1], width[1]) == BOX_DEFAULTS[AgentKind.PEDESTRIAN]
    assert (length[2], width[2]) == (4.0, 1.8)


def test_a_lane_starting_within_1_5_m_of_another_lanes_end_is_its_successor():
    a = lane_from_centerline("a", _line(0, 50), 1.75, CFG)
    b = lane_from_centerline("b", _line(51.2, 90), 1.75, CFG)  # 1.2 m gap
    far = lane_from_centerline("far", _line(52.0, 90, y=0.5), 1.75, CFG)  # ~2.06 m
    back = lane_from_centerline("back", _line(50.5, 10), 1.75, CFG)  # opposite heading
    lanes = {l.id: l for l in derive_successors([a, b, far, back], CFG)}
    assert lanes["a"].successors == ("b",)
    assert lanes["b"].predecessors == ("a",)
    assert lanes["far"].predecessors == () and lanes["back"].predecessors == ()


def test_roadblocks_group_same_direction_neighbours_not_consecutive_or_oncoming_lanes():
    l0 = straight_lane("l0", 0.0, 100, roadblock="")
    l1 = straight_lane("l1", 3.5, 100, roadblock="")
    onc = replace(straight_lane("onc", -3.5, 100, roadblock=""),
                  centerline=straight_lane("onc", -3.5, 100).centerline[::-1])
    nxt = straight_lane("nxt", 0.0, 100, roadblock="", x0=50.0)
    lanes = derive_neighbours([l0, l1, onc], CFG)
    by = {l.id: l for l in lanes}
    assert by["l0"].left_neighbor == "l1" and by["l1"].right_neighbor == "l0"
    assert by["l0"].right_neighbor is None, "the oncoming lane is not a neighbour"
    rb = {l.id: l.roadblock_id for l in derive_roadblocks(
        [replace(by["l0"], successors=("nxt",)), by["l1"], by["onc"],
         replace(nxt, left_neighbor="l0", predecessors=("l0",))], CFG)}
    assert rb["l0"] == rb["l1"]
    assert rb["onc"] != rb["l0"] and rb["nxt"] != rb["l0"]


def test_lane_half_width_is_measured_across_the_polygon_also_at_its_ends():
    c = _line(0, 20, n=11)
    ring = np.array([[0, -1.6], [20, -1.6], [20, 1.6], [0, 1.6]], float)
    assert half_widths_in_polygon(c, ring, CFG) == pytest.approx(np.full(11, 1.6))


def test_connectors_are_joined_to_their_lanes_and_as_wide_as_them():
    a = lane_from_centerline("a", _line(0, 50), 2.0, CFG)
    conn = lane_from_centerline("c", _line(51.0, 60), 1.0, CFG, is_connector=True,
                                predecessors=("a",))
    fitted = {l.id: l for l in fit_connectors([a, conn], {"c"}, CFG)}["c"]
    assert fitted.centerline[0] == pytest.approx([50.0, 0.0]), "the 1 m gap is closed"
    width = np.hypot(*(fitted.left_boundary - fitted.right_boundary).T)
    assert width[0] == pytest.approx(4.0)


def test_route_is_the_roadblocks_the_ego_drives_through_in_order():
    sc = straight_road_scenario(num_steps=151, ego_speed=10.0)
    lanes = [straight_lane("a", 0.0, 60, roadblock="rbA", x0=-10.0),
             straight_lane("b", 0.0, 200, roadblock="rbB", x0=50.0),
             straight_lane("left", 3.5, 260, roadblock="rbL", x0=-10.0)]
    index = MapIndex(MapData(lanes=tuple(lanes)))
    assert route_from_ego_path(index, sc.ego.center_xy, sc.ego.heading, CFG) == ("rbA", "rbB")


def test_truncate_keeps_the_first_seconds_and_drops_agents_never_seen_in_them():
    from tests.factories import AgentSpec

    sc = straight_road_scenario([AgentSpec("early", 20.0), AgentSpec("late", 40.0,
                                                                     valid_steps=(160, 200))],
                                num_steps=201)
    cut = truncate(sc, 15.0)
    assert cut.num_steps == 151 and cut.timestamps[-1] == pytest.approx(15.0)
    assert cut.agents.ids == ("early",)
    assert truncate(sc, None) is sc
