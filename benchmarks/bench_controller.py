"""LQR two-stage controller speed: CPU time per step and per 150-step rollout, one core.

Target (project): <= ~10 ms of controller time per 150-step rollout (~65 us per step), so that
an IDM rollout (planner ~27 ms) fits in 50 ms in total.

Run: ``OPENBLAS_NUM_THREADS=1 python -m benchmarks.bench_controller``. The (ego, trajectory)
pairs the controller sees are recorded from real rollouts on the ``bench_rollout`` scene (the
``idm`` planner: 17 states over 8 s; ``log-replay``: up to 151 states at 0.1 s; non-reactive and
reactive), then replayed through ``LQRController.step`` alone, so the figures exclude planner
and agents. Each figure is the best of REPEATS process-CPU times, which a loaded machine inflates
far less than wall time; the load average is printed first.
"""

from __future__ import annotations

import os
import time

from dualad_cli.planners.base import PlannerContext, build_planner, planner_names
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.controller import LQRController
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import EgoState, Mode, Trajectory

from benchmarks.bench_rollout import scene

REPEATS = 7


def record(sc, mi: MapIndex, name: str, mode: Mode) -> list[tuple[EgoState, Trajectory, float]]:
    """The controller's inputs, step by step, in one rollout of planner ``name``."""
    ctrl = LQRController(sc.ego.params)
    calls: list[tuple[EgoState, Trajectory, float]] = []
    step = ctrl.step

    def recording_step(ego: EgoState, trajectory: Trajectory, t_next: float) -> EgoState:
        calls.append((ego, trajectory, t_next))
        return step(ego, trajectory, t_next)

    ctrl.step = recording_step
    rollout(sc, build_planner(name, PlannerContext(sc, mi)), mode=mode, controller=ctrl, map_index=mi)
    return calls


def cpu_per_call(fn, calls) -> float:
    """Best-of-REPEATS process CPU seconds for one pass over ``calls``."""
    best = float("inf")
    for _ in range(REPEATS):
        c0 = time.process_time()
        for args in calls:
            fn(*args)
        best = min(best, time.process_time() - c0)
    return best


def main() -> None:
    sc = scene()
    mi = MapIndex(sc.map)
    print("load average (1, 5, 15 min): " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    ctrl = LQRController(sc.ego.params)
    for name in (n for n in ("idm", "log-replay") if n in planner_names()):
        for mode in (Mode.NON_REACTIVE, Mode.REACTIVE):
            calls = record(sc, mi, name, mode)
            sizes = sorted({c[1].t.size for c in calls})
            step = cpu_per_call(ctrl.step, calls)
            tracker = cpu_per_call(ctrl.commands, [c[:2] for c in calls])
            n = len(calls)
            print(f"{name:10s} {mode.value:>2} lqr  {1e6 * step / n:6.1f} us/step "
                  f"(tracker alone {1e6 * tracker / n:5.1f})  "
                  f"{1e3 * step / n * 150:5.2f} ms per 150 steps   "
                  f"trajectory states {sizes[0]}-{sizes[-1]}")


if __name__ == "__main__":
    main()
