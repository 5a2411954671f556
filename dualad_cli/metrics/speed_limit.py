"""speed_limit_compliance (B.6): time-integrated overspeed relative to 2.23 m/s x duration."""

from __future__ import annotations

import numpy as np

from dualad_cli.metrics.context import MetricContext, MetricResult
from dualad_cli.metrics.lanes import LaneGraph

NAME = "speed_limit_compliance"


def speed_limits(ctx: MetricContext) -> np.ndarray:
    """Limit per sample (S,) in m/s; NaN where no penalty applies.

    Lane: its limit. Connectors: the max over the incoming and outgoing lanes of all of them.
    Off-lane, or any limit in the list missing (None/0), means no penalty (nuPlan).
    """
    mi = ctx.map_index
    graph = LaneGraph.of(mi) if any(mi.is_connector) else None
    lim = np.full(len(ctx.lanes.center), np.nan)
    cache: dict[tuple[int, ...], float] = {}
    for i, e in enumerate(ctx.lanes.center):
        if not e:
            continue
        if e not in cache:
            if not mi.is_connector[e[0]]:
                vals = [mi.speed_limits[e[0]]]
            else:
                near = set().union(*(graph.incoming[c] | graph.outgoing[c] for c in e))
                vals = [mi.speed_limits[j] for j in sorted(near)]
            ok = vals and all(np.isfinite(v) and v > 0 for v in vals)
            cache[e] = float(max(vals)) if ok else np.nan
        lim[i] = cache[e]
    return lim


def speed_limit_compliance(ctx: MetricContext) -> MetricResult:
    cfg, t = ctx.cfg, ctx.ego.t
    lim = speed_limits(ctx)
    over = np.where(np.isfinite(lim), np.maximum(0.0, ctx.ego.speed - np.nan_to_num(lim)), 0.0)
    stats = {"max_overspeed_mps": float(over.max()), "n_overspeed_samples": float((over > 0).sum())}
    duration = float(t[-1] - t[0])
    if not (over > 0).any() or duration <= 0:
        return MetricResult(NAME, 1.0, stats)
    loss = over.sum() * float(np.mean(np.diff(t))) / (max(cfg.max_overspeed_mps, 1e-3) * duration)
    return MetricResult(NAME, float(max(0.0, 1.0 - loss)), stats)
