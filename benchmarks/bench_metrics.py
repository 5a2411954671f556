"""Speed of the nuPlan score: one 150-step rollout with 50 agents on a 4-lane road.

Prints the time to score the rollout (median of repeats, one core) and the split between the
shared context (lane assignment, collisions) and each metric. Target: under 50 ms in total.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from dualad_cli.metrics.collisions import find_collisions
from dualad_cli.metrics.context import MetricContext
from dualad_cli.metrics.lanes import LaneAssignment
from dualad_cli.metrics.progress import compute_progress
from dualad_cli.metrics.score import METRIC_NAMES, METRICS, ScoreConfig, score_rollout
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind
from dualad_cli.sim.state import EgoHistory, Mode, Rollout
from tests.factories import AgentSpec, straight_road_scenario

REPEATS = 20


def bench_rollout(num_agents: int = 50, num_steps: int = 151) -> Rollout:
    rng = np.random.default_rng(0)
    kinds = [AgentKind.VEHICLE] * 8 + [AgentKind.PEDESTRIAN, AgentKind.TRAFFIC_CONE]
    agents = [AgentSpec(f"a{i}", float(rng.uniform(-40, 300)), float(3.5 * rng.integers(0, 4)),
                        float(rng.uniform(0, 14)), kind=kinds[i % len(kinds)])
              for i in range(num_agents)]
    sc = straight_road_scenario(agents, num_steps=num_steps, num_lanes=4)
    s = num_steps - 1
    e = sc.ego
    t = sc.timestamps[:s]
    y = 0.2 * np.sin(t)  # a gentle weave so lane assignment and comfort do real work
    z = np.zeros(s)
    ego = EgoHistory(t, e.x[:s], y, np.gradient(y, t) / 10.0, e.vx[:s], z, z, z, z, z, z)
    return Rollout(sc, "bench", Mode.NON_REACTIVE, ego, sc.agents.sliced(slice(0, s)),
                   ((),) * s, {})


def timed(fn, repeats: int = REPEATS, clock=time.process_time) -> float:
    """Median time of one call in ms. CPU time of this process by default: the machine is
    shared, and CPU time is what one job costs one core."""
    out = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return statistics.median(out) * 1e3


def main() -> None:
    r = bench_rollout()
    mi = MapIndex(r.scenario.map)
    _ = mi.drivable_area, mi.intersection_area, mi.roadblock_polygons  # built once per job
    cfg = ScoreConfig()
    score_rollout(r, mi)  # warm-up
    total = timed(lambda: score_rollout(r, mi, cfg))
    wall = timed(lambda: score_rollout(r, mi, cfg), clock=time.perf_counter)
    print(f"score_rollout: {total:.1f} ms CPU ({wall:.1f} ms wall) for {len(r.ego)} samples x "
          f"{r.agents.num_agents} agents (target < 50 ms)")
    ctx = MetricContext.build(r, mi, cfg)
    e = ctx.ego
    print(f"  context total                      {timed(lambda: MetricContext.build(r, mi, cfg)):.2f} ms")
    print(f"    lane assignment (B.0)            "
          f"{timed(lambda: LaneAssignment.compute(mi, e.center_xy, e.corners)):.2f} ms")
    print(f"    collisions (B.1)                 "
          f"{timed(lambda: find_collisions(r, e, ctx.lanes.in_lane, cfg)):.2f} ms")
    print(f"    progress along the route (B.4)   "
          f"{timed(lambda: compute_progress(mi, e.center_xy, r.scenario.ego.center_xy, cfg)):.2f} ms")
    for name in METRIC_NAMES:
        print(f"  {name:34s} {timed(lambda: METRICS[name](ctx)):.2f} ms")


if __name__ == "__main__":
    main()
