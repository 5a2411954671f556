"""log-replay returns the expert's logged trajectory from the current step."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.errors import DualadError
from dualad_cli.planners.log_replay import LogReplayPlanner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import AgentsView, EgoState, Mode, Observation
from tests.factories import intersection_scenario, straight_road_scenario


def observation_at(scenario, step: int, t: float | None = None) -> Observation:
    e = scenario.ego
    ego = EgoState(t=float(scenario.timestamps[step]), x=float(e.x[step]) + 0.7,
                   y=float(e.y[step]) - 0.3, heading=float(e.heading[step]), vx=float(e.vx[step]))
    return Observation(step=step, t=float(scenario.timestamps[step]) if t is None else t, ego=ego,
                       agents=AgentsView.from_tracks(scenario.agents, step), history=(),
                       red_connectors=())


def test_returns_the_log_from_the_current_step_whatever_the_ego_did():
    scene = intersection_scenario()
    step = 20
    traj = LogReplayPlanner(scene).plan(observation_at(scene, step))
    n = scene.num_steps - step
    assert np.array_equal(traj.x[:n], scene.ego.x[step:])
    assert np.array_equal(traj.y[:n], scene.ego.y[step:])
    assert np.allclose(traj.heading[:n], scene.ego.heading[step:])
    assert np.allclose(traj.v[:n], np.hypot(scene.ego.vx, scene.ego.vy)[step:])
    assert np.allclose(traj.t[:n], scene.timestamps[step:])


def test_times_follow_the_simulation_clock():
    scene = straight_road_scenario()
    traj = LogReplayPlanner(scene).plan(observation_at(scene, 5, t=100.0))
    assert traj.t[0] == 100.0
    assert np.allclose(np.diff(traj.t), 0.1)


def test_pads_the_end_of_the_log_at_constant_velocity_to_eight_seconds():
    scene = straight_road_scenario(ego_speed=10.0)
    last = scene.num_steps - 1
    traj = LogReplayPlanner(scene).plan(observation_at(scene, last - 10))
    assert traj.duration >= 8.0 - 1e-9
    assert np.all(np.diff(traj.t) <= 0.5 + 1e-12)
    # Beyond the log the last pose moves on at its 10 m/s along +x.
    tail = traj.t > scene.timestamps[last] + 1e-9
    assert tail.any()
    dt = traj.t[tail] - scene.timestamps[last]
    assert np.allclose(traj.x[tail], scene.ego.x[last] + 10.0 * dt)
    assert np.allclose(traj.y[tail], 0.0) and np.allclose(traj.v[tail], 10.0)


def test_a_speed_cap_slows_the_replay_along_the_same_path():
    scene = intersection_scenario()  # 8 m/s along +x
    traj = LogReplayPlanner(scene).plan(observation_at(scene, 0), speed_cap=3.0)
    assert traj.v.max() <= 3.0 + 1e-12
    assert traj.duration >= 8.0 - 1e-9
    assert np.allclose(np.diff(traj.x), 3.0 * 0.1)
    assert np.allclose(traj.y, scene.ego.y[0])


def test_a_zero_cap_holds_the_current_pose():
    scene = straight_road_scenario()
    traj = LogReplayPlanner(scene).plan(observation_at(scene, 10), speed_cap=0.0)
    assert np.allclose(traj.x, scene.ego.x[10]) and np.all(traj.v == 0.0)


def test_replays_the_log_in_closed_loop_with_perfect_tracking():
    scene = intersection_scenario()
    r = rollout(scene, LogReplayPlanner(scene), mode=Mode.NON_REACTIVE, controller="perfect",
                map_index=MapIndex(scene.map))
    s = len(r.ego)
    assert np.allclose(r.ego.x, scene.ego.x[:s], atol=1e-6)
    assert np.allclose(r.ego.y, scene.ego.y[:s], atol=1e-6)


def test_a_step_outside_the_log_is_a_domain_error():
    scene = straight_road_scenario(num_steps=20)
    obs = observation_at(scene, 0)
    bad = Observation(step=25, t=0.0, ego=obs.ego, agents=obs.agents, history=(), red_connectors=())
    with pytest.raises(DualadError, match="outside the log"):
        LogReplayPlanner(scene).plan(bad)
