"""Types every metric module shares: a metric's result and the ego's geometry per sample.

Kept apart from ``metrics/context.py`` (which builds the shared quantities from the collision
and progress modules) so those modules can use these types without importing the context.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.geometry import box_corners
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
