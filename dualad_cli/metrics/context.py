"""What every metric reads: the rollout, the map, and the quantities shared between metrics.

``MetricContext.build`` computes once per rollout what several metrics need (ego boxes, the
lane assignment of B.0, the collision events of B.1 that TTC reuses, the progress ratio that
both progress metrics read), so no metric reads state
another metric left behind and each metric is a pure function of the context.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.geometry import box_corners
from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.lanes import LaneAssignment
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import MapData
from dualad_cli.sim.state import Rollout


@dataclass(frozen=True, slots=True)
class MetricResult:
    """One metric's outcome. ``score`` in [0, 1] or None (skipped in the combination);
    ``stats``: raw figures behind the score, snake_case names with units."""

    name: str
    score: float | None
    stats: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class EgoGeometry:
    """Ego quantities per sample, shapes (S, ...). Positions in m, heading rad, speed m/s."""

    t: np.ndarray  # (S,) s
    rear_xy: np.ndarray  # (S, 2) rear axle
    center_xy: np.ndarray  # (S, 2) box centre = rear axle + rear_axle_to_center along heading
    heading: np.ndarray  # (S,)
    speed: np.ndarray  # (S,) |rear-axle velocity|
    corners: np.ndarray  # (S, 4, 2) FL, RL, RR, FR
    length: float
    width: float


@dataclass(frozen=True, slots=True)
class MetricContext:
    """Everything the metrics read for one rollout (see module doc)."""

    rollout: Rollout
    map_index: MapIndex
    cfg: ScoreConfig
    ego: EgoGeometry
    lanes: LaneAssignment
    collisions: "CollisionEvents"  # noqa: F821  (dualad_cli.metrics.collisions)
    progress: "ProgressOutcome"  # noqa: F821  (dualad_cli.metrics.progress)

    @staticmethod
    def build(rollout: Rollout, map_index: MapIndex | None = None,
              cfg: ScoreConfig = ScoreConfig()) -> "MetricContext":
        # Computed once here because two metrics read each (B.1 -> TTC; the progress pair).
        from dualad_cli.metrics.collisions import find_collisions
        from dualad_cli.metrics.progress import compute_progress

        if map_index is None:
            map_index = MapIndex(MapData(lanes=()))
        ego = ego_geometry(rollout)
        lanes = LaneAssignment.compute(map_index, ego.center_xy, ego.corners,
                                       cfg.connector_proximity_m)
        collisions = find_collisions(rollout, ego, lanes.in_lane, cfg)
        progress = compute_progress(map_index, ego.center_xy, rollout.scenario.ego.center_xy, cfg)
        return MetricContext(rollout, map_index, cfg, ego, lanes, collisions, progress)


def ego_geometry(rollout: Rollout) -> EgoGeometry:
    """Ego boxes of a rollout; raises DualadError on an empty or non-monotonic history."""
    e, p = rollout.ego, rollout.params
    if len(e) == 0:
        raise DualadError(f"scenario {rollout.scenario.id}: the rollout has no samples to score")
    if len(e) > 1 and not np.all(np.diff(e.t) > 0):
        raise DualadError(
            f"scenario {rollout.scenario.id}: rollout timestamps are not strictly increasing")
    c, s = np.cos(e.heading), np.sin(e.heading)
    d = p.rear_axle_to_center
    center = np.stack([e.x + d * c, e.y + d * s], -1)
    corners = box_corners(center[:, 0], center[:, 1], e.heading, p.length, p.width)
    return EgoGeometry(
        t=np.asarray(e.t, float),
        rear_xy=np.stack([e.x, e.y], -1),
        center_xy=center,
        heading=np.asarray(e.heading, float),
        speed=np.hypot(e.vx, e.vy),
        corners=corners,
        length=p.length,
        width=p.width,
    )


Metric = Callable[[MetricContext], MetricResult]
