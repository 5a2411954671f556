"""Compiled kernels of the Frenetix-style sampler's Cartesian and road checks, used by
``frenetix_feasibility`` and ``planners.frenetix``.

The checks are a chain of elementwise steps over L samples x K time steps (~400 x 31 per call):
as numpy operations each step is a full (L, K) temporary, and on this kind of machine the ~25
temporaries cost more than the arithmetic. Here they are fused into loops that stop a sample at
its first failing step and run the road check only for samples that pass the Cartesian one.

Exactness: the kernels do the same IEEE operations, in the same order, as the numpy code they
replace (``np.interp``'s formula and edge cases, ``np.remainder`` as Python's float ``%``, floor and
truncation, ``sin``/``cos``/``hypot`` of the C library, which numpy's loops also use here), so
every flag and value is bitwise equal (``tests/planners/test_frenetix_kernel.py`` checks it with
``==``). ``arctan2`` stays in numpy: its vectorised loop rounds differently from the C library's.

Compiled once per machine (``cache=True``); ``nogil=True`` as the other kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def interp1(x, xp, fp):
    """``np.interp(x, xp, fp)`` for one float ``x`` and strictly increasing ``xp`` (P,): the same
    formula and edge cases (left / right values, exact knots, the NaN fallback)."""
    n = xp.size
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    if x == xp[n - 1]:
        return fp[n - 1]
    # Largest j with xp[j] <= x (xp[0] <= x < xp[n-1] here).
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    j = lo
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if r != r:
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if r != r and fp[j] == fp[j + 1]:
            r = fp[j]
    return r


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
            # Python's float % is numpy's remainder (fmod, then the sign fix).
            yaw = (heading[i, k + 1] - heading[i, k] + math.pi) % two_pi - math.pi
            yaw = yaw / dt
            kappa = yaw / max(speed[i, k + 1], 1e-3)
            if not (abs(kappa) <= kappa_max) or not (abs(yaw) <= max_yaw_rate):
                ok[i] = False
                break
    return ok


@njit(cache=True, nogil=True)
def road_flags(idx, px, py, speed, heading, s, rows, d, drows, ks, path_s, unwrapped, lon_c, lat_c,
               origin_x, origin_y, cell, grid, dir_lo, dir_hi, rear_axle_to_center,
               off_road, wrong_way):
    """Off-road and wrong-way flags (F, k) of the samples ``idx`` (F,) at the steps ``ks`` (k,),
    written in place (``RoadCheck.bad_steps``, which documents the check).

    ``px``, ``py`` (L, K): rear axles; ``speed``, ``heading`` (L, K-1): the steps; ``s`` (R, K),
    ``d`` (D, K): the Frenet profiles, sample l using rows ``rows[l]``, ``drows[l]``; ``lon_c``, ``lat_c`` (4,): the box corners about the rear axle;
    ``grid`` (X, Y) the drivable raster with its ``origin`` and ``cell``; ``dir_lo``, ``dir_hi``
    (P,): the oncoming-free lateral extent at the path vertices ``path_s``."""
    nx, ny = grid.shape
    for f in range(idx.size):
        i = idx[f]
        r, q = rows[i], drows[i]
        for j in range(ks.size):
            k = ks[j]
            if speed[i, k - 1] > 0.5:
                ang = heading[i, k - 1]
            else:
                ang = interp1(s[r, k], path_s, unwrapped)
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
            sc = s[r, k] + rear_axle_to_center
            lo = interp1(sc, path_s, dir_lo)
            hi = interp1(sc, path_s, dir_hi)
            wrong_way[f, j] = (d[q, k] < lo - 1e-6) or (d[q, k] > hi + 1e-6)
