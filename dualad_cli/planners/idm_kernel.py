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
                  seg_heading, pts, s, d, heading, far):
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
    """
    pts[0] = complex(zc_re, zc_im)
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


@njit(cache=True, nogil=True)
def strip_parts(s, d, half_width, s_lo, s_hi, meets):
    """``idm.strip_extent`` of the boxes whose corners straddle the strip, in place.

    ``s``, ``d``: (K, 4) Frenet corners in ring order. ``meets[k]``: the box's corners are not
    all on one side of the strip (``min d <= w and max d >= -w``); for those boxes ``s_lo``,
    ``s_hi`` get the arc-length extent of the part inside |d| <= half_width (+inf / -inf when it
    misses the strip, including a box with a non-finite corner), as ``strip_extent``.
    """
    for k in range(s.shape[0]):
        dmin, dmax = d[k, 0], d[k, 0]
        for c in range(1, 4):
            # np.min / np.max propagate nan; d is never nan here (inf outside the band).
            dmin = min(dmin, d[k, c])
            dmax = max(dmax, d[k, c])
        meets[k] = (dmin <= half_width) and (dmax >= -half_width)
        if not meets[k]:
            continue
        lo, hi = math.inf, -math.inf
        finite = True
        for c in range(4):
            if not np.isfinite(d[k, c]):
                finite = False
        # A box with a corner outside the band misses the strip (strip_extent's ``bad`` rows).
        for c in range(4 if finite else 0):
            n = (c + 1) % 4
            sc, dc = s[k, c], d[k, c]
            if abs(dc) <= half_width:
                lo, hi = min(lo, sc), max(hi, sc)
            dd, ds = d[k, n] - dc, s[k, n] - sc
            if dd != 0.0:  # an edge parallel to the strip crosses nothing
                t_hi = (half_width - dc) / dd
                t_lo = (-half_width - dc) / dd
                if 0.0 <= t_hi <= 1.0:
                    v = sc + t_hi * ds
                    lo, hi = min(lo, v), max(hi, v)
                if 0.0 <= t_lo <= 1.0:
                    v = sc + t_lo * ds
                    lo, hi = min(lo, v), max(hi, v)
        s_lo[k], s_hi[k] = lo, hi
