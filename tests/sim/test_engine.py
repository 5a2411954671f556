"""The closed-loop loop (nuPlan spec C.1): timing, samples, observations, log replay."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dualad_cli.errors import DualadError
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, LightStatus, TrafficLights
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode
from tests.factories import AgentSpec, straight_road_scenario
from tests.sim.scenes import ConstantVelocity, LoggedEgo


def curved_log_scenario(num_steps: int = 101):
    """A log whose ego accelerates through a gentle left curve (so replay is non-trivial)."""
    base = straight_road_scenario(num_steps=num_steps)
    t = base.timestamps
    v = 8.0 + 0.5 * t
    heading = 0.02 * t ** 2
    step = np.concatenate([[0.0], v[:-1] * np.diff(t)])
    x = np.cumsum(step * np.cos(np.concatenate([[0.0], heading[:-1]])))
    y = np.cumsum(step * np.sin(np.concatenate([[0.0], heading[:-1]])))
    ego = replace(base.ego, x=x, y=y, heading=heading, vx=v, ax=np.full(num_steps, 0.5))
    return replace(base, ego=ego)


def test_a_log_of_n_steps_gives_n_minus_1_samples_and_n_minus_1_planner_calls():
    sc = straight_road_scenario(num_steps=151)
    planner = ConstantVelocity(10.0)
    r = rollout(sc, planner, mode=Mode.NON_REACTIVE)
    assert len(r.ego) == 150 and r.agents.num_steps == 150
    assert len(planner.calls) == 150 and [o.step for o in planner.calls] == list(range(150))
    np.testing.assert_array_equal(r.ego.t, sc.timestamps[:150])
    assert len(r.red_connectors) == 150 and r.mode is Mode.NON_REACTIVE


def test_steps_use_the_logs_own_jittered_timestamps():
    sc = straight_road_scenario(num_steps=61)
    jitter = np.where(np.arange(61) % 2 == 1, 0.01, 0.0)
    sc = replace(sc, timestamps=sc.timestamps + jitter)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.NON_REACTIVE, controller="perfect")
    np.testing.assert_allclose(r.ego.t, sc.timestamps[:60])
    # Perfect tracking of a 10 m/s plan: the distance covered follows the real time steps.
    np.testing.assert_allclose(r.ego.x, 10.0 * sc.timestamps[:60], atol=1e-9)


def test_initial_state_is_the_logged_one_with_zero_steering_and_yaw_terms():
    sc = curved_log_scenario()
    r = rollout(sc, LoggedEgo(sc), mode=Mode.NON_REACTIVE)
    e = sc.ego
    assert (r.ego.x[0], r.ego.y[0], r.ego.heading[0], r.ego.vx[0], r.ego.ax[0]) == (
        e.x[0], e.y[0], e.heading[0], e.vx[0], e.ax[0])
    assert (r.ego.steering[0], r.ego.yaw_rate[0], r.ego.yaw_accel[0]) == (0.0, 0.0, 0.0)


def test_log_replay_with_perfect_tracking_reproduces_the_log_exactly():
    sc = curved_log_scenario()
    r = rollout(sc, LoggedEgo(sc), mode=Mode.NON_REACTIVE, controller="perfect")
    s = len(r.ego)
    np.testing.assert_allclose(r.ego.x, sc.ego.x[:s], atol=1e-9)
    np.testing.assert_allclose(r.ego.y, sc.ego.y[:s], atol=1e-9)
    np.testing.assert_allclose(r.ego.heading, sc.ego.heading[:s], atol=1e-12)
    np.testing.assert_allclose(r.ego.vx, sc.ego.vx[:s], atol=1e-12)


def test_registered_log_replay_planner_with_perfect_tracking_reproduces_the_log():
    sc = curved_log_scenario()
    planner = build_planner("log-replay", PlannerContext(sc, MapIndex(sc.map)))
    r = rollout(sc, planner, mode=Mode.NON_REACTIVE, controller="perfect")
    np.testing.assert_allclose(r.ego.x, sc.ego.x[:-1], atol=1e-9)
    np.testing.assert_allclose(r.ego.y, sc.ego.y[:-1], atol=1e-9)


def test_log_replay_with_the_lqr_stays_close_to_the_log():
    sc = curved_log_scenario()
    r = rollout(sc, LoggedEgo(sc), mode=Mode.NON_REACTIVE, controller="lqr")
    dx, dy, h = r.ego.x - sc.ego.x[:-1], r.ego.y - sc.ego.y[:-1], sc.ego.heading[:-1]
    along = dx * np.cos(h) + dy * np.sin(h)
    across = -dx * np.sin(h) + dy * np.cos(h)
    assert np.abs(across).max() < 0.15
    # The log accelerates at 0.5 m/s^2; the tracker aims at the speed 1 s ahead and the
    # actuator lags 0.2 s, so the ego trails the log slightly.
    assert np.abs(along).max() < 0.5


def test_history_holds_up_to_21_earlier_states_oldest_first():
    sc = straight_road_scenario(num_steps=41)
    planner = ConstantVelocity(10.0)
    rollout(sc, planner, mode=Mode.NON_REACTIVE)
    assert planner.calls[0].history == ()
    assert [h.t for h in planner.calls[5].history] == pytest.approx(list(sc.timestamps[:5]))
    late = planner.calls[30]
    assert len(late.history) == 21
    assert late.history[0].t == pytest.approx(sc.timestamps[9])
    assert late.history[-1].t == pytest.approx(sc.timestamps[29]) and late.ego.t == pytest.approx(sc.timestamps[30])


def test_observation_carries_the_logged_agents_and_the_lights_of_the_step():
    sc = straight_road_scenario([AgentSpec("car", 30.0, speed=5.0),
                                 AgentSpec("late", 60.0, valid_steps=(10, 41))], num_steps=41)
    status = np.full((41, 1), int(LightStatus.GREEN), np.int8)
    status[20:] = int(LightStatus.RED)
    sc = replace(sc, traffic_lights=TrafficLights(("c1",), status))
    planner = ConstantVelocity(10.0)
    r = rollout(sc, planner, mode=Mode.NON_REACTIVE)
    o = planner.calls[12]
    assert o.agents.ids == ("car", "late")
    assert o.agents.x[0] == pytest.approx(30.0 + 5.0 * 1.2)
    assert planner.calls[5].agents.ids == ("car",)
    assert planner.calls[19].red_connectors == () and planner.calls[20].red_connectors == ("c1",)
    assert planner.calls[20].traffic_lights == (("c1", int(LightStatus.RED)),)
    assert r.red_connectors[25] == ("c1",)


def test_planner_info_becomes_per_step_arrays():
    sc = curved_log_scenario(num_steps=31)
    r = rollout(sc, LoggedEgo(sc), mode=Mode.NON_REACTIVE)
    np.testing.assert_array_equal(r.planner_info["step_seen"], np.arange(30))
    np.testing.assert_allclose(r.planner_info["ego_speed"], r.ego.vx)


def test_non_reactive_agents_are_the_log_for_every_class():
    specs = [AgentSpec("car", 30.0, speed=5.0), AgentSpec("bike", 10.0, 3.5, 4.0, kind=AgentKind.BICYCLE),
             AgentSpec("ped", 20.0, -3.0, kind=AgentKind.PEDESTRIAN)]
    sc = straight_road_scenario(specs, num_steps=51)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.NON_REACTIVE)
    np.testing.assert_array_equal(r.agents.x, sc.agents.x[:50])
    np.testing.assert_array_equal(r.agents.valid, sc.agents.valid[:50])


def test_a_one_step_log_is_a_domain_error():
    sc = straight_road_scenario(num_steps=1)
    with pytest.raises(DualadError, match="at least 2 log steps"):
        rollout(sc, ConstantVelocity(), mode=Mode.NON_REACTIVE)
