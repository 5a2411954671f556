"""The sped-up IDM, Frenetix-style, Lattice-IDM and PDM-Closed planners choose exactly what they chose
before.

``tests/planners/reference/`` keeps the implementations as they were before the speed-up. In a
closed-loop rollout of the shipped planner, every observation is also handed to a fresh reference
planner, and the two trajectories (time, x, y, heading, speed at every state) and diagnostics must
agree. A different chosen sample or lattice candidate moves the trajectory by centimetres at
least; the tolerance of 1e-9 m (rad, m/s) only absorbs floating-point reassociation (sums and
products regrouped by the vectorised code, ~1e-13 relative), so it cannot hide a different choice.

For PDM-Closed the diagnostics include the chosen proposal index, its score and the emergency
brake flag, so a different choice fails even where the trajectories happen to agree.

Scenes: a handful of built-in suite types (seed 0) in the fast suite (three for PDM-Closed, the
slowest planner); under ``-m slow`` every suite type in both modes and every shared real log
(``../shared/data``, skipped when absent); for PDM-Closed, non-reactive, the types where its
choices turn on a lead, a red light, cross traffic or pedestrians (``SLOW_TYPES_PDM``). A
PDM-Closed lockstep runs two PDM-Closed planners for 150 steps (about a CPU-minute): every type
in both modes and the real logs would add about an hour of CPU to every CI run, and the real
logs are driven against tuplan_garage's own rollouts in ``test_originals.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.planners.frenetix import FrenetixPlanner
from dualad_cli.planners.idm import IDMPlanner
from dualad_cli.planners.lattice_idm import LatticeIDMPlanner
from dualad_cli.planners.pdm_closed import PDMClosedPlanner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import REACTIVE_TYPES, SCENARIO_TYPES, generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode, Observation, Trajectory
from tests.importers.conftest import real_inputs
from tests.planners.reference.frenetix_v1 import FrenetixPlanner as ReferenceFrenetix
from tests.planners.reference.idm_v1 import IDMPlanner as ReferenceIDM
from tests.planners.reference.lattice_idm_v1 import LatticeIDMPlanner as ReferenceLatticeIDM
from tests.planners.reference.pdm_closed_v1 import PDMClosedPlanner as ReferencePDMClosed

PLANNERS = {"idm": (IDMPlanner, ReferenceIDM),
            "frenetix": (FrenetixPlanner, ReferenceFrenetix),
            "lattice-idm": (LatticeIDMPlanner, ReferenceLatticeIDM),
            "pdm-closed": (PDMClosedPlanner, ReferencePDMClosed)}
#: m, rad, m/s: far below any change of choice (see the module docstring).
TOL = 1e-9
FAST_TYPES = ("starting_left_turn", "starting_straight_traffic_light_intersection_traversal",
              "near_multiple_vehicles", "changing_lane", "pedestrian_behind_parked_vehicle",
              "blocked_lane", "high_lateral_acceleration")
#: PDM-Closed's fast set: a turn, a red light, traffic on several lanes.
FAST_TYPES_PDM = ("starting_left_turn", "starting_straight_traffic_light_intersection_traversal",
                  "near_multiple_vehicles")
FAST_CASES = [(planner, t) for planner in PLANNERS
              for t in (FAST_TYPES_PDM if planner == "pdm-closed" else FAST_TYPES)]


class Lockstep:
    """Plans with the shipped planner and checks the reference's plan of the same observation."""

    def __init__(self, new, ref):
        self.new, self.ref, self.name, self.steps = new, ref, new.name, 0

    @property
    def last_info(self):
        return self.new.last_info

    def reference_path(self):
        return self.new.reference_path()

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        got = self.new.plan(obs, speed_cap)
        want = self.ref.plan(obs, speed_cap)
        where = f"step {obs.step}"
        assert got.t.shape == want.t.shape, where
        for field in ("t", "x", "y", "heading", "v"):
            np.testing.assert_allclose(getattr(got, field), getattr(want, field), rtol=0, atol=TOL,
                                       err_msg=f"{where}: {field}")
        assert self.new.last_info.keys() == self.ref.last_info.keys(), where
        for key, value in self.ref.last_info.items():
            assert self.new.last_info[key] == pytest.approx(value, rel=1e-9, abs=TOL), f"{where}: {key}"
        self.steps += 1
        return got


def run_lockstep(scenario, planner: str, mode: Mode) -> int:
    mi = MapIndex(scenario.map)
    new_cls, ref_cls = PLANNERS[planner]
    lock = Lockstep(new_cls(scenario, mi), ref_cls(scenario, mi))
    rollout(scenario, lock, mode=mode, map_index=mi)
    return lock.steps


@pytest.mark.parametrize(("planner", "scenario_type"), FAST_CASES)
def test_same_choices_as_the_reference_on_suite_scenes(planner, scenario_type):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    assert run_lockstep(sc, planner, Mode.NON_REACTIVE) == sc.num_steps - 1


#: PDM-Closed's slow set (non-reactive): leads, red lights, cross traffic, pedestrians, and
#: every type whose danger survives the reactive rule.
SLOW_TYPES_PDM = ("stopping_with_lead", "lead_vehicle_hard_braking", "red_light_runner",
                  "unprotected_left_turn_oncoming", *REACTIVE_TYPES)
#: The slow suite cases (see the module docstring).
SLOW_SUITE_CASES = ([(t, planner, mode) for t in SCENARIO_TYPES for planner in PLANNERS
                     if planner != "pdm-closed" for mode in (Mode.NON_REACTIVE, Mode.REACTIVE)]
                    + [(t, "pdm-closed", Mode.NON_REACTIVE) for t in SLOW_TYPES_PDM])
#: Real-log lockstep planners: PDM-Closed's real logs are compared with tuplan_garage's rollouts.
REAL_LOG_PLANNERS = [p for p in PLANNERS if p != "pdm-closed"]


@pytest.mark.slow
@pytest.mark.parametrize(("scenario_type", "planner", "mode"), SLOW_SUITE_CASES)
def test_same_choices_as_the_reference_on_every_suite_type(planner, scenario_type, mode):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    assert run_lockstep(sc, planner, mode) == sc.num_steps - 1


REAL = real_inputs()


@pytest.mark.slow
@pytest.mark.skipif(not REAL, reason="shared real data (../shared/data) not found")
@pytest.mark.parametrize("planner", REAL_LOG_PLANNERS)
@pytest.mark.parametrize("fmt,path", REAL, ids=[p.name for _, p in REAL])
def test_same_choices_as_the_reference_on_real_logs(planner, fmt, path):
    from dualad_cli.scenario.importers.batch import FORMATS
    from dualad_cli.scenario.importers.common import ImportConfig

    sc = FORMATS[fmt][1](path, ImportConfig(), None)
    assert run_lockstep(sc, planner, Mode.NON_REACTIVE) == sc.num_steps - 1
