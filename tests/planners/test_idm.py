"""The IDM planner behaves as nuPlan's (spec section E) with DualAD's 50 m occupancy radius."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.planners.idm import IDMPlanner, IDMPlannerConfig
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, LightStatus
from dualad_cli.sim.engine import initial_ego_state, rollout
from dualad_cli.sim.state import AgentsView, Mode, Observation
from tests.factories import AgentSpec, straight_road_scenario
from tests.planners.scenes import CONNECTOR_START, Capped, connector_road_scenario, ego_speed, front_gap

CFG = IDMPlannerConfig()


def idm(scenario, cfg: IDMPlannerConfig | None = None) -> IDMPlanner:
    return IDMPlanner(scenario, MapIndex(scenario.map), cfg)


def first_observation(scenario) -> Observation:
    return Observation(step=0, t=float(scenario.timestamps[0]), ego=initial_ego_state(scenario),
                       agents=AgentsView.from_tracks(scenario.agents, 0), history=(),
                       red_connectors=scenario.traffic_lights.red_connectors(0))


def closed_loop(scenario, planner, controller="perfect"):
    return rollout(scenario, planner, mode=Mode.NON_REACTIVE, controller=controller,
                   map_index=MapIndex(scenario.map))


# ----------------------------------------------------------------------------- stopping
def test_stops_about_min_gap_behind_a_stopped_car():
    """IDM's equilibrium at v = 0 is the minimum gap s0 = 1 m (perfect tracking)."""
    scene = straight_road_scenario([AgentSpec("stopped", 60.0)])
    r = closed_loop(scene, idm(scene))
    gap = front_gap(r)
    assert ego_speed(r)[-1] < 0.05
    # 0.5 s Euler steps let the stop land a little short of or past s0, never into the car.
    assert gap.min() > 0.5
    assert gap[-1] == pytest.approx(CFG.min_gap, abs=0.3)


def test_stops_behind_a_stopped_car_with_the_lqr_tracker():
    scene = straight_road_scenario([AgentSpec("stopped", 60.0)])
    r = closed_loop(scene, idm(scene), controller="lqr")
    gap = front_gap(r)
    assert gap.min() > 0.0  # no collision
    assert gap[-1] < 2.0 and ego_speed(r)[-1] < 0.1


def test_follows_a_slower_lead_without_collision():
    """Behind a 5 m/s lead the ego slows to 5 m/s and settles near IDM's desired gap
    s0 + v T = 8.5 m."""
    scene = straight_road_scenario([AgentSpec("lead", 30.0, speed=5.0)], num_steps=301,
                                   ego_speed=10.0)
    r = closed_loop(scene, idm(scene), controller="lqr")
    gap = front_gap(r)
    assert gap.min() > 2.0
    assert ego_speed(r)[-1] == pytest.approx(5.0, abs=0.3)
    desired = CFG.min_gap + 5.0 * CFG.headway
    assert gap[-1] == pytest.approx(desired, abs=2.0)


def test_stops_at_a_red_connector():
    scene = connector_road_scenario(LightStatus.RED)
    r = closed_loop(scene, idm(scene))
    front = r.ego.x + scene.ego.params.front_length
    assert front.max() < CONNECTOR_START
    assert ego_speed(r)[-1] < 0.05
    assert CONNECTOR_START - front[-1] == pytest.approx(CFG.min_gap, abs=0.3)


def test_drives_through_a_green_connector():
    scene = connector_road_scenario(LightStatus.GREEN)
    r = closed_loop(scene, idm(scene))
    assert r.ego.x[-1] > CONNECTOR_START + 50.0


# ----------------------------------------------------------------------------- speed
def test_reaches_the_speed_limit_on_a_free_road_and_never_exceeds_it():
    scene = connector_road_scenario(None, num_steps=301, ego_speed=8.0, road_end=800.0,
                                    speed_limit=12.0)
    r = closed_loop(scene, idm(scene))
    v = ego_speed(r)
    assert v[-1] == pytest.approx(12.0, abs=0.4)
    assert v.max() <= 12.0 + 1e-6


def test_target_velocity_is_the_ego_speed_when_above_the_limit():
    """nuPlan: target = max(limit of the first route lane, current ego speed)."""
    scene = straight_road_scenario(ego_speed=20.0, speed_limit=15.0)
    planner = idm(scene)
    traj = planner.plan(first_observation(scene))
    assert planner.last_info["idm_target_velocity"] == pytest.approx(20.0)
    assert traj.v.max() == pytest.approx(20.0, abs=1e-9)


def test_missing_speed_limit_falls_back_to_ten_metres_per_second():
    scene = straight_road_scenario(ego_speed=5.0, speed_limit=None)
    planner = idm(scene)
    planner.plan(first_observation(scene))
    assert planner.last_info["idm_target_velocity"] == pytest.approx(CFG.target_velocity)


@pytest.mark.parametrize("cap", [0.0, 3.0, 7.5])
def test_the_speed_cap_bounds_every_planned_speed(cap):
    scene = straight_road_scenario(ego_speed=10.0)
    traj = idm(scene).plan(first_observation(scene), speed_cap=cap)
    assert traj.v.max() <= cap + 1e-12
    # After the first 0.5 s step (which keeps the current speed, as DualAD), the progress per
    # step is at most cap x 0.5 s.
    step = np.hypot(np.diff(traj.x), np.diff(traj.y))
    assert np.all(step[1:] <= cap * CFG.sample_interval + 1e-9)


def test_the_speed_cap_holds_in_closed_loop():
    scene = straight_road_scenario(ego_speed=10.0)
    r = closed_loop(scene, Capped(idm(scene), 4.0), controller="lqr")
    v = ego_speed(r)
    assert v[50:].max() <= 4.0 + 0.2


# ----------------------------------------------------------------------------- occupancy
def test_occupancy_radius_is_dualads_fifty_metres():
    """A stopped car whose centre is 45 m from the ego's centre is a lead with DualAD's 50 m
    radius, and invisible with nuPlan's 40 m (the free road is the lead then)."""
    center_x = 1.461  # rear axle at 0 plus rear_axle_to_center
    scene = straight_road_scenario([AgentSpec("far", center_x + 45.0)])
    obs = first_observation(scene)
    dualad = idm(scene)
    dualad.plan(obs)
    nuplan = idm(scene, IDMPlannerConfig(occupancy_radius=40.0))
    nuplan.plan(obs)
    expected_gap = 45.0 - 4.5 / 2 - scene.ego.params.length / 2
    assert dualad.last_info["idm_lead_gap"] == pytest.approx(expected_gap, abs=1e-6)
    assert nuplan.last_info["idm_lead_gap"] > 200.0


@pytest.mark.parametrize(("y", "blocks"), [(3.5, False), (2.2, False), (2.0, True), (-2.0, True)])
def test_a_box_blocks_only_if_it_overlaps_the_corridor(y, blocks):
    """The corridor is the path +- ego width / 2 (1.1485 m): a 2 m wide car centred 2.2 m aside
    leaves 0.05 m clearance, one centred 2.0 m aside overlaps it by 0.15 m."""
    scene = straight_road_scenario([AgentSpec("side", 20.0, y)], num_lanes=2)
    planner = idm(scene)
    planner.plan(first_observation(scene))
    is_lead = planner.last_info["idm_lead_gap"] < 30.0
    assert is_lead is blocks


def _skewed_car_scene():
    half_diag = math.hypot(4.5, 2.0) / 2
    return straight_road_scenario([AgentSpec("skew", 30.0, 1.1485 + half_diag * 0.9,
                                             heading=math.pi / 4)]), half_diag


def test_a_rotated_box_gap_is_nuplans_polygon_distance():
    """A car at 45 deg beside the lane, one corner in the corridor: nuPlan's gap is the polygon
    distance between the two boxes (occupancy map), here to a corner outside the corridor."""
    import shapely

    from dualad_cli.geometry import box_polygons

    scene, _ = _skewed_car_scene()
    planner = idm(scene)
    planner.plan(first_observation(scene))
    e, a, p = initial_ego_state(scene), scene.agents, scene.ego.params
    cx, cy = e.center(p)
    ego_box = box_polygons(cx, cy, e.heading, p.length, p.width)
    car = box_polygons(a.x[0, 0], a.y[0, 0], a.heading[0, 0], a.length[0], a.width[0])
    assert planner.last_info["idm_lead_gap"] == pytest.approx(shapely.distance(ego_box, car), abs=1e-9)


def test_corridor_gap_option_uses_the_part_inside_the_corridor():
    """``idm:gap=corridor``: the gap is measured to the corner inside the corridor, not to the
    box's rearmost point outside it."""
    scene, half_diag = _skewed_car_scene()
    planner = build_planner("idm:gap=corridor", PlannerContext(scene, MapIndex(scene.map)))
    planner.plan(first_observation(scene))
    gap = planner.last_info["idm_lead_gap"]
    rear_of_box = 30.0 - half_diag  # its rearmost corner, outside the corridor
    front = 1.461 + scene.ego.params.length / 2
    assert gap > rear_of_box - front + 0.5


def test_static_objects_and_oncoming_agents_give_their_projected_lead_speed():
    scene = straight_road_scenario([AgentSpec("cone", 25.0, kind=AgentKind.TRAFFIC_CONE,
                                              length=0.5, width=0.5, speed=0.0),
                                    AgentSpec("oncoming", 15.0, speed=4.0, heading=math.pi)])
    planner = idm(scene)
    planner.plan(first_observation(scene))
    # The nearer lead is the oncoming car: |v| cos(pi) = -4 m/s.
    assert planner.last_info["idm_lead_speed"] == pytest.approx(-4.0)


# ----------------------------------------------------------------------------- trajectory
def test_plan_is_seventeen_rear_axle_states_along_the_lane():
    scene = straight_road_scenario(ego_speed=10.0)
    obs = first_observation(scene)
    traj = idm(scene).plan(obs)
    assert len(traj.t) == CFG.num_samples + 1
    assert traj.t[0] == obs.t and traj.duration == pytest.approx(8.0)
    # The first state is the ego projected onto the path: the log's rear axle on the centreline.
    assert traj.x[0] == pytest.approx(obs.ego.x, abs=1e-9)
    assert np.allclose(traj.y, 0.0) and np.allclose(traj.heading, 0.0)


def test_reference_path_is_the_followed_route():
    scene = connector_road_scenario(None)
    planner = idm(scene)
    path = planner.reference_path()  # ready when built: no plan() needed
    assert path.shape[1] == 3
    # nuPlan's create_path_from_se2 drops the route's last baseline vertex.
    second_last = [l for l in scene.map.lanes if l.id == "out"][0].centerline[-2, 0]
    assert path[0, 0] == pytest.approx(-50.0) and path[-1, 0] == pytest.approx(second_last)
    assert planner.route.lane_ids == ("in", "c", "out")
    keep = build_planner("idm:keep_last_vertex=true", PlannerContext(scene, MapIndex(scene.map)))
    keep.plan(first_observation(scene))
    assert keep.reference_path()[-1, 0] == pytest.approx(400.0)


def test_registered_as_idm():
    scene = straight_road_scenario()
    planner = build_planner("idm", PlannerContext(scene, MapIndex(scene.map)))
    assert isinstance(planner, IDMPlanner) and planner.name == "idm"


def test_options_are_named_by_the_canonical_spec():
    """A planner spec names its variant; defaults are left out, so ``idm:gap=polygon`` is ``idm``."""
    from dualad_cli.errors import DualadError
    from dualad_cli.planners.base import canonical_planner_spec

    scene = straight_road_scenario()
    ctx = PlannerContext(scene, MapIndex(scene.map))
    planner = build_planner("idm:route_search=lenient:extend_route=yes", ctx)
    assert planner.name == "idm:extend_route=true:route_search=lenient"
    assert planner.options.extend_route and planner.options.route_search == "lenient"
    assert canonical_planner_spec("idm:gap=polygon") == "idm"
    for bad, msg in (("idm:nope=1", "unknown option 'nope'"), ("idm:gap=box", "one of polygon"),
                     ("idm:extend_route=maybe", "true or false"), ("log-replay:x=1", "no options")):
        with pytest.raises(DualadError, match=msg):
            build_planner(bad, ctx)


def test_strip_extent_clips_boxes_to_the_corridor_strip():
    """(s, d) corners in ring order; the strip is |d| <= 1."""
    from dualad_cli.planners.idm import strip_extent

    s = np.array([[10.0, 5.0, 5.0, 10.0]] * 4)
    d = np.array([[0.5, 0.5, 2.5, 2.5],       # straddles the left edge: its whole s-range
                  [3.0, 3.0, 2.0, 2.0],       # beside the strip: a miss
                  [np.inf, 0.0, 0.0, np.inf],  # a corner outside a projector band: a miss
                  [2.0, 0.0, -2.0, 0.0]])     # a diamond across the strip
    s_lo, s_hi = strip_extent(s, d, 1.0)
    assert s_lo[0] == 5.0 and s_hi[0] == 10.0
    assert np.isinf(s_lo[1:3]).all() and np.isinf(s_hi[1:3]).all()
    # Diamond: corners (10,2) (5,0) (5,-2) (10,0); inside the strip from s = 5 to 10, its
    # edges cross d = +1 at s = 7.5 and d = -1 at s = 5.
    assert s_lo[3] == pytest.approx(5.0) and s_hi[3] == pytest.approx(10.0)
