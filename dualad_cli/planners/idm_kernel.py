"""Compiled per-step kernel of the IDM planner's corridor geometry, used by ``planners.idm``.

``corner_frenet`` does, in one call, what ``project_ego_and_agents`` did with a dozen small numpy
calls per step: the corners of the boxes near the ego, their projection on the path with
``PathProjector``'s raster and segments, and (``strip_parts``) the arc-length extent of each
box's part inside the corridor strip (``idm.strip_extent``). A step of ~50 boxes is a few
microseconds here, where the array version pays ~100 us of dispatch per numpy call chain.

Bit for bit the numpy code: every product and sum is the one numpy evaluates, in its order.
numpy's complex multiplication on arrays is ``re = fma(ar, br, -(ai bi))``,
``im = fma(ar, bi, ai br)`` (its SIMD loop), so ``cmul`` fuses the same way; a real times a
complex array is a complex product with a zero imaginary part, which ``fma`` rounds like a plain
product. ``tests/planners/test_idm_kernel.py`` checks the kernel against the numpy code with
``==``. The extension beyond the path ends (``route.extend_ends``) and the far points stay with
the caller, in numpy, on the same arrays as before.

Compiled once per machine (``cache=True``); ``nogil=True`` as ``sim.agents_kernel``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma intrinsic), for float64."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@njit(cache=True, nogil=True, inline="always")
def cmul(ar, ai, br, bi):
    """Complex product (ar + i ai)(br + i bi) rounded as numpy's array loop: (re, im)."""
    return fma(ar, br, -(ai * bi)), fma(ar, bi, ai * br)


#: Box corners FL, RL, RR, FR as multiples of (length/2, width/2) (``idm._CORNER_LON/_LAT``).
_LON = (1.0, -1.0, -1.0, 1.0)
_LAT = (1.0, 1.0, -1.0, -1.0)


@njit(cache=True, nogil=True)
def corner_frenet(zc_re, zc_im, x, y, length, width, cos_h, sin_h, grid, origin_x, origin_y,
                  cell, max_ix, max_iy, a_re, a_im, ab_re, ab_im, seg_len, seg_len2, seg_s0,
                  seg_heading, path_length, pts, s, d, heading, far):
    """Ego centre and box corners, projected on the path (``PathProjector.project_complex``).

    Inputs: ego centre (``zc_re``, ``zc_im``) m; the K near boxes' centres ``x``, ``y``,
    ``length``, ``width`` (m) and their ``cos_h``, ``sin_h`` (numpy's exp(i heading), (K,));
    the projector's raster ``grid`` (int64, padded vertex index or -1), origin, cell size and
    largest cell indices, and its padded per-segment arrays (start point, direction, length,
    squared length, start arc length, heading).

    Outputs, written in place, 1 + 4K entries (the ego centre first, then FL, RL, RR, FR of
    each box): the points ``pts`` (complex), arc length ``s``, signed offset ``d``, the
    segment ``heading`` and ``far`` (the point's cell lies outside the band: its s, d, heading
    are to be replaced by nan, inf, nan, as the projector does after extending the ends).

    Returns True when a point's s lies within 1e-9 m of an end of the path (0 or
    ``path_length``): only then has ``route.extend_ends`` anything to do.
    """
    pts[0] = complex(zc_re, zc_im)
    at_end = False
    for k in range(x.size):
        for c in range(4):
            # local = length (0.5 lon) + 1j width (0.5 lat): numpy's (a + (+-0)) and b.
            lr, li = length[k] * (0.5 * _LON[c]), width[k] * (0.5 * _LAT[c])
            er, ei = cmul(cos_h[k], sin_h[k], lr, li)
            pts[1 + 4 * k + c] = complex(x[k] + er, y[k] + ei)
    for m in range(pts.size):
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
        best_j = -1
        best_d2 = best_t = best_rr = best_ri = 0.0
        for j in range(base - 2, base + 2):
            apr, api = zr - a_re[j], zi - a_im[j]
            dot, _ = cmul(apr, api, ab_re[j], -ab_im[j])  # (ap * conj(ab)).real
            t = min(max(dot / seg_len2[j], 0.0), 1.0)
            tr, ti = cmul(t, 0.0, ab_re[j], ab_im[j])  # t * ab, t cast to t + 0i
            rr, ri = apr - tr, api - ti
            d2 = rr * rr + ri * ri
            if best_j < 0 or d2 < best_d2:
                best_j, best_d2, best_t, best_rr, best_ri = j, d2, t, rr, ri
        s[m] = seg_s0[best_j] + best_t * seg_len[best_j]
        # Im(conj(ab) r): the side of the segment.
        _, side = cmul(ab_re[best_j], -ab_im[best_j], best_rr, best_ri)
        d[m] = math.copysign(math.sqrt(best_d2), side)
        heading[m] = seg_heading[best_j]
        if abs(s[m] - 0.0) < 1e-9 or abs(s[m] - path_length) < 1e-9:
            at_end = True
    return at_end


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
