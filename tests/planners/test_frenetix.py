"""The Frenet sampling planner: lane keeping, obstacles, feasibility, the speed cap."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.frenet_sampling import quartic_velocity_keeping, quintic
from dualad_cli.planners.frenetix import FrenetixConfig, FrenetixPlanner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import initial_ego_state, rollout
from dualad_cli.sim.state import AgentsView, Mode, Observation
from tests.factories import AgentSpec, straight_road_scenario
from tests.planners.scenes import Capped, ego_speed, front_gap

CFG = FrenetixConfig()


def first_observation(scenario) -> Observation:
    return Observation(step=0, t=float(scenario.timestamps[0]), ego=initial_ego_state(scenario),
                       agents=AgentsView.from_tracks(scenario.agents, 0), history=(),
                       red_connectors=())


def closed_loop(scenario, cap: float | None = None):
    mi = MapIndex(scenario.map)
    planner = FrenetixPlanner(scenario, mi)
    r = rollout(scenario, planner if cap is None else Capped(planner, cap), mode=Mode.NON_REACTIVE,
                map_index=mi)
    return r, score_rollout(r, mi)


# ----------------------------------------------------------------------------- polynomials
def test_quartic_reaches_the_end_velocity_with_zero_acceleration():
    t = np.linspace(0.0, 4.0, 41)
    s, ds, dds = quartic_velocity_keeping(5.0, 10.0, 1.0, np.array([0.0, 15.0]), np.array([2.0, 3.0]), t)
    assert s[:, 0] == pytest.approx([5.0, 5.0]) and ds[:, 0] == pytest.approx([10.0, 10.0])
    assert dds[:, 0] == pytest.approx([1.0, 1.0])
    assert ds[0, 20] == pytest.approx(0.0, abs=1e-9) and ds[1, 30] == pytest.approx(15.0)
    assert dds[0, 20:] == pytest.approx(0.0, abs=1e-9)
    # Past the horizon the sample moves on at its end velocity.
    assert np.diff(s[1, 30:]) == pytest.approx(15.0 * 0.1)


def test_quintic_meets_its_boundary_conditions():
    u = np.linspace(0.0, 3.0, 301)
    d = quintic(1.0, 0.5, -0.2, np.array([-2.0]), np.array([3.0]), u)[0]
    d1, d2 = np.gradient(d, u), np.gradient(np.gradient(d, u), u)
    assert d[0] == pytest.approx(1.0) and d[-1] == pytest.approx(-2.0)
    assert d1[0] == pytest.approx(0.5, abs=2e-2) and d1[-1] == pytest.approx(0.0, abs=2e-2)
    assert d2[-1] == pytest.approx(0.0, abs=5e-2)


# ----------------------------------------------------------------------------- behaviour
def test_keeps_the_lane_at_the_speed_limit_on_a_free_road():
    scene = straight_road_scenario(num_steps=101, speed_limit=15.0)
    r, score = closed_loop(scene)
    assert np.abs(r.ego.y).max() < 0.05
    assert ego_speed(r)[-1] == pytest.approx(15.0, abs=0.3)
    assert ego_speed(r).max() <= 15.0 + 0.3
    assert score.score == pytest.approx(1.0)


def test_stops_for_a_stopped_car_when_it_cannot_pass():
    scene = straight_road_scenario([AgentSpec("stopped", 50.0)], num_lanes=1)
    r, score = closed_loop(scene)
    assert front_gap(r).min() > 0.0
    assert ego_speed(r)[-1] < 0.3
    assert score.metrics["no_ego_at_fault_collisions"] == 1.0


def test_swerves_around_a_stopped_car_when_the_next_lane_is_free():
    scene = straight_road_scenario([AgentSpec("stopped", 50.0)], num_lanes=2, num_steps=101)
    r, score = closed_loop(scene)
    assert r.ego.x[-1] > 60.0  # past the car
    assert r.ego.y.max() > 1.5  # in the next lane while passing
    assert score.metrics["no_ego_at_fault_collisions"] == 1.0
    assert score.metrics["drivable_area_compliance"] == 1.0


@pytest.mark.parametrize("agents, lanes", [
    ([], 1),
    ([AgentSpec("stopped", 30.0)], 1),
    ([AgentSpec("slow", 20.0, speed=3.0), AgentSpec("left", 5.0, 3.5, speed=12.0)], 2),
])
def test_never_plans_an_infeasible_acceleration(agents, lanes):
    """Over the sampled 3 s the planned acceleration stays within the sampling limits (nuPlan's
    comfort bounds -4.05 .. 2.40 m/s^2); only the emergency stop may brake harder, at the
    vehicle's physical limit (11.5 m/s^2), never beyond."""
    scene = straight_road_scenario(agents, num_lanes=lanes, num_steps=61)
    mi = MapIndex(scene.map)
    planner = FrenetixPlanner(scene, mi)
    normal, emergency = [], []

    class Spy:
        name = "spy"

        def plan(self, obs, speed_cap=np.inf):
            traj = planner.plan(obs, speed_cap)
            a = np.diff(traj.v[:CFG.num_steps + 1]) / CFG.dt
            (emergency if planner.last_info["frenetix_emergency"] else normal).append(a)
            return traj

        def reference_path(self):
            return planner.reference_path()

    rollout(scene, Spy(), mode=Mode.NON_REACTIVE, map_index=mi)
    a = np.concatenate(normal)
    assert a.min() >= CFG.a_min - 1e-6 and a.max() <= CFG.a_max + 1e-6
    if emergency:
        a = np.concatenate(emergency)
        assert a.min() >= -CFG.physical_a_max - 1e-6 and a.max() <= 1e-9


def test_honours_the_speed_cap_in_closed_loop():
    scene = straight_road_scenario(num_steps=81, ego_speed=4.0)
    r, _ = closed_loop(scene, cap=6.0)
    assert ego_speed(r).max() <= 6.0 + 0.1
    assert ego_speed(r)[-1] == pytest.approx(6.0, abs=0.3)


def test_reference_path_is_the_route_path():
    scene = straight_road_scenario(num_lanes=2)
    planner = FrenetixPlanner(scene, MapIndex(scene.map))
    planner.plan(first_observation(scene))
    path = planner.reference_path()
    assert np.allclose(path[:, 1], 0.0) and np.allclose(path[:, 2], 0.0)  # lane 0's centreline
    assert path[0, 0] <= 0.0 and path[-1, 0] >= 100.0


def test_output_covers_8_s_and_extends_at_the_end_speed():
    scene = straight_road_scenario(num_lanes=1)
    planner = FrenetixPlanner(scene, MapIndex(scene.map))
    traj = planner.plan(first_observation(scene), speed_cap=12.0)
    assert traj.duration == pytest.approx(8.0)
    tail = slice(CFG.num_steps, None)
    assert np.allclose(traj.v[tail], traj.v[CFG.num_steps])
    assert np.allclose(np.diff(traj.x[tail]), traj.v[CFG.num_steps] * CFG.dt)
    assert traj.v.max() <= 12.0


def test_stops_at_a_red_light():
    from tests.planners.scenes import CONNECTOR_START, connector_road_scenario

    r, _ = closed_loop(connector_road_scenario())
    front = r.ego.x + r.params.front_length
    assert front.max() <= CONNECTOR_START + 0.5
    assert ego_speed(r)[-1] < 0.5
