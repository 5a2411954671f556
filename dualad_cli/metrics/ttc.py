"""time_to_collision_within_bound (B.5): constant-velocity time to collision per sample.

For every sample the ego and the kept tracks are moved along their headings at constant speed
in steps of 0.1 s up to (not including) the horizon; TTC is the first step at which the boxes
overlap. Everything is batched over (sample, track) pairs and future steps: relative motion
reduces the test at step j to "ego box vs track box shifted by j * (d_track - d_ego)".
"""

from __future__ import annotations

import numpy as np
import shapely

from dualad_cli.geometry import box_corners
from dualad_cli.metrics.boxes import circles_may_touch, overlap, overlap_offsets
from dualad_cli.metrics.collisions import relative_angle
from dualad_cli.metrics.context import MetricContext, MetricResult
from dualad_cli.metrics.ttc_kernel import pair_ttc
from dualad_cli.scenario.model import AGENT_KINDS

NAME = "time_to_collision_within_bound"


def ttc_series(ctx: MetricContext) -> np.ndarray:
    """TTC per sample (S,) in s: 0 at at-fault collision samples, inf when nothing is hit."""
    cfg, ego, ev = ctx.cfg, ctx.ego, ctx.collisions
    a = ctx.rollout.agents
    s_count = ego.t.shape[0]
    n = a.num_agents
    ttc = np.full(s_count, np.inf)
    steps = min(s_count, a.num_steps)
    if n and steps:
        # Tracks that collided at or before a sample are no longer considered (nuPlan).
        first_hit = np.full(n, np.iinfo(np.int64).max)
        first_hit[ev.agent] = ev.step
        k_idx = np.arange(steps)
        excluded = first_hit[None, :] <= k_idx[:, None]
        in_inter = shapely.contains(ctx.map_index.intersection_area,
                                    shapely.points(ego.rear_xy[:steps]))
        wide = (~ctx.lanes.in_lane[:steps]) | in_inter
        # The angle is needed only where the track is valid, not excluded and the ego moves:
        # computed for those pairs alone (the same values as over the full (S, N) grid).
        ks, ns = np.nonzero(a.valid[:steps] & ~excluded
                            & (ego.speed[:steps] > cfg.ttc_ego_stopped_mps)[:, None])
        theta = relative_angle(ego.rear_xy[ks], ego.heading[ks],
                               np.stack([a.x[ks, ns], a.y[ks, ns]], -1))
        keep = (theta < cfg.ahead_angle_rad) | ((theta <= cfg.behind_angle_rad) & wide[ks])
        ks, ns = ks[keep], ns[keep]
        if ks.size:
            ttc[:steps] = np.minimum(ttc[:steps], _pair_ttc(ctx, ks, ns, steps))
    at_fault_steps = ev.step[ev.at_fault]
    ttc[at_fault_steps] = 0.0
    return ttc


def _pair_ttc(ctx: MetricContext, ks: np.ndarray, ns: np.ndarray, steps: int) -> np.ndarray:
    """Min TTC per sample over the kept (sample, track) pairs; inf where none is hit. One
    compiled loop over the pairs (``ttc_kernel.pair_ttc``), bit for bit ``_pair_ttc_numpy``."""
    cfg, ego = ctx.cfg, ctx.ego
    a = ctx.rollout.agents
    dt, horizon = cfg.ttc_step_s, cfg.ttc_horizon_s
    times = np.arange(dt, horizon, dt)  # nuPlan: np.arange(0.1, 3.0, 0.1), 29 steps
    is_agent = np.isin(a.kind, [int(k) for k in AGENT_KINDS])
    out = np.full(steps, np.inf)
    pair_ttc(ks.astype(np.int64), ns.astype(np.int64), ego.heading, ego.speed,
             ego.center_xy[:, 0], ego.center_xy[:, 1], float(ego.length), float(ego.width),
             a.x, a.y, a.heading, a.vx, a.vy, a.length, a.width, is_agent,
             bool(cfg.corrected_ttc_heading), float(dt), float(horizon / dt), times, out)
    return out


def _pair_ttc_numpy(ctx: MetricContext, ks: np.ndarray, ns: np.ndarray, steps: int) -> np.ndarray:
    """``_pair_ttc`` in numpy, batched over the pairs (the reference of the compiled loop)."""
    cfg, ego = ctx.cfg, ctx.ego
    a = ctx.rollout.agents
    dt, horizon = cfg.ttc_step_s, cfg.ttc_horizon_s
    times = np.arange(dt, horizon, dt)  # nuPlan: np.arange(0.1, 3.0, 0.1), 29 steps
    n_elong = horizon / dt
    d_e = np.stack([np.cos(ego.heading), np.sin(ego.heading)], -1) * (ego.speed * dt)[:, None]
    # Elementwise work is done only for the pairs still in play: each value is the one the
    # full arrays would hold at that pair (same operations on the same inputs).
    is_agent = np.isin(a.kind, [int(k) for k in AGENT_KINDS])
    v_a = np.where(is_agent[ns], np.hypot(a.vx[ks, ns], a.vy[ks, ns]), 0.0)  # agent_speed
    if cfg.corrected_ttc_heading:
        vel = np.stack([a.vx[ks, ns], a.vy[ks, ns]], -1)
        static = v_a == 0
        d_a = np.where(static[:, None], 0.0, vel) * dt
    else:
        h = a.heading[ks, ns]
        d_a = np.stack([np.cos(h), np.sin(h)], -1) * (v_a * dt)[:, None]
    de = d_e[ks]
    ce = ego.center_xy[ks]
    ca = np.stack([a.x[ks, ns], a.y[ks, ns]], -1)
    L_a, W_a = a.length[ns], a.width[ns]
    # Relevance: boxes stretched over the whole horizon must overlap. Their bounding circles
    # discard far pairs first; the stretched boxes are built only for the rest.
    le = np.hypot(de[:, 0], de[:, 1])
    la = np.hypot(d_a[:, 0], d_a[:, 1])
    r_e = 0.5 * np.hypot(ego.length + le * n_elong, ego.width)
    r_a = 0.5 * np.hypot(L_a + la * n_elong, W_a)
    c_e = ce + n_elong / 2 * de
    c_a = ca + n_elong / 2 * d_a
    rel = circles_may_touch(c_e, r_e, c_a, r_a)
    idx = np.flatnonzero(rel)
    ki, ni = ks[idx], ns[idx]
    ego_long = box_corners(c_e[idx, 0], c_e[idx, 1], ego.heading[ki], ego.length + le[idx] * n_elong,
                           ego.width)
    ag_long = box_corners(c_a[idx, 0], c_a[idx, 1], a.heading[ki, ni], L_a[idx] + la[idx] * n_elong,
                          W_a[idx])
    rel[idx] = overlap(ego_long, ag_long)
    out = np.full(steps, np.inf)
    if not rel.any():
        return out
    ks, ns, de, d_a, ce, ca = ks[rel], ns[rel], de[rel], d_a[rel], ce[rel], ca[rel]
    eb = box_corners(ce[:, 0], ce[:, 1], ego.heading[ks], ego.length, ego.width)
    ab = box_corners(ca[:, 0], ca[:, 1], a.heading[ks, ns], a.length[ns], a.width[ns])
    j = np.arange(1, times.size + 1)
    shifts = (d_a - de)[:, None, :] * j[None, :, None]  # (P, J, 2)
    hit = overlap_offsets(eb, ab, shifts)
    any_hit = hit.any(1)
    t_pair = np.where(any_hit, times[np.argmax(hit, axis=1)], np.inf)
    np.minimum.at(out, ks, t_pair)
    return out


def time_to_collision_within_bound(ctx: MetricContext) -> MetricResult:
    """1 if TTC > 0.95 s at every sample (nuPlan's least_min_ttc), else 0."""
    ttc = ttc_series(ctx)
    fail = ttc <= ctx.cfg.ttc_min_s
    t = ctx.ego.t
    stats = {
        "min_ttc_s": float(ttc.min()),
        "n_ttc_violations": float(fail.sum()),
        "first_ttc_violation_s": float(t[np.argmax(fail)] - t[0]) if fail.any() else np.nan,
    }
    return MetricResult(NAME, 0.0 if fail.any() else 1.0, stats)
