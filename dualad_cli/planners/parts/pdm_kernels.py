"""Compiled kernels of PDM-Closed's proposal unroll (``pdm_closed._unroll_tuplan``).

The unroll advances 15 IDM proposals over 80 steps and, every second step, searches each
proposal's leading object: the candidates meeting its path's corridor ahead of it, the nearest
by polygon distance from the ego box at its pose. As array operations that is a few hundred
numpy calls per step on arrays of 15 x 50; here it is one loop over proposals x candidates.

Every kernel performs the floating-point operations of the numpy code it replaces, in the same
order (``Polyline.interpolate``, ``np.interp``, ``box_corners``, the numpy ``quad_distances``
of ``tests/planners/reference/pdm_closed_v1.py``, ``boxes_intersect``), so the results are identical bit for bit and no tie between two
candidates or proposals can resolve differently (``tests/planners/test_pdm_kernels.py``
compares them with ``==``). Only operations numba and numpy evaluate identically are used
(+, -, *, /, sqrt, sin, cos); the IDM update with its ``** 10`` stays in numpy, whose ``pow``
rounds differently from numba's.

Paths are packed flat: path j's vertices are rows ``off[j]:off[j + 1]`` of ``s`` (V,) arc
length (m), ``xy`` (V, 2) and ``hd`` (V,) the unwrapped heading (rad); ``plen`` (J,) is each
path's length. Proposal p runs on path ``path_of[p]``. Boxes are (4, 2) corners FL, RL, RR, FR.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualad_cli.fp_kernels import cmul, segment_distance, svml_pow8
from dualad_cli.planners.parts.route_kernel import nearest_of_four


@njit(cache=True, nogil=True)
def _interp(x, xp, fp):
    """``np.interp(x, xp, fp)`` of one value, as numpy's compiled loop computes it."""
    n = xp.size
    if x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    j = np.searchsorted(xp, x, side="right") - 1
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if np.isnan(out):
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if np.isnan(out) and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@njit(cache=True, nogil=True)
def path_pose(x, s, xy, hd, length, out):
    """Rear-axle pose (x, y, heading) at arc length ``x`` (m) on one path, written to ``out``
    (3,): ``Polyline.interpolate``'s point and ``np.interp`` of the unwrapped heading, both
    at ``x`` clipped to [0, length] (``PDMClosedPlanner._poses_along``)."""
    c = min(max(x, 0.0), length)
    n = s.size
    i = min(max(np.searchsorted(s, c, side="right") - 1, 0), n - 2)
    seg = s[i + 1] - s[i]
    f = (c - s[i]) / seg if seg > 0 else 0.0
    out[0] = xy[i, 0] + f * (xy[i + 1, 0] - xy[i, 0])
    out[1] = xy[i, 1] + f * (xy[i + 1, 1] - xy[i, 1])
    out[2] = _interp(c, s, hd)


@njit(cache=True, nogil=True)
def poses_along(progress, path_of, off, s, xy, hd, plen, out):
    """Poses (P, K, 3) at the progress (P, K) m of each proposal on its path, into ``out``:
    ``path_pose`` of each, its vertex search walking from the previous pose's vertex (a
    proposal's progress moves a few vertices per step) instead of bisecting. The walk ends at
    the vertex the bisection finds (the last one with arc length <= the clipped progress), so
    the poses are ``path_pose``'s bit for bit."""
    for p in range(progress.shape[0]):
        j = path_of[p]
        a, b = off[j], off[j + 1]
        sj, xyj, hdj = s[a:b], xy[a:b], hd[a:b]
        n = b - a
        length = plen[j]
        last = -1  # the last vertex with arc length <= c (-1: none)
        for k in range(progress.shape[1]):
            c = min(max(progress[p, k], 0.0), length)
            if c != c:  # NaN: numpy's search puts it after every vertex
                last = n - 1
            while last + 1 < n and sj[last + 1] <= c:
                last += 1
            while last >= 0 and sj[last] > c:
                last -= 1
            i = min(max(last, 0), n - 2)
            seg = sj[i + 1] - sj[i]
            f = (c - sj[i]) / seg if seg > 0 else 0.0
            o = out[p, k]
            o[0] = xyj[i, 0] + f * (xyj[i + 1, 0] - xyj[i, 0])
            o[1] = xyj[i, 1] + f * (xyj[i + 1, 1] - xyj[i, 1])
            # _interp(c, sj, hdj) with its search index ``last``.
            if c < sj[0]:
                o[2] = hdj[0]
            elif c > sj[n - 1]:
                o[2] = hdj[n - 1]
            elif last == n - 1 or sj[last] == c:
                o[2] = hdj[last]
            else:
                slope = (hdj[last + 1] - hdj[last]) / (sj[last + 1] - sj[last])
                v = slope * (c - sj[last]) + hdj[last]
                if np.isnan(v):
                    v = slope * (c - sj[last + 1]) + hdj[last + 1]
                    if np.isnan(v) and hdj[last] == hdj[last + 1]:
                        v = hdj[last]
                o[2] = v


@njit(cache=True, nogil=True)
def _box(x, y, heading, length, width, out):
    """``box_corners`` of one box (centre x, y) into ``out`` (4, 2)."""
    c, sn = np.cos(heading), np.sin(heading)
    hl, hw = length / 2.0, width / 2.0
    lon = (hl, -hl, -hl, hl)
    lat = (hw, hw, -hw, -hw)
    for k in range(4):
        out[k, 0] = x + lon[k] * c - lat[k] * sn
        out[k, 1] = y + lon[k] * sn + lat[k] * c


@njit(cache=True, nogil=True)
def _point_segment_d2(px, py, ax, ay, bx, by):
    """Squared distance (m^2) from a point to a segment: the projection parameter clamped to
    [0, 1], as the reference's numpy ``_point_segment_d2``."""
    ex, ey = bx - ax, by - ay
    l2 = ex * ex + ey * ey
    t = ((px - ax) * ex + (py - ay) * ey) / (l2 if l2 > 0.0 else 1.0)
    t = min(max(t, 0.0), 1.0)
    rx = ax + t * ex - px
    ry = ay + t * ey - py
    return rx * rx + ry * ry


@njit(cache=True, nogil=True)
def _separated_on(nx, ny, a, b):
    """Whether boxes a, b (4, 2) are strictly separated along the axis (nx, ny)."""
    a_lo, a_hi = np.inf, -np.inf
    b_lo, b_hi = np.inf, -np.inf
    for k in range(4):
        pa = a[k, 0] * nx + a[k, 1] * ny
        pb = b[k, 0] * nx + b[k, 1] * ny
        a_lo, a_hi = min(a_lo, pa), max(a_hi, pa)
        b_lo, b_hi = min(b_lo, pb), max(b_hi, pb)
    return a_hi < b_lo or b_hi < a_lo


@njit(cache=True, nogil=True)
def boxes_meet(a, b):
    """``pdm_scorer.boxes_intersect`` of two boxes (4, 2): the separating-axis test on the two
    edge normals of each; touching counts."""
    return not (_separated_on_edges(a, a, b) or _separated_on_edges(b, a, b))


@njit(cache=True, nogil=True)
def _separated_on_edges(box, a, b):
    """Whether a, b (4, 2) are strictly separated along a normal of ``box``'s first two edges."""
    for e in range(2):
        ex, ey = box[e + 1, 0] - box[e, 0], box[e + 1, 1] - box[e, 1]
        if _separated_on(-ey, ex, a, b):
            return True
    return False


@njit(cache=True, nogil=True)
def quad_distance(a, b):
    """The reference's numpy ``quad_distances`` of two convex quadrilaterals (4, 2): 0 where they meet,
    else the least vertex-edge distance either way (m)."""
    if boxes_meet(a, b):
        return 0.0
    best = np.inf
    for k in range(4):
        for e in range(4):
            n = (e + 1) % 4
            best = min(best, _point_segment_d2(a[k, 0], a[k, 1], b[e, 0], b[e, 1], b[n, 0], b[n, 1]))
            best = min(best, _point_segment_d2(b[k, 0], b[k, 1], a[e, 0], a[e, 1], a[n, 0], a[n, 1]))
    return np.sqrt(best)


@njit(cache=True, nogil=True)
def quad_distance_table(a, b, out):
    """``quad_distance`` of every box of ``a`` (P, 4, 2) and every one of ``b`` (M, 4, 2) into
    ``out`` (P, M)."""
    for p in range(a.shape[0]):
        for q in range(b.shape[0]):
            out[p, q] = quad_distance(a[p], b[q])


@njit(cache=True, nogil=True)
def lead_candidates(pos, path_of, meet, s_c, corners, red_meet, red_s, off, s, xy, hd, plen,
                    rear_to_center, length, width, pose, ego_box, gap, red_ahead):
    """One lead-search step of ``_unroll_tuplan`` before the red lights' distances.

    ``pos`` (P,) progress (m); ``meet`` (J, M) bool, ``s_c`` (J, M) m: the objects of the current
    forecast map meeting each path's corridor and their centres' progress; ``corners``
    (M, 4, 2) their boxes; ``red_meet``, ``red_s`` (J, R): the same for red connectors. A
    candidate is ahead when its progress exceeds the proposal's. When any proposal has one,
    every proposal's ``pose`` (P, 3) and ``ego_box`` (P, 4, 2) (its box at that pose) are
    written, and ``gap`` (P, M + R) gets, for objects ahead, the polygon distance (m) from the
    ego box, or for boxes far beyond a row's least one a lower bound of it (see below; inf
    where no object is ahead; red columns are left for the caller). ``red_ahead`` (P, R) is
    written. Returns whether any candidate (object or red) is ahead of any proposal."""
    num_p, m = pos.size, meet.shape[1]
    num_r = red_meet.shape[1]
    any_ahead = False
    for p in range(num_p):
        j = path_of[p]
        for r in range(num_r):
            red_ahead[p, r] = red_meet[j, r] and red_s[j, r] > pos[p]
            any_ahead = any_ahead or red_ahead[p, r]
        for q in range(m):
            any_ahead = any_ahead or (meet[j, q] and s_c[j, q] > pos[p])
    gap[:] = np.inf
    if not any_ahead:
        pose[:] = 0.0
        return False
    # Only each row's least gap and its first column matter (lead_update's argmin). A box
    # whose bounding box lies farther from the ego box's than U + 1e-6 (1 + U) m, U an exact
    # gap of the row, is farther than the least gap by far more than either distance's
    # rounding: it gets that bounding-box distance (a lower bound of its gap, above the least)
    # instead of its exact gap, and the argmin and its value are those of the exact gaps.
    bound = np.empty(m)
    for p in range(num_p):
        j = path_of[p]
        a, b = off[j], off[j + 1]
        path_pose(pos[p], s[a:b], xy[a:b], hd[a:b], plen[j], pose[p])
        h = pose[p, 2]
        _box(pose[p, 0] + rear_to_center * np.cos(h), pose[p, 1] + rear_to_center * np.sin(h), h,
             length, width, ego_box[p])
        ex_lo, ex_hi, ey_lo, ey_hi = np.inf, -np.inf, np.inf, -np.inf
        for c in range(4):
            ex_lo, ex_hi = min(ex_lo, ego_box[p, c, 0]), max(ex_hi, ego_box[p, c, 0])
            ey_lo, ey_hi = min(ey_lo, ego_box[p, c, 1]), max(ey_hi, ego_box[p, c, 1])
        first, first_bound = -1, np.inf
        for q in range(m):
            if meet[j, q] and s_c[j, q] > pos[p]:
                ox_lo, ox_hi, oy_lo, oy_hi = np.inf, -np.inf, np.inf, -np.inf
                for c in range(4):
                    ox_lo, ox_hi = min(ox_lo, corners[q, c, 0]), max(ox_hi, corners[q, c, 0])
                    oy_lo, oy_hi = min(oy_lo, corners[q, c, 1]), max(oy_hi, corners[q, c, 1])
                dx = max(ox_lo - ex_hi, ex_lo - ox_hi, 0.0)
                dy = max(oy_lo - ey_hi, ey_lo - oy_hi, 0.0)
                bound[q] = np.sqrt(dx * dx + dy * dy)
                if first < 0 or bound[q] < first_bound:
                    first, first_bound = q, bound[q]
        if first < 0:
            continue
        upper = quad_distance(ego_box[p], corners[first])
        gap[p, first] = upper
        limit = upper + 1e-6 * (1.0 + upper)
        for q in range(m):
            if q != first and meet[j, q] and s_c[j, q] > pos[p]:
                gap[p, q] = bound[q] if bound[q] > limit else quad_distance(ego_box[p], corners[q])
    return True


@njit(cache=True, nogil=True)
def lead_update(gap, pos, pose_heading, speed, heading, num_objects, path_end, half_length,
                n_frac, carry, lead_p, lead_v, lead_rear):
    """The lead state from one step's gaps (P, M + R) (``_unroll_tuplan``), into ``lead_p``,
    ``lead_v``, ``lead_rear`` (P,).

    The lead is the first column of least gap (np.argmin); with a finite gap its progress is
    pos + gap and its speed, for an object, |v| cos(psi_obj - psi_pose) (``speed``, ``heading``
    (M,)), without one the path end (``path_end`` (P,)) with rear length ``half_length``.
    ``carry`` (within the proposal horizon): tuplan's one lead array per path and step, so a
    field a proposal does not set (the speed after a red light or free road, the rear length
    after a lead) keeps the value the previous proposal of its path (``n_frac`` proposals per
    path, lateral-major) left, 0 for the first; else unset fields are 0."""
    num_p, cols = gap.shape
    cur_v, cur_r = 0.0, 0.0
    for p in range(num_p):
        if p % n_frac == 0:
            cur_v, cur_r = 0.0, 0.0
        j, g = 0, np.inf
        if cols:
            g = gap[p, 0]
            for q in range(1, cols):
                if gap[p, q] < g:
                    j, g = q, gap[p, q]
        has = np.isfinite(g)
        new_v, new_r = np.nan, np.nan
        if has and j < num_objects:
            new_v = speed[j] * np.cos(heading[j] - pose_heading[p])
        if not has:
            new_r = half_length
        lead_p[p] = pos[p] + g if has else path_end[p]
        if carry:
            if not np.isnan(new_v):
                cur_v = new_v
            if not np.isnan(new_r):
                cur_r = new_r
            lead_v[p], lead_rear[p] = cur_v, cur_r
        else:
            lead_v[p] = 0.0 if np.isnan(new_v) else new_v
            lead_rear[p] = 0.0 if np.isnan(new_r) else new_r


# ---------------------------------------------------------------------------- projection
#: Segments per block of ``locate_setup``'s bounding boxes.
LOCATE_BLOCK = 8


@njit(cache=True, nogil=True)
def locate_setup(line, box, start):
    """Per-path tables of ``locate_on_path``: ``box`` (B, 4) x_min, y_min, x_max, y_max of each
    block of ``LOCATE_BLOCK`` segments of ``line`` (V, 2), and ``start`` (V - 1,) the in-order
    sum of the segment lengths before each segment (GEOS's running measure)."""
    nseg = line.shape[0] - 1
    acc = 0.0
    for k in range(nseg):
        start[k] = acc
        lx, ly = line[k, 0] - line[k + 1, 0], line[k, 1] - line[k + 1, 1]
        acc += np.sqrt(lx * lx + ly * ly)
    for b in range(box.shape[0]):
        lo, hi = b * LOCATE_BLOCK, min((b + 1) * LOCATE_BLOCK, nseg)
        box[b, 0], box[b, 1] = np.inf, np.inf
        box[b, 2], box[b, 3] = -np.inf, -np.inf
        for v in range(lo, hi + 1):
            box[b, 0], box[b, 1] = min(box[b, 0], line[v, 0]), min(box[b, 1], line[v, 1])
            box[b, 2], box[b, 3] = max(box[b, 2], line[v, 0]), max(box[b, 3], line[v, 1])


def locate_tables(line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``locate_setup``'s tables of ``line`` (V, 2), V >= 2: block boxes (B, 4), starts (V - 1,)."""
    line = np.ascontiguousarray(line, dtype=float)
    nseg = line.shape[0] - 1
    box = np.empty((-(-nseg // LOCATE_BLOCK), 4))
    start = np.empty(nseg)
    locate_setup(line, box, start)
    return box, start


# error_model="numpy": a degenerate closest segment (the two coinciding vertices of a lane join,
# kept as tuplan keeps them) divides 0 by 0, which must give NaN and land on the segment's end
# below, as in GEOS, not raise ZeroDivisionError.
@njit(cache=True, nogil=True, error_model="numpy")
def locate_on_path(line, box, start, pts, out):
    """shapely's ``line_locate_point(LineString(line), points)`` (GEOS's project), bit for bit:
    arc length (m) along ``line`` (V, 2) of the closest point to each of ``pts`` (M, 2), into
    ``out`` (M,). ``box``, ``start``: ``locate_setup``'s tables.

    The float operations of ``metrics.locate.locate_on_line``: GEOS's Distance::pointToSegment
    over the segments in order, the first strictly smallest wins, the measure the in-order sum
    of the segment lengths before it plus the clamped projection factor times its length.
    Blocks of segments that cannot hold the winner are skipped: an upper bound U of the least
    distance is the least distance to the segments of the block with the nearest bounding box;
    a block whose bounding box lies farther than U + 1e-6 (1 + U) m (far beyond the rounding of
    either distance) holds no segment at or below the least distance, so the in-order scan of
    the other blocks finds the same first smallest segment."""
    nseg = line.shape[0] - 1
    nb = box.shape[0]
    lb = np.empty(nb)
    for i in range(pts.shape[0]):
        px, py = pts[i, 0], pts[i, 1]
        # Lower bounds per block, and the block with the nearest bounding box.
        near_b, near_lb = 0, np.inf
        for b in range(nb):
            dx = max(box[b, 0] - px, 0.0, px - box[b, 2])
            dy = max(box[b, 1] - py, 0.0, py - box[b, 3])
            lb[b] = np.sqrt(dx * dx + dy * dy)
            if lb[b] < near_lb:
                near_b, near_lb = b, lb[b]
        upper = np.inf
        for k in range(near_b * LOCATE_BLOCK, min((near_b + 1) * LOCATE_BLOCK, nseg)):
            upper = min(upper, segment_distance(px, py, line[k, 0], line[k, 1], line[k + 1, 0],
                                                 line[k + 1, 1]))
        limit = upper + 1e-6 * (1.0 + upper)
        best, best_k = np.inf, -1
        for b in range(nb):
            if lb[b] > limit:
                continue
            for k in range(b * LOCATE_BLOCK, min((b + 1) * LOCATE_BLOCK, nseg)):
                d = segment_distance(px, py, line[k, 0], line[k, 1], line[k + 1, 0], line[k + 1, 1])
                if d < best:
                    best, best_k = d, k
        if best_k < 0:
            out[i] = 0.0
            continue
        best_start = start[best_k]
        ax, ay = line[best_k, 0], line[best_k, 1]
        bx, by = line[best_k + 1, 0], line[best_k + 1, 1]
        lx, ly = ax - bx, ay - by
        ln = np.sqrt(lx * lx + ly * ly)
        if px == ax and py == ay:
            f = 0.0
        elif px == bx and py == by:
            f = 1.0
        else:
            dx, dy = bx - ax, by - ay
            f = ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)
        # f <= 0: the start; f <= 1: inside; else (also NaN, a degenerate segment): the end.
        if f <= 0.0:
            out[i] = best_start
        elif f <= 1.0:
            out[i] = best_start + f * ln
        else:
            out[i] = best_start + ln


@njit(cache=True, nogil=True)
def boxes_meet_pairs(a, b, out):
    """``boxes_meet`` of the pairs a[k], b[k] (K, 4, 2) into ``out`` (K,) bool."""
    for k in range(a.shape[0]):
        out[k] = boxes_meet(a[k], b[k])


# ---------------------------------------------------------------------------- the unroll step
@njit(cache=True, nogil=True)
def idm_update(k, pw, state, idm, nonnegative, prog, vel):
    """One batch-IDM step of ``_unroll_tuplan`` for every proposal, in place.

    ``state`` (5, P): progress (m), speed (m/s), lead progress (m), lead speed (m/s), lead rear
    length (m); ``pw`` (P,) numpy's ``min(v / v_des, 10) ** exponent`` at this step's speed (its
    ``pow`` rounds differently from numba's, so the caller computes it); ``idm`` (7,): s0 (m),
    T (s), 2 sqrt(a b) (m/s^2), a, b (m/s^2), dt (s), the speed cap (m/s). The new progress and
    speed go to ``prog[:, k]``, ``vel[:, k]`` (P, K+1). The float operations of the array code:
    s* = s0 + v T + v (v - v_lead) / 2 sqrt(ab); s_alpha = max(p_lead - p - l_rear, s0);
    dv = a (1 - pw - (s*/s_alpha)^2) clipped to [-b, a]; p += dt v; v = min(v + dt dv, cap)."""
    min_gap, headway, ab2, a_max, b_max, dt, cap = idm[0], idm[1], idm[2], idm[3], idm[4], idm[5], idm[6]
    for p in range(state.shape[1]):
        pos, v = state[0, p], state[1, p]
        s_star = min_gap + v * headway + v * (v - state[3, p]) / ab2
        s_alpha = max(state[2, p] - pos - state[4, p], min_gap)
        q = s_star / s_alpha
        dv = a_max * (1.0 - pw[p] - q * q)
        dv = min(max(dv, -b_max), a_max)
        pos = pos + dt * v
        v = min(v + dt * dv, cap)
        if nonnegative:
            v = max(v, 0.0)
        state[0, p], state[1, p] = pos, v
        prog[p, k], vel[p, k] = pos, v


@njit(cache=True, nogil=True)
def unroll_step(k, update, f, carry, pw, state, path_of, meet, s_c, corners, red_meet, red_s, off,
                s, xy, hd, plen, geo, speed, heading, path_end, n_frac, pose, ego_box, gap,
                red_ahead, idm, nonnegative, prog, vel):
    """Step ``k`` of ``_unroll_tuplan``: on an ``update`` step the lead search of forecast map
    ``f`` (``lead_candidates`` on ``meet[:, f]``, ``s_c[:, f]``, ``corners[f]``, then
    ``lead_update``), then ``idm_update``. ``geo`` (4,): rear axle to centre, length, width
    (m), half the length. Returns True, before the lead update, when a red connector is ahead of
    a proposal: its polygon distances stay with shapely, and the caller finishes the step with
    ``unroll_finish`` once it has written them into ``gap[:, M:]``."""
    if update:
        if lead_candidates(state[0], path_of, meet[:, f], s_c[:, f], corners[f], red_meet, red_s,
                           off, s, xy, hd, plen, geo[0], geo[1], geo[2], pose, ego_box, gap,
                           red_ahead):
            for p in range(red_ahead.shape[0]):
                for r in range(red_ahead.shape[1]):
                    if red_ahead[p, r]:
                        return True
        lead_update(gap, state[0], pose[:, 2], speed, heading, speed.size, path_end, geo[3],
                    n_frac, carry, state[2], state[3], state[4])
    idm_update(k, pw, state, idm, nonnegative, prog, vel)
    return False


@njit(cache=True, nogil=True)
def unroll_finish(k, carry, pw, state, pose, gap, speed, heading, path_end, half_length, n_frac,
                  idm, nonnegative, prog, vel):
    """The rest of an ``unroll_step`` that returned True: the lead update and the IDM step."""
    lead_update(gap, state[0], pose[:, 2], speed, heading, speed.size, path_end, half_length,
                n_frac, carry, state[2], state[3], state[4])
    idm_update(k, pw, state, idm, nonnegative, prog, vel)


@njit(cache=True, nogil=True)
def unroll_run(k, steps, k_prop, rate, res, f_num, v_des, ratio, expo, pw, state, path_of, meet,
               s_c, corners, red_meet, red_s, off, s, xy, hd, plen, geo, speed, heading, path_end,
               n_frac, pose, ego_box, gap, red_ahead, idm, nonnegative, prog, vel):
    """Steps ``k`` .. ``steps`` of ``_unroll_tuplan`` in one call: per step numpy's
    ``minimum(v / v_des, 10) ** exponent`` (numpy's own SVML ``pow``: ``fp_kernels.svml_pow8``,
    so only when ``svml_exact()``), then ``unroll_step`` (the lead search every ``rate``-th step
    on forecast map min(k // res, f_num - 1), carrying the lead state up to ``k_prop``). Returns
    the step at which a red connector is ahead (``unroll_step`` returned True; that step's
    powers are in ``pw``, for the caller's ``unroll_finish``), else steps + 1.

    ``ratio``, ``expo``, ``pw`` are scratch arrays of P rounded up to a multiple of 8, ``expo``
    filled with the exponent and the padding of ``ratio`` with 1."""
    num_p = state.shape[1]
    while k <= steps:
        for p in range(num_p):
            r = state[1, p] / v_des[p]
            if r > 10.0:  # np.minimum(r, 10.0); a NaN stays NaN
                r = 10.0
            ratio[p] = r
        for i in range(0, ratio.size, 8):
            svml_pow8(ratio, expo, pw, i)
        if unroll_step(k, k % rate == 0, min(k // res, f_num - 1), k <= k_prop, pw, state, path_of,
                       meet, s_c, corners, red_meet, red_s, off, s, xy, hd, plen, geo, speed, heading,
                       path_end, n_frac, pose, ego_box, gap, red_ahead, idm, nonnegative, prog, vel):
            return k
        k += 1
    return k


@njit(cache=True, nogil=True)
def box_bounds(corners, lo, hi):
    """Bounding boxes of boxes ``corners`` (F, M, 4, 2): ``lo`` and ``hi`` (F, M, 2) their
    corners' least and greatest x and y (numpy's ``min`` / ``max`` over axis 2: exact; only
    the sign of a zero may differ, which no comparison sees)."""
    for f in range(corners.shape[0]):
        for m in range(corners.shape[1]):
            for a in range(2):
                v_lo = corners[f, m, 0, a]
                v_hi = v_lo
                for c in range(1, 4):
                    v = corners[f, m, c, a]
                    if v < v_lo or v != v:  # numpy's min and max propagate a NaN
                        v_lo = v
                    if v > v_hi or v != v:
                        v_hi = v
                lo[f, m, a], hi[f, m, a] = v_lo, v_hi


# ---------------------------------------------------------------------------- observation
@njit(cache=True, nogil=True)
def forecast_boxes(x, y, step, cos_dir, sin_dir, cos_h, sin_h, length, width, corners, center):
    """The constant-velocity forecast's boxes (``pdm_closed.constant_velocity_forecast``): per
    map f and object m the centre x + step cos(direction), y + step sin(direction) into
    ``center`` (F, M, 2) and its ``box_corners`` (heading h, ``cos_h``, ``sin_h`` (M,) numpy's)
    into ``corners`` (F, M, 4, 2). ``step`` (F, M) m travelled; the others (M,). The float
    operations of the array code, in its order."""
    for m in range(x.size):
        hl, hw = length[m] / 2.0, width[m] / 2.0
        c, s = cos_h[m], sin_h[m]
        for f in range(step.shape[0]):
            cx = x[m] + step[f, m] * cos_dir[m]
            cy = y[m] + step[f, m] * sin_dir[m]
            center[f, m, 0], center[f, m, 1] = cx, cy
            out = corners[f, m]
            out[0, 0], out[0, 1] = cx + hl * c - hw * s, cy + hl * s + hw * c
            out[1, 0], out[1, 1] = cx + -hl * c - hw * s, cy + -hl * s + hw * c
            out[2, 0], out[2, 1] = cx + -hl * c - -hw * s, cy + -hl * s + -hw * c
            out[3, 0], out[3, 1] = cx + hl * c - -hw * s, cy + hl * s + -hw * c


@njit(cache=True, nogil=True)
def boxes_touch_box(ego, x, y, cos_h, sin_h, length, width, rows, out):
    """Whether each box ``rows`` (K,) (centre ``x``, ``y``, heading cosine and sine numpy's,
    ``length``, ``width``, all (N,)) meets the box ``ego`` (4, 2): ``box_corners`` then
    ``boxes_meet``, into ``out`` (K,) bool (``PDMClosedPlanner._update_collided``)."""
    box = np.empty((4, 2))
    for k in range(rows.size):
        i = rows[k]
        hl, hw = length[i] / 2.0, width[i] / 2.0
        c, s = cos_h[i], sin_h[i]
        box[0, 0], box[0, 1] = x[i] + hl * c - hw * s, y[i] + hl * s + hw * c
        box[1, 0], box[1, 1] = x[i] + -hl * c - hw * s, y[i] + -hl * s + hw * c
        box[2, 0], box[2, 1] = x[i] + -hl * c - -hw * s, y[i] + -hl * s + -hw * c
        box[3, 0], box[3, 1] = x[i] + hl * c - -hw * s, y[i] + hl * s + -hw * c
        out[k] = boxes_meet(ego, box)


# ---------------------------------------------------------------------------- corridor prefilter
@njit(cache=True, nogil=True)
def corridor_near(z, grid, origin_x, origin_y, cell, max_ix, max_iy, a_re, a_im, ab_re, ab_im,
                  seg_len, seg_len2, seg_s0, seg_heading, path_length, mapped, even_s, path_s, hw,
                  diag, lim_lo, lim_hi, near):
    """The Frenet corridor prefilter of ``_unroll_tuplan`` for K boxes, into ``near`` (K,).

    ``z`` (4K,) the boxes' corners as complex x + iy (FL, RL, RR, FR of each box); then the
    path projector's raster and padded segments (``PathProjector.kernel_args()``); ``mapped``:
    whether the projector runs on a resampled copy whose arc lengths ``even_s`` map onto the
    path's ``path_s`` (``_path_s``); ``hw`` the corridor's half width (m), ``diag`` (K,) each
    box's bounding-box diagonal (m), ``lim_lo`` = p0 - hw and ``lim_hi`` = end + hw (m).

    Per box, the float operations of ``PathProjector.project_complex`` (the four segments
    around the cell's vertex, the first least squared distance), ``_path_s``, ``strip_extent``
    and the test ``isfinite(lo) & (hi >= lim_lo - diag - 1) & (lo <= lim_hi + diag + 1)``, where
    a box with a corner off the projector's band, or wholly on one side of the strip, has
    lo = inf. Returns False, with ``near`` unfinished, when a corner projects within 1e-9 m of
    a path end: ``route.extend_ends`` then moves it, and the caller runs the numpy code."""
    s4 = np.empty(4)
    d4 = np.empty(4)
    last = even_s.size - 1
    for b in range(near.size):
        bad = False
        for c in range(4):
            zr, zi = z[4 * b + c].real, z[4 * b + c].imag
            ix = min(max(int((zr - origin_x) / cell), 0), max_ix)
            iy = min(max(int((zi - origin_y) / cell), 0), max_iy)
            g = grid[ix, iy]
            base = max(g, 2)
            best_j, best_d2, best_t, best_rr, best_ri = nearest_of_four(
                zr, zi, base, a_re, a_im, ab_re, ab_im, seg_len2)
            sv = seg_s0[best_j] + best_t * seg_len[best_j]
            if abs(sv - 0.0) < 1e-9 or abs(sv - path_length) < 1e-9:
                return False
            if g < 0:
                bad = True  # off the band: s = nan, d = inf
                continue
            _, side = cmul(ab_re[best_j], -ab_im[best_j], best_rr, best_ri)
            d4[c] = math.copysign(math.sqrt(best_d2), side)
            if mapped:
                m = _interp(sv, even_s, path_s)
                if sv < 0.0:
                    m = sv
                if sv > even_s[last]:
                    m = path_s[last] + (sv - even_s[last])
                sv = m
            s4[c] = sv
        if bad or max(d4[0], d4[1], d4[2], d4[3]) < -hw or min(d4[0], d4[1], d4[2], d4[3]) > hw:
            near[b] = False
            continue
        lo, hi = np.inf, -np.inf
        for c in range(4):
            n = (c + 1) % 4
            if abs(d4[c]) <= hw:
                lo, hi = min(lo, s4[c]), max(hi, s4[c])
            dd = d4[n] - d4[c]
            if dd != 0.0:  # an edge parallel to the strip crosses nothing
                ds = s4[n] - s4[c]
                t_hi = (hw - d4[c]) / dd
                t_lo = (-hw - d4[c]) / dd
                if t_hi >= 0.0 and t_hi <= 1.0:
                    v = s4[c] + t_hi * ds
                    lo, hi = min(lo, v), max(hi, v)
                if t_lo >= 0.0 and t_lo <= 1.0:
                    v = s4[c] + t_lo * ds
                    lo, hi = min(lo, v), max(hi, v)
        near[b] = (np.isfinite(lo) and hi >= lim_lo - diag[b] - 1.0
                   and lo <= lim_hi + diag[b] + 1.0)
    return True


# ---------------------------------------------------------------------------- corridor band
#: Relative margin of ``corridor_band``'s decisions. GEOS's buffer of a line lies within a few
#: per cent of the half width hw of the exact one: its round joins are chords 8 to a quarter
#: circle (at least hw cos(pi / 32) = 0.995 hw from the line), its input simplification moves the
#: offset curves by at most 0.01 hw, its square caps reach hw sqrt 2 from an end vertex.
BAND_MARGIN = 0.1
#: Relative margin at the start's cap and first segment, which GEOS builds exactly (up to the
#: rounding of its offset points, some 1e-15 hw): a millimetre for a car's half width.
BAND_CAP_MARGIN = 1e-3


@njit(cache=True, nogil=True)
def _inside_box(px, py, box):
    """Whether (px, py) lies in the convex box (4, 2) or on its boundary (either orientation)."""
    pos, neg = False, False
    for e in range(4):
        n = (e + 1) % 4
        cr = (box[n, 0] - box[e, 0]) * (py - box[e, 1]) - (box[n, 1] - box[e, 1]) * (px - box[e, 0])
        pos = pos or cr > 0.0
        neg = neg or cr < 0.0
    return not (pos and neg)


@njit(cache=True, nogil=True)
def _cross(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True, nogil=True)
def box_segment_distance(box, ax, ay, bx, by):
    """Distance (m) from the convex box (4, 2) to the segment (ax, ay)-(bx, by): 0 when the
    segment has an end in the box or properly crosses an edge, else the least end-to-edge or
    corner-to-segment distance (0 for touching or overlapping collinear segments). Plain floating point: ``corridor_band`` decides only with a
    margin far above its rounding."""
    if _inside_box(ax, ay, box) or _inside_box(bx, by, box):
        return 0.0
    best = np.inf
    for e in range(4):
        n = (e + 1) % 4
        c1 = _cross(ax, ay, bx, by, box[e, 0], box[e, 1])
        c2 = _cross(ax, ay, bx, by, box[n, 0], box[n, 1])
        c3 = _cross(box[e, 0], box[e, 1], box[n, 0], box[n, 1], ax, ay)
        c4 = _cross(box[e, 0], box[e, 1], box[n, 0], box[n, 1], bx, by)
        if c1 * c2 < 0.0 and c3 * c4 < 0.0:  # a proper crossing; touching and collinear
            return 0.0  # segments get their (zero or not) end distances below
        best = min(best, segment_distance(box[e, 0], box[e, 1], ax, ay, bx, by),
                   segment_distance(ax, ay, box[e, 0], box[e, 1], box[n, 0], box[n, 1]),
                   segment_distance(bx, by, box[e, 0], box[e, 1], box[n, 0], box[n, 1]))
    return best


@njit(cache=True, nogil=True)
def corridor_band(line, blocks, i0, i1, hw, corners, rows, state):
    """Decide without the corridor polygon whether boxes meet it: tuplan's driving corridor is
    the line through vertices ``i0`` .. ``i1 - 1`` (i1 - i0 >= 2) of the path ``line`` (V, 2)
    buffered by ``hw`` (m) with square caps (``corridor_polygon``). For the boxes ``rows`` (K,)
    of ``corners`` (N, 4, 2), into ``state`` (K,) int8: 1 when the box comes nearer than
    hw (1 - BAND_MARGIN) to the line (it meets GEOS's polygon), 0 when it stays farther than
    hw (1 + BAND_MARGIN) from the line and hw sqrt 2 (1 + BAND_MARGIN) from both ends (it
    misses), else 2 (the caller asks the polygon). ``blocks`` (B, 4): ``locate_setup``'s
    bounding boxes of the path's segments, LOCATE_BLOCK to a block, to skip far segments.
    A line shorter than hw (a corridor GEOS may buffer to a point's cap) leaves every box at 2.

    The start is GEOS's exactly: its buffer input simplifier never deletes the second vertex
    (``deleteShallowConcavities`` starts its window there), so the first segment (from the first
    vertex to the first one distinct from it) is offset as it is and its square cap is the
    rectangle hw beyond the first vertex, 2 hw wide; near them the band is BAND_CAP_MARGIN.
    The simplifier may delete the last vertex but one, so at the end the disc hw sqrt 2 stays."""
    near, far = hw * (1.0 - BAND_MARGIN), hw * (1.0 + BAND_MARGIN)
    far_end = hw * math.sqrt(2.0) * (1.0 + BAND_MARGIN)
    length = 0.0
    for k in range(i0, i1 - 1):
        length += math.hypot(line[k + 1, 0] - line[k, 0], line[k + 1, 1] - line[k, 1])
    if length < hw:
        state[:] = 2
        return
    b_first, b_last = i0 // LOCATE_BLOCK, (i1 - 2) // LOCATE_BLOCK
    # The start: the first segment's rectangle and GEOS's square cap beyond it form one
    # rectangle, from the first segment's end to hw beyond the first vertex, 2 hw wide (its
    # offset lines and cap are GEOS's to rounding): ``big_in`` (lateral sides pulled in by
    # hw BAND_MARGIN, the cap's end by hw BAND_CAP_MARGIN) lies in the polygon, and near the
    # first segment the polygon lies in ``big_out`` (grown by hw BAND_CAP_MARGIN). Only when
    # the first distinct segment is not tiny; else the start is a disc of hw sqrt 2 as the end.
    big_in = np.empty((4, 2))
    big_out = np.empty((4, 2))
    have_cap = False
    ex, ey = line[i0, 0], line[i0, 1]
    k1 = i1  # the first vertex distinct from the first
    for k in range(i0 + 1, i1):
        if line[k, 0] != ex or line[k, 1] != ey:
            k1 = k
            break
    if k1 < i1:
        ux, uy = ex - line[k1, 0], ey - line[k1, 1]
        first_len = math.hypot(ux, uy)
        if first_len >= 1e-3:
            ux, uy = ux / first_len, uy / first_len
            _rectangle(big_in, ex, ey, ux, uy, -first_len, hw * (1.0 - BAND_CAP_MARGIN),
                       hw * (1.0 - BAND_MARGIN))
            _rectangle(big_out, ex, ey, ux, uy, -first_len, hw * (1.0 + BAND_CAP_MARGIN),
                       hw * (1.0 + BAND_CAP_MARGIN))
            have_cap = True
    for r in range(rows.size):
        box = corners[rows[r]]
        x_lo, x_hi = min(box[0, 0], box[1, 0], box[2, 0], box[3, 0]), max(box[0, 0], box[1, 0], box[2, 0], box[3, 0])
        y_lo, y_hi = min(box[0, 1], box[1, 1], box[2, 1], box[3, 1]), max(box[0, 1], box[1, 1], box[2, 1], box[3, 1])
        best, best_rest = np.inf, np.inf  # least distance to all segments, to those after the first
        for b in range(b_first, b_last + 1):
            dx = max(blocks[b, 0] - x_hi, x_lo - blocks[b, 2], 0.0)
            dy = max(blocks[b, 1] - y_hi, y_lo - blocks[b, 3], 0.0)
            if dx * dx + dy * dy > far * far:
                continue
            for k in range(max(b * LOCATE_BLOCK, i0), min((b + 1) * LOCATE_BLOCK, i1 - 1)):
                ax, ay, bx, by = line[k, 0], line[k, 1], line[k + 1, 0], line[k + 1, 1]
                dx = max(min(ax, bx) - x_hi, x_lo - max(ax, bx), 0.0)
                dy = max(min(ay, by) - y_hi, y_lo - max(ay, by), 0.0)
                if dx * dx + dy * dy > far * far:
                    continue
                d = box_segment_distance(box, ax, ay, bx, by)
                best = min(best, d)
                if k >= k1:
                    best_rest = min(best_rest, d)
                if best < near:
                    break
            if best < near:
                break
        if best < near or (have_cap and boxes_meet(box, big_in)):
            state[r] = 1
            continue
        if have_cap:
            clear = best_rest > far and not boxes_meet(box, big_out)
        else:
            clear = best > far
        for v in (i0, i1 - 1):
            if not clear or (v == i0 and have_cap):
                continue
            px, py = line[v, 0], line[v, 1]
            end_d = 0.0 if _inside_box(px, py, box) else np.inf
            for e in range(4):
                n = (e + 1) % 4
                end_d = min(end_d, segment_distance(px, py, box[e, 0], box[e, 1], box[n, 0], box[n, 1]))
            clear = end_d > far_end
        state[r] = 0 if clear else 2


@njit(cache=True, nogil=True)
def _rectangle(out, ex, ey, ux, uy, a_lo, a_hi, half_width):
    """The rectangle (4, 2) of the points (ex, ey) + a u + b n, a in [a_lo, a_hi], |b| <=
    ``half_width``, n = u turned left; u = (ux, uy) a unit vector."""
    nx, ny = -uy * half_width, ux * half_width
    out[0, 0], out[0, 1] = ex + a_hi * ux + nx, ey + a_hi * uy + ny
    out[1, 0], out[1, 1] = ex + a_lo * ux + nx, ey + a_lo * uy + ny
    out[2, 0], out[2, 1] = ex + a_lo * ux - nx, ey + a_lo * uy - ny
    out[3, 0], out[3, 1] = ex + a_hi * ux - nx, ey + a_hi * uy - ny


# ---------------------------------------------------------------------------- scorer contacts
@njit(cache=True, nogil=True)
def first_hits(ego_x, ego_y, ego_h, length, width, ego_r, obj_xy, obj_r, obj_box, obj_row, ok):
    """The first contact of every (proposal, object) pair: index arrays (pi, ni, mi), ordered
    by proposal then object, of the least step n at which ``ok[p, n]``, the bounding circles
    overlap (squared distance <= (ego_r + obj_r)^2, the reference's circle prefilter) and the
    boxes meet (``boxes_meet``). The ego box at (p, n): centre ``ego_x``, ``ego_y``, heading
    ``ego_h`` (P, N) (m, rad), ``length`` x ``width`` (``box_corners``' operations); the
    objects at step n: row ``obj_row[n]`` of ``obj_xy`` (F, M, 2) centres, ``obj_box``
    (F, M, 4, 2) boxes, radii ``obj_r`` (M,). The scorer's pairs, filtered, sorted by (p, m, n)
    and cut to the first of each (p, m) (``_collisions``, ``_ttc``) are these."""
    num_p, num_n = ego_x.shape
    m = obj_xy.shape[1]
    r2 = np.empty(m)
    for q in range(m):
        r2[q] = (ego_r + obj_r[q]) * (ego_r + obj_r[q])
    cap = num_p * m
    pi = np.empty(cap, np.int64)
    ni = np.empty(cap, np.int64)
    mi = np.empty(cap, np.int64)
    box = np.empty((4, 2))
    k = 0
    for p in range(num_p):
        for q in range(m):
            for n in range(num_n):
                if not ok[p, n]:
                    continue
                f = obj_row[n]
                dx = ego_x[p, n] - obj_xy[f, q, 0]
                dy = ego_y[p, n] - obj_xy[f, q, 1]
                if dx * dx + dy * dy <= r2[q]:
                    _box(ego_x[p, n], ego_y[p, n], ego_h[p, n], length, width, box)
                    if boxes_meet(box, obj_box[f, q]):
                        pi[k], ni[k], mi[k] = p, n, q
                        k += 1
                        break
    return pi[:k], ni[:k], mi[:k]
