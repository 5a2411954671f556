"""Compiled kernels of the Frenetix-style sampler's Cartesian and road checks, used by
``frenetix_feasibility`` and ``planners.frenetix``.

The checks are a chain of elementwise steps over L samples x K time steps (~400 x 31 per call):
as numpy operations each step is a full (L, K) temporary, and on this kind of machine the ~25
temporaries cost more than the arithmetic. Here they are fused into loops that stop a sample at
its first failing step and run the road check only for samples that pass the Cartesian one.

Exactness: the kernels do the same IEEE operations, in the same order, as the numpy code they
replace (``np.remainder`` as Python's float ``%``, floor and truncation, ``sin``/``cos``/``hypot``
of the C library, which numpy's loops also use here), so every flag and value is bitwise equal (``tests/planners/test_frenetix_kernel.py`` checks it with
``==``). ``arctan2`` stays in numpy: its vectorised loop rounds differently from the C library's.

Compiled once per machine (``cache=True``); ``nogil=True`` as the other kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualad_cli.fp_kernels import cmul
from dualad_cli.planners.parts.route_kernel import nearest_of_four


@njit(cache=True, nogil=True)
def sample_steps(fx, fy, fsin, fcos, rows, d, drows, dt, px, py, dx, dy, speed):
    """Rear-axle points and steps of L samples, written in place.

    ``fx``, ``fy``, ``fsin``, ``fcos`` (R, K): the path frame (``FrenetixPlanner._path_frame``)
    at each longitudinal profile's s; sample l uses row ``rows[l]`` of them and row
    ``drows[l]`` of the lateral profiles ``d`` (D, K).
    Out: ``px``, ``py`` (L, K) = x - d sin, y + d cos; ``dx``, ``dy`` (L, K-1) their steps;
    ``speed`` (L, K-1) = hypot(dx, dy) / dt (m/s)."""
    num_l, num_k = px.shape
    for i in range(num_l):
        r, q = rows[i], drows[i]
        for k in range(num_k):
            px[i, k] = fx[r, k] - d[q, k] * fsin[r, k]
            py[i, k] = fy[r, k] + d[q, k] * fcos[r, k]
        for k in range(num_k - 1):
            ax = px[i, k + 1] - px[i, k]
            ay = py[i, k + 1] - py[i, k]
            dx[i, k] = ax
            dy[i, k] = ay
            speed[i, k] = math.hypot(ax, ay) / dt


@njit(cache=True, nogil=True)
def cartesian_ok(speed, heading, dt, kappa_max, max_yaw_rate):
    """Feasibility (L,) of the samples' steps: ``speed``, ``heading`` (L, K-1) from
    ``sample_steps`` and ``np.arctan2``. Between two moving steps (both > 0.5 m/s: headings of
    standing steps are noise) the yaw rate wrap(heading change) / dt must stay within
    ``max_yaw_rate`` and the curvature yaw rate / speed within ``kappa_max``."""
    num_l, num_s = speed.shape
    ok = np.ones(num_l, np.bool_)
    two_pi = 2.0 * math.pi
    for i in range(num_l):
        for k in range(num_s - 1):
            if not (speed[i, k + 1] > 0.5 and speed[i, k] > 0.5):
                continue
            # Python's float % is numpy's remainder (fmod, then the sign fix); on [0, 2 pi)
            # it is the identity (fmod returns such a dividend unchanged, no sign fix).
            a = heading[i, k + 1] - heading[i, k] + math.pi
            if not (a >= 0.0 and a < two_pi):
                a = a % two_pi
            yaw = a - math.pi
            yaw = yaw / dt
            kappa = yaw / max(speed[i, k + 1], 1e-3)
            if not (abs(kappa) <= kappa_max) or not (abs(yaw) <= max_yaw_rate):
                ok[i] = False
                break
    return ok


@njit(cache=True, nogil=True)
def road_flags(idx, px, py, speed, heading, rows, d, drows, ks, path_heading, lon_c, lat_c,
               origin_x, origin_y, cell, grid, dir_lo, dir_hi, off_road, wrong_way):
    """Off-road and wrong-way flags (F, k) of the samples ``idx`` (F,) at the steps ``ks`` (k,),
    written in place (``RoadCheck.bad_steps``, which documents the check).

    ``px``, ``py`` (L, K): rear axles; ``speed``, ``heading`` (L, K-1): the steps; ``d`` (D, K):
    the lateral profiles, sample l using row ``drows[l]``; ``lon_c``, ``lat_c`` (4,): the box
    corners about the rear axle; ``grid`` (X, Y) the drivable raster with its ``origin`` and
    ``cell``. What depends only on the longitudinal profile (row ``rows[l]``) comes per
    profile and checked step, (R, k): the path heading at s (``path_heading``, for standing
    poses) and the oncoming-free lateral extent ``dir_lo``, ``dir_hi`` at the centre."""
    nx, ny = grid.shape
    for f in range(idx.size):
        i = idx[f]
        r, q = rows[i], drows[i]
        for j in range(ks.size):
            k = ks[j]
            if speed[i, k - 1] > 0.5:
                ang = heading[i, k - 1]
            else:
                ang = path_heading[r, j]
            cos, sin = math.cos(ang), math.sin(ang)
            bad = False
            for c in range(4):
                cx = px[i, k] + lon_c[c] * cos - lat_c[c] * sin
                cy = py[i, k] + lon_c[c] * sin + lat_c[c] * cos
                # Floor as a float first: a NaN or huge value is simply outside.
                gx = np.floor((cx - origin_x) / cell)
                gy = np.floor((cy - origin_y) / cell)
                if not (gx >= 0.0 and gy >= 0.0 and gx < nx and gy < ny) \
                        or not grid[np.int64(gx), np.int64(gy)]:
                    bad = True
                    break
            off_road[f, j] = bad
            wrong_way[f, j] = (d[q, k] < dir_lo[r, j] - 1e-6) or (d[q, k] > dir_hi[r, j] + 1e-6)


@njit(cache=True, nogil=True)
def axis_gap_terms(x, lo, hi, ahead, behind, sigma, over, arg):
    """Overlap flags and risk exponents along one Frenet axis, written in place
    (``frenetix_cost.axis_gaps``, which documents them).

    ``x`` (A, K): the ego's reference coordinate, its rectangle [x - behind, x + ahead]; ``lo``,
    ``hi`` (K, M): the agents' extents; ``sigma`` (K,): the risk spread, or empty for no risk.
    Out: ``over`` (A, K, M) gap <= 0 and ``arg`` (A, K, M) -min((gap / sigma)^2, 50), the
    exponent of the risk factor (exp stays in numpy: its vectorised loop rounds differently
    from the C library's), with gap = max(lo - (x + ahead), (x - behind) - hi, 0)."""
    num_a, num_k = x.shape
    num_m = lo.shape[1]
    risk = sigma.size > 0
    for a in range(num_a):
        for k in range(num_k):
            xa = x[a, k] + ahead
            xb = x[a, k] - behind
            for m in range(num_m):
                u = lo[k, m] - xa
                v = xb - hi[k, m]
                g = u if u >= v else v
                if not (g >= 0.0):
                    g = 0.0
                over[a, k, m] = g <= 0.0
                if risk:
                    q = g / sigma[k]
                    q = q * q
                    arg[a, k, m] = -(q if q <= 50.0 else 50.0)


@njit(cache=True, nogil=True)
def _segment_lengths(x, y, first):
    """Per vertex v of the concatenated lines: the length of segment v .. v+1 (GEOS
    ``Coordinate::distance``, sqrt(dx^2 + dy^2)) and the running sum of the lengths before it
    along its line (the measure at v, summed in GEOS's order); the last vertex of a line holds
    the line's length (``Length::ofLine``) as its measure."""
    seg = np.zeros(x.size)
    start = np.zeros(x.size)
    for i in range(first.size - 1):
        total = 0.0
        for v in range(first[i], first[i + 1] - 1):
            dx = x[v] - x[v + 1]
            dy = y[v] - y[v + 1]
            seg[v] = math.sqrt(dx * dx + dy * dy)
            start[v] = total
            total += seg[v]
        start[first[i + 1] - 1] = total
    return seg, start


#: Segments per block of ``_segment_blocks``' bounding boxes.
_BLOCK = 8
#: Margin (m) of a block's distance bound over the nearest segment so far: far above the
#: rounding of either distance (~1e-10 m at map coordinates), so a skipped block holds no
#: segment as near as the nearest so far.
_BLOCK_MARGIN = 1e-6


@njit(cache=True, nogil=True)
def _segment_blocks(x, y, first):
    """Bounding boxes (B, 4: x min, y min, x max, y max) of the lines' segments in blocks of
    ``_BLOCK`` (line i's segment v in block ``block0[i] + (v - first[i]) // _BLOCK``), and
    ``block0`` (L + 1,)."""
    num_l = first.size - 1
    block0 = np.zeros(num_l + 1, np.int64)
    for i in range(num_l):
        n_seg = max(first[i + 1] - first[i] - 1, 0)
        block0[i + 1] = block0[i] + (n_seg + _BLOCK - 1) // _BLOCK
    box = np.empty((block0[num_l], 4))
    for i in range(num_l):
        lo, hi = first[i], first[i + 1]
        for b in range(block0[i + 1] - block0[i]):
            v0 = lo + b * _BLOCK
            v1 = min(v0 + _BLOCK, hi - 1)  # the block's last vertex
            x0, y0, x1, y1 = x[v0], y[v0], x[v0], y[v0]
            for v in range(v0 + 1, v1 + 1):
                x0, y0 = min(x0, x[v]), min(y0, y[v])
                x1, y1 = max(x1, x[v]), max(y1, y[v])
            j = block0[i] + b
            box[j, 0], box[j, 1], box[j, 2], box[j, 3] = x0, y0, x1, y1
    return box, block0


@njit(cache=True, nogil=True, inline="always")
def _segment_candidate(x, y, seg, start, v, px, py, measure, min_dist):
    """One step of GEOS's ``LengthIndexedLine::project`` loop: segment v's distance to the
    point and, when strictly below ``min_dist``, its measure; returns (measure, min_dist)."""
    ax, ay, bx, by = x[v], y[v], x[v + 1], y[v + 1]
    # Distance::pointToSegment
    if ax == bx and ay == by:
        ex, ey = px - ax, py - ay
        dist = math.sqrt(ex * ex + ey * ey)
    else:
        len2 = (bx - ax) * (bx - ax) + (by - ay) * (by - ay)
        r = ((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / len2
        if r <= 0.0:
            ex, ey = px - ax, py - ay
            dist = math.sqrt(ex * ex + ey * ey)
        elif r >= 1.0:
            ex, ey = px - bx, py - by
            dist = math.sqrt(ex * ex + ey * ey)
        else:
            s = ((ay - py) * (bx - ax) - (ax - px) * (by - ay)) / len2
            dist = abs(s) * math.sqrt(len2)
    if not (dist < min_dist):
        return measure, min_dist
    # LineSegment::projectionFactor and LengthIndexOfPoint::segmentNearestMeasure (a
    # zero-length segment's factor is +-inf or NaN: its measure is its start either way)
    if ax == bx and ay == by:
        frac = 0.0
    elif px == ax and py == ay:
        frac = 0.0
    elif px == bx and py == by:
        frac = 1.0
    else:
        dx, dy = bx - ax, by - ay
        frac = ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)
    if frac <= 0.0:
        seg_measure = start[v]
    elif frac <= 1.0:
        seg_measure = start[v] + frac * seg[v]
    else:
        seg_measure = start[v] + seg[v]
    if seg_measure > -1.0:
        return seg_measure, dist
    return measure, min_dist


@njit(cache=True, nogil=True)
def _geos_project(x, y, seg, start, lo, hi, px, py, box, b0):
    """GEOS ``LengthIndexedLine::project`` (shapely's ``line_locate_point``) of the point (px, py)
    on the line of vertices lo .. hi-1: the measure of the first segment strictly nearest.

    The segments are visited in order, a block of them (``_segment_blocks``: its boxes from
    ``box[b0]`` on) skipped when its box lies farther than the nearest segment so far plus
    ``_BLOCK_MARGIN``: none of its segments could be strictly nearer, so the first nearest
    segment and its measure are GEOS's."""
    min_dist = math.inf
    measure = -1.0
    for b in range((hi - 1 - lo + _BLOCK - 1) // _BLOCK):
        v0 = lo + b * _BLOCK
        if min_dist < math.inf:
            j = b0 + b
            ex = max(box[j, 0] - px, 0.0, px - box[j, 2])
            ey = max(box[j, 1] - py, 0.0, py - box[j, 3])
            if math.sqrt(ex * ex + ey * ey) > min_dist + _BLOCK_MARGIN:
                continue
        for v in range(v0, min(v0 + _BLOCK, hi - 1)):
            measure, min_dist = _segment_candidate(x, y, seg, start, v, px, py, measure, min_dist)
    return measure


@njit(cache=True, nogil=True)
def _geos_interpolate(x, y, seg, start, lo, hi, length):
    """GEOS ``LengthIndexedLine::extractPoint`` (shapely's ``line_interpolate_point``) at a
    distance ``length`` >= 0 along the line of vertices lo .. hi-1."""
    if length <= 0.0:
        return x[lo], y[lo]
    for v in range(lo, hi - 1):
        if start[v] + seg[v] > length:
            frac = (length - start[v]) / seg[v]
            if frac <= 0.0:
                return x[v], y[v]
            if frac >= 1.0:
                return x[v + 1], y[v + 1]
            return (x[v + 1] - x[v]) * frac + x[v], (y[v + 1] - y[v]) * frac + y[v]
    return x[hi - 1], y[hi - 1]


@njit(cache=True, nogil=True)
def lane_chords(vx, vy, first, lane, px, py, ahead, out):
    """The chord over ``ahead`` metres of each probe's lane at the probe, written to ``out`` (H, 4)
    as x0, y0, x1, y1 (``direction_extent``: shapely's ``line_locate_point``, ``length`` and two
    ``line_interpolate_point`` calls, with GEOS's operations in GEOS's order, so bitwise equal).

    ``vx``, ``vy``: the lanes' baseline vertices, concatenated, lane i at ``first[i]`` ..
    ``first[i + 1]`` - 1 (at least two each); probe h (``px[h]``, ``py[h]``) lies in lane
    ``lane[h]``. The chord starts at the probe's projection, moved back so that it ends at the
    baseline's end at most: a = min(at, max(length - ahead, 0))."""
    seg, start = _segment_lengths(vx, vy, first)
    box, block0 = _segment_blocks(vx, vy, first)
    for h in range(px.size):
        lo, hi = first[lane[h]], first[lane[h] + 1]
        at = _geos_project(vx, vy, seg, start, lo, hi, px[h], py[h], box, block0[lane[h]])
        length = start[hi - 1]
        a = min(at, max(length - ahead, 0.0))
        out[h, 0], out[h, 1] = _geos_interpolate(vx, vy, seg, start, lo, hi, a)
        out[h, 2], out[h, 3] = _geos_interpolate(vx, vy, seg, start, lo, hi, a + ahead)


@njit(cache=True, nogil=True)
def agent_corners_frenet(x, y, vx, vy, cos, sin, half_l, half_w, t, grid, origin_x, origin_y,
                         cell, max_ix, max_iy, a_re, a_im, ab_re, ab_im, seg_len, seg_len2,
                         seg_s0, path_length, cx, cy, s, d, far):
    """The corners of M agents' boxes predicted at constant velocity over K time steps, and
    their Frenet coordinates on the path (``frenetix_cost.predicted_boxes``: ``box_corners`` of
    the translated centres, then ``PathProjector.project_complex``), written in place.

    Inputs: the agents' centres ``x``, ``y`` (M,) m, velocities ``vx``, ``vy`` (M,) m/s (0 for
    objects), numpy's ``cos``, ``sin`` of their headings (M,), half length and width (M,) m;
    the times ``t`` (K,) s; the projector's raster and padded segment arrays
    (``PathProjector.kernel_args``).
    Out, (K, M, 4) each, corners FL, RL, RR, FR: ``cx``, ``cy`` the corner, ``s``, ``d`` its arc
    length and signed offset on the path, ``far`` its cell outside the projector's band (s, d
    to be replaced, as the projector does after extending the ends).

    Returns True when some s lies within 1e-9 m of an end of the path (0 or ``path_length``):
    only then has ``route.extend_ends`` anything to do.
    """
    num_k, num_m = t.size, x.size
    at_end = False
    for k in range(num_k):
        for m in range(num_m):
            # box_corners: x + lon cos - lat sin, y + lon sin + lat cos of the centre at t.
            px = x[m] + vx[m] * t[k]
            py = y[m] + vy[m] * t[k]
            for c in range(4):
                lon = half_l[m] if c == 0 or c == 3 else -half_l[m]
                lat = half_w[m] if c < 2 else -half_w[m]
                zr = px + lon * cos[m] - lat * sin[m]
                zi = py + lon * sin[m] + lat * cos[m]
                cx[k, m, c], cy[k, m, c] = zr, zi
                # PathProjector.project_complex: the cell's vertex, the four segments around
                # it, the first smallest distance wins (np.argmin).
                ix = min(max(int((zr - origin_x) / cell), 0), max_ix)
                iy = min(max(int((zi - origin_y) / cell), 0), max_iy)
                g = grid[ix, iy]
                far[k, m, c] = g < 0
                base = max(g, 2)
                best_j, best_d2, best_t, best_rr, best_ri = nearest_of_four(
                    zr, zi, base, a_re, a_im, ab_re, ab_im, seg_len2)
                sk = seg_s0[best_j] + best_t * seg_len[best_j]
                _, side = cmul(ab_re[best_j], -ab_im[best_j], best_rr, best_ri)
                s[k, m, c] = sk
                d[k, m, c] = math.copysign(math.sqrt(best_d2), side)
                if abs(sk - 0.0) < 1e-9 or abs(sk - path_length) < 1e-9:
                    at_end = True
    return at_end


@njit(cache=True, nogil=True)
def quintic_rows(c0, c1, c2, c3, c4, c5, uu, p2, p3, p4, p5, rows, out):
    """Quintics c0 + c1 u + c2 u^2 + c3 u^3 + c4 u^4 + c5 u^5 of N samples, written to ``out``
    (N, K), summed left to right as numpy's expression (``frenet_sampling.quintic``).

    ``c0``, ``c1``, ``c2``: shared coefficients; ``c3``, ``c4``, ``c5`` (N,) per sample; ``uu``
    (R, K) the clamped parameter per distinct row and ``p2`` .. ``p5`` (R, K) numpy's powers of
    it (``**``: numpy's power loop rounds differently from the C library's ``pow``); sample n
    uses row ``rows[n]``."""
    num_n, num_k = out.shape
    for n in range(num_n):
        r = rows[n]
        for k in range(num_k):
            out[n, k] = (c0 + c1 * uu[r, k] + c2 * p2[r, k] + c3[n] * p3[r, k]
                         + c4[n] * p4[r, k] + c5[n] * p5[r, k])
