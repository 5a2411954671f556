"""Compiled Frenet projection on a path without a raster (``route.ExactProjector``: Lattice-IDM's
IDM path, rebuilt every step), and the corners of the boxes near the ego projected on it.

``project_plain`` is ``Polyline.project`` (every segment, the clamped parameter, the first
smallest squared distance wins) for complex points; ``project_on_path`` follows it by
``route.extend_ends`` (points whose projection clamps to an end measured along that end
segment's extension). Frenetix-style's far corners take ``project_plain``.
``corner_frenet_exact`` adds what ``idm.project_ego_and_agents`` computed around it in numpy: the
boxes whose centre lies within the occupancy radius and their corners; ``near_boxes_exact``
(Python) runs it for ``idm._project_ego_and_agents_numpy``, which clips them to the strip as
for the rastered path (``idm._strip_obstacles``). With ~50 near boxes and ~120 path segments a step is a few tens of microseconds, where the
numpy code paid ~40 small array calls.

Bit for bit the numpy code: each product and sum is the one numpy evaluates, in its order
(no contraction: numba does not fuse without fastmath). Complex products go through
``fp_kernels.cmul``, which rounds as numpy's array loop does; the unit direction of an end
segment is Python's ``complex / float`` (``_Py_c_quot`` with a zero imaginary divisor: the
real part is ``(re + im * 0.0) / h``). NaN follows numpy: ``np.maximum`` and ``np.clip`` keep
it, ``np.argmin`` takes the first NaN, ``np.sign`` of NaN is NaN and of +-0 is +0.
``tests/planners/test_exact_project_kernel.py`` checks all of it with ``==``.

Compiled once per machine (``cache=True``); ``nogil=True`` as ``sim.agents_kernel``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualad_cli.fp_kernels import cmul
# _LON, _LAT: the box corners FL, RL, RR, FR as multiples of (length/2, width/2).
from dualad_cli.planners.parts.idm_kernel import _LAT, _LON, NEAR_MARGIN


#: Segments per block of ``project_on_path``'s pruning, and its margins: a block is skipped when
#: the squared distance to its box exceeds the bound by PRUNE_REL relatively plus PRUNE_ABS m^2,
#: far above the rounding of either (~1e-12 m^2 at a few hundred metres).
BLOCK = 8
PRUNE_REL = 1e-6
PRUNE_ABS = 1e-6


@njit(cache=True, nogil=True)
def _segment_dist2(xy, k, px, py):
    """The squared distance of (``px``, ``py``) to segment ``k`` of ``xy``, as
    ``project_on_path`` computes it."""
    ax, ay = xy[k, 0], xy[k, 1]
    bx, by = xy[k + 1, 0] - ax, xy[k + 1, 1] - ay
    len2 = bx * bx + by * by
    if len2 < 1e-12:
        len2 = 1e-12
    dx, dy = px - ax, py - ay
    t = (dx * bx + dy * by) / len2
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    ex = dx - t * bx
    ey = dy - t * by
    return ex * ex + ey * ey


@njit(cache=True, nogil=True)
def project_plain(xy, path_s, pts, s, d, seg):
    """``Polyline.project`` of the points ``pts`` (M,) complex (re, im) on the polyline with
    vertices ``xy`` (P, 2) and arc lengths ``path_s`` (P,), P >= 2, written to ``s``, ``d`` (M,)
    m and ``seg`` (M,) int64 (the nearest segment), without any end extension."""
    n_seg = xy.shape[0] - 1
    # Blocks of BLOCK segments with the bounding box of their vertices: a block whose box lies
    # farther (by a margin far above rounding) than a segment already measured cannot hold the
    # first nearest segment, and is skipped whole.
    n_blk = (n_seg + BLOCK - 1) // BLOCK
    box = np.empty((n_blk, 4))
    for b in range(n_blk):
        lo, hi = b * BLOCK, min((b + 1) * BLOCK, n_seg)
        box[b, 0], box[b, 1], box[b, 2], box[b, 3] = xy[lo, 0], xy[lo, 1], xy[lo, 0], xy[lo, 1]
        for v in range(lo + 1, hi + 1):
            box[b, 0] = min(box[b, 0], xy[v, 0])
            box[b, 1] = min(box[b, 1], xy[v, 1])
            box[b, 2] = max(box[b, 2], xy[v, 0])
            box[b, 3] = max(box[b, 3], xy[v, 1])
    seed = 0
    for m in range(pts.size):
        px, py = pts[m].real, pts[m].imag
        # An upper bound of the smallest distance: the segment nearest the previous point.
        bound = _segment_dist2(xy, seed, px, py)
        best, best_k, best_t = math.inf, -1, 0.0
        best_ex, best_ey, best_bx, best_by, best_len2 = 0.0, 0.0, 0.0, 0.0, 0.0
        done = False
        for b in range(n_blk):
            ox = max(box[b, 0] - px, 0.0, px - box[b, 2])
            oy = max(box[b, 1] - py, 0.0, py - box[b, 3])
            if ox * ox + oy * oy > bound * (1.0 + PRUNE_REL) + PRUNE_ABS:
                continue  # every segment of the block is farther than the bound (NaN: never)
            for k in range(b * BLOCK, min((b + 1) * BLOCK, n_seg)):
                ax, ay = xy[k, 0], xy[k, 1]
                bx, by = xy[k + 1, 0] - ax, xy[k + 1, 1] - ay
                len2 = bx * bx + by * by
                if len2 < 1e-12:  # np.maximum(len2, 1e-12): NaN kept
                    len2 = 1e-12
                dx, dy = px - ax, py - ay
                t = (dx * bx + dy * by) / len2
                if t < 0.0:  # np.clip(t, 0, 1): NaN kept
                    t = 0.0
                elif t > 1.0:
                    t = 1.0
                ex = dx - t * bx
                ey = dy - t * by
                dist2 = ex * ex + ey * ey
                nan = dist2 != dist2
                # np.argmin: the first smallest wins, or the first NaN.
                if best_k < 0 or dist2 < best or nan:
                    best, best_k, best_t = dist2, k, t
                    best_ex, best_ey, best_bx, best_by, best_len2 = ex, ey, bx, by, len2
                    if nan:
                        done = True
                        break
            if done:
                break
            bound = min(bound, best)
        seed = best_k
        s[m] = path_s[best_k] + best_t * math.sqrt(best_len2)
        cross = best_bx * best_ey - best_by * best_ex
        # np.sign: +1, -1, +0 for +-0, NaN for NaN.
        sign = 1.0 if cross > 0.0 else (-1.0 if cross < 0.0 else (0.0 if cross == 0.0 else cross))
        d[m] = sign * math.sqrt(best)
        seg[m] = best_k


@njit(cache=True, nogil=True)
def project_on_path(xy, path_s, pts, s, d, seg):
    """Frenet coordinates of the points ``pts`` (M,) complex on the polyline with vertices
    ``xy`` (P, 2) and arc lengths ``path_s`` (P,), P >= 2, written to ``s``, ``d`` (M,) m and
    ``seg`` (M,) int64: ``Polyline.project`` of (re, im) (``project_plain``), then
    ``route.extend_ends`` (s within 1e-9 m of 0 or of the length: s and d along the end
    segment's straight extension). ``seg`` is the nearest segment (before the extension, as
    ``ExactProjector``'s heading)."""
    project_plain(xy, path_s, pts, s, d, seg)
    n_seg = xy.shape[0] - 1
    length = path_s[-1]
    for e in range(2):
        end = 0.0 if e == 0 else length
        j = 0 if e == 0 else n_seg - 1
        # The origin of the extension: the end point, but the start point whenever the end
        # segment is the first (``extend_ends`` picks ``xy[0 if seg == 0 else -1]``, so on a
        # one-segment path the far end measures from the start too).
        o = 0 if j == 0 else n_seg
        ur, ui = xy[j + 1, 0] - xy[j, 0], xy[j + 1, 1] - xy[j, 1]
        h = math.hypot(ur, ui)  # Python's abs(complex)
        if not h > 0.0:
            h = 1.0
        ur, ui = (ur + ui * 0.0) / h, (ui - ur * 0.0) / h  # complex / float (_Py_c_quot)
        for m in range(pts.size):
            if abs(s[m] - end) < 1e-9:
                rr, ri = cmul(pts[m].real - xy[o, 0], pts[m].imag - xy[o, 1], ur, -ui)
                s[m], d[m] = end + rr, ri


@njit(cache=True, nogil=True)
def corner_frenet_exact(zc_re, zc_im, radius, given, near, x, y, heading, length, width, xy,
                        path_s, pts, s, d, seg):
    """The boxes near the ego, then the ego centre and their corners projected on the path
    (``project_on_path``).

    Inputs: ego centre (``zc_re``, ``zc_im``) m and the occupancy ``radius`` (m); the agents'
    ``x``, ``y``, ``heading``, ``length``, ``width`` (N,) (m, rad); the path's ``xy`` (P, 2) and
    ``path_s`` (P,). ``near``: with ``given`` the K indices of the near boxes (numpy's
    ``abs(z - zc) < radius``), else a buffer (N,) filled here: a box is near when its centre's
    distance is below the radius; a distance within ``idm_kernel.NEAR_MARGIN`` of it is left to
    numpy's complex ``abs`` (it rounds differently): the kernel then returns -1 and writes
    nothing else, and the caller passes numpy's ``near``.

    Writes 1 + 4K entries of ``pts`` (complex), ``s``, ``d``, ``seg``: the ego centre, then FL,
    RL, RR, FR of each near box, as numpy's centre + exp(i heading) (lon + i lat) (numpy's
    exp(i h) is libm's (cos h, sin h); the product is ``cmul``, as ``idm_kernel.corner_frenet``).
    Returns K.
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
                return -1
    pts[0] = complex(zc_re, zc_im)
    for k in range(k_near):
        a = near[k]
        c_h, s_h = math.cos(heading[a]), math.sin(heading[a])
        for c in range(4):
            lr, li = length[a] * (0.5 * _LON[c]), width[a] * (0.5 * _LAT[c])
            er, ei = cmul(c_h, s_h, lr, li)
            pts[1 + 4 * k + c] = complex(x[a] + er, y[a] + ei)
    n = 1 + 4 * k_near
    project_on_path(xy, path_s, pts[:n], s[:n], d[:n], seg[:n])
    return k_near


def near_boxes_exact(xy: np.ndarray, path_s: np.ndarray, agents, center: tuple[float, float],
                     radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The ego centre and the corners of the agent boxes (``AgentsView``) near it projected
    exactly on the path with vertices ``xy`` (P, 2) and arc lengths ``path_s`` (P,)
    (``route.ExactProjector``), compiled: ``pts``, ``s``, ``d`` (1 + 4K,) (the ego centre, then
    FL, RL, RR, FR of each near box), the near boxes' indices ``near`` (K,) and K. The strip
    clipping and the recorded fields are ``idm``'s, as for the rastered path."""
    n_agents = agents.x.size
    n = 4 * n_agents + 1
    pts = np.empty(n, complex)
    s, d = np.empty(n), np.empty(n)
    seg = np.empty(n, np.int64)
    near = np.empty(n_agents, np.int64)
    args = (agents.x, agents.y, agents.heading, agents.length, agents.width, xy, path_s, pts, s, d, seg)
    k = corner_frenet_exact(center[0], center[1], radius, False, near, *args)
    if k < 0:  # a centre within NEAR_MARGIN of the radius: numpy's abs decides (as before)
        z = agents.x + 1j * agents.y
        near = np.flatnonzero(np.abs(z - complex(center[0], center[1])) < radius)
        k = corner_frenet_exact(center[0], center[1], radius, True, near, *args)
    n = 4 * k + 1
    return pts[:n], s[:n], d[:n], near, k
