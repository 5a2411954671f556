"""Every registered planner drives every scenario type of the built-in suite and every real log.

The contract (planners/base.py) is checked at every step of a full closed-loop rollout: the plan
covers at least 8 s at <= 0.5 s spacing from the current time, and holds no NaN. Marked slow:
five planners x (30 suite types + 15 real logs) full rollouts take a few minutes on one core.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from dualad_cli.planners.base import PlannerContext, build_planner, planner_names
from dualad_cli.scenario.importers.batch import FORMATS
from dualad_cli.scenario.importers.common import ImportConfig
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import SCENARIO_TYPES, generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode, Observation, Trajectory
from tests.importers.conftest import real_inputs

pytestmark = pytest.mark.slow

#: nuPlan docs/competition.md: at least 8 s; the Planner protocol: at most 0.5 s spacing.
MIN_HORIZON = 8.0
MAX_SPACING = 0.5

SCENES = [("suite", t) for t in SCENARIO_TYPES] + [(fmt, str(p)) for fmt, p in real_inputs()]
SCENE_IDS = [f"{kind}:{name.rsplit('/', 1)[-1]}" for kind, name in SCENES]


@cache
def scene(kind: str, name: str):
    if kind == "suite":
        sc = generate_scenario(name, seed=0, index=0)
    else:
        from pathlib import Path

        sc = FORMATS[kind][1](Path(name), ImportConfig(), None)
    return sc, MapIndex(sc.map)


class ContractChecker:
    """Wraps a planner and checks every trajectory it returns against the contract."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.steps = 0

    @property
    def last_info(self):
        return getattr(self.inner, "last_info", {})

    def reference_path(self):
        return self.inner.reference_path()

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        traj = self.inner.plan(obs, speed_cap)
        where = f"{self.name} at step {obs.step}"
        arrays = np.stack([traj.t, traj.x, traj.y, traj.heading, traj.v])
        assert np.isfinite(arrays).all(), f"{where}: non-finite trajectory"
        assert len(traj.t) >= 2 and np.all(np.diff(traj.t) > 0), f"{where}: time not increasing"
        assert traj.t[0] <= obs.t + 1e-6, f"{where}: plan starts after the current time"
        assert traj.t[-1] - obs.t >= MIN_HORIZON - 1e-6, f"{where}: horizon {traj.t[-1] - obs.t:.2f} s"
        assert np.diff(traj.t).max() <= MAX_SPACING + 1e-9, f"{where}: spacing above 0.5 s"
        assert np.all(traj.v >= -1e-9), f"{where}: negative speed"
        self.steps += 1
        return traj


@pytest.mark.parametrize("name", planner_names())
@pytest.mark.parametrize(("kind", "scene_name"), SCENES, ids=SCENE_IDS)
def test_planner_drives_the_whole_scene_within_its_contract(name, kind, scene_name):
    sc, index = scene(kind, scene_name)
    checker = ContractChecker(build_planner(name, PlannerContext(sc, index)))
    ro = rollout(sc, checker, mode=Mode.NON_REACTIVE, controller="lqr", map_index=index)
    assert checker.steps == sc.num_steps - 1 == len(ro.ego)
    assert np.isfinite(np.stack([ro.ego.x, ro.ego.y, ro.ego.heading, ro.ego.vx])).all()
