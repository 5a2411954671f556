"""What every metric reads: the rollout, the map, and the quantities shared between metrics.

``MetricContext.build`` computes once per rollout what several metrics need (ego boxes, the
lane assignment of B.0, the collision events of B.1 that TTC reuses, the progress ratio that
both progress metrics read), so no metric reads state
another metric left behind and each metric is a pure function of the context.

The types the metric modules share (``MetricResult``, ``EgoGeometry``) live in
``metrics/base.py``, so the modules that compute the shared quantities (collisions, progress)
import them from there and this module imports those modules plainly, with no cycle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from dualad_cli.metrics.collisions import CollisionEvents, find_collisions
from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.lanes import LaneAssignment
from dualad_cli.metrics.progress import ProgressOutcome, compute_progress
from dualad_cli.metrics.base import EgoGeometry, MetricResult, ego_geometry
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import MapData
from dualad_cli.sim.state import Rollout


@dataclass(frozen=True, slots=True)
class MetricContext:
    """Everything the metrics read for one rollout (see module doc)."""

    rollout: Rollout
    map_index: MapIndex
    cfg: ScoreConfig
    ego: EgoGeometry
    lanes: LaneAssignment
    collisions: CollisionEvents
    progress: ProgressOutcome

    @staticmethod
    def build(rollout: Rollout, map_index: MapIndex | None = None,
              cfg: ScoreConfig = ScoreConfig()) -> "MetricContext":
        # Computed once here because two metrics read each (B.1 -> TTC; the progress pair).
        if map_index is None:
            map_index = MapIndex(MapData(lanes=()))
        ego = ego_geometry(rollout)
        lanes = LaneAssignment.compute(map_index, ego.center_xy, ego.corners,
                                       cfg.connector_proximity_m)
        collisions = find_collisions(rollout, ego, lanes.in_lane, cfg)
        progress = compute_progress(map_index, ego.center_xy, rollout.scenario.ego.center_xy, cfg)
        return MetricContext(rollout, map_index, cfg, ego, lanes, collisions, progress)


Metric = Callable[[MetricContext], MetricResult]

__all__ = ["EgoGeometry", "Metric", "MetricContext", "MetricResult", "ego_geometry"]
