"""Compiled pair loop of the TTC metric (``metrics.ttc._pair_ttc``).

The numpy version builds a dozen (P,)-sized arrays and (P, 29, 8) projections for the
(sample, track) pairs kept by ``ttc_series``; as one loop over the pairs it does the same float
operations per pair, in the same order, without the temporaries.

Bit for bit the numpy code: element-wise products, sums and quotients are IEEE operations that
numpy does not fuse (its baseline build has no FMA) and numba does not contract; ``math.cos``,
``math.sin`` and ``math.hypot`` are libm's, which equal numpy's here
(``tests/metrics/test_ttc_kernel.py`` checks the whole loop against ``_pair_ttc_numpy`` with
``==`` on the score's own inputs). ``x ** 2`` of an array is numpy's square, x * x.

Compiled once per machine (``cache=True``); ``nogil=True`` as the other kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Box corners FL, RL, RR, FR as multiples of (length/2, width/2) (``geometry.box_corners``).
_LON = (1.0, -1.0, -1.0, 1.0)
_LAT = (1.0, 1.0, -1.0, -1.0)


@njit(cache=True, nogil=True, inline="always")
def _corners(x, y, c, s, length, width, out):
    """``geometry.box_corners`` of one box into ``out`` (4, 2): x + lon c - lat s,
    y + lon s + lat c, with lon = +-length / 2, lat = +-width / 2."""
    hl, hw = length / 2.0, width / 2.0
    for i in range(4):
        lon, lat = hl * _LON[i], hw * _LAT[i]
        out[i, 0] = x + lon * c - lat * s
        out[i, 1] = y + lon * s + lat * c


@njit(cache=True, nogil=True, inline="always")
def _axes(a, b, axes):
    """``boxes.box_axes`` of both boxes (4, 2) into ``axes`` (4, 2): FL->RL, RL->RR of ``a``,
    then of ``b``, each divided by its length (by 1 when the length is 0)."""
    for q in range(2):
        box = a if q == 0 else b
        for e in range(2):
            ex, ey = box[e + 1, 0] - box[e, 0], box[e + 1, 1] - box[e, 1]
            n = math.hypot(ex, ey)
            if not n > 0:
                n = 1.0
            axes[2 * q + e, 0] = ex / n
            axes[2 * q + e, 1] = ey / n


@njit(cache=True, nogil=True, inline="always")
def _extent(box, axes, lo, hi):
    """``boxes._project``: min and max of the corners (4, 2) projected on each axis, (4,)."""
    for k in range(4):
        for i in range(4):
            p = box[i, 0] * axes[k, 0] + box[i, 1] * axes[k, 1]
            if i == 0 or p < lo[k]:
                lo[k] = p
            if i == 0 or p > hi[k]:
                hi[k] = p


@njit(cache=True, nogil=True)
def pair_ttc(ks, ns, e_heading, e_speed, e_cx, e_cy, e_length, e_width, a_x, a_y, a_heading,
             a_vx, a_vy, a_length, a_width, is_agent, corrected, dt, n_elong, times, out):
    """Min TTC per sample over the pairs (``metrics.ttc._pair_ttc``), into ``out`` (steps,),
    which holds inf on entry.

    Pairs (P,): sample ``ks``, track ``ns``. Ego per sample (S,): ``e_heading`` rad,
    ``e_speed`` m/s, centre ``e_cx``, ``e_cy`` m; box ``e_length`` x ``e_width`` m. Tracks:
    ``a_x``, ``a_y``, ``a_heading``, ``a_vx``, ``a_vy`` (T, N), sizes ``a_length``,
    ``a_width`` (N,), ``is_agent`` (N,) (moving kinds: their speed counts). ``corrected``:
    the track moves along its velocity, else along its heading at |v|. ``times`` (J,): the
    future steps' times, step j at offset j dt (j = 1..J) of the relative motion.

    Per pair, as the numpy code: the per-step displacements, the boxes stretched over the whole
    horizon (bounding circles first, then the separating axes), and for the pairs whose
    stretched boxes overlap the first step j at which the boxes overlap; the sample's TTC is the
    least such time.
    """
    half = n_elong / 2
    eb, ab = np.empty((4, 2)), np.empty((4, 2))
    axes = np.empty((4, 2))
    a_lo, a_hi, b_lo, b_hi = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    for p in range(ks.size):
        k, n = ks[p], ns[p]
        he = e_heading[k]
        ce_h, se_h = math.cos(he), math.sin(he)
        step_e = e_speed[k] * dt
        dex, dey = ce_h * step_e, se_h * step_e
        vx, vy = a_vx[k, n], a_vy[k, n]
        v_a = math.hypot(vx, vy) if is_agent[n] else 0.0
        ha = a_heading[k, n]
        ca_h, sa_h = math.cos(ha), math.sin(ha)
        if corrected:
            if v_a == 0:
                dax, day = 0.0 * dt, 0.0 * dt
            else:
                dax, day = vx * dt, vy * dt
        else:
            step_a = v_a * dt
            dax, day = ca_h * step_a, sa_h * step_a
        la_len, wa = a_length[n], a_width[n]
        le = math.hypot(dex, dey)
        la = math.hypot(dax, day)
        r_e = 0.5 * math.hypot(e_length + le * n_elong, e_width)
        r_a = 0.5 * math.hypot(la_len + la * n_elong, wa)
        cex, cey = e_cx[k] + half * dex, e_cy[k] + half * dey
        cax, cay = a_x[k, n] + half * dax, a_y[k, n] + half * day
        gx, gy = cex - cax, cey - cay
        r = r_e + r_a
        if not gx * gx + gy * gy <= r * r:
            continue
        _corners(cex, cey, ce_h, se_h, e_length + le * n_elong, e_width, eb)
        _corners(cax, cay, ca_h, sa_h, la_len + la * n_elong, wa, ab)
        _axes(eb, ab, axes)
        _extent(eb, axes, a_lo, a_hi)
        _extent(ab, axes, b_lo, b_hi)
        apart = False
        for q in range(4):
            if b_lo[q] > a_hi[q] or b_hi[q] < a_lo[q]:
                apart = True
        if apart:
            continue
        # The boxes now, and the first step at which the track's box, moved by j times the
        # relative displacement, overlaps the ego's.
        _corners(e_cx[k], e_cy[k], ce_h, se_h, e_length, e_width, eb)
        _corners(a_x[k, n], a_y[k, n], ca_h, sa_h, la_len, wa, ab)
        _axes(eb, ab, axes)
        _extent(eb, axes, a_lo, a_hi)
        _extent(ab, axes, b_lo, b_hi)
        rx, ry = dax - dex, day - dey
        for j in range(times.size):
            sx, sy = rx * float(j + 1), ry * float(j + 1)
            hit = True
            for q in range(4):
                ds = sx * axes[q, 0] + sy * axes[q, 1]
                if b_lo[q] + ds > a_hi[q] or b_hi[q] + ds < a_lo[q]:
                    hit = False
                    break
            if hit:
                if times[j] < out[k]:
                    out[k] = times[j]
                break
