"""The scenario score (A.3: product of multipliers x weighted mean) and its aggregation (A.4).

Every metric is a pure function of a ``MetricContext`` registered under nuPlan's name. A metric
whose score is None is skipped in the product and in the weighted mean (its weight leaves the
denominator), as nuPlan's weighted_average_metric_aggregator does.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from typing import Iterable, Mapping

from dualad_cli.metrics.collisions import no_ego_at_fault_collisions
from dualad_cli.metrics.comfort import ego_is_comfortable
from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.context import Metric, MetricContext, MetricResult
from dualad_cli.metrics.direction import driving_direction_compliance
from dualad_cli.metrics.drivable import drivable_area_compliance
from dualad_cli.metrics.progress import ego_is_making_progress, ego_progress_along_expert_route
from dualad_cli.metrics.speed_limit import speed_limit_compliance
from dualad_cli.metrics.ttc import time_to_collision_within_bound
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.state import Rollout

__all__ = [
    "METRIC_NAMES", "MULTIPLIER_NAMES", "WEIGHTED_NAMES", "METRICS", "ScoreConfig",
    "ScenarioScore", "MetricContext", "MetricResult", "score_rollout", "combine", "weights",
    "mean_score", "mean_by_type", "to_percent",
]

#: Multipliers, in nuPlan's aggregator order.
MULTIPLIER_NAMES = (
    "no_ego_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "ego_is_making_progress",
)
#: Weighted metrics (weights from ScoreConfig).
WEIGHTED_NAMES = (
    "ego_progress_along_expert_route",
    "time_to_collision_within_bound",
    "speed_limit_compliance",
    "ego_is_comfortable",
)
METRIC_NAMES = MULTIPLIER_NAMES + WEIGHTED_NAMES

METRICS: dict[str, Metric] = {
    "no_ego_at_fault_collisions": no_ego_at_fault_collisions,
    "drivable_area_compliance": drivable_area_compliance,
    "driving_direction_compliance": driving_direction_compliance,
    "ego_is_making_progress": ego_is_making_progress,
    "ego_progress_along_expert_route": ego_progress_along_expert_route,
    "time_to_collision_within_bound": time_to_collision_within_bound,
    "speed_limit_compliance": speed_limit_compliance,
    "ego_is_comfortable": ego_is_comfortable,
}


@dataclass(frozen=True, slots=True)
class ScenarioScore:
    """One scenario's score in [0, 1], each metric's score (None = not applicable) and the raw
    statistics behind them (snake_case names with units; one results.csv column each)."""

    score: float
    metrics: dict[str, float | None]
    stats: dict[str, float]


def weights(cfg: ScoreConfig) -> dict[str, float]:
    return {
        "ego_progress_along_expert_route": cfg.weight_progress,
        "time_to_collision_within_bound": cfg.weight_ttc,
        "speed_limit_compliance": cfg.weight_speed_limit,
        "ego_is_comfortable": cfg.weight_comfort,
    }


def combine(scores: Mapping[str, float | None], cfg: ScoreConfig = ScoreConfig()) -> float:
    """A.3: prod(multipliers) x sum(w_i s_i) / sum(w_i), None entries skipped; W = 0 when no
    weighted metric has a score."""
    m = 1.0
    for name in MULTIPLIER_NAMES:
        s = scores.get(name)
        if s is not None:
            m *= s
    w = weights(cfg)
    num = sum(w[n] * scores[n] for n in WEIGHTED_NAMES if scores.get(n) is not None)
    den = sum(w[n] for n in WEIGHTED_NAMES if scores.get(n) is not None)
    return m * (num / den if den > 0 else 0.0)


def score_rollout(rollout: Rollout, map_index: MapIndex | None = None,
                  cfg: ScoreConfig = ScoreConfig()) -> ScenarioScore:
    """Score one rollout. ``map_index`` defaults to an index of the scenario's own map."""
    if map_index is None:
        map_index = MapIndex(rollout.scenario.map)
    ctx = MetricContext.build(rollout, map_index, cfg)
    results = {name: METRICS[name](ctx) for name in METRIC_NAMES}
    scores = {name: r.score for name, r in results.items()}
    stats: dict[str, float] = {}
    for r in results.values():
        stats.update(r.stats)
    return ScenarioScore(combine(scores, cfg), scores, stats)


# ----------------------------------------------------------------------------- aggregation
def mean_score(scores: Iterable[float]) -> float:
    """A.4 final score: the plain mean over all scenarios (NaN for none)."""
    vals = list(scores)
    return sum(vals) / len(vals) if vals else math.nan


def mean_by_type(rows: Iterable[tuple[str, float]]) -> dict[str, float]:
    """Per-scenario-type mean score from (scenario_type, score) rows, types sorted by name."""
    acc: dict[str, list[float]] = defaultdict(list)
    for t, s in rows:
        acc[t].append(s)
    return {t: sum(v) / len(v) for t, v in sorted(acc.items())}


def to_percent(score: float) -> float:
    """NR-CLS / R-CLS are reported on the 0-100 scale in tables."""
    return 100.0 * score
