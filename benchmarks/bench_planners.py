"""Speed of the bottom-layer planners: per-call planning time in a 150-step rollout, 50 agents.

Project target: a whole 150-step rollout with ~50 agents under 50 ms including the simulator,
so IDM has ~0.15 ms per call. nuPlan's own IDM planner needs about 27 ms per step (the DualAD
reference's Lattice-IDM more), the figure lattice-idm must beat.

Prints, per planner: the one-off set-up (route plan, projector raster), the median and 95th
percentile of one ``plan`` call over a closed-loop rollout, and the rollout's total time. CPU
time of this process (the machine is shared; CPU time is what one job costs one core).
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from dualad_cli.planners.base import PlannerContext, build_planner, planner_names
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode
from tests.factories import AgentSpec, intersection_scenario, straight_road_scenario

REPEATS = 3
CLOCK = time.process_time


def busy_road(num_agents: int = 50, num_steps: int = 151):
    """A 4-lane road with 50 agents (cars, a pedestrian and a cone in every ten) around the ego."""
    rng = np.random.default_rng(0)
    kinds = [AgentKind.VEHICLE] * 8 + [AgentKind.PEDESTRIAN, AgentKind.TRAFFIC_CONE]
    agents = [AgentSpec(f"a{i}", float(rng.uniform(-40, 300)), float(3.5 * rng.integers(0, 4)),
                        float(rng.uniform(0, 14)), kind=kinds[i % len(kinds)])
              for i in range(num_agents)]
    return straight_road_scenario(agents, num_steps=num_steps, num_lanes=4)


class Timed:
    """Wraps a planner and records the CPU time of every ``plan`` call."""

    def __init__(self, planner):
        self.planner, self.name, self.calls = planner, planner.name, []

    def plan(self, obs, speed_cap=float("inf")):
        t0 = CLOCK()
        out = self.planner.plan(obs, speed_cap)
        self.calls.append(CLOCK() - t0)
        return out

    @property
    def last_info(self):
        return getattr(self.planner, "last_info", None)

    def reference_path(self):
        return self.planner.reference_path()


def bench(name: str, scene, controller: str) -> dict[str, float]:
    mi = MapIndex(scene.map)
    first, per_call, total = [], [], []
    for _ in range(REPEATS):
        timed = Timed(build_planner(name, PlannerContext(scene, mi)))
        t0 = CLOCK()
        rollout(scene, timed, mode=Mode.NON_REACTIVE, controller=controller, map_index=mi)
        total.append(CLOCK() - t0)
        first.append(timed.calls[0])
        per_call.extend(timed.calls[1:])
    return {
        "first call (set-up) ms": 1e3 * statistics.median(first),
        "plan median ms": 1e3 * statistics.median(per_call),
        "plan p95 ms": 1e3 * float(np.percentile(per_call, 95)),
        "planner per rollout ms": 1e3 * (statistics.median(first) + 149 * statistics.median(per_call)),
        "rollout total ms": 1e3 * statistics.median(total),
    }


def main(argv: list[str]) -> None:
    """``python -m benchmarks.bench_planners [planner ...]``; default: every registered planner."""
    names = tuple(argv) or planner_names()
    scenes = {"4-lane road, 50 agents": busy_road(), "junction with lights": intersection_scenario()}
    for scene_name, scene in scenes.items():
        for controller in ("perfect", "lqr"):
            print(f"\n{scene_name}, {controller} tracker")
            for name in names:
                row = bench(name, scene, controller)
                print(f"  {name:12s} " + "  ".join(f"{k} {v:7.3f}" for k, v in row.items()))


if __name__ == "__main__":
    main(sys.argv[1:])
