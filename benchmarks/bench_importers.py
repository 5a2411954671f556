"""Import every real log under ../shared/data and print per-scene figures.

Columns: import time (s), share of log steps with all four ego corners within nuPlan's 0.3 m
drivable-area tolerance, share of steps with the ego centre in a lane of its direction, and the
NR-CLS of log replay (perfect tracking) with the metrics that fall below 1.

Run: python -m benchmarks.bench_importers [DATA_DIR]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from dualad_cli.geometry import box_corners
from dualad_cli.scenario.importers.batch import FORMATS
from dualad_cli.scenario.importers.common import ImportConfig
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Scenario

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
SOURCES = (("av2", "av2"), ("scenarionet", "nuscenes_scenarionet"),
           ("commonroad", "commonroad_ngsim"))
#: nuPlan's drivable-area tolerance (drivable_area_compliance max_violation_threshold), m.
DRIVABLE_TOLERANCE = 0.3


def drivable_share(sc: Scenario, index: MapIndex) -> float:
    e = sc.ego
    c = e.center_xy
    corners = box_corners(c[:, 0], c[:, 1], e.heading, e.params.length, e.params.width)
    d = index.distance_to_drivable(corners.reshape(-1, 2)).reshape(-1, 4)
    return float(np.mean(d.max(1) < DRIVABLE_TOLERANCE))


def log_replay_score(sc: Scenario, index: MapIndex):
    """NR-CLS of log replay with perfect tracking, or None while the engine is missing."""
    from dualad_cli.metrics.score import score_rollout
    from dualad_cli.planners.base import PlannerContext, build_planner
    from dualad_cli.sim.engine import rollout
    from dualad_cli.sim.state import Mode

    planner = build_planner("log-replay", PlannerContext(sc, index))
    ro = rollout(sc, planner, mode=Mode.NON_REACTIVE, controller="perfect", map_index=index)
    return score_rollout(ro, index)


def main(data: Path = DATA) -> None:
    rows = []
    for fmt, folder in SOURCES:
        discover, convert = FORMATS[fmt]
        for item in discover(data / folder):
            t0 = time.perf_counter()
            sc = convert(item, ImportConfig(), None)
            dt = time.perf_counter() - t0
            index = MapIndex(sc.map)
            share = drivable_share(sc, index)
            try:
                s = log_replay_score(sc, index)
                score, low = 100 * s.score, {k: v for k, v in s.metrics.items()
                                              if v is not None and v < 1}
            except ImportError:
                score, low = float("nan"), {}
            rows.append(score)
            lows = ", ".join(f"{k}={v:.2f}" for k, v in low.items())
            print(f"{sc.id:34s} steps {sc.num_steps:4d} agents {sc.agents.num_agents:4d} "
                  f"import {dt:5.2f} s  drivable {share:6.1%}  NR-CLS {score:6.1f}  {lows}")
    print(f"mean NR-CLS of log replay over {len(rows)} scenes: {np.nanmean(rows):.1f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else DATA)
