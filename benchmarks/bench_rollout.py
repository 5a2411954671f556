"""Rollout speed: ms per 150-step rollout on a ~50-agent scene, one core.

Target (project): < 50 ms per rollout for IDM-class planners in total, i.e. engine + LQR
controller < ~15 ms and reactive agents < ~15 ms per 150 steps.

Run: ``OPENBLAS_NUM_THREADS=1 python -m benchmarks.bench_rollout`` (multithreaded BLAS slows the
controller's small matrices). Prints ms per rollout for a trivial constant-velocity planner
(non-reactive and reactive, LQR and perfect tracking), the split into planner, controller, agents
(``advance``) and engine (the rest: agent set-up, views, the loop), and, when registered, the
``idm`` and ``log-replay`` planners. Each figure is the best of REPEATS wall times; ``cpu`` is the
process CPU time of that rollout, which a loaded machine inflates far less than wall time. The
load average is printed first so that figures from different runs can be compared.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind
from dualad_cli.sim import agents as agents_mod
from dualad_cli.sim import controller as controller_mod
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import EgoState, Mode, Trajectory
from tests.factories import AgentSpec, straight_road_scenario

REPEATS = 7


class ConstantVelocity:
    name = "constant-velocity"

    def plan(self, obs, speed_cap: float = math.inf) -> Trajectory:
        e = obs.ego
        dt = np.arange(17) * 0.5
        d = 10.0 * dt
        return Trajectory(obs.t + dt, e.x + d * math.cos(e.heading), e.y + d * math.sin(e.heading),
                          np.full(17, e.heading), np.full(17, 10.0))

    def reference_path(self):
        return None


def scene():
    """Three lanes, 34 vehicles in traffic, 10 pedestrians, 6 cones: 50 agents, 151 steps (the
    ego deletes the vehicles beyond 100 m at the first step: about 11 stay reactive)."""
    specs = [AgentSpec(f"car{i}", -30.0 + 11.0 * i, 3.5 * (i % 3), 6.0 + (i % 4), kind=AgentKind.VEHICLE)
             for i in range(34)]
    specs += [AgentSpec(f"ped{i}", 10.0 + 15.0 * i, -4.0, 1.2, heading=math.pi / 2,
                        kind=AgentKind.PEDESTRIAN, length=0.6, width=0.6) for i in range(10)]
    specs += [AgentSpec(f"cone{i}", 60.0 + 20.0 * i, 8.6, kind=AgentKind.TRAFFIC_CONE,
                        length=0.5, width=0.5) for i in range(6)]
    return straight_road_scenario(specs, num_steps=151, num_lanes=3)


class Timed:
    """Wraps a callable and accumulates its wall time."""

    def __init__(self, fn):
        self.fn, self.total = fn, 0.0

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.total += time.perf_counter() - t0


def measure(sc, planner_factory, mode, controller="lqr", map_index=None) -> dict[str, float]:
    """Best-of-REPEATS ms per rollout, with the time in planner, controller and agents."""
    best = None
    for _ in range(REPEATS):
        planner = planner_factory()
        plan = Timed(planner.plan)
        planner.plan = plan
        ctrl = controller_mod.build_controller(controller, sc.ego.params)
        step = Timed(ctrl.step)
        ctrl.step = step
        adv = Timed(agents_mod.ReactiveAgents.advance)
        agents_mod.ReactiveAgents.advance = lambda self, *a, _f=adv: _f(self, *a)
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            rollout(sc, planner, mode=mode, controller=ctrl, map_index=map_index)
            total, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            agents_mod.ReactiveAgents.advance = adv.fn
        row = {"total": total, "cpu": cpu, "planner": plan.total, "controller": step.total,
               "agents": adv.total}
        if best is None or row["total"] < best["total"]:
            best = row
    return {k: 1e3 * v for k, v in best.items()}


def report(label: str, row: dict[str, float]) -> None:
    rest = row["total"] - row["planner"] - row["controller"] - row["agents"]
    print(f"{label:34s} {row['total']:7.1f} ms/rollout (cpu {row['cpu']:6.1f})  "
          f"{1e3 / row['total']:6.1f} rollouts/s   "
          f"planner {row['planner']:6.1f}  controller {row['controller']:6.1f}  "
          f"agents {row['agents']:6.1f}  engine {rest:5.1f}")


def agents_alone(sc, mi, repeats: int = 3 * REPEATS) -> dict[str, float]:
    """CPU ms of the reactive agents alone over one rollout (set-up + every ``advance``), fed
    the ego states of a constant-velocity rollout; best of ``repeats``; and of the set-up alone.
    Also the same with every agent x obstacle pair tested (leader_prefilter=False), which
    chooses the same leaders: the difference is what the corridor prefilter saves."""
    ref = rollout(sc, ConstantVelocity(), mode=Mode.REACTIVE, map_index=mi)
    e = ref.ego
    egos = [EgoState(t=float(e.t[i]), x=float(e.x[i]), y=float(e.y[i]), heading=float(e.heading[i]),
                     vx=float(e.vx[i]), vy=float(e.vy[i])) for i in range(len(e.x) - 1)]
    dts = np.diff(sc.timestamps)
    out = {}
    for label, cfg in (("agents", None), ("agents_full_check", agents_mod.IDMAgentsConfig(leader_prefilter=False))):
        best = best_setup = math.inf
        for _ in range(repeats):
            c0 = time.process_time()
            model = agents_mod.ReactiveAgents(sc, mi, sc.num_steps - 1, cfg)
            c1 = time.process_time()
            for i, ego in enumerate(egos):
                model.advance(i, ego, float(dts[i]))
            best = min(best, time.process_time() - c0)
            best_setup = min(best_setup, c1 - c0)
        out[label] = 1e3 * best
        out[label + "_setup"] = 1e3 * best_setup
    out["steps"] = len(egos)
    return out


def main() -> None:
    sc = scene()
    mi = MapIndex(sc.map)
    print("load average (1, 5, 15 min): " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    print(f"scene: {sc.agents.num_agents} agents, {sc.num_steps} log steps -> {sc.num_steps - 1} samples")
    for mode in (Mode.NON_REACTIVE, Mode.REACTIVE):
        for ctrl in ("lqr", "perfect"):
            report(f"constant-velocity {mode.value:>2} {ctrl}", measure(sc, ConstantVelocity, mode, ctrl, mi))
    try:
        from dualad_cli.planners.base import PlannerContext, build_planner, planner_names

        names = [n for n in ("idm", "log-replay") if n in planner_names()]
    except Exception as exc:  # the planners package may be mid-way; the core figures stand
        print(f"(registered planners unavailable: {exc})")
        names = []
    for name in names:
        for mode in (Mode.NON_REACTIVE, Mode.REACTIVE):
            row = measure(sc, lambda: build_planner(name, PlannerContext(sc, mi)), mode, "lqr", mi)
            report(f"{name} {mode.value:>2} lqr", row)
    a = agents_alone(sc, mi)
    n = a["steps"]
    print(f"{'reactive agents alone (cpu)':34s} {a['agents']:7.1f} ms/rollout  "
          f"(set-up {a['agents_setup']:5.1f} ms, steps {1e3 * (a['agents'] - a['agents_setup']) / n:5.1f} us/step)"
          f"   every pair tested {a['agents_full_check']:6.1f} ms")
    print("load average (1, 5, 15 min): " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))


if __name__ == "__main__":
    main()
