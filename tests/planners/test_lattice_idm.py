"""Lattice-IDM: GameFormer's state-lattice path over the route's lanes with IDM speed (DualAD)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dualad_cli.planners.parts.bezier import cubic_bezier, discrete_curvature
from dualad_cli.planners.lattice_idm import LatticeIDMConfig, LatticeIDMPlanner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import LightStatus, TrafficLights
from dualad_cli.sim.engine import initial_ego_state, rollout
from dualad_cli.sim.state import AgentsView, Mode, Observation
from tests.factories import AgentSpec, straight_road_scenario
from tests.planners.scenes import CONNECTOR_START, Capped, connector_road_scenario, ego_speed, front_gap

CFG = LatticeIDMConfig()
LANE_WIDTH = 3.5


def lattice(scene, cfg: LatticeIDMConfig | None = None) -> LatticeIDMPlanner:
    return LatticeIDMPlanner(scene, MapIndex(scene.map), cfg)


def closed_loop(scene, planner, controller="lqr"):
    return rollout(scene, planner, mode=Mode.NON_REACTIVE, controller=controller,
                   map_index=MapIndex(scene.map))


def first_observation(scene) -> Observation:
    return Observation(step=0, t=float(scene.timestamps[0]), ego=initial_ego_state(scene),
                       agents=AgentsView.from_tracks(scene.agents, 0), history=(),
                       red_connectors=scene.traffic_lights.red_connectors(0),
                       traffic_lights=tuple(zip(scene.traffic_lights.lane_connector_ids,
                                                (int(s) for s in scene.traffic_lights.status[0]))))


def with_light_data(scene):
    """The same scene with traffic-light data present (for an unrelated connector)."""
    lights = TrafficLights(("elsewhere",), np.full((scene.num_steps, 1), int(LightStatus.GREEN), np.int8))
    return dataclasses.replace(scene, traffic_lights=lights)


def test_changes_lane_around_a_stopped_car_when_the_next_lane_is_free():
    scene = straight_road_scenario([AgentSpec("stopped", 40.0)], num_lanes=2)
    r = closed_loop(scene, lattice(scene))
    # The ego passes the car (its rear axle beyond the car's front) in the left lane, unhurt.
    assert r.ego.x[-1] > 40.0 + 2.25 + 10.0
    assert r.ego.y[-1] == pytest.approx(LANE_WIDTH, abs=0.3)
    beside = np.abs(r.ego.x - 40.0) < 6.0
    assert np.all(r.ego.y[beside] > LANE_WIDTH - 1.0)


def test_stays_in_lane_and_stops_when_stay_in_lane_applies():
    """With traffic-light data the lane offset weighs x5: a lane change costs more than the
    obstacle, so the ego stops behind the car like IDM."""
    scene = with_light_data(straight_road_scenario([AgentSpec("stopped", 40.0)], num_lanes=2))
    r = closed_loop(scene, lattice(scene), controller="perfect")
    assert np.abs(r.ego.y).max() < 0.05
    assert front_gap(r).min() > 0.0 and ego_speed(r)[-1] < 0.1


def test_follows_a_slower_lead_in_its_lane():
    """A moving lead is no obstacle for the path and the neighbour lane earns no target-lane
    bonus while the lead is within 5 m of it: the ego follows."""
    scene = straight_road_scenario([AgentSpec("lead", 30.0, speed=5.0)], num_steps=201)
    r = closed_loop(scene, lattice(scene))
    assert np.abs(r.ego.y).max() < 0.05
    assert front_gap(r).min() > 2.0
    assert ego_speed(r)[-1] == pytest.approx(5.0, abs=0.5)


def test_stops_at_a_red_connector():
    scene = connector_road_scenario(LightStatus.RED)
    r = closed_loop(scene, lattice(scene), controller="perfect")
    front = r.ego.x + scene.ego.params.front_length
    assert front.max() < CONNECTOR_START and ego_speed(r)[-1] < 0.05


def test_default_target_velocity_is_the_lane_speed_limit():
    scene = straight_road_scenario(ego_speed=10.0, speed_limit=12.0)
    planner = lattice(scene)
    planner.plan(first_observation(scene))
    assert planner.last_info["idm_target_velocity"] == pytest.approx(12.0)
    r = closed_loop(scene, lattice(scene), controller="perfect")
    assert ego_speed(r).max() <= 12.0 + 1e-6


def test_faithful_target_velocity_ignores_the_limit():
    """DualAD sets 100 m/s: the ego accelerates well past the 12 m/s limit. What bounds it is
    the end of the 120 m path, a standing lead for IDM's free road: the IDM equilibrium
    s0 + v T + v^2 / (2 sqrt(a b)) = 120 m - length/2 gives about 17.6 m/s; DualAD's 30 m/s
    constant and the language model's cap bound it too."""
    faithful = dataclasses.replace(CFG, faithful_target_velocity=True)
    scene = straight_road_scenario(ego_speed=10.0, speed_limit=12.0)
    planner = lattice(scene, faithful)
    planner.plan(first_observation(scene))
    assert planner.last_info["idm_target_velocity"] == pytest.approx(100.0)
    v = ego_speed(closed_loop(scene, lattice(scene, faithful), controller="perfect"))
    idm = CFG.idm
    gap = CFG.max_path_length - scene.ego.params.length / 2
    root = math.sqrt(idm.accel_max * idm.decel_max)
    # v^2 / (2 root) + T v + s0 - gap = 0
    equilibrium = (-idm.headway + math.sqrt(idm.headway ** 2 + 2 * (gap - idm.min_gap) / root)) * root
    assert 15.0 < v.max() <= equilibrium + 0.2
    fast = straight_road_scenario(ego_speed=32.0, speed_limit=12.0)
    assert lattice(fast, faithful).plan(first_observation(fast)).v[1:].max() <= idm.max_speed
    capped = ego_speed(closed_loop(scene, Capped(lattice(scene, faithful), 11.0), "perfect"))
    assert capped.max() <= 11.0 + 1e-6


def test_reference_path_is_the_smoothed_lattice_path():
    scene = straight_road_scenario([AgentSpec("stopped", 30.0)])
    planner = lattice(scene)
    assert planner.reference_path() is None
    planner.plan(first_observation(scene))
    path = planner.reference_path()
    assert path.shape[1] == 3 and len(path) <= CFG.max_points
    step = np.hypot(*np.diff(path[:, :2], axis=0).T)
    assert np.allclose(step, CFG.spline_spacing, atol=0.01)
    # The chosen path swerves left of the stopped car.
    assert path[np.argmin(np.abs(path[:, 0] - 30.0)), 1] > 2.0


def test_bezier_leaves_and_arrives_along_the_poses():
    start, end = np.array([0.0, 0.0, 0.0]), np.array([20.0, 3.5, 0.0])
    pts = cubic_bezier(start, end, 41)
    assert np.allclose(pts[0], start[:2]) and np.allclose(pts[-1], end[:2])
    d0, d1 = pts[1] - pts[0], pts[-1] - pts[-2]
    assert abs(math.atan2(d0[1], d0[0])) < 0.05 and abs(math.atan2(d1[1], d1[0])) < 0.05
    # Symmetric S-curve: the midpoint lies half-way across.
    assert pts[20, 1] == pytest.approx(1.75)


def test_discrete_curvature_of_a_circle_is_one_over_its_radius():
    theta = np.linspace(0.0, 1.0, 101)
    circle = np.column_stack([20.0 * np.cos(theta), 20.0 * np.sin(theta)])
    assert np.allclose(discrete_curvature(circle), 1 / 20.0, rtol=1e-3)


# ---------------------------------------------------------------------------- route following
def _line(x0: float, x1: float, y: float = 0.0) -> np.ndarray:
    xs = np.arange(x0, x1 + 1e-9, 1.0)
    return np.stack([xs, np.full_like(xs, y)], -1)


def _scene(lanes, route, *, num_steps=151, x0=0.0, ego_speed_mps=10.0, lights=None):
    from dualad_cli.scenario.model import MapData, Scenario, Source
    from tests.factories import DT, constant_speed_ego, tracks_from_specs

    return Scenario(
        id="lattice-route", scenario_type="on_intersection",
        timestamps=np.arange(num_steps) * DT,
        ego=constant_speed_ego(num_steps, ego_speed_mps, x0=x0),
        agents=tracks_from_specs([], num_steps),
        map=MapData(lanes=tuple(lanes), drivable_areas=()),
        route_roadblock_ids=tuple(route),
        traffic_lights=lights or TrafficLights.none(num_steps),
        source=Source(dataset="test-factory", license="CC0-1.0"))


def turn_off_scene():
    """Two lanes of roadblock ``A`` (x 0 .. 60): the right one (y = 0) goes on into the route's
    last roadblock ``B`` (130 m), the left one (y = 3.5) into ``C`` (300 m), off the route."""
    from tests.factories import lane_from_centerline as lane

    return _scene([
        lane("a_r", _line(0, 60), "A", successors=("b",)),
        lane("a_l", _line(0, 60, LANE_WIDTH), "A", successors=("c",)),
        lane("b", _line(60, 190), "B", predecessors=("a_r",)),
        lane("c", _line(60, 360, LANE_WIDTH), "C", predecessors=("a_l",)),
    ], ["A", "B"], x0=2.0)


def test_a_lane_that_turns_off_the_route_is_not_the_target_lane():
    """A chain that leaves a route which goes on through a neighbour lane ends where it leaves
    (as in the reference, whose search runs over route lanes only): it is shorter than the
    route's chain and cannot win the target-lane bonus, so the ego keeps its route lane."""
    scene = turn_off_scene()
    r = closed_loop(scene, lattice(scene))
    assert r.ego.x[-1] > 100.0
    assert np.abs(r.ego.y).max() < 0.3


def branch_scene():
    """Lane ``in`` (x -50 .. 0) forks into two overlapping connectors: ``c_go`` straight on to
    ``out`` (the route) and ``c_side`` bending right to ``side``. The logged route lists the
    side connector's roadblock too, *before* the one taken (as an importer that keeps every
    connector roadblock of a junction does)."""
    from tests.factories import lane_from_centerline as lane

    xs = np.arange(0.0, 20.0 + 1e-9, 1.0)
    bend = np.stack([xs, -0.02 * xs ** 2], -1)  # ends at (20, -8), heading atan(-0.8)
    u = np.array([1.0, -0.8]) / math.hypot(1.0, -0.8)
    side = bend[-1] + np.arange(0.0, 200.0 + 1e-9, 1.0)[:, None] * u
    return _scene([
        lane("in", _line(-50, 0), "R0", successors=("c_go", "c_side")),
        lane("c_go", _line(0, 20), "CGO", is_connector=True, predecessors=("in",), successors=("out",)),
        lane("c_side", bend, "CSIDE", is_connector=True, predecessors=("in",), successors=("side",)),
        lane("out", _line(20, 300), "R1", predecessors=("c_go",)),
        lane("side", side, "S", predecessors=("c_side",)),
    ], ["R0", "CSIDE", "CGO", "R1"], x0=-30.0)


def test_a_side_branch_listed_in_the_route_does_not_capture_the_ego():
    """The start roadblock is the first route roadblock under the ego; where the connectors
    overlap that would be the side branch. Roadblocks that cannot reach the route's end are
    not part of the planner's route, so the ego drives straight on into ``out``."""
    scene = branch_scene()
    r = closed_loop(scene, lattice(scene))
    assert r.ego.x[-1] > 60.0
    assert np.abs(r.ego.y).max() < 0.3


def test_a_red_light_on_a_connector_the_ego_is_in_does_not_stop_it():
    """The light turns red while the ego's front is already past the connector's entry (logs
    start so): the ego clears the junction instead of stopping inside it. The same light ahead
    of the ego stops it (``test_stops_at_a_red_connector``)."""
    scene = connector_road_scenario(LightStatus.RED)
    inside = dataclasses.replace(scene, ego=dataclasses.replace(
        scene.ego, x=scene.ego.x + CONNECTOR_START + 1.0 - scene.ego.params.rear_axle_to_center))
    r = closed_loop(inside, lattice(inside), controller="perfect")
    assert ego_speed(r).min() > 9.0
    assert r.ego.x[-1] > CONNECTOR_START + 100.0
