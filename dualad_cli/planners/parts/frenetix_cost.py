"""Cost of the Frenetix-style samples and their checks against predicted agents.

Agents are predicted at constant velocity (static objects stand) and become Frenet boxes per
time step (``predicted_boxes``). A sample collides when its ego rectangle [s - rear, s + front] x
[d - width/2, d + width/2] (rear axle at s, d) overlaps a box at some step; it is not safe when
its end state cannot stop behind a box ahead (``short_of_stopping``). Its collision risk is the
time integral of sum over agents of exp(-(gap_s / sigma_s)^2 - (gap_d / sigma_d)^2), the spreads
growing with the prediction time; ``sample_cost`` adds the Frenetix cost.yaml terms (jerks,
velocity offset, distance to the path, prediction).

Shapes: sample n uses longitudinal row ``lon[n]`` of ``s``, ``ds`` (V*T, K) and lateral row
``lat[n]`` of ``d`` ((D*T, K) when separable, (N, K) in the low-velocity mode); M agents.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np

from dualad_cli.planners.parts import frenetix_eval_kernel as eval_kernel
from dualad_cli.planners.parts import frenetix_kernel as kernel
from dualad_cli.scenario.model import AGENT_KINDS, AgentKind, VehicleParams
from dualad_cli.sim.state import AgentsView

if TYPE_CHECKING:
    from dualad_cli.planners.frenetix import FrenetixConfig

#: Frenet extents (s_lo, s_hi, d_lo, d_hi) of M boxes at K steps, (K, M) each.
Extents = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

_IS_AGENT = np.zeros(max(int(k) for k in AgentKind) + 1, bool)
_IS_AGENT[[int(k) for k in AGENT_KINDS]] = True


def predicted_boxes(agents: AgentsView, center: tuple[float, float], s: np.ndarray, d: np.ndarray,
                    t: np.ndarray, project_boxes: Callable[..., tuple[np.ndarray, np.ndarray]],
                    walls: np.ndarray | None, cfg: "FrenetixConfig", params: VehicleParams
                    ) -> Extents | None:
    """Predicted agents as Frenet boxes per time step, (K, M) each, followed by the ``walls``
    (red connectors, end of road: (W, 2) arc-length intervals, standing across the road,
    d in [-extent_reach, extent_reach]); only agents that come within reach of some sample are
    kept (None if nothing is left).

    Constant velocity: each box is translated by its velocity (static objects stand); its
    corners (K, M, 4) are projected onto the path with ``project_boxes`` (centres x, y (M,),
    velocities vx, vy (M,), heading, length, width (M,), times t (K,) -> s, d (K, M, 4) of the
    corners FL, RL, RR, FR, d infinite outside the projector's band) and bounded in (s, d).
    Boxes outside the projector's band are far from every sample (dropped at that step); the
    samples' Frenet envelope is widened by three spreads: agents that never enter it add
    neither collisions nor risk. The bounds, the envelope and the walls in one kernel
    (``frenetix_eval_kernel.box_extents``)."""
    c, p, a = cfg, params, agents
    cx, cy = center
    near = np.flatnonzero(np.hypot(a.x - cx, a.y - cy) < c.agent_radius) if len(a) else np.zeros(0, int)
    if near.size == 0 and walls is None:
        return None
    num_k = t.shape[0]
    if near.size:
        kind = a.kind[near].astype(int)
        vx = np.where(_IS_AGENT[kind], a.vx[near], 0.0)
        vy = np.where(_IS_AGENT[kind], a.vy[near], 0.0)
        cs, cd = project_boxes(a.x[near], a.y[near], vx, vy, a.heading[near], a.length[near],
                               a.width[near], t)  # (K, M, 4)
    else:
        cs = cd = np.zeros((num_k, 0, 4))
    reach_s = 3.0 * (c.risk_sigma_s + c.risk_sigma_s_rate * t[-1])
    reach_d = 3.0 * (c.risk_sigma_d + c.risk_sigma_d_rate * t[-1])
    w = np.zeros((0, 2)) if walls is None else np.ascontiguousarray(walls, float)
    f64 = np.ascontiguousarray
    ext = eval_kernel.box_extents(f64(cs, float), f64(cd, float), f64(s, float), f64(d, float),
                                  float(p.rear_length), float(p.front_length), float(reach_s),
                                  float(p.width / 2.0), float(reach_d), w[:, 0].copy(),
                                  w[:, 1].copy(), float(c.extent_reach))
    return ext if ext[0].shape[1] else None


def axis_gaps(x, lo, hi, ahead: float, behind: float, sigma):
    """Overlap flags and risk factors along one Frenet axis, shapes (..., K, M).

    ``x`` (..., K): the ego's reference coordinate, its rectangle [x - behind, x + ahead];
    ``lo``, ``hi`` (K, M): the agents' extents; ``sigma`` (K, 1): the risk spread. Returns
    (gap <= 0, exp(-(gap / sigma)^2)), the exponent clipped: far agents give a tiny constant
    without slow denormal arithmetic; no risk (None) when ``sigma`` is None. Compiled
    (``frenetix_kernel.axis_gap_terms``) but for the exponential."""
    x = np.asarray(x, float)
    flat = np.ascontiguousarray(x).reshape(-1, x.shape[-1])
    shape = x.shape + lo.shape[-1:]
    over = np.empty(shape, bool)
    arg = np.empty(shape if sigma is not None else (0,) * len(shape))
    flat3 = flat.shape + lo.shape[-1:]
    kernel.axis_gap_terms(flat, np.ascontiguousarray(lo, float), np.ascontiguousarray(hi, float),
                          float(ahead), float(behind),
                          np.zeros(0) if sigma is None else np.ascontiguousarray(sigma[:, 0], float),
                          over.reshape(flat3), arg.reshape(flat3 if sigma is not None else (0, 0, 0)))
    return over, None if sigma is None else np.exp(arg)


def _sigma_s(t: np.ndarray, c: "FrenetixConfig") -> np.ndarray:
    return (c.risk_sigma_s + c.risk_sigma_s_rate * t)[:, None]


def _sigma_d(t: np.ndarray, c: "FrenetixConfig") -> np.ndarray:
    return (c.risk_sigma_d + c.risk_sigma_d_rate * t)[:, None]


def short_of_stopping(s, ds, ext: Extents, cfg: "FrenetixConfig", params: VehicleParams) -> np.ndarray:
    """Whether a sample ends too close behind an agent ahead to stop behind it, (..., M).

    The samples end after 3 s, but the output drives on at the end speed: an end state is safe
    only if braking from it at the comfort limit b stops the ego a minimum gap s0 behind the
    point where the agent would stop braking as hard from now on (a responsibility-sensitive
    rule that does not trust the constant-velocity forecast of a braking lead):
    s_end + front + v_end^2 / (2 b) + s0 <= s_agent + v_agent^2 / (2 b). The end of the mapped
    road and red lights are agents at v = 0. Only agents that overlap laterally count (the
    caller masks with the lateral overlap at the last step)."""
    c, p = cfg, params
    s_lo = ext[0]
    b = -c.a_min
    v_agent = np.maximum((s_lo[1] - s_lo[0]) / c.dt, 0.0) if s_lo.shape[0] > 1 else 0.0
    agent_stop = s_lo[0] + v_agent**2 / (2.0 * b)  # (M,)
    ahead = s_lo[0] > (s[..., 0] + p.front_length)[..., None]
    ego_stop = s[..., -1] + p.front_length + np.maximum(ds[..., -1], 0.0) ** 2 / (2.0 * b) + c.min_gap
    return ahead & (ego_stop[..., None] > agent_stop)


def prediction(s, ds, d, lon: np.ndarray, t, ext: Extents | None, feasible: np.ndarray,
               cfg: "FrenetixConfig", params: VehicleParams):
    """Collision flags (N,), terminal-safety flags (N,) and risk (N,) against the boxes ``ext``.

    The longitudinal gaps are computed once per s profile. When d is separable too ((D*T, K):
    sample n = (i_d * V + i_v) * T + i_t), the lateral gaps are computed once per d profile and
    combined by one matrix product per horizon, whose sum over time steps and agents is exactly
    what the risk and the collision count need. Otherwise (d is (N, K)) the risk is computed
    only for ``feasible`` samples (no other is chosen; the rest get 0), the collision flags for
    all (a diagnostic counts them)."""
    c, p = cfg, params
    n = lon.size
    if ext is None:
        return np.zeros(n, bool), np.zeros(n, bool), np.zeros(n)
    nd, nv, nt = c.num_d, c.num_v, c.num_t
    f64 = np.ascontiguousarray
    if d.shape[0] == n:
        # Lateral overlap flags of all samples (d_lo <= d + w/2 and d - w/2 <= d_hi): for the
        # collisions at the (time step, agent) pairs its longitudinal profile overlaps, for the
        # terminal safety at the last step; the risk factors of feasible samples only. In one
        # kernel (``frenetix_eval_kernel.lowvel_gaps``); the exponentials here, the risk's sums
        # in ``risk_sums`` (numpy's pairwise order).
        f = np.flatnonzero(feasible)
        num_k, num_m = ext[0].shape
        arg_s = np.empty((s.shape[0], num_k, num_m))
        arg_d = np.empty((f.size, num_k, num_m))
        collide, unsafe = np.empty(n, bool), np.empty(n, bool)
        eval_kernel.lowvel_gaps(f64(s, float), f64(ds, float), f64(d, float), lon, f,
                                *(f64(e, float) for e in ext), float(p.front_length),
                                float(p.rear_length), float(p.width / 2.0),
                                f64(_sigma_s(t, c)[:, 0]), f64(_sigma_d(t, c)[:, 0]), float(c.dt),
                                float(-c.a_min), float(c.min_gap), arg_s, arg_d, collide, unsafe)
        risk = np.zeros(n)
        if f.size:
            risk_f = np.empty(f.size)
            eval_kernel.risk_sums(np.exp(arg_s), np.exp(arg_d), lon[f], float(c.dt), risk_f)
            risk[f] = risk_f
        return collide, unsafe, risk
    # The gap terms, the collision and terminal-safety flags in one kernel (the Boolean
    # matrix products of the overlaps are its any-loops); the exponentials and the risk's
    # matrix product (T, D, K*M) @ (T, K*M, V) -> (T, D, V), in BLAS's summation order, here.
    num_k, num_m = ext[0].shape
    arg_s = np.empty((nv * nt, num_k, num_m))
    arg_d = np.empty((nd * nt, num_k, num_m))
    collide = np.empty((nd, nv, nt), bool)
    unsafe = np.empty((nd, nv, nt), bool)
    eval_kernel.separable_gaps(f64(s, float), f64(ds, float), f64(d, float),
                               *(f64(e, float) for e in ext), float(p.front_length),
                               float(p.rear_length), float(p.width / 2.0),
                               f64(_sigma_s(t, c)[:, 0]), f64(_sigma_d(t, c)[:, 0]), float(c.dt),
                               float(-c.a_min), float(c.min_gap), nt, arg_s, arg_d, collide,
                               unsafe)
    k_m = num_k * num_m
    rs, rd = np.exp(arg_s), np.exp(arg_d)
    risk = np.matmul(rd.reshape(nd, nt, k_m).transpose(1, 0, 2),
                     rs.reshape(nv, nt, k_m).transpose(1, 2, 0))
    return collide.ravel(), unsafe.ravel(), risk.transpose(1, 2, 0).ravel() * c.dt


def sample_cost(s, ds, d, lon: np.ndarray, lat: np.ndarray, risk: np.ndarray, v_des: float,
                cfg: "FrenetixConfig") -> np.ndarray:
    """Cost (N,): Frenetix cost.yaml terms, each a time integral over the horizon, computed per
    profile and combined per sample in the order of the cost formula. The integrals are
    compiled (``frenetix_eval_kernel.jerk_integrals``: the squared ``third_difference``;
    ``offset_integrals``), summed in numpy's pairwise order."""
    c, dt = cfg, cfg.dt
    jerk_d, jerk_s = np.empty(d.shape[0]), np.empty(s.shape[0])
    v_off, dist = np.empty(s.shape[0]), np.empty(d.shape[0])
    eval_kernel.jerk_integrals(np.ascontiguousarray(d, float), dt, dt**3, c.w_lateral_jerk, jerk_d)
    eval_kernel.jerk_integrals(np.ascontiguousarray(s, float), dt, dt**3, c.w_longitudinal_jerk,
                               jerk_s)
    eval_kernel.offset_integrals(np.ascontiguousarray(ds, float), float(v_des),
                                 np.ascontiguousarray(d, float), dt, c.w_velocity_offset,
                                 c.w_distance_to_reference, v_off, dist)
    return jerk_d[lat] + jerk_s[lon] + v_off[lon] + dist[lat] + c.w_prediction * risk
