"""Compiled per-step kernels of the IDM planner, used by ``planners.idm`` (and, through
``idm_profile`` and ``trajectory_on_path``, by Lattice-IDM).

``corner_frenet`` does, in one call, what ``project_ego_and_agents`` did with a dozen small numpy
calls per step: the corners of the boxes near the ego, their projection on the path with
``PathProjector``'s raster and segments, and (``strip_select``) the arc-length extent of each
box's part inside the corridor strip (``idm.strip_extent``). ``idm_steps`` is the forward-Euler
IDM loop of ``idm_profile`` (with ``box_gap``, ``quad_distance``, ``ego_quad``),
``poses_on_path`` the rear-axle poses of ``trajectory_on_path``. A step of ~50 boxes is a few
microseconds here, where the array version pays ~100 us of dispatch per numpy call chain.

Bit for bit the numpy code: every product and sum is the one numpy evaluates, in its order.
Complex products go through ``fp_kernels.cmul``, which fuses as numpy's array loop does.
``tests/planners/test_idm_kernel.py`` checks the kernel against the numpy code with ``==``.
The extension beyond the path ends (``route.extend_ends``) and the far points stay with the
caller, in numpy, on the same arrays as before.

Compiled once per machine (``cache=True``); ``nogil=True`` as ``sim.agents_kernel``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualad_cli.fp_kernels import cmul
from dualad_cli.planners.parts.route_kernel import nearest_of_four


#: Box corners FL, RL, RR, FR as multiples of (length/2, width/2) (``geometry.box_corners``' order).
_LON = (1.0, -1.0, -1.0, 1.0)
_LAT = (1.0, 1.0, -1.0, -1.0)


#: Relative margin around the occupancy radius inside which numpy's complex ``abs`` decides
#: whether a box is near (its SIMD loop rounds neither as ``hypot`` nor as the naive square
#: root; both are within 4e-16 of it relatively, far inside this margin).
NEAR_MARGIN = 1e-12


@njit(cache=True, nogil=True)
def corner_frenet(zc_re, zc_im, radius, given, near, x, y, heading, length, width, grid,
                  origin_x, origin_y, cell, max_ix, max_iy, a_re, a_im, ab_re, ab_im, seg_len,
                  seg_len2, seg_s0, seg_heading, path_length, pts, s, d, hd, far):
    """The boxes near the ego, then the ego centre and their corners projected on the path
    (``PathProjector.project_complex``).

    Inputs: ego centre (``zc_re``, ``zc_im``) m and the occupancy ``radius`` (m); the agents'
    centres ``x``, ``y``, ``heading``, ``length``, ``width`` (N,) (m, rad); the projector's raster
    ``grid`` (int64, padded vertex index or -1), origin, cell size and largest cell indices, and
    its padded per-segment arrays (start point, direction, length, squared length, start arc
    length, heading).

    ``near``: with ``given`` the K indices of the near boxes (numpy's ``abs(z - zc) < radius``,
    taken by the caller); else a buffer (N,) this kernel fills with them: a box is near when the
    distance of its centre is below the radius. A distance within ``NEAR_MARGIN`` of the radius
    is not decided here (numpy's complex ``abs`` rounds differently): the kernel then returns
    K = -1 and writes nothing else, and the caller passes numpy's ``near``.

    Outputs, written in place, 1 + 4K entries (the ego centre first, then FL, RL, RR, FR of
    each box): the points ``pts`` (complex), arc length ``s``, signed offset ``d``, the
    segment heading ``hd`` and ``far`` (the point's cell lies outside the band: its s, d,
    heading are to be replaced by nan, inf, nan, as the projector does after extending the
    ends). The corners are numpy's centre + exp(i heading) (lon + i lat): numpy's exp(i h) is
    (cos h, sin h) of libm here, and the product is ``cmul``.

    Returns (K, at_end): at_end is True when a point's s lies within 1e-9 m of an end of the
    path (0 or ``path_length``): only then has ``route.extend_ends`` anything to do.
    """
    if given:
        k_near = near.size
    else:
        k_near = 0
        lo, hi = radius * (1.0 - NEAR_MARGIN), radius * (1.0 + NEAR_MARGIN)
        for a in range(x.size):
            dx, dy = x[a] - zc_re, y[a] - zc_im
            r = math.sqrt(dx * dx + dy * dy)
            if r < lo:
                near[k_near] = a
                k_near += 1
            elif r <= hi:
                return -1, False
    pts[0] = complex(zc_re, zc_im)
    at_end = False
    for k in range(k_near):
        a = near[k]
        c_h, s_h = math.cos(heading[a]), math.sin(heading[a])
        for c in range(4):
            # local = length (0.5 lon) + 1j width (0.5 lat): numpy's (a + (+-0)) and b.
            lr, li = length[a] * (0.5 * _LON[c]), width[a] * (0.5 * _LAT[c])
            er, ei = cmul(c_h, s_h, lr, li)
            pts[1 + 4 * k + c] = complex(x[a] + er, y[a] + ei)
    for m in range(1 + 4 * k_near):
        zr, zi = pts[m].real, pts[m].imag
        ix = int((zr - origin_x) / cell)
        iy = int((zi - origin_y) / cell)
        ix = min(max(ix, 0), max_ix)
        iy = min(max(iy, 0), max_iy)
        g = grid[ix, iy]
        far[m] = g < 0
        base = max(g, 2)
        # The four segments around the cell's vertex; the first smallest distance wins
        # (np.argmin).
        best_j, best_d2, best_t, best_rr, best_ri = nearest_of_four(
            zr, zi, base, a_re, a_im, ab_re, ab_im, seg_len2)
        s[m] = seg_s0[best_j] + best_t * seg_len[best_j]
        # Im(conj(ab) r): the side of the segment.
        _, side = cmul(ab_re[best_j], -ab_im[best_j], best_rr, best_ri)
        d[m] = math.copysign(math.sqrt(best_d2), side)
        hd[m] = seg_heading[best_j]
        if abs(s[m] - 0.0) < 1e-9 or abs(s[m] - path_length) < 1e-9:
            at_end = True
    return k_near, at_end


@njit(cache=True, nogil=True)
def strip_select(s, d, far, half_width, s_lo, s_hi, sel):
    """The boxes that meet the corridor strip and their parts' arc-length extent, in place.

    ``s``, ``d``: the (1 + 4K,) projections of ``corner_frenet`` (ego centre first), after
    ``extend_ends``; the ``far`` points get s = nan, d = inf first (the projector's outside).
    A box meets the strip when its corners are not all on one side (``min d <= w`` and
    ``max d >= -w``) and its part inside |d| <= half_width is not empty; a box with a corner
    outside the band misses it (``idm.strip_extent``'s ``bad`` rows). For the m boxes that meet
    it, in box order: ``sel[:m]`` their box indices, ``s_lo[:m]``, ``s_hi[:m]`` the extent (m)
    as ``strip_extent`` computes it. Returns m and whether any box's corners straddled the
    strip (the first test, before the clipping).
    """
    for m in range(s.size):
        if far[m]:
            s[m], d[m] = np.nan, np.inf
    count = 0
    straddle = False
    for k in range((s.size - 1) // 4):
        b = 1 + 4 * k
        dmin, dmax = d[b], d[b]
        finite = np.isfinite(d[b])
        for c in range(1, 4):
            dmin = min(dmin, d[b + c])
            dmax = max(dmax, d[b + c])
            finite = finite and np.isfinite(d[b + c])
        if not (dmin <= half_width and dmax >= -half_width):
            continue
        straddle = True
        if not finite:
            continue
        lo, hi = math.inf, -math.inf
        for c in range(4):
            n = b + (c + 1) % 4
            sc, dc = s[b + c], d[b + c]
            if abs(dc) <= half_width:
                lo, hi = min(lo, sc), max(hi, sc)
            dd, ds = d[n] - dc, s[n] - sc
            if dd != 0.0:  # an edge parallel to the strip crosses nothing
                t_hi = (half_width - dc) / dd
                t_lo = (-half_width - dc) / dd
                if 0.0 <= t_hi <= 1.0:
                    v = sc + t_hi * ds
                    lo, hi = min(lo, v), max(hi, v)
                if 0.0 <= t_lo <= 1.0:
                    v = sc + t_lo * ds
                    lo, hi = min(lo, v), max(hi, v)
        if lo < math.inf:
            s_lo[count], s_hi[count], sel[count] = lo, hi, k
            count += 1
    return count, straddle


@njit(cache=True, nogil=True)
def obstacle_fields(m, sel, near, s, d, pts, s_lo, kind_static, kind, vx, vy, heading,
                    keep_corners, speed, hdg, corners, world, frenet_s, frenet_d, world_c):
    """What ``idm._record`` stores of the m boxes ``strip_select`` kept, in place.

    ``sel[:m]`` their rows among the near boxes, ``near`` those rows' agent indices; ``s``,
    ``d``, ``pts``: the (1 + 4K,) projections and corners (ego centre first); ``s_lo[:m]`` their
    strip entries (m). Writes ``speed`` (|v| = hypot(vx, vy), 0 for a static kind:
    ``kind_static[kind]``), ``hdg`` (rad); with ``keep_corners`` each box's Frenet corners
    ``frenet_s``/``frenet_d`` (m, 4) and world corners ``world_c`` (m, 4) complex, ``world``
    = its row and ``corners`` = its row when its strip entry lies more than 1e-9 m beyond its
    lowest corner s (a tilted box whose polygon distance can be shorter), else -1 (both -1
    without ``keep_corners``). Returns the largest such reach (m), -inf when none is tilted.
    """
    reach = -math.inf
    for i in range(m):
        a = near[sel[i]]
        speed[i] = 0.0 if kind_static[kind[a]] else math.hypot(vx[a], vy[a])
        hdg[i] = heading[a]
        if not keep_corners:
            corners[i] = world[i] = -1
            continue
        b = 1 + 4 * sel[i]
        lowest = s[b]
        for c in range(4):
            frenet_s[i, c], frenet_d[i, c], world_c[i, c] = s[b + c], d[b + c], pts[b + c]
            lowest = min(lowest, s[b + c])
        ext = s_lo[i] - lowest
        world[i] = i
        if ext > 1e-9:
            corners[i] = i
            reach = max(reach, ext)
        else:
            corners[i] = -1
    return reach


@njit(cache=True, nogil=True)
def poses_on_path(path_s, path_x, path_y, path_heading, progress, interpolate_heading, offset,
                  x, y, heading):
    """Rear-axle poses at centre progress along a path (``idm.trajectory_on_path``), in place.

    ``path_s``, ``path_x``, ``path_y``, ``path_heading``: the path's vertices (P,), m and rad;
    ``progress`` (T,) m, clamped to [0, length]; ``offset``: rear axle to centre (m). Writes
    ``x``, ``y``, ``heading`` (T,). The segment is the last vertex at or before the progress
    (``searchsorted(side="right") - 1``, at most the last segment); with
    ``interpolate_heading`` the heading runs linearly towards the next vertex's, the difference
    wrapped into [-pi, pi) (``geometry.wrap_angle``).
    """
    last = path_s.size - 2
    length = path_s[-1]
    for n in range(progress.size):
        q = min(max(progress[n], 0.0), length)
        i = np.searchsorted(path_s, q, side="right") - 1
        i = min(i, last)
        f = (q - path_s[i]) / max(path_s[i + 1] - path_s[i], 1e-12)
        hd = path_heading[i]
        if interpolate_heading:
            hd = hd + f * ((path_heading[i + 1] - hd + np.pi) % (2.0 * np.pi) - np.pi)
        x[n] = path_x[i] + f * (path_x[i + 1] - path_x[i]) - offset * math.cos(hd)
        y[n] = path_y[i] + f * (path_y[i + 1] - path_y[i]) - offset * math.sin(hd)
        heading[n] = hd


@njit(cache=True, nogil=True)
def quad_distance(a, b):
    """Euclidean distance (m) between two convex quadrilaterals that do not overlap, given by
    their corners (8,) (x0, y0, .., x3, y3): the nearest vertex-edge pair either way."""
    best = math.inf
    for w in range(2):
        p, q = (a, b) if w == 0 else (b, a)
        for i in range(0, 8, 2):
            px, py = p[i], p[i + 1]
            for j in range(0, 8, 2):
                k = (j + 2) % 8
                ax, ay = q[j], q[j + 1]
                ex, ey = q[k] - ax, q[k + 1] - ay
                l2 = ex * ex + ey * ey
                t = ((px - ax) * ex + (py - ay) * ey) / l2 if l2 > 0.0 else 0.0
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                dx, dy = ax + t * ex - px, ay + t * ey - py
                dd = dx * dx + dy * dy
                if dd < best:
                    best = dd
    return math.sqrt(best)


@njit(cache=True, nogil=True)
def ego_quad(x, y, heading, half_length, half_width):
    """Corners (8,) (FL, RL, RR, FR as x, y) of the ego box centred at (x, y), heading (rad)."""
    c, s = math.cos(heading), math.sin(heading)
    out = np.empty(8)
    for n in range(4):
        lon, lat = _LON[n], _LAT[n]
        out[2 * n] = x + lon * half_length * c - lat * half_width * s
        out[2 * n + 1] = y + lon * half_length * s + lat * half_width * c
    return out


@njit(cache=True, nogil=True)
def box_gap(front, back, half_width, fs, fd):
    """Polygon distance (m) between the ego box [back, front] x [-w, w] in Frenet coordinates
    and a box given by its Frenet corners ``fs``, ``fd`` (4,) s and d, which must not overlap it:
    the minimum over the box corners' distances to the ego rectangle and the ego corners'
    distances to the box edges (the two polygons' nearest features)."""
    best = math.inf
    for i in range(4):
        s, d = fs[i], fd[i]
        dx = back - s if s < back else (s - front if s > front else 0.0)
        dy = abs(d) - half_width
        dd = dx * dx + (dy * dy if dy > 0.0 else 0.0)
        if dd < best:
            best = dd
    for c in range(4):
        ps = front if c < 2 else back
        pd = half_width if c % 2 == 0 else -half_width
        for i in range(4):
            k = (i + 1) % 4
            a_s, a_d = fs[i], fd[i]
            es, ed = fs[k] - a_s, fd[k] - a_d
            l2 = es * es + ed * ed
            t = ((ps - a_s) * es + (pd - a_d) * ed) / l2 if l2 > 0.0 else 0.0
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            qx, qy = a_s + t * es - ps, a_d + t * ed - pd
            dd = qx * qx + qy * qy
            if dd < best:
                best = dd
    return math.sqrt(best)


@njit(cache=True, nogil=True)
def stable_order(key):
    """The permutation (n,) int64 that sorts ``key`` (n,): numpy's ``argsort(kind="stable")``
    (equal keys keep their order, NaN last), by insertion (n is a handful of obstacles)."""
    n = key.size
    order = np.empty(n, np.int64)
    for i in range(n):
        k = key[i]
        j = i
        # Move up while the key before is greater (k < it, or it is NaN and k is not).
        while j > 0 and (k < key[order[j - 1]] or (key[order[j - 1]] != key[order[j - 1]]
                                                   and k == k)):
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
    return order


@njit(cache=True, nogil=True)
def trajectory_samples(path_s, path_x, path_y, path_heading, progress, interpolate_heading,
                       offset, t0, dt, speed, v_max, t, x, y, heading, v):
    """``idm.trajectory_on_path``'s arrays, in place: the rear-axle poses of ``poses_on_path``,
    the times t0 + dt i (numpy's ``t0 + dt * arange``) and the speeds clipped to [0, ``v_max``]
    as ``np.clip`` does it (NaN kept, -0.0 kept: only x < 0 and x > v_max move)."""
    poses_on_path(path_s, path_x, path_y, path_heading, progress, interpolate_heading, offset,
                  x, y, heading)
    for i in range(progress.size):
        t[i] = t0 + dt * float(i)
        sv = speed[i]
        if sv < 0.0:
            sv = 0.0
        if sv > v_max:
            sv = v_max
        v[i] = sv


@njit(cache=True, nogil=True)
def idm_steps(p0, v0, s_lo_in, s_hi_in, spd_in, hdg_in, corners_in, world_in, frenet_s, frenet_d, world_xy,
              reach, path_s, path_heading, path_x, path_y, path_turn, path_length, v_target,
              speed_cap, half_length, half_width, dt, s0, headway, accel_max, decel_max, delta,
              num_samples, horizon, max_speed, two, curved_gap_rad, polygon_gap, use_world,
              ego_heading0,
              use_heading0, ego_x0, ego_y0, ego_h0, use_pose0, progress, speed):
    """``idm.idm_profile``'s forward-Euler loop, same arithmetic in the same order.

    Obstacles (n,) in any order (taken in ``s_lo`` order here, ``stable_order``): extent
    ``s_lo``/``s_hi`` (m), ``spd`` (m/s),
    ``hdg`` (rad), ``corners``/``world`` the row of their Frenet (``frenet_s``/``frenet_d``,
    (K, 4)) and world corners (``world_xy`` (K, 8)), -1 for none. Path vertices (P,):
    ``path_s``, ``path_heading``, ``path_x``, ``path_y``, ``path_turn`` (unwrapped headings).
    ``use_world``: the Euclidean gap on curves (``path_xy`` given); ``use_heading0`` /
    ``use_pose0``: the real ego's heading / centre pose at the first step. Writes ``progress``
    and ``speed`` (num_samples + 1,); returns (gap, lead speed) of the first step.

    ``two`` is 2.0, passed at run time: Python's ``x ** 2`` is libm's pow(x, 2.0), which
    differs from x * x in the last bit for about 1 in 1000 values, and LLVM rewrites a pow by the
    constant 2.0 as x * x.
    """
    ab2 = 2.0 * math.sqrt(accel_max * decel_max)
    v_des = max(v_target, 1e-3)
    cap = min(speed_cap, max_speed)
    lookahead = v_target * horizon
    end_margin = half_width if polygon_gap else 0.0
    n_obs = s_lo_in.size
    order = stable_order(s_lo_in)
    s_lo, s_hi, spd, hdg = np.empty(n_obs), np.empty(n_obs), np.empty(n_obs), np.empty(n_obs)
    corners, world = np.empty(n_obs, np.int64), np.empty(n_obs, np.int64)
    for i in range(n_obs):
        j = order[i]
        s_lo[i], s_hi[i], spd[i], hdg[i] = s_lo_in[j], s_hi_in[j], spd_in[j], hdg_in[j]
        corners[i], world[i] = corners_in[j], world_in[j]
    p, v = p0, v0
    progress[0], speed[0] = p, v
    first_gap, first_speed = math.inf, 0.0
    for n in range(num_samples):
        front, back = p + half_length, p - half_length
        end = p + lookahead
        if end > path_length:
            end = path_length
        end += end_margin
        j_best = -1
        gap = math.inf
        if polygon_gap:
            for j in range(n_obs):
                if s_hi[j] < back:
                    continue
                g = s_lo[j] - front
                if s_lo[j] > end or g - reach > gap:
                    break
                if g < 0.0:
                    g = 0.0
                elif corners[j] >= 0:
                    g = box_gap(front, back, half_width, frenet_s[corners[j]], frenet_d[corners[j]])
                if g < gap or (g == gap and spd[j] < spd[j_best]):
                    gap, j_best = g, j
            if j_best >= 0 and gap > 0.0 and use_world and world[j_best] >= 0:
                k0 = np.searchsorted(path_s, p, side="right") - 1
                k1 = np.searchsorted(path_s, s_lo[j_best], side="right") - 1
                k0, k1 = (k0 if k0 >= 0 else 0), (k1 if k1 >= 0 else 0)
                if abs(path_turn[k1] - path_turn[k0]) > curved_gap_rad:
                    if n == 0 and use_pose0:
                        box = ego_quad(ego_x0, ego_y0, ego_h0, half_length, half_width)
                    else:
                        kk = k0 if k0 < path_x.size - 1 else path_x.size - 2
                        f = (p - path_s[kk]) / ((path_s[kk + 1] - path_s[kk]) or 1.0)
                        f = 0.0 if f < 0.0 else (1.0 if f > 1.0 else f)
                        box = ego_quad(path_x[kk] + f * (path_x[kk + 1] - path_x[kk]),
                                       path_y[kk] + f * (path_y[kk + 1] - path_y[kk]),
                                       path_heading[kk], half_length, half_width)
                    gap = quad_distance(box, world_xy[world[j_best]])
        else:
            for j in range(n_obs):
                if s_hi[j] < back:
                    continue
                if s_lo[j] <= end:
                    j_best = j
                    # Overlapping obstacles (gap 0) tie: the slowest is the lead.
                    while j + 1 < n_obs and s_lo[j + 1] <= front and s_lo[j + 1] <= end:
                        j += 1
                        if s_hi[j] >= back and spd[j] < spd[j_best]:
                            j_best = j
                    gap = s_lo[j_best] - front
                    if gap < 0.0:
                        gap = 0.0
                break
        lead_v = 0.0
        if j_best >= 0:
            if spd[j_best] > 0.0:
                if n == 0 and use_heading0:
                    ego_hd = ego_heading0
                else:
                    k = np.searchsorted(path_s, p, side="right") - 1
                    ego_hd = path_heading[k if k >= 0 else 0]
                lead_v = spd[j_best] * math.cos(hdg[j_best] - ego_hd)
            s_alpha = gap if gap > s0 else s0
        else:
            gap = path_length - p  # free road: the path end, l_rear = length / 2
            s_alpha = gap - half_length if gap - half_length > s0 else s0
        if n == 0:
            first_gap, first_speed = gap, lead_v
        s_star = s0 + v * headway + v * (v - lead_v) / ab2
        dv = accel_max * (1.0 - (v / v_des) ** delta - (s_star / s_alpha) ** two)
        dv = -decel_max if dv < -decel_max else (accel_max if dv > accel_max else dv)
        p += v * dt
        v += dv * dt
        v = 0.0 if v < 0.0 else (cap if v > cap else v)
        progress[n + 1] = p
        speed[n + 1] = v
    return first_gap, first_speed


@njit(cache=True, nogil=True)
def corridor_boxes(zc_re, zc_im, radius, x, y, heading, length, width, grid, origin_x, origin_y,
                   cell, max_ix, max_iy, a_re, a_im, ab_re, ab_im, seg_len, seg_len2, seg_s0,
                   seg_heading, path_length, half_width, kind_static, kind, vx, vy, keep_corners):
    """``corner_frenet``, ``strip_select`` and ``obstacle_fields`` in one call, as
    ``idm.project_ego_and_agents`` chains them (the same functions in the same order, buffers
    allocated here: one dispatch instead of three on the per-step path).

    Returns (done, p0, m, s_lo (m,), s_hi (m,), speed (m,), heading (m,), corners (m,), world (m,),
    frenet_s, frenet_d (m or 0, 4), world corners (m or 0, 4) complex, reach). ``done`` is False,
    with nothing else meaningful, when a box centre lies within ``NEAR_MARGIN`` of the radius
    (numpy's ``abs`` decides) or a projection lands on a path end (``extend_ends`` is numpy's):
    the caller then takes the three calls one by one. ``m`` is -1 when no box straddles the
    strip (nothing to record)."""
    n_agents = x.size
    n = 4 * n_agents + 1
    pts = np.empty(n, np.complex128)
    s, d, hd = np.empty(n), np.empty(n), np.empty(n)
    far = np.empty(n, np.bool_)
    near = np.empty(n_agents, np.int64)
    k, at_end = corner_frenet(zc_re, zc_im, radius, False, near, x, y, heading, length, width,
                              grid, origin_x, origin_y, cell, max_ix, max_iy, a_re, a_im, ab_re,
                              ab_im, seg_len, seg_len2, seg_s0, seg_heading, path_length, pts, s,
                              d, hd, far)
    none_1 = np.empty(0)
    none_i = np.empty(0, np.int64)
    none_2 = np.empty((0, 4))
    none_c = np.empty((0, 4), np.complex128)
    if k < 0 or at_end:
        return (False, 0.0, 0, none_1, none_1, none_1, none_1, none_i, none_i, none_2, none_2,
                none_c, 0.0)
    n = 4 * k + 1
    pts, s, d, far = pts[:n], s[:n], d[:n], far[:n]
    s_lo, s_hi = np.empty(k), np.empty(k)
    sel = np.empty(k, np.int64)
    m, straddle = strip_select(s, d, far, half_width, s_lo, s_hi, sel)
    p0 = s[0]
    if not straddle:
        return (True, p0, -1, none_1, none_1, none_1, none_1, none_i, none_i, none_2, none_2,
                none_c, 0.0)
    speed, hdg = np.empty(m), np.empty(m)
    corners, world = np.empty(m, np.int64), np.empty(m, np.int64)
    rows = m if keep_corners else 0
    fs, fd, fw = np.empty((rows, 4)), np.empty((rows, 4)), np.empty((rows, 4), np.complex128)
    reach = obstacle_fields(m, sel, near, s, d, pts, s_lo, kind_static, kind, vx, vy, heading,
                            keep_corners, speed, hdg, corners, world, fs, fd, fw)
    return True, p0, m, s_lo[:m], s_hi[:m], speed, hdg, corners, world, fs, fd, fw, reach
