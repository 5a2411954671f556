"""Every registered planner honours the planner contract (planners/base.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.planners.base import PlannerContext, build_planner, planner_names
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import initial_ego_state
from dualad_cli.sim.state import AgentsView, Observation
from tests.factories import AgentSpec, intersection_scenario, straight_road_scenario

#: nuPlan docs/competition.md: at least 8 s; the Planner protocol: at most 0.5 s spacing.
MIN_HORIZON = 8.0
MAX_SPACING = 0.5

SCENES = {
    "straight-with-lead": lambda: straight_road_scenario(
        [AgentSpec("lead", 25.0, speed=6.0), AgentSpec("left", 10.0, 3.5, speed=9.0)]),
    "junction": intersection_scenario,
}


def observation(scene, step: int = 0) -> Observation:
    return Observation(step=step, t=float(scene.timestamps[step]), ego=initial_ego_state(scene),
                       agents=AgentsView.from_tracks(scene.agents, step), history=(),
                       red_connectors=scene.traffic_lights.red_connectors(step))


def fresh(name: str, scene):
    return build_planner(name, PlannerContext(scene, MapIndex(scene.map)))


@pytest.fixture(params=sorted(SCENES))
def scene(request):
    return SCENES[request.param]()


@pytest.mark.parametrize("name", planner_names())
def test_trajectory_is_valid(name, scene):
    obs = observation(scene)
    traj = fresh(name, scene).plan(obs)
    arrays = (traj.t, traj.x, traj.y, traj.heading, traj.v)
    assert len({a.shape for a in arrays}) == 1 and traj.t.ndim == 1 and len(traj.t) >= 2
    assert all(np.all(np.isfinite(a)) for a in arrays)
    assert traj.t[0] == pytest.approx(obs.t)
    assert traj.duration >= MIN_HORIZON - 1e-9
    assert np.all(np.diff(traj.t) > 0) and np.all(np.diff(traj.t) <= MAX_SPACING + 1e-9)
    assert np.all(traj.v >= 0)


@pytest.mark.parametrize("name", planner_names())
def test_deterministic_for_a_fixed_input(name, scene):
    obs = observation(scene)
    a, b = fresh(name, scene).plan(obs), fresh(name, scene).plan(obs)
    for field in ("t", "x", "y", "heading", "v"):
        assert np.array_equal(getattr(a, field), getattr(b, field))


@pytest.mark.parametrize("name", planner_names())
@pytest.mark.parametrize("cap", [0.0, 2.5])
def test_speed_never_exceeds_the_cap(name, cap, scene):
    traj = fresh(name, scene).plan(observation(scene), speed_cap=cap)
    assert traj.v.max() <= cap + 1e-9


@pytest.mark.parametrize("name", planner_names())
def test_reference_path_after_planning(name, scene):
    planner = fresh(name, scene)
    planner.plan(observation(scene))
    path = planner.reference_path()
    assert path is not None and path.ndim == 2 and path.shape[1] == 3 and len(path) >= 2
    assert np.all(np.isfinite(path))


@pytest.mark.parametrize("name", planner_names())
def test_last_info_is_floats(name, scene):
    planner = fresh(name, scene)
    planner.plan(observation(scene), speed_cap=math.inf)
    info = getattr(planner, "last_info", {})
    assert all(isinstance(k, str) and isinstance(v, float) for k, v in info.items())
