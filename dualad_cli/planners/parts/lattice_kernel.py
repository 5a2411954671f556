"""Compiled kernel of the Lattice-IDM planner: the ego's Frenet coordinates on a lane chain.

Every step projects the ego onto each of its start lanes' chains (polylines of ~500 segments
at 0.25 m). ``Polyline.project`` does it with a dozen numpy calls over all segments, each a
temporary; for one point a loop is a few microseconds.

Exactness: the same IEEE operations in the same order as ``Polyline.project`` (the clamped
segment parameter, the squared distance, the first smallest distance wins, s and the signed
offset), so the result is bitwise equal (``tests/planners/test_lattice_kernel.py``).
Compiled once per machine (``cache=True``); ``nogil=True`` as the other kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def project_point(xy, s, px, py):
    """Arc length (m), signed lateral offset (m, positive left) and nearest segment index of
    the finite point (``px``, ``py``) on the polyline with vertices ``xy`` (P, 2) and vertex arc
    lengths ``s`` (P,): ``Polyline.project`` for one point."""
    best, best_k, best_t = math.inf, -1, 0.0
    best_ex, best_ey, best_bx, best_by, best_len2 = 0.0, 0.0, 0.0, 0.0, 0.0
    for k in range(xy.shape[0] - 1):
        ax, ay = xy[k, 0], xy[k, 1]
        bx, by = xy[k + 1, 0] - ax, xy[k + 1, 1] - ay
        len2 = max(bx * bx + by * by, 1e-12)
        dx, dy = px - ax, py - ay
        t = (dx * bx + dy * by) / len2
        t = min(max(t, 0.0), 1.0)
        ex = dx - t * bx
        ey = dy - t * by
        dist2 = ex * ex + ey * ey
        # np.argmin: the first smallest wins (finite points: no NaN distances).
        if dist2 < best or best_k < 0:
            best, best_k, best_t = dist2, k, t
            best_ex, best_ey, best_bx, best_by, best_len2 = ex, ey, bx, by, len2
    s_out = s[best_k] + best_t * math.sqrt(best_len2)
    cross = best_bx * best_ey - best_by * best_ex
    sign = 1.0 if cross > 0.0 else (-1.0 if cross < 0.0 else 0.0)  # np.sign
    return s_out, sign * math.sqrt(best), best_k


@njit(cache=True, nogil=True)
def bezier_points_ragged(sx, sy, s_cos, s_sin, ex, ey, e_cos, e_sin, w, w_start, num, out_start, out):
    """Points of R cubic Beziers from one start pose to R end poses (``bezier.cubic_bezier``:
    the same operations in the same order), Bezier r with ``num[r]`` points, written to
    ``out[out_start[r]:out_start[r] + num[r]]`` (``out``: (sum num, 2)).

    ``sx``, ``sy``, ``s_cos``, ``s_sin``: the start point and numpy's cosine and sine of its
    heading; ``ex``, ``ey``, ``e_cos``, ``e_sin`` (R,) the same of the end poses; ``w`` (4, W)
    the Bernstein weights, Bezier r's in columns ``w_start[r]:w_start[r] + num[r]``. Inner
    control points one third of the chord along each heading."""
    for r in range(ex.size):
        c = math.hypot(ex[r] - sx, ey[r] - sy) / 3.0
        p1x, p1y = sx + c * s_cos, sy + c * s_sin
        p2x, p2y = ex[r] - c * e_cos[r], ey[r] - c * e_sin[r]
        o, b = out_start[r], w_start[r]
        for i in range(num[r]):
            b0, b1, b2, b3 = w[0, b + i], w[1, b + i], w[2, b + i], w[3, b + i]
            out[o + i, 0] = b0 * sx + b1 * p1x + b2 * p2x + b3 * ex[r]
            out[o + i, 1] = b0 * sy + b1 * p1y + b2 * p2y + b3 * ey[r]


@njit(cache=True, nogil=True)
def spline_knots(xy, every):
    """The knots of the path smoothing (``LatticeIDMPlanner._spline_poses``): every
    ``every``-th point of ``xy`` (P, 2), the last point added unless the last kept one is close
    to it (``np.allclose``'s tolerances), points within 1e-6 m of their predecessor dropped.
    Returns the knots (n, 2) and their arc lengths (n,) from 0 (the same operations in the same
    order as the numpy code: ``np.hypot`` is libm's ``hypot``, ``np.cumsum`` sums in order)."""
    m = (xy.shape[0] + every - 1) // every
    last_x, last_y = xy[xy.shape[0] - 1, 0], xy[xy.shape[0] - 1, 1]
    kx, ky = xy[(m - 1) * every, 0], xy[(m - 1) * every, 1]
    close = (abs(kx - last_x) <= 1e-8 + 1e-5 * abs(last_x)
             and abs(ky - last_y) <= 1e-8 + 1e-5 * abs(last_y))
    n_all = m if (m >= 2 and close) else m + 1
    pts = np.empty((n_all, 2))
    for i in range(m):
        pts[i, 0], pts[i, 1] = xy[i * every, 0], xy[i * every, 1]
    if n_all > m:
        pts[m, 0], pts[m, 1] = last_x, last_y
    keep = np.empty(n_all, np.bool_)
    keep[0] = True
    n = 1
    for i in range(1, n_all):
        keep[i] = math.hypot(pts[i, 0] - pts[i - 1, 0], pts[i, 1] - pts[i - 1, 1]) > 1e-6
        n += keep[i]
    out = np.empty((n, 2))
    k = 0
    for i in range(n_all):
        if keep[i]:
            out[k, 0], out[k, 1] = pts[i, 0], pts[i, 1]
            k += 1
    s = np.empty(n)
    s[0] = 0.0
    acc = 0.0
    for i in range(1, n):
        d = math.hypot(out[i, 0] - out[i - 1, 0], out[i, 1] - out[i - 1, 1])
        acc = d if i == 1 else acc + d
        s[i] = acc
    return out, s


@njit(cache=True, nogil=True)
def obstacle_hits(pts, starts, ox, oy, o_cos, o_sin, reach_lon, reach_lat):
    """Whether each candidate's check points hit an obstacle box (``LatticeIDMPlanner._costs``).

    ``pts`` (P, 2) the check points of all candidates, candidate i owning the run from
    ``starts[i]`` to the next start (every run non-empty); the obstacles' centres ``ox``, ``oy``
    (K,), numpy's cosine and sine of their headings, and their reaches ``reach_lon`` =
    length / 2 + ego half width, ``reach_lat`` = width / 2 + ego half width (K,). A point hits
    when |lon| <= reach_lon and |lat| <= reach_lat in the obstacle's frame, lon = rx c + ry s,
    lat = -rx s + ry c (the numpy expression, operation by operation). Returns (C,) bool."""
    n = starts.size
    hit = np.zeros(n, np.bool_)
    for i in range(n):
        end = starts[i + 1] if i + 1 < n else pts.shape[0]
        for p in range(starts[i], end):
            for k in range(ox.size):
                rx = pts[p, 0] - ox[k]
                ry = pts[p, 1] - oy[k]
                lon = rx * o_cos[k] + ry * o_sin[k]
                lat = -rx * o_sin[k] + ry * o_cos[k]
                if abs(lon) <= reach_lon[k] and abs(lat) <= reach_lat[k]:
                    hit[i] = True
                    break
            if hit[i]:
                break
    return hit


@njit(cache=True, nogil=True)
def head_steps(pts, starts, n_head):
    """The steps between the first ``n_head`` check points of each candidate (``pts``,
    ``starts`` as in ``obstacle_hits``; a shorter run gives all its points): dx, dy, flat, with
    candidate i's ``h_i - 1`` steps from ``offsets[i]`` (``np.diff`` of each head), for numpy's
    ``arctan2`` and ``head_curvature``. Returns dx, dy (S,), offsets (C + 1,)."""
    n = starts.size
    offsets = np.empty(n + 1, np.int64)
    offsets[0] = 0
    for i in range(n):
        end = starts[i + 1] if i + 1 < n else pts.shape[0]
        offsets[i + 1] = offsets[i] + max(min(n_head, end - starts[i]) - 1, 0)
    dx = np.empty(offsets[n])
    dy = np.empty(offsets[n])
    for i in range(n):
        a = starts[i]
        for k in range(offsets[i + 1] - offsets[i]):
            dx[offsets[i] + k] = pts[a + k + 1, 0] - pts[a + k, 0]
            dy[offsets[i] + k] = pts[a + k + 1, 1] - pts[a + k, 1]
    return dx, dy, offsets


@njit(cache=True, nogil=True)
def head_curvature(dx, dy, heading, offsets):
    """Max |curvature| (1/m) of each candidate's head (``bezier.discrete_curvature`` then
    ``.max(-1, initial=0.0)``): heading change (wrapped to [-pi, pi), absolute) over the mean of
    the two step lengths, 0 where that mean is <= 1e-9 m. ``dx``, ``dy``, ``offsets`` from
    ``head_steps``, ``heading`` numpy's ``arctan2(dy, dx)``. NaN propagates as in ``np.max``.
    Returns (C,)."""
    n = offsets.size - 1
    out = np.empty(n)
    pi = np.pi
    for i in range(n):
        acc = 0.0
        for k in range(offsets[i], offsets[i + 1] - 1):
            dh = abs((heading[k + 1] - heading[k] + pi) % (2 * pi) - pi)
            ds = 0.5 * (math.hypot(dx[k + 1], dy[k + 1]) + math.hypot(dx[k], dy[k]))
            v = dh / ds if ds > 1e-9 else 0.0
            if v != v or (acc == acc and v > acc):
                acc = v
        out[i] = acc
    return out


@njit(cache=True, nogil=True)
def min_gap(pts, ax, ay, half_width, ego_half_width):
    """The smallest clearance (m) between the points ``pts`` (P, 2) and the agents at ``ax``,
    ``ay`` (K, K >= 1) of half widths ``half_width``: per agent the nearest point's distance
    (``np.hypot``, i.e. libm) minus its half width minus ``ego_half_width``, then the minimum
    over agents (``LatticeIDMPlanner._costs``' target-lane gap)."""
    best = math.inf
    for k in range(ax.size):
        d = math.inf
        for p in range(pts.shape[0]):
            h = math.hypot(pts[p, 0] - ax[k], pts[p, 1] - ay[k])
            if h < d or h != h:
                d = h
                if h != h:
                    break
        g = d - half_width[k] - ego_half_width
        if g < best or g != g:
            best = g
            if g != g:
                break
    return best


@njit(cache=True, nogil=True)
def agents_in_range(x, y, vx, vy, kind, is_static, vehicle_kind, cx, cy, obstacle_range, stopped_speed):
    """The agents that steer the lattice (``LatticeIDMPlanner._costs``): within
    ``obstacle_range`` (m) of (``cx``, ``cy``) (``np.hypot`` of the offsets, i.e. libm), the
    obstacles (static kinds, ``is_static[kind]``, and vehicles slower than ``stopped_speed``)
    and the moving vehicles, as ascending indices into the (M,) agent arrays (``np.flatnonzero``
    of the numpy masks)."""
    n = x.size
    obst = np.empty(n, np.int64)
    moving = np.empty(n, np.int64)
    n_obst = n_moving = 0
    for i in range(n):
        if not math.hypot(x[i] - cx, y[i] - cy) < obstacle_range:
            continue
        vehicle = kind[i] == vehicle_kind
        speed = math.hypot(vx[i], vy[i])
        if is_static[kind[i]] or (vehicle and speed < stopped_speed):
            obst[n_obst] = i
            n_obst += 1
        if vehicle and speed >= stopped_speed:
            moving[n_moving] = i
            n_moving += 1
    return obst[:n_obst], moving[:n_moving]


@njit(cache=True, nogil=True)
def polyline_steps(xy):
    """``Polyline.from_xy``'s arithmetic but the headings: the points of ``xy`` (P, 2) kept
    (a step of <= 1e-9 m, ``np.hypot``, i.e. libm, drops the later point), their steps dx, dy
    (K-1,) and arc lengths (K,) from 0 (``np.cumsum`` sums in order). Returns (kept (K, 2), dx,
    dy, s); the caller takes the headings from numpy's ``arctan2(dy, dx)`` and handles K < 2."""
    n = xy.shape[0]
    keep = np.empty(n, np.bool_)
    k = 0
    for i in range(n):
        keep[i] = i == 0 or math.hypot(xy[i, 0] - xy[i - 1, 0], xy[i, 1] - xy[i - 1, 1]) > 1e-9
        k += keep[i]
    out = np.empty((k, 2))
    j = 0
    for i in range(n):
        if keep[i]:
            out[j, 0], out[j, 1] = xy[i, 0], xy[i, 1]
            j += 1
    m = max(k - 1, 0)
    dx, dy, s = np.empty(m), np.empty(m), np.empty(k)
    if k:
        s[0] = 0.0
    acc = 0.0
    for i in range(m):
        dx[i] = out[i + 1, 0] - out[i, 0]
        dy[i] = out[i + 1, 1] - out[i, 1]
        seg = math.hypot(dx[i], dy[i])
        acc = seg if i == 0 else acc + seg
        s[i + 1] = acc
    return out, dx, dy, s
