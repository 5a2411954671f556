"""The logged future is read by log replay and never simulated or scored."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.future import split_future
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import EgoTrack
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import AgentsView, EgoState, Mode, Observation
from tests.factories import straight_road_scenario


def _without_future(sc):
    return dataclasses.replace(sc, future=None)


def _run(sc, planner, mode, controller="lqr"):
    mi = MapIndex(sc.map)
    return rollout(sc, build_planner(planner, PlannerContext(sc, mi)), mode=mode,
                   controller=controller, map_index=mi)


@pytest.mark.parametrize("mode", [Mode.NON_REACTIVE, Mode.REACTIVE])
def test_a_rollout_and_its_score_do_not_depend_on_the_future(mode):
    sc = generate_scenario("short_gap_cut_in", 0, 16)
    assert sc.future is not None
    with_f, without = _run(sc, "idm", mode), _run(_without_future(sc), "idm", mode)
    assert np.array_equal(with_f.ego.x, without.ego.x) and np.array_equal(with_f.agents.x, without.agents.x)
    a, b = score_rollout(with_f), score_rollout(dataclasses.replace(with_f, scenario=_without_future(sc)))
    assert a.score == b.score and a.metrics == b.metrics


def test_scoring_never_reads_the_future_even_when_it_is_absurd():
    sc = generate_scenario("jaywalker", 0, 15)
    ro = _run(sc, "log-replay", Mode.NON_REACTIVE, "perfect")
    f = sc.future
    wild = dataclasses.replace(f, ego=dataclasses.replace(f.ego, x=f.ego.x + 500.0, vx=f.ego.vx * 9),
                               agents=dataclasses.replace(f.agents, x=np.full_like(f.agents.x, sc.ego.x[-1])))
    a = score_rollout(ro)
    b = score_rollout(dataclasses.replace(ro, scenario=dataclasses.replace(sc, future=wild)))
    assert a.score == b.score and a.metrics == b.metrics


def _braking_future_scene():
    """10 m/s along +x for 15 s, then a logged stop within 4 s (the future)."""
    full = straight_road_scenario(num_steps=231, ego_speed=10.0)
    t = np.arange(231) * 0.1
    tau = np.clip(t - 15.0, 0.0, 4.0)
    v = np.where(t <= 15.0, 10.0, 10.0 - 2.5 * tau)
    x = np.where(t <= 15.0, 10.0 * t, 150.0 + 10.0 * tau - 1.25 * tau ** 2)
    e = full.ego
    ego = EgoTrack(x=x, y=e.y, heading=e.heading, vx=v, vy=e.vy,
                   ax=np.where((t > 15.0) & (t < 19.0), -2.5, 0.0), ay=e.ay, params=e.params)
    return split_future(dataclasses.replace(full, ego=ego), 151, 8.0)


def test_log_replay_plans_along_the_future_instead_of_padding():
    sc = _braking_future_scene()
    planner = build_planner("log-replay", PlannerContext(sc, MapIndex(sc.map)))
    ro = rollout(sc, planner, mode=Mode.NON_REACTIVE, controller="perfect")
    assert ro.ego.vx[-1] == pytest.approx(10.0)  # the window itself is unchanged
    last = sc.num_steps - 2
    obs = Observation(step=last, t=float(sc.timestamps[last]), ego=EgoState(
        t=float(sc.timestamps[last]), x=float(sc.ego.x[last]), y=0.0, heading=0.0, vx=10.0),
        agents=AgentsView.from_tracks(sc.agents, last), history=(), red_connectors=())
    traj = planner.plan(obs)
    n = sc.num_steps - last
    assert np.allclose(traj.x[n:n + sc.future.num_steps], sc.future.ego.x)
    assert traj.v[n + 40] == pytest.approx(0.0)  # stopped, as logged (padding would say 10 m/s)
    padded = build_planner("log-replay", PlannerContext(_without_future(sc), MapIndex(sc.map))).plan(obs)
    assert padded.v[n + 40] == pytest.approx(10.0)
