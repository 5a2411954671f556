"""driving_direction_compliance (B.3): how far the ego drives backwards along its lane in 1 s.

Per sample the progress of the ego centre along the baseline of the first object of its route
entry; progress is 0 on a new lane (nuPlan resets there) or off-lane. The worst sum over a
1 s window decides: < 2 m is compliant (1), < 6 m half (0.5), else 0.
"""

from __future__ import annotations

import numpy as np

from dualad_cli.metrics.context import MetricContext, MetricResult
from dualad_cli.metrics.locate import locate_on_line

NAME = "driving_direction_compliance"


def window_samples(t: np.ndarray, horizon_s: float) -> int:
    """nuPlan's n_h = int(horizon / mean dt) with time in integer microseconds (so 0.1 s
    gives exactly 10 and jittery logs slightly above 0.1 s give 9)."""
    if t.size < 2:
        return 0
    t_us = np.round(np.asarray(t) * 1e6).astype(np.int64)
    return int(horizon_s * 1e6 / np.mean(np.diff(t_us)))


def lane_progress(ctx: MetricContext) -> np.ndarray:
    """Per-sample progress p_i (S,) in m along the first object of the centre's route entry."""
    center = ctx.lanes.center
    s_count = len(center)
    first = np.array([e[0] if e else -1 for e in center])
    arc = np.zeros(s_count)
    for lane in np.unique(first[first >= 0]):  # one batched projection per lane
        rows = np.flatnonzero(first == lane)
        arc[rows] = locate_on_line(ctx.map_index.baselines[lane].xy, ctx.ego.center_xy[rows])
    p = np.zeros(s_count)
    prev_id = first[0]
    s_prev: float | None = None
    for i in range(s_count):
        if first[i] < 0:
            continue
        if first[i] == prev_id:
            s_i = arc[i]
            if s_prev is not None and s_i != 0.0:
                p[i] = s_i - s_prev
            s_prev = s_i
        else:
            s_prev, prev_id = None, first[i]
    return p


def driving_direction_compliance(ctx: MetricContext) -> MetricResult:
    cfg = ctx.cfg
    p = lane_progress(ctx)
    n_h = window_samples(ctx.ego.t, cfg.direction_horizon_s)
    c = np.concatenate([[0.0], np.cumsum(p)])
    i = np.arange(p.size)
    window = c[i + 1] - c[np.maximum(0, i - n_h)]  # sum of p_j, j in [i - n_h, i]
    worst = abs(float(min(window.min(), 0.0)))
    if worst < cfg.direction_compliance_m:
        score = 1.0
    elif worst < cfg.direction_violation_m:
        score = 0.5
    else:
        score = 0.0
    return MetricResult(NAME, score, {"max_backward_m": worst})
