"""ego_progress_along_expert_route (B.4, weight 5) and ego_is_making_progress (multiplier).

The expert's log route (centre positions, all N states) becomes a chain of roadblocks with the
baseline of the first lane the expert used in each. Ego (S samples) and expert are walked along
the chain with the same rules; the score is the ratio of their progress with a 2 m floor.
Containment and projections are computed for every (node, pose) pair up front; the walk itself
is a cheap loop over poses because it is stateful (nuPlan).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely

from dualad_cli.geometry import Polyline
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.base import MetricResult
from dualad_cli.metrics.lanes import LaneGraph, route_entries, simplify_route
from dualad_cli.metrics.locate import locate_on_line

if TYPE_CHECKING:  # the context is built from this module: a type-only import
    from dualad_cli.metrics.context import MetricContext

NAME = "ego_progress_along_expert_route"
MAKING_PROGRESS = "ego_is_making_progress"


@dataclass(frozen=True, slots=True)
class RouteChain:
    """Roadblock polygons and baselines of the expert route, in order."""

    polygons: tuple[shapely.Geometry, ...]
    baselines: tuple[Polyline, ...]


@dataclass(frozen=True, slots=True)
class ProgressOutcome:
    """Progress ratio in [0, 1] and its statistics; shared by the two progress metrics."""

    ratio: float
    stats: dict[str, float]


def expert_chain(mi: MapIndex, expert_xy: np.ndarray, cfg: ScoreConfig) -> RouteChain:
    """The roadblock chain of the expert's centre positions (N, 2)."""
    route = simplify_route(route_entries(mi, LaneGraph.of(mi), expert_xy,
                                         proximity_m=cfg.connector_proximity_m))
    polys, bases, prev = [], [], None
    for e in route:
        rb = mi.lanes[e[0]].roadblock_id
        if rb != prev:
            prev = rb
            polys.append(mi.roadblock_polygons[rb])
            bases.append(mi.baselines[e[0]])
    return RouteChain(tuple(polys), tuple(bases))


def _proj(line: Polyline, xy: np.ndarray) -> np.ndarray:
    """Arc length of the closest baseline point (shapely's project, as nuPlan, bit for bit),
    (M,) m."""
    return locate_on_line(line.xy, xy)


def walk_progress(chain: RouteChain, xy: np.ndarray) -> np.ndarray:
    """Per-pose progress (M,) in m of poses (M, 2) along the chain (nuPlan's walker)."""
    m, n = xy.shape[0], len(chain.polygons)
    pts = shapely.points(xy)
    # Prepared roadblocks (in place, kept by the map index): the same exact predicate, without
    # a walk over every vertex of the polygon for every pose.
    shapely.prepare(list(chain.polygons))
    inside = np.array([shapely.contains(p, pts) for p in chain.polygons]).reshape(n, m)
    proj = np.array([_proj(b, xy) for b in chain.baselines]).reshape(n, m)
    prog = np.zeros(m)
    cur, s_prev = 0, float(proj[0, 0])
    for i in range(1, m):
        if inside[cur, i]:
            prog[i] = proj[cur, i] - s_prev
            s_prev = float(proj[cur, i])
            continue
        skipped, prev = 0.0, cur
        for c in range(cur + 1, n):
            if inside[c, i]:
                b_cur, b_new = chain.baselines[cur], chain.baselines[c]
                prog[i] = ((b_cur.length - s_prev)
                           + (proj[c, i] - _proj(b_new, b_cur.xy[-1])[0]) + skipped)
                cur, s_prev = c, float(proj[c, i])
                break
            if c == n - 1:
                break  # outside every remaining roadblock: no progress, walker stays
            b_skip = chain.baselines[c]
            skipped += float(_proj(b_skip, chain.baselines[c + 1].xy[0])[0]
                             - _proj(b_skip, chain.baselines[prev].xy[-1])[0])
            prev = c
    return prog


#: The expert's chain and progress by map: a memo of a pure function of the (immutable) map, the
#: expert's positions and the connector proximity, held weakly by the map (it lives exactly as
#: long as the map: a worker keeps a scenario's MapIndex for its jobs, which share the expert),
#: at most ``EXPERT_MEMO_SIZE`` routes per map.
_EXPERT: "weakref.WeakKeyDictionary[MapIndex, dict[tuple, tuple[RouteChain, float]]]" = (
    weakref.WeakKeyDictionary())
EXPERT_MEMO_SIZE = 4


def expert_progress(mi: MapIndex, expert_xy: np.ndarray, cfg: ScoreConfig) -> tuple[RouteChain, float]:
    """The expert's roadblock chain and its total progress (m) along it (``walk_progress``),
    remembered per map for the next rollouts of the scenario."""
    xy = np.ascontiguousarray(expert_xy, dtype=float)
    key = (xy.shape, xy.tobytes(), float(cfg.connector_proximity_m))
    memo = _EXPERT.setdefault(mi, {})
    hit = memo.get(key)
    if hit is None:
        chain = expert_chain(mi, expert_xy, cfg)
        expert = float(walk_progress(chain, expert_xy).sum()) if chain.polygons else 0.0
        if len(memo) >= EXPERT_MEMO_SIZE:
            del memo[next(iter(memo))]
        hit = memo[key] = (chain, expert)
    return hit


def compute_progress(mi: MapIndex, ego_xy: np.ndarray, expert_xy: np.ndarray,
                     cfg: ScoreConfig) -> ProgressOutcome:
    """Ego centres (S, 2) against expert centres (N, 2). An empty expert route: ratio 1."""
    tau = cfg.progress_floor_m
    chain, expert = expert_progress(mi, expert_xy, cfg)
    if not chain.polygons:
        return ProgressOutcome(1.0, {"progress_ratio": 1.0, "ego_progress_m": 0.0,
                                     "expert_progress_m": 0.0})
    ego = float(walk_progress(chain, ego_xy).sum())
    ratio = 0.0 if ego < -tau else min(1.0, max(ego, tau) / max(expert, tau))
    return ProgressOutcome(ratio, {"progress_ratio": ratio, "ego_progress_m": ego,
                                   "expert_progress_m": expert})


def ego_progress_along_expert_route(ctx: MetricContext) -> MetricResult:
    return MetricResult(NAME, ctx.progress.ratio, dict(ctx.progress.stats))


def ego_is_making_progress(ctx: MetricContext) -> MetricResult:
    ok = ctx.progress.ratio >= ctx.cfg.min_progress_ratio
    return MetricResult(MAKING_PROGRESS, 1.0 if ok else 0.0, {})
