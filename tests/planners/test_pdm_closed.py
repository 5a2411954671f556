"""PDM-Closed behaves as tuplan_garage's (spec D): proposals, scorer, emergency brake."""

from __future__ import annotations


import numpy as np
import pytest

from dualad_cli.geometry import box_corners
from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.pdm_closed import PDMClosedPlanner, PDMConfig, dijkstra_chain
from dualad_cli.planners.parts.pdm_scorer import (
    Forecast,
    PDMScorer,
    ProposalStates,
    boxes_intersect,
    segment_intersects_box,
)
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, VehicleParams
from dualad_cli.sim.engine import initial_ego_state, rollout
from dualad_cli.sim.state import AgentsView, Mode, Observation
from tests.factories import AgentSpec, straight_road_scenario
from tests.planners.scenes import CONNECTOR_START, connector_road_scenario, ego_speed, front_gap

CFG = PDMConfig()
PARAMS = VehicleParams()


def first_observation(scenario) -> Observation:
    return Observation(step=0, t=float(scenario.timestamps[0]), ego=initial_ego_state(scenario),
                       agents=AgentsView.from_tracks(scenario.agents, 0), history=(),
                       red_connectors=scenario.traffic_lights.red_connectors(0))


def closed_loop(scenario):
    mi = MapIndex(scenario.map)
    r = rollout(scenario, PDMClosedPlanner(scenario, mi), mode=Mode.NON_REACTIVE, map_index=mi)
    return r, score_rollout(r, mi)


# ----------------------------------------------------------------------------- closed loop
def test_stops_behind_a_stopped_car_without_collision():
    scene = straight_road_scenario([AgentSpec("stopped", 60.0)], num_lanes=1)
    r, score = closed_loop(scene)
    gap = front_gap(r)
    assert gap.min() > 0.0  # never touches it
    assert gap[-1] < 3.0 and ego_speed(r)[-1] < 0.2  # and comes to rest close behind
    assert score.metrics["no_ego_at_fault_collisions"] == 1.0


def test_takes_the_offset_path_around_a_car_parked_partly_in_the_lane():
    """The car reaches 1.15 m into the ego lane: centreline proposals must stop behind it, the
    +1 m proposals clear it by 0.45 m and make full progress, so the scorer prefers them."""
    parked = AgentSpec("parked", 40.0, -1.6, length=4.5, width=2.0)
    scene = straight_road_scenario([parked], num_lanes=2)
    planner = PDMClosedPlanner(scene, MapIndex(scene.map))
    planner.plan(first_observation(scene))
    best = int(planner.last_info["pdm_best_proposal"])
    n_speeds = len(CFG.speed_limit_fractions)
    assert best // n_speeds == 2  # path 2 = centreline shifted +1 m (left)
    r, score = closed_loop(scene)
    assert r.ego.x[-1] > 60.0  # passed the car
    assert score.metrics["no_ego_at_fault_collisions"] == 1.0


def test_honours_the_speed_cap_in_closed_loop():
    from tests.planners.scenes import Capped

    scene = straight_road_scenario(ego_speed=4.0, num_lanes=1)
    mi = MapIndex(scene.map)
    r = rollout(scene, Capped(PDMClosedPlanner(scene, mi), 5.0), mode=Mode.NON_REACTIVE, map_index=mi)
    assert ego_speed(r).max() <= 5.0 + 0.1


def test_stops_at_a_red_light():
    scene = connector_road_scenario()
    r, _ = closed_loop(scene)
    front = r.ego.x + PARAMS.front_length
    assert front.max() <= CONNECTOR_START + 0.5
    assert ego_speed(r)[-1] < 0.5


# ----------------------------------------------------------------------------- emergency brake
@pytest.mark.parametrize("speed, brakes", [(4.0, True), (8.0, False)])
def test_emergency_brake_when_collision_within_2s_at_low_speed(speed, brakes):
    """D.5: fires when the best proposal hits something within 2 s and ego <= 5 m/s."""
    front = PARAMS.front_length
    # A stopped car 1.5 m ahead of the front bumper on a one-lane road: every proposal hits it.
    scene = straight_road_scenario([AgentSpec("stopped", front + 1.5 + 2.25)], num_lanes=1,
                                   ego_speed=speed)
    planner = PDMClosedPlanner(scene, MapIndex(scene.map))
    traj = planner.plan(first_observation(scene))
    assert planner.last_info["pdm_emergency_brake"] == float(brakes)
    if brakes:
        assert np.all(traj.v == 0.0) and np.allclose(traj.y, 0.0)
        # c = 1.1 (v + clip(-10 v, -4.05, 2.40)) m/s along the heading.
        c = CFG.brake_speed_factor * (speed + max(-CFG.brake_gain_moving * speed, CFG.brake_min_accel))
        assert traj.x[-1] == pytest.approx(c * 8.0)


# ----------------------------------------------------------------------------- proposals
def test_fifteen_proposals_lateral_major_with_fractional_speeds():
    planner = PDMClosedPlanner(straight_road_scenario(), MapIndex(straight_road_scenario().map))
    assert CFG.num_proposals == 15
    assert list(planner._path_of) == [0] * 5 + [1] * 5 + [2] * 5
    assert list(planner._fraction[:5]) == [0.2, 0.4, 0.6, 0.8, 1.0]


def test_dijkstra_prefers_the_cheaper_lane_chain():
    """Two chains to the goal roadblock: via a 20 m connector or a 60 m detour."""
    from dualad_cli.scenario.model import MapData
    from tests.factories import lane_from_centerline

    def line(x0, x1, y=0.0):
        xs = np.linspace(x0, x1, 21)
        return np.stack([xs, np.full_like(xs, y)], -1)

    detour = np.stack([np.linspace(50, 70, 21), 20 * np.sin(np.linspace(0, np.pi, 21))], -1)
    lanes = (
        lane_from_centerline("a", line(0, 50), "rb_a", successors=("short", "long")),
        lane_from_centerline("long", detour, "rb_c", is_connector=True, successors=("b",)),
        lane_from_centerline("short", line(50, 70), "rb_c", is_connector=True, successors=("b",)),
        lane_from_centerline("b", line(70, 120), "rb_b"),
    )
    mi = MapIndex(MapData(lanes=lanes))
    chain = dijkstra_chain(mi, 0, ("rb_a", "rb_c", "rb_b"), CFG.dijkstra_window)
    assert [mi.lane_ids[i] for i in chain] == ["a", "short", "b"]


# ----------------------------------------------------------------------------- scorer
def _straight_states(ys, v=10.0, steps=41, dt=0.1):
    t = np.arange(steps) * dt
    ys = np.asarray(ys, float)
    x = np.broadcast_to(v * t, (len(ys), steps)).copy()
    return ProposalStates(x=x, y=np.repeat(ys[:, None], steps, 1), heading=np.zeros_like(x),
                          v=np.full_like(x, v), ax=np.zeros_like(x), dt=dt)


def _standing(x, y, kind=AgentKind.VEHICLE, steps=50):
    corners = box_corners(np.full((steps, 1), x), np.full((steps, 1), y), 0.0, 4.5, 2.0)
    return Forecast(corners=corners, center=np.tile([[x, y]], (steps, 1, 1)), heading=np.zeros(1),
                    speed=np.zeros(1), is_agent=np.array([kind in (AgentKind.VEHICLE,)]))


@pytest.fixture(scope="module")
def scorer():
    scene = straight_road_scenario(num_lanes=2)
    mi = MapIndex(scene.map)
    return PDMScorer(mi, set(range(len(mi.lanes))), PARAMS)


@pytest.mark.parametrize("kind, multiplier", [(AgentKind.VEHICLE, 0.0), (AgentKind.TRAFFIC_CONE, 0.5)])
def test_hitting_a_stopped_vehicle_zeroes_and_an_object_halves_the_proposal(scorer, kind, multiplier):
    states = _straight_states([0.0, 3.5])  # lane 0 drives into it, lane 1 passes it
    result = scorer.score(states, _standing(30.0, 0.0, kind), lambda pts: pts[:, 0])
    assert result.collision.tolist() == [multiplier, 1.0]
    assert result.best == 1
    # First contact: front bumper 10 t + 1.461 + 2.588 reaches the car's rear 27.75 m at t ~ 2.37 s.
    assert result.collision_step[0] == pytest.approx(24)


def test_progress_is_relative_to_the_best_proposal(scorer):
    states = _straight_states([0.0, 0.0])
    slow = ProposalStates(x=states.x * np.array([[1.0], [0.5]]), y=states.y, heading=states.heading,
                          v=states.v * np.array([[1.0], [0.5]]), ax=states.ax, dt=states.dt)
    result = scorer.score(slow, Forecast(np.zeros((50, 0, 4, 2)), np.zeros((50, 0, 2)), np.zeros(0),
                                         np.zeros(0), np.zeros(0, bool)), lambda pts: pts[:, 0])
    assert result.progress.tolist() == pytest.approx([1.0, 0.5])
    assert result.score[0] == pytest.approx(1.0)
    assert result.score[1] == pytest.approx((5 * 0.5 + 5 + 2) / 12)


def test_leaving_the_road_zeroes_the_drivable_multiplier(scorer):
    states = _straight_states([0.0, -2.0])  # -2 m: the right corners leave the road (edge -1.75)
    empty = Forecast(np.zeros((50, 0, 4, 2)), np.zeros((50, 0, 2)), np.zeros(0), np.zeros(0),
                     np.zeros(0, bool))
    result = scorer.score(states, empty, lambda pts: pts[:, 0])
    assert result.drivable.tolist() == [1.0, 0.0]


def test_a_car_ahead_within_0_9_s_fails_ttc(scorer):
    """A car standing 8 m ahead of the front bumper is met by the 0.9 s projection of the
    first state (10 m/s x 0.9 s = 9 m): TTC 0; the proposal in the next lane never meets it."""
    states = _straight_states([0.0, 3.5])
    result = scorer.score(states, _standing(PARAMS.rear_axle_to_center + 2.588 + 8.0 + 2.25, 0.0),
                          lambda pts: pts[:, 0])
    assert result.ttc.tolist() == [0.0, 1.0]


def test_separating_axis_matches_shapely():
    import shapely

    rng = np.random.default_rng(0)
    a = box_corners(rng.uniform(-3, 3, 500), rng.uniform(-3, 3, 500), rng.uniform(-3, 3, 500), 4.0, 2.0)
    b = box_corners(rng.uniform(-3, 3, 500), rng.uniform(-3, 3, 500), rng.uniform(-3, 3, 500), 3.0, 1.0)
    expected = shapely.intersects(shapely.polygons(a), shapely.polygons(b))
    assert np.array_equal(boxes_intersect(a, b), expected)
    seg = shapely.linestrings(np.stack([a[:, 0], a[:, 3]], 1))
    assert np.array_equal(segment_intersects_box(a[:, 0], a[:, 3], b),
                          shapely.intersects(seg, shapely.polygons(b)))


def test_the_lead_gap_is_shapelys_polygon_distance_between_boxes():
    """tuplan measures the gap as ``ego_polygon.distance(object_polygon)``: 0 where boxes meet."""
    import shapely

    from dualad_cli.planners.pdm_closed import quad_distances

    rng = np.random.default_rng(3)
    a = box_corners(rng.uniform(-5, 5, 6), rng.uniform(-5, 5, 6), rng.uniform(-3, 3, 6), 4.8, 1.9)
    b = box_corners(rng.uniform(-8, 8, 9), rng.uniform(-8, 8, 9), rng.uniform(-3, 3, 9),
                    rng.uniform(0.5, 12, 9), rng.uniform(0.5, 3, 9))
    want = shapely.distance(shapely.polygons(a)[:, None], shapely.polygons(b)[None])
    got = quad_distances(a, b)
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert (got == 0).any() and (got > 0).any()


def test_offset_paths_keep_the_centrelines_heading_as_tuplans_parallel_path():
    from dualad_cli.geometry import Polyline
    from dualad_cli.planners.pdm_closed import parallel_path

    t = np.linspace(0, np.pi / 2, 12)
    center = Polyline.from_xy(np.column_stack([10 * np.cos(t), 10 * np.sin(t)]))
    left = parallel_path(center, 1.0)
    np.testing.assert_array_equal(left.heading, center.heading)
    moved = left.xy - center.xy
    np.testing.assert_allclose(np.hypot(*moved.T), 1.0)
    np.testing.assert_allclose(moved[:, 0] * np.cos(center.heading) + moved[:, 1] * np.sin(center.heading),
                               0.0, atol=1e-12)
