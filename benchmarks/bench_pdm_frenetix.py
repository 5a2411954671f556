"""Planning time per step of ``pdm-closed`` and ``frenetix`` against their published anchors.

Anchors (one core): tuplan_garage's README gives PDM-Closed 91 ms and nuPlan's IDM 27 ms per
step; Frenetix's C++ core needs about 8 ms for 800 trajectories. Each of ours must be faster.

Prints, per planner and scene: the median and 95th percentile CPU time of one ``plan`` call over
a closed-loop rollout (the first call, which builds the path and its raster, separately), and for
frenetix the number of samples per call.
"""

from __future__ import annotations

import statistics

import numpy as np

from benchmarks.bench_planners import CLOCK, Timed, busy_road
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode
from tests.factories import intersection_scenario

ANCHORS_MS = {"pdm-closed": 91.0, "frenetix": 8.0, "idm": 27.0}


def bench(name: str, scene) -> dict[str, float]:
    mi = MapIndex(scene.map)
    timed = Timed(build_planner(name, PlannerContext(scene, mi)))
    t0 = CLOCK()
    rollout(scene, timed, mode=Mode.NON_REACTIVE, map_index=mi)
    total = CLOCK() - t0
    calls = timed.calls[1:]
    return {
        "first ms": 1e3 * timed.calls[0],
        "median ms": 1e3 * statistics.median(calls),
        "p95 ms": 1e3 * float(np.percentile(calls, 95)),
        "rollout s": total,
    }


def main() -> None:
    scenes = {"4-lane road, 50 agents": busy_road(), "junction with lights": intersection_scenario()}
    from dualad_cli.planners.frenetix import FrenetixConfig

    c = FrenetixConfig()
    print(f"frenetix samples per call: {c.num_d * c.num_v * c.num_t} "
          f"({c.num_d} offsets x {c.num_v} velocities x {c.num_t} horizons), "
          f"{c.num_steps + 1} time steps")
    print(f"{'planner':<12} {'scene':<24} {'first ms':>9} {'median ms':>10} {'p95 ms':>8} "
          f"{'anchor ms':>10} {'rollout s':>10}")
    for name in ("pdm-closed", "frenetix", "idm"):
        for label, scene in scenes.items():
            r = bench(name, scene)
            verdict = "faster" if r["median ms"] < ANCHORS_MS[name] else "SLOWER"
            print(f"{name:<12} {label:<24} {r['first ms']:9.1f} {r['median ms']:10.2f} "
                  f"{r['p95 ms']:8.2f} {ANCHORS_MS[name]:10.0f} {r['rollout s']:10.2f}  {verdict}")


if __name__ == "__main__":
    main()
