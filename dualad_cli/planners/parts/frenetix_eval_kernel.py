"""Compiled kernels of the Frenetix-style sampler's per-step evaluation: the path frame at the
samples' progress, the agents' Frenet boxes (``box_extents``), the gap terms with the collision
and terminal-safety flags (``separable_gaps``, ``lowvel_gaps``, ``risk_sums``), the cost
integrals, the on-road flags and recovery order (``road_outcome``) and the output trajectory
(``trajectory_points``, ``trajectory_headings``). Used by ``planners.frenetix``,
``frenetix_cost``, ``frenetix_feasibility`` and ``frenet_sampling``.

Each replaces a chain of numpy calls (a dozen ``np.interp`` per step, (V*T, K, M) temporaries, two
Boolean matrix products) whose per-call overhead and temporaries cost more than the arithmetic
at these sizes (~90-810 profiles x 31 steps x ~10-30 agents).

Exactness: the same IEEE operations in the same order as the numpy code replaced, so every value
is bitwise equal (``tests/planners/test_frenetix_eval_kernel.py`` and
``test_frenetix_step_kernel.py`` check it with ``==`` on real rollouts' inputs):

* ``np.interp`` (numpy's ``compiled_base.c``): the interval is the last vertex at or below x;
  x equal to a vertex gives its value; otherwise slope (x - x_j) + y_j with the slope
  (y_j+1 - y_j) / (x_j+1 - x_j), whether numpy precomputes the slopes or not;
* ``np.maximum`` / ``np.minimum`` with their NaN propagation, ``sin`` / ``cos`` of the C library
  (which numpy's float64 loops call here);
* ``np.clip`` as np.maximum then np.minimum (-0.0 stays), ``np.unwrap`` step by step (numpy's
  mod, the +pi boundary, the cumulative sum in order);
* ``np.sum`` along a contiguous row: numpy's pairwise sum (eight accumulators for 8 .. 128
  elements, combined ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), the rest added in
  order; longer rows in halves, the first a multiple of 8, as numpy splits them), added to 0.0;
* ``np.exp`` and the risk matrix product stay in numpy (its exp loop rounds differently from the
  C library's; the product's summation order is BLAS's); Boolean products are exact anyway.

Compiled once per machine (``cache=True``); ``nogil=True`` as the other kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualad_cli.fp_kernels import pairwise_sum


@njit(cache=True, nogil=True, inline="always")
def _maximum(a, b):
    """np.maximum of two floats (NaN propagates)."""
    return a if (a >= b or a != a) else b


@njit(cache=True, nogil=True, inline="always")
def _minimum(a, b):
    """np.minimum of two floats (NaN propagates)."""
    return a if (a <= b or a != a) else b


@njit(cache=True, nogil=True)
def _interval(x, xp, guess):
    """Index j with xp[j] <= x < xp[j + 1] (strictly increasing ``xp``, P >= 2,
    xp[0] <= x <= xp[-1]; P - 1 for x == xp[-1]). Looks next to ``guess`` first, then within
    eight vertices of it, then bisects (as numpy's ``binary_search_with_guess``: the samples'
    stations grow by about one path vertex per step)."""
    n = xp.size
    if x >= xp[n - 1]:
        return n - 1
    g = min(max(guess, 0), n - 2)
    lo, hi = 0, n - 1  # xp[lo] <= x < xp[hi]
    if x >= xp[g]:
        if x < xp[g + 1]:
            return g
        if g + 2 < n and x < xp[g + 2]:
            return g + 1
        lo = g + 1
        if g + 8 < n and x < xp[g + 8]:
            hi = g + 8
    else:
        if g >= 1 and x >= xp[g - 1]:
            return g - 1
        hi = g
        if g >= 8 and x >= xp[g - 8]:
            lo = g - 8
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _interp_nan(x, j, xp, fp):
    """np.interp's retry when slope (x - x_j) + y_j is NaN (infinite vertex values): from the
    right end of interval j, else y_j when both ends are equal."""
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j + 1]) + fp[j + 1]
    if r != r and fp[j] == fp[j + 1]:
        r = fp[j]
    return r


@njit(cache=True, nogil=True)
def interp(x, xp, fp, out):
    """``np.interp(x, xp, fp)`` of the flat points ``x`` (n,) on every row of ``fp`` (F, P),
    written to ``out`` (F, n); ``xp`` (P,) strictly increasing, P >= 2. Outside
    [xp[0], xp[-1]] the end values, NaN stays NaN."""
    n, nf, last = x.size, fp.shape[0], xp.size - 1
    j = 0
    for i in range(n):
        v = x[i]
        if v >= xp[0] and v < xp[last]:
            j = _interval(v, xp, j)
            dx = v - xp[j]
            w = xp[j + 1] - xp[j]
            for f in range(nf):
                r = (fp[f, j + 1] - fp[f, j]) / w * dx + fp[f, j]
                if dx == 0.0:
                    r = fp[f, j]
                if r != r:
                    r = _interp_nan(v, j, xp, fp[f])
                out[f, i] = r
        else:
            for f in range(nf):
                out[f, i] = v if v != v else (fp[f, 0] if v < xp[0] else fp[f, last])


@njit(cache=True, nogil=True)
def path_frame(s, ps, px, py, hd, start_dir_x, start_dir_y, end_dir_x, end_dir_y, x, y, sin,
               cos):
    """The path frame at progress ``s`` (n,), written to ``x``, ``y``, ``sin``, ``cos`` (n,)
    (``FrenetixPlanner._path_frame``): the vertices' ``px``, ``py`` and unwrapped heading ``hd``
    (P,) interpolated at s on the stations ``ps`` (P,) as ``interp``, the point continued
    straight along the end direction beyond either end (over = max(s - ps[-1], 0) + min(s, 0)
    metres), sine and cosine of the heading."""
    last = ps.size - 1
    j = 0
    for i in range(s.size):
        v = s[i]
        if v >= ps[0] and v < ps[last]:
            j = _interval(v, ps, j)
            dx = v - ps[j]
            w = ps[j + 1] - ps[j]
            xv = (px[j + 1] - px[j]) / w * dx + px[j]
            yv = (py[j + 1] - py[j]) / w * dx + py[j]
            hv = (hd[j + 1] - hd[j]) / w * dx + hd[j]
            if dx == 0.0:
                xv, yv, hv = px[j], py[j], hd[j]
            if xv != xv or yv != yv or hv != hv:
                xv = _interp_nan(v, j, ps, px) if xv != xv else xv
                yv = _interp_nan(v, j, ps, py) if yv != yv else yv
                hv = _interp_nan(v, j, ps, hd) if hv != hv else hv
        elif v != v:
            xv = yv = hv = v
        elif v < ps[0]:
            xv, yv, hv = px[0], py[0], hd[0]
        else:
            xv, yv, hv = px[last], py[last], hd[last]
        over = _maximum(v - ps[last], 0.0) + _minimum(v, 0.0)
        if v > 0.0:
            x[i] = xv + over * end_dir_x
            y[i] = yv + over * end_dir_y
        else:
            x[i] = xv + over * start_dir_x
            y[i] = yv + over * start_dir_y
        sin[i] = math.sin(hv)
        cos[i] = math.cos(hv)


@njit(cache=True, nogil=True)
def _short_of_stopping(s, ds, s_lo, dt, brake, front, min_gap):
    """``short_of_stopping`` (S, M) bool: agent m starts ahead of profile a's front and the
    profile's end state (s, ds (S, K)) cannot stop, with ``min_gap``, behind the agent's stopping
    point (its entry ``s_lo`` (K, M) and speed from the first two steps, braking at ``brake``)."""
    num_s, num_k = s.shape
    num_m = s_lo.shape[1]
    agent_stop = np.empty(num_m)
    for m in range(num_m):
        if num_k > 1:
            va = _maximum((s_lo[1, m] - s_lo[0, m]) / dt, 0.0)
            agent_stop[m] = s_lo[0, m] + va * va / (2.0 * brake)
        else:
            agent_stop[m] = s_lo[0, m] + 0.0 / (2.0 * brake)
    short = np.zeros((num_s, num_m), np.bool_)
    for a in range(num_s):
        vend = _maximum(ds[a, num_k - 1], 0.0)
        ego_stop = s[a, num_k - 1] + front + vend * vend / (2.0 * brake) + min_gap
        head = s[a, 0] + front
        for m in range(num_m):
            short[a, m] = (s_lo[0, m] > head) and (ego_stop > agent_stop[m])
    return short


@njit(cache=True, nogil=True)
def separable_gaps(s, ds, d, s_lo, s_hi, d_lo, d_hi, front, rear, half_w, sig_s, sig_d, dt,
                   brake, min_gap, num_t, arg_s, arg_d, collide, unsafe):
    """Gap terms, collision and terminal-safety flags of the separable samples
    (``frenetix_cost.prediction``, time-parametrised mode, which documents them), in place.

    ``s``, ``ds`` (V*T, K): the longitudinal profiles, ``d`` (D*T, K) the lateral ones (row
    i_v * T + i_t, i_d * T + i_t); ``s_lo`` .. ``d_hi`` (K, M): the agents' Frenet extents;
    ``front``, ``rear``, ``half_w``: the ego rectangle about its rear axle; ``sig_s``, ``sig_d``
    (K,): the risk spreads; ``brake`` = -a_min; ``num_t`` = T.
    Out: ``arg_s`` (V*T, K, M), ``arg_d`` (D*T, K, M): the risk exponents (``axis_gap_terms``);
    ``collide``, ``unsafe`` (D, V, T): some (step, agent) with both overlaps, some agent
    overlapping laterally at the last step that the end state cannot stop behind
    (``short_of_stopping``)."""
    num_s, num_k = s.shape
    num_d = d.shape[0]
    num_m = s_lo.shape[1]
    num_v = num_s // num_t
    nd = num_d // num_t
    over_s = np.empty((num_s, num_k, num_m), np.bool_)
    over_d = np.empty((num_d, num_k, num_m), np.bool_)
    # Beyond 7.1 spreads (g / sigma)^2 > 50.4 whatever the rounding: the exponent is the clip,
    # -50 (most longitudinal gaps are that long). The inner loops are selects without
    # branches (NaN gaps become 0 as ``not (g >= 0)`` did), which the compiler vectorises.
    for a in range(num_s):
        for k in range(num_k):
            xa = s[a, k] + front
            xb = s[a, k] - rear
            sk = sig_s[k]
            fk = 7.1 * sk
            for m in range(num_m):
                u = s_lo[k, m] - xa
                w = xb - s_hi[k, m]
                g = u if u >= w else w
                g = g if g >= 0.0 else 0.0
                over_s[a, k, m] = g <= 0.0
                q = g / sk
                q = q * q
                r = -(q if q <= 50.0 else 50.0)
                arg_s[a, k, m] = -50.0 if g > fk else r
    for a in range(num_d):
        for k in range(num_k):
            xa = d[a, k] + half_w
            xb = d[a, k] - half_w
            sk = sig_d[k]
            for m in range(num_m):
                u = d_lo[k, m] - xa
                w = xb - d_hi[k, m]
                g = u if u >= w else w
                g = g if g >= 0.0 else 0.0
                over_d[a, k, m] = g <= 0.0
                q = g / sk
                q = q * q
                arg_d[a, k, m] = -(q if q <= 50.0 else 50.0)
    short = _short_of_stopping(s, ds, s_lo, dt, brake, front, min_gap)
    # Collisions: the (step, agent) pairs each longitudinal profile overlaps, then every
    # lateral profile of the same horizon at those pairs.
    pk = np.empty(num_k * num_m, np.int64)
    pm = np.empty(num_k * num_m, np.int64)
    for iv in range(num_v):
        for it in range(num_t):
            a = iv * num_t + it
            n_p = 0
            for k in range(num_k):
                for m in range(num_m):
                    if over_s[a, k, m]:
                        pk[n_p], pm[n_p] = k, m
                        n_p += 1
            for i_d in range(nd):
                b = i_d * num_t + it
                hit = False
                for p in range(n_p):
                    if over_d[b, pk[p], pm[p]]:
                        hit = True
                        break
                collide[i_d, iv, it] = hit
                bad = False
                for m in range(num_m):
                    if over_d[b, num_k - 1, m] and short[a, m]:
                        bad = True
                        break
                unsafe[i_d, iv, it] = bad


@njit(cache=True, nogil=True)
def jerk_integrals(x, dt, dt3, weight, out):
    """weight * sum(third_difference(x, dt) ** 2) * dt per row of ``x`` (R, K), written to
    ``out`` (R,) (``frenetix_cost.sample_cost``): np.diff(x, 3) as three first differences,
    divided by ``dt3`` (Python's dt**3), squared, summed pairwise."""
    num_r, num_k = x.shape
    buf = np.empty(num_k)
    for r in range(num_r):
        for k in range(num_k):
            buf[k] = x[r, k]
        n = num_k
        for _ in range(3):
            for k in range(n - 1):
                buf[k] = buf[k + 1] - buf[k]
            n -= 1
        for k in range(n):
            v = buf[k] / dt3
            buf[k] = v * v
        out[r] = weight * (0.0 + pairwise_sum(buf, n)) * dt


@njit(cache=True, nogil=True)
def offset_integrals(ds, v_des, d, dt, w_v, w_d, v_off, dist):
    """The velocity-offset integrals w_v sum((ds - v_des)^2) dt per row of ``ds`` (R, K) into
    ``v_off`` (R,) and the distance integrals w_d sum(|d|) dt per row of ``d`` (Q, K) into
    ``dist`` (Q,) (``frenetix_cost.sample_cost``), summed pairwise."""
    num_k = ds.shape[1]
    buf = np.empty(max(num_k, d.shape[1]))
    for r in range(ds.shape[0]):
        for k in range(num_k):
            v = ds[r, k] - v_des
            buf[k] = v * v
        v_off[r] = w_v * (0.0 + pairwise_sum(buf, num_k)) * dt
    for r in range(d.shape[0]):
        for k in range(d.shape[1]):
            buf[k] = abs(d[r, k])
        dist[r] = w_d * (0.0 + pairwise_sum(buf, d.shape[1])) * dt


@njit(cache=True, nogil=True)
def quartic_profiles(s0, v0, a0, v_end, horizon, t, s, ds, dds):
    """s(t), s'(t), s''(t) of the velocity-keeping quartics (``frenet_sampling
    .quartic_velocity_keeping``, which documents them), written to ``s``, ``ds``, ``dds``
    (N, K): ``v_end``, ``horizon`` (N,), ``t`` (K,); numpy's expressions term by term."""
    a2 = 0.5 * a0
    for n in range(v_end.size):
        T = horizon[n]
        dv = v_end[n] - v0 - a0 * T
        a3 = (3.0 * dv + a0 * T) / (3.0 * T * T)
        a4 = (-a0 - 6.0 * a3 * T) / (12.0 * T * T)
        for k in range(t.size):
            tt = _minimum(t[k], T)
            rest = t[k] - tt
            s[n, k] = s0 + tt * (v0 + tt * (a2 + tt * (a3 + tt * a4))) + v_end[n] * rest
            ds[n, k] = v0 + tt * (2.0 * a2 + tt * (3.0 * a3 + tt * 4.0 * a4))
            dds[n, k] = 2.0 * a2 + tt * (6.0 * a3 + tt * 12.0 * a4)


@njit(cache=True, nogil=True)
def longitudinal_ok(ds, dds, a_max, physical_a_max, v_switch, a_min, out):
    """Per profile (R,) into ``out`` (``frenetix_feasibility.longitudinal_feasible``): every
    s'' within [a_min, min(a_max, physical_a_max min(1, v_switch / max(s', 1e-3)))] (1e-9
    slack) and every s' >= -1e-6, for ``ds``, ``dds`` (R, K)."""
    for r in range(ds.shape[0]):
        ok = True
        for k in range(ds.shape[1]):
            a_up = _minimum(a_max, physical_a_max * _minimum(1.0, v_switch / _maximum(ds[r, k], 1e-3)))
            if not (dds[r, k] <= a_up + 1e-9 and dds[r, k] >= a_min - 1e-9 and ds[r, k] >= -1e-6):
                ok = False
                break
        out[r] = ok


@njit(cache=True, nogil=True)
def box_extents(cs, cd, s, d, rear, front, reach_s, half_w, reach_d, wall_lo, wall_hi,
                wall_reach):
    """The agents' Frenet boxes per step, the ones that enter the samples' envelope, followed by
    the standing walls (``frenetix_cost.predicted_boxes``, which documents them).

    ``cs``, ``cd`` (K, M, 4): arc length and offset of the agents' corners (``cd`` not finite
    outside the projector's band: such a box is dropped at that step, s_lo = s_hi = inf);
    ``s`` (R, K), ``d`` (Q, K): the samples' profiles, their envelope widened by the ego's
    ``rear``, ``front``, ``half_w`` and the spreads' reach ``reach_s``, ``reach_d``;
    ``wall_lo``, ``wall_hi`` (W,): the walls' arc-length intervals, across d in
    [-wall_reach, wall_reach]. Returns s_lo, s_hi, d_lo, d_hi (K, M_kept + W): min and max
    over the corners with NaN propagating (``ndarray.min`` / ``max``), kept agents in order."""
    num_k, num_m = cs.shape[0], cs.shape[1]
    s_min, s_max = s[0, 0], s[0, 0]
    for r in range(s.shape[0]):
        for k in range(s.shape[1]):
            s_min, s_max = _minimum(s_min, s[r, k]), _maximum(s_max, s[r, k])
    d_min, d_max = d[0, 0], d[0, 0]
    for r in range(d.shape[0]):
        for k in range(d.shape[1]):
            d_min, d_max = _minimum(d_min, d[r, k]), _maximum(d_max, d[r, k])
    env_s0, env_s1 = s_min - rear - reach_s, s_max + front + reach_s
    env_d0, env_d1 = d_min - half_w - reach_d, d_max + half_w + reach_d
    ext = np.empty((4, num_k, num_m))
    keep = np.zeros(num_m, np.bool_)
    for k in range(num_k):
        for m in range(num_m):
            s_lo, s_hi = cs[k, m, 0], cs[k, m, 0]
            d_lo, d_hi = cd[k, m, 0], cd[k, m, 0]
            far = not math.isfinite(cd[k, m, 0])
            for c in range(1, 4):
                s_lo, s_hi = _minimum(s_lo, cs[k, m, c]), _maximum(s_hi, cs[k, m, c])
                d_lo, d_hi = _minimum(d_lo, cd[k, m, c]), _maximum(d_hi, cd[k, m, c])
                far = far or not math.isfinite(cd[k, m, c])
            if far:
                s_lo, s_hi = np.inf, np.inf
            ext[0, k, m], ext[1, k, m], ext[2, k, m], ext[3, k, m] = s_lo, s_hi, d_lo, d_hi
            if s_hi >= env_s0 and s_lo <= env_s1 and d_hi >= env_d0 and d_lo <= env_d1:
                keep[m] = True
    num_w = wall_lo.size
    width = int(keep.sum()) + num_w
    out = np.empty((4, num_k, width))
    j = 0
    for m in range(num_m):
        if keep[m]:
            for k in range(num_k):
                for e in range(4):
                    out[e, k, j] = ext[e, k, m]
            j += 1
    for w in range(num_w):
        for k in range(num_k):
            out[0, k, j] = wall_lo[w]
            out[1, k, j] = wall_hi[w]
            out[2, k, j] = -wall_reach
            out[3, k, j] = wall_reach
        j += 1
    return out[0], out[1], out[2], out[3]


@njit(cache=True, nogil=True)
def road_outcome(cand, off_road, wrong_way, feasible, collide, on_road, fallback):
    """On-road flags and recovery order of N samples (``FrenetixPlanner._evaluate``), written
    to ``on_road`` (N,) and ``fallback`` (N,); returns how many of the checked samples are
    ever off the road and ever in an oncoming lane.

    ``cand`` (F,): the checked samples (increasing), ``off_road``, ``wrong_way`` (F, k) their
    flags at the checked steps; every other sample counts as bad at all k steps. A sample's
    steps are bad where either flag is set: on road when none is; fallback, for the feasible
    (``feasible`` (N,)) collision-free (not ``collide`` (N,)) ones, -first bad step (k when
    none) - bad steps / (k + 1), else inf."""
    num_n = on_road.size
    num_c, num_k = off_road.shape
    n_off = n_wrong = 0
    f = 0
    for i in range(num_n):
        if f < num_c and cand[f] == i:
            first, count, any_off, any_wrong = num_k, 0, False, False
            for j in range(num_k):
                bad = off_road[f, j] or wrong_way[f, j]
                any_off = any_off or off_road[f, j]
                any_wrong = any_wrong or wrong_way[f, j]
                if bad:
                    count += 1
                    if first == num_k:
                        first = j
            n_off += any_off
            n_wrong += any_wrong
            f += 1
        else:
            first, count = 0, num_k
        on_road[i] = count == 0
        if feasible[i] and not collide[i]:
            fallback[i] = -float(first) - float(count) / (num_k + 1.0)
        else:
            fallback[i] = np.inf
    return float(n_off), float(n_wrong)


@njit(cache=True, nogil=True, inline="always")
def _clip(x, lo, hi):
    """np.clip of a float: np.maximum, then np.minimum (NaN stays; np.clip(-0.0, 0.0, hi) is
    -0.0, as np.maximum's)."""
    return _minimum(_maximum(x, lo), hi)


@njit(cache=True, nogil=True)
def trajectory_points(s, d, v, tau, v_end, cap, ps, px, py, hd, start_dir_x, start_dir_y,
                      end_dir_x, end_dir_y, length, hd_rows, xy, step, moving, hd_path, v_all):
    """The chosen sample extended to the output horizon, its points and steps
    (``FrenetixPlanner._to_trajectory``), written in place.

    ``s``, ``d``, ``v`` (n,): the sample; ``tau`` (K,) the output times from now (K >= n);
    past the sample it drives on at ``v_end`` at its end offset. The path: stations ``ps``,
    vertices ``px``, ``py``, unwrapped heading ``hd`` (P,) (also as ``hd_rows`` (1, P)), end
    directions and ``length``. Out: ``xy`` (K, 2) the points at offset d along the normal
    (``path_frame``), ``step`` (K-1, 2) their differences, ``moving`` (K-1,) steps longer
    than 1e-6 m (hypot), ``hd_path`` (K,) the path heading at s clipped to [0, length]
    (``interp``), ``v_all`` (K,) the speeds clipped to [0, cap]."""
    n, num_k = s.size, tau.size
    s_all, d_all = np.empty(num_k), np.empty(num_k)
    for i in range(n):
        s_all[i], d_all[i], v_all[i] = s[i], d[i], _clip(v[i], 0.0, cap)
    for i in range(n, num_k):
        s_all[i] = s[n - 1] + v_end * (tau[i] - tau[n - 1])
        d_all[i], v_all[i] = d[n - 1], _clip(v_end, 0.0, cap)
    x, y, sin, cos = np.empty(num_k), np.empty(num_k), np.empty(num_k), np.empty(num_k)
    path_frame(s_all, ps, px, py, hd, start_dir_x, start_dir_y, end_dir_x, end_dir_y, x, y,
               sin, cos)
    for i in range(num_k):
        xy[i, 0] = x[i] - d_all[i] * sin[i]
        xy[i, 1] = y[i] + d_all[i] * cos[i]
    for i in range(num_k - 1):
        step[i, 0] = xy[i + 1, 0] - xy[i, 0]
        step[i, 1] = xy[i + 1, 1] - xy[i, 1]
        moving[i] = math.hypot(step[i, 0], step[i, 1]) > 1e-6
    clipped = np.empty(num_k)
    for i in range(num_k):
        clipped[i] = _clip(s_all[i], 0.0, length)
    interp(clipped, ps, hd_rows, hd_path.reshape(1, num_k))


@njit(cache=True, nogil=True)
def trajectory_headings(step_heading, moving, hd_path, out):
    """Output headings (K,) into ``out`` (``FrenetixPlanner._to_trajectory``): each point the
    heading of the step leaving it (``step_heading`` (K-1,), numpy's arctan2) where that step
    moves, else the path's ``hd_path`` (K,); the last point that of the last moving step; then
    ``np.unwrap``'s corrections (period 2 pi, numpy's mod, the +pi boundary, the cumulative
    sum in order)."""
    num_k = hd_path.size
    last = -1
    for i in range(num_k - 1):
        out[i] = step_heading[i] if moving[i] else hd_path[i]
        if moving[i]:
            last = i
    out[num_k - 1] = hd_path[num_k - 1]
    if last >= 0:
        out[num_k - 1] = out[last]
    period = 2.0 * math.pi
    high = period / 2.0
    low = -high
    acc = 0.0
    prev = out[0]
    for i in range(1, num_k):
        dd = out[i] - prev
        prev = out[i]
        ddmod = (dd - low) % period + low
        if ddmod == low and dd > 0.0:
            ddmod = high
        ph = ddmod - dd
        if abs(dd) < high:
            ph = 0.0
        acc = ph if i == 1 else acc + ph
        out[i] = out[i] + acc


@njit(cache=True, nogil=True)
def lowvel_gaps(s, ds, d, lon, feas, s_lo, s_hi, d_lo, d_hi, front, rear, half_w, sig_s, sig_d,
                dt, brake, min_gap, arg_s, arg_d, collide, unsafe):
    """Gap terms, collision and terminal-safety flags of the low-velocity samples
    (``frenetix_cost.prediction`` when every sample has its own lateral profile), in place.

    ``s``, ``ds`` (V*T, K): the longitudinal profiles; ``d`` (N, K): the samples' lateral
    profiles, sample n using longitudinal row ``lon[n]``; ``feas`` (F,): the samples whose
    lateral risk exponents are wanted; ``s_lo`` .. ``d_hi`` (K, M): the agents' extents; the
    ego rectangle and spreads as ``separable_gaps``.
    Out: ``arg_s`` (V*T, K, M), ``arg_d`` (F, K, M): the risk exponents (``axis_gap_terms``);
    ``collide`` (N,): some (step, agent) where the longitudinal gap is <= 0 and
    d_lo <= d + w/2, d - w/2 <= d_hi; ``unsafe`` (N,): some agent overlapping so at the last
    step that the end state cannot stop behind (``short_of_stopping``)."""
    num_s, num_k = s.shape
    num_m = s_lo.shape[1]
    num_n = d.shape[0]
    # Longitudinal gaps per profile, and the (step, agent) pairs each profile overlaps.
    far_s = np.empty(num_k)
    for k in range(num_k):
        far_s[k] = 7.1 * sig_s[k]
    pk = np.empty((num_s, num_k * num_m), np.int64)
    pm = np.empty((num_s, num_k * num_m), np.int64)
    n_pairs = np.zeros(num_s, np.int64)
    for a in range(num_s):
        n_p = 0
        for k in range(num_k):
            xa = s[a, k] + front
            xb = s[a, k] - rear
            for m in range(num_m):
                u = s_lo[k, m] - xa
                w = xb - s_hi[k, m]
                g = u if u >= w else w
                if not (g >= 0.0):
                    g = 0.0
                if g <= 0.0:
                    pk[a, n_p], pm[a, n_p] = k, m
                    n_p += 1
                if g > far_s[k]:
                    arg_s[a, k, m] = -50.0
                else:
                    q = g / sig_s[k]
                    q = q * q
                    arg_s[a, k, m] = -(q if q <= 50.0 else 50.0)
        n_pairs[a] = n_p
    short = _short_of_stopping(s, ds, s_lo, dt, brake, front, min_gap)
    last = num_k - 1
    for n in range(num_n):
        a = lon[n]
        hit = False
        for p in range(n_pairs[a]):
            k, m = pk[a, p], pm[a, p]
            if d_lo[k, m] <= d[n, k] + half_w and d[n, k] - half_w <= d_hi[k, m]:
                hit = True
                break
        collide[n] = hit
        bad = False
        for m in range(num_m):
            if short[a, m] and d_lo[last, m] <= d[n, last] + half_w \
                    and d[n, last] - half_w <= d_hi[last, m]:
                bad = True
                break
        unsafe[n] = bad
    for f in range(feas.size):
        n = feas[f]
        for k in range(num_k):
            xa = d[n, k] + half_w
            xb = d[n, k] - half_w
            for m in range(num_m):
                u = d_lo[k, m] - xa
                w = xb - d_hi[k, m]
                g = u if u >= w else w
                if not (g >= 0.0):
                    g = 0.0
                q = g / sig_d[k]
                q = q * q
                arg_d[f, k, m] = -(q if q <= 50.0 else 50.0)


@njit(cache=True, nogil=True)
def _pairwise_block(t, lo, n):
    """numpy's pairwise sum of t[lo:lo + n] for n <= 128: in order below 8, else eight partial
    sums combined as a tree, then the remainder in order."""
    if n < 8:
        r = 0.0
        for i in range(lo, lo + n):
            r += t[i]
        return r
    r0, r1, r2, r3 = t[lo], t[lo + 1], t[lo + 2], t[lo + 3]
    r4, r5, r6, r7 = t[lo + 4], t[lo + 5], t[lo + 6], t[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += t[lo + i]
        r1 += t[lo + i + 1]
        r2 += t[lo + i + 2]
        r3 += t[lo + i + 3]
        r4 += t[lo + i + 4]
        r5 += t[lo + i + 5]
        r6 += t[lo + i + 6]
        r7 += t[lo + i + 7]
        i += 8
    r = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        r += t[lo + i]
        i += 1
    return r


@njit(cache=True, nogil=True)
def _pairwise(t, n, seg_lo, seg_n, seg_state, vals):
    """numpy's pairwise sum of t[:n]: blocks of <= 128 as ``_pairwise_block``, longer runs
    split in halves (the first a multiple of 8) summed apart and added, evaluated with an
    explicit stack (``seg_*`` (S,) int64, ``vals`` (S,) float64 scratch: numba's cache does not
    keep recursive functions)."""
    sp, vp = 1, 0
    seg_lo[0], seg_n[0], seg_state[0] = 0, n, 0
    while sp > 0:
        top = sp - 1
        lo, m = seg_lo[top], seg_n[top]
        if m <= 128:
            sp -= 1
            vals[vp] = _pairwise_block(t, lo, m)
            vp += 1
            continue
        m2 = m // 2
        m2 -= m2 % 8
        if seg_state[top] == 0:
            seg_state[top] = 1
            seg_lo[sp], seg_n[sp], seg_state[sp] = lo, m2, 0
            sp += 1
        elif seg_state[top] == 1:
            seg_state[top] = 2
            seg_lo[sp], seg_n[sp], seg_state[sp] = lo + m2, m - m2, 0
            sp += 1
        else:
            sp -= 1
            vp -= 1
            vals[vp - 1] = vals[vp - 1] + vals[vp]
    return vals[0]


@njit(cache=True, nogil=True)
def risk_sums(rs, rd, rows, dt, out):
    """The low-velocity risk (``frenetix_cost.prediction``), into ``out`` (F,): the sum over
    steps and agents of ``rs[rows[f]] * rd[f]`` (rs (R, K, M), rd (F, K, M), numpy's
    exponentials), times ``dt``, summed as numpy sums the product over its last two axes (one
    pairwise sum over the K*M elements, added to 0.0)."""
    num_f, num_k, num_m = rd.shape
    buf = np.empty(num_k * num_m)
    seg_lo, seg_n, seg_state = np.empty(64, np.int64), np.empty(64, np.int64), np.empty(64, np.int64)
    vals = np.empty(64)
    for f in range(num_f):
        r = rows[f]
        j = 0
        for k in range(num_k):
            for m in range(num_m):
                buf[j] = rs[r, k, m] * rd[f, k, m]
                j += 1
        out[f] = (0.0 + _pairwise(buf, j, seg_lo, seg_n, seg_state, vals)) * dt
