"""Compiled parts of the LQR tracker's step (``sim.controller.LQRController.commands``).

The tracker's step is a fixed chain of small array operations (three ``np.interp`` on the
resample times, the fits' right-hand sides, two more ``np.interp`` for the reference speed and
the curvatures over the horizon, the 3-state lateral problem). As numpy calls each of them costs
a few microseconds of dispatch on ~80-element arrays; compiled, the whole chain is a handful of
loops. The two banded LAPACK solves (``dpbtrs`` of the velocity fit, ``dgtsv`` of the curvature
fit) stay in scipy between the kernels, so the results are the numpy / LAPACK code's bit for bit:

* ``interp`` is numpy's ``arr_interp`` (``numpy/_core/src/multiarray/compiled_base.c``): the
  last xp[j] <= x, ``fp[j]`` when x == xp[j] or j is the last point, else
  ``slope * (x - xp[j]) + fp[j]`` with ``slope = (fp[j+1] - fp[j]) / (xp[j+1] - xp[j])``, plain
  multiply and add (numpy's baseline build has no FMA, and numba does not contract);
* ``cos``, ``sin`` and ``%`` agree bit for bit with numpy's and Python's on this machine (tested
  in ``tests/sim/test_controller_kernel.py`` on real rollouts' inputs);
* each float expression keeps the evaluation order of the numpy code it replaces.

Shapes: a trajectory of K states, R resample times (the ``count`` of ``controller._resample``),
M = R - 1 profile samples. Units: s, m, rad, m/s, 1/m.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualad_cli.fp_kernels import fma

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True, inline="always")
def _mul_add(a, b, c, fused):
    """a * b + c, rounded once when ``fused`` (an FMA), else twice."""
    if fused:
        return fma(a, b, c)
    return a * b + c


@njit(cache=True, nogil=True)
def pbtrs(factor, b, fused):
    """LAPACK ``dpbtrs`` (upper, kd = 2, one right-hand side) with the banded Cholesky factor
    ``factor`` (3, M) of ``dpbtrf``: returns x (M,) with U^T U x = b (M,).

    dpbtrs is two ``dtbsv`` calls, and OpenBLAS's dtbsv works by dot products (the forward
    solve with U^T: b_i -= dot(U[i-2:i, i], x[i-2:i]), then / U_ii) and axpys (the backward
    solve with U: x_i /= U_ii, then x[i-2:i] -= x_i U[i-2:i, i]), each in index order. Its
    AVX2 / AVX-512 kernels fuse those multiply-adds (``fused``); ``solve_flags`` finds out which
    rounding this machine's scipy uses.
    """
    m = b.size
    z = b.copy()
    for i in range(m):
        ln = min(i, 2)
        if ln > 0:
            dot = 0.0
            for q in range(ln):
                dot = _mul_add(factor[2 - ln + q, i], z[i - ln + q], dot, fused)
            z[i] -= dot
        z[i] /= factor[2, i]
    for i in range(m - 1, -1, -1):
        z[i] /= factor[2, i]
        alpha = -z[i]
        ln = min(i, 2)
        for q in range(ln):
            z[i - ln + q] = _mul_add(alpha, factor[2 - ln + q, i], z[i - ln + q], fused)
    return z


@njit(cache=True, nogil=True)
def gtsv(off, diag, rhs, fused):
    """LAPACK ``dgtsv`` (one right-hand side) of the symmetric tridiagonal system with the
    constant off-diagonal ``off`` and diagonal ``diag`` (M,): returns x (M,). Gaussian
    elimination with partial pivoting, the reference Fortran's loop and operation order;
    ``fused`` rounds its multiply-adds once (``solve_flags`` decides)."""
    n = diag.size
    dl = np.full(max(n - 1, 0), off)
    du = np.full(max(n - 1, 0), off)
    d = diag.copy()
    b = rhs.copy()
    if n == 0:
        return b
    for i in range(n - 1):
        if abs(d[i]) >= abs(dl[i]):
            # No row interchange (d[i] != 0 here: the matrix is positive definite).
            fact = dl[i] / d[i]
            d[i + 1] = _mul_add(-fact, du[i], d[i + 1], fused)
            b[i + 1] = _mul_add(-fact, b[i], b[i + 1], fused)
            if i < n - 2:
                dl[i] = 0.0
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = _mul_add(-fact, temp, du[i], fused)
            if i < n - 2:
                dl[i] = du[i + 1]
                du[i + 1] = -fact * dl[i]
            du[i] = temp
            temp = b[i]
            b[i] = b[i + 1]
            b[i + 1] = _mul_add(-fact, b[i + 1], temp, fused)
    b[n - 1] = b[n - 1] / d[n - 1]
    if n > 1:
        b[n - 2] = _mul_add(-du[n - 2], b[n - 1], b[n - 2], fused) / d[n - 2]
    for i in range(n - 3, -1, -1):
        b[i] = _mul_add(-dl[i], b[i + 2], _mul_add(-du[i], b[i + 1], b[i], fused), fused) / d[i]
    return b


@njit(cache=True, nogil=True)
def _value(x, xp, fp, j):
    """numpy's interpolated value at x, given j: the last index with xp[j] <= x, for
    xp[0] <= x <= xp[-1]."""
    if j == xp.size - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    res = slope * (x - xp[j]) + fp[j]
    if res != res:  # numpy: if NaN in one direction, try the other
        res = slope * (x - xp[j + 1]) + fp[j + 1]
        if res != res and fp[j] == fp[j + 1]:
            res = fp[j]
    return res


@njit(cache=True, nogil=True)
def interp(x, xp, fp):
    """``np.interp(x, xp, fp)`` for a scalar x, xp increasing (K,), K >= 1; same operations."""
    n = xp.size
    if x != x:
        return x
    if n == 1 or x < xp[0]:  # numpy: left value (fp[0]); with K = 1 every x gives fp[0]
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    # The last j with xp[j] <= x (numpy's binary_search_with_guess finds the same j).
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return _value(x, xp, fp, hi if xp[hi] <= x else lo)


@njit(cache=True, nogil=True)
def interp_sorted(xs, xp, fp, out):
    """``out[:] = np.interp(xs, xp, fp)`` for increasing ``xs`` (Q,): one forward walk over xp
    (K,), K >= 1, finding the same j as numpy's search for every x, then ``_value``'s
    operations (written out here: the loop runs ~5x faster with the tail inline)."""
    n = xp.size
    j = 0
    for i in range(xs.size):
        x = xs[i]
        if x != x:
            out[i] = x
            continue
        if n == 1 or x < xp[0]:
            out[i] = fp[0]
            continue
        if x > xp[n - 1]:
            out[i] = fp[n - 1]
            continue
        while j + 1 < n and xp[j + 1] <= x:
            j += 1
        if j == n - 1 or xp[j] == x:
            out[i] = fp[j]
            continue
        slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
        res = slope * (x - xp[j]) + fp[j]
        if res != res:
            res = slope * (x - xp[j + 1]) + fp[j + 1]
            if res != res and fp[j] == fp[j + 1]:
                res = fp[j]
        out[i] = res


@njit(cache=True, nogil=True)
def needs_unwrap(heading):
    """True when some step of ``heading`` (K,) exceeds pi in magnitude (``np.unwrap`` would
    change it); ``controller._unwrapped``'s test."""
    for k in range(heading.size - 1):
        d = heading[k + 1] - heading[k]
        if d > _PI or d < -_PI:
            return True
    return False


@njit(cache=True, nogil=True)
def resample(t, x, y, heading, start_us, step_us, count, t_extra, has_extra):
    """``controller._resample``'s interpolations, for an already unwrapped ``heading`` (K,).

    Query times are start + k step in integer microseconds, times 1e-6, for k < count (R), plus
    ``t_extra`` as the last one when ``has_extra``. Returns query, xs, ys, hs (R or R + 1,).
    """
    size = count + 1 if has_extra else count
    query = np.empty(size)
    for k in range(count):
        query[k] = float(start_us + k * step_us) * 1e-6
    if has_extra:
        query[count] = t_extra
    xs = np.empty(size)
    ys = np.empty(size)
    hs = np.empty(size)
    grid = query[:count]  # increasing
    interp_sorted(grid, t, x, xs)
    interp_sorted(grid, t, y, ys)
    interp_sorted(grid, t, heading, hs)
    if has_extra:
        xs[count] = interp(t_extra, t, x)
        ys[count] = interp(t_extra, t, y)
        hs[count] = interp(t_extra, t, heading)
    return query, xs, ys, hs


@njit(cache=True, nogil=True)
def profile_terms(xs, ys, hs, count, dt):
    """The data terms of ``controller._profiles`` from the first ``count`` = M + 1 poses: the
    velocity fit's right-hand side dt * (cos h_k dx_k + sin h_k dy_k) (M,) and the wrapped
    heading steps dpsi (M,) of the curvature fit."""
    m = count - 1
    rhs = np.empty(m)
    dpsi = np.empty(m)
    for k in range(m):
        hd = hs[k]
        proj = math.cos(hd) * (xs[k + 1] - xs[k])
        proj += math.sin(hd) * (ys[k + 1] - ys[k])
        rhs[k] = dt * proj
        d = hs[k + 1] - hd
        d += _PI
        d %= _TWO_PI
        d -= _PI
        dpsi[k] = d
    return rhs, dpsi


@njit(cache=True, nogil=True)
def profiles(xs, ys, hs, count, dt, factor, rate_penalty, initial_penalty, pb_fused, gt_fused):
    """``controller._profiles`` in one call: velocity (M,) m/s and curvature (M,) 1/m from the
    first ``count`` = M + 1 poses, with the velocity fit's cached banded Cholesky factor
    ``factor`` (3, M) and the solves of ``pbtrs`` / ``gtsv`` rounded as ``pb_fused`` /
    ``gt_fused`` say (``controller.solve_flags``)."""
    rhs, dpsi = profile_terms(xs, ys, hs, count, dt)
    velocity = pbtrs(factor, rhs, pb_fused)
    diag, b = curvature_system(velocity, dpsi, dt, rate_penalty, initial_penalty)
    return velocity, gtsv(-(rate_penalty / (dt * dt)), diag, b, gt_fused)


@njit(cache=True, nogil=True)
def curvature_system(velocity, dpsi, dt, rate_penalty, initial_penalty):
    """Diagonal (M,) and right-hand side (M,) of the curvature fit's tridiagonal normal
    equations (``controller._curvature_fit``; its off-diagonal is the constant -mu)."""
    m = dpsi.size
    mu = rate_penalty / (dt * dt)
    diag = np.empty(m)
    rhs = np.empty(m)
    if m == 0:  # no fit to make (numba does not check bounds: no diag[0] on an empty array)
        return diag, rhs
    for k in range(m):
        w = velocity[k] * dt
        d = w * w
        d += 2.0 * mu
        diag[k] = d
        rhs[k] = w * dpsi[k]
    if m == 1:
        w0 = velocity[0] * dt
        diag[0] = w0 * w0 + initial_penalty
    else:
        diag[0] += initial_penalty - mu
        diag[m - 1] -= mu
    return diag, rhs


@njit(cache=True, nogil=True)
def _principal(a):
    """nuPlan's principal_value, as ``controller._principal``."""
    return (a + _PI) % _TWO_PI - _PI


@njit(cache=True, nogil=True)
def lqr_commands(query, xs, ys, hs, count, velocity, curvature, t0, ego_x, ego_y, ego_heading,
                 v0, steering, dt, n, wheelbase, q_lon, r_lon, q0, q1, q2, r_lat,
                 stopping_velocity, stopping_gain):
    """The tracker's (acceleration m/s^2, steering rate rad/s) from the profiles (M,): the
    reference speed one horizon ahead, stopping mode, the one-step longitudinal LQR and the
    n-step lateral LQR composed in floats, as the end of ``LQRController.commands``."""
    m = count - 1
    profile_times = query[:m]
    v_ref = interp(t0 + n * dt, profile_times, velocity)
    if v_ref <= stopping_velocity and v0 <= stopping_velocity:
        return -stopping_gain * (v0 - v_ref), 0.0
    big_b = n * dt
    accel = -(big_b * q_lon * (v0 - v_ref)) / (big_b * q_lon * big_b + r_lon)
    rx, ry, rh = xs[count], ys[count], hs[count]
    ex, ey = ego_x - rx, ego_y - ry
    lateral_error = -ex * math.sin(rh) + ey * math.cos(rh)
    heading_error = _principal(ego_heading - rh)
    horizon = np.empty(n)
    for k in range(n):
        horizon[k] = t0 + dt * k
    kappa = np.empty(n)
    interp_sorted(horizon, profile_times, curvature, kappa)
    a01 = a02 = a12 = 0.0
    b0 = b1 = b2 = 0.0
    g0 = g1 = 0.0
    for k in range(n):
        vk = v0 + k * dt * accel
        p, q = vk * dt, vk * dt / wheelbase
        a02 += p * a12
        a01 += p
        a12 += q
        b0, b1, b2 = b0 + p * b1, b1 + q * b2, b2 + dt
        g0, g1 = g0 + p * g1, g1 - vk * kappa[k] * dt
    x0, x1, x2 = lateral_error, heading_error, steering
    e0 = x0 + a01 * x1 + a02 * x2 + g0
    e1 = _principal(x1 + a12 * x2 + g1)
    e2 = _principal(x2)
    steering_rate = -(b0 * q0 * e0 + b1 * q1 * e1 + b2 * q2 * e2) / (
        b0 * q0 * b0 + b1 * q1 * b1 + b2 * q2 * b2 + r_lat)
    return accel, steering_rate


@njit(cache=True, nogil=True)
def lqr_step(t, x, y, heading, start_us, step_us, count, t0, factor, dt, rate_penalty,
             initial_penalty, pb_fused, gt_fused, ego_x, ego_y, ego_heading, v0, steering, n,
             wheelbase, q_lon, r_lon, q0, q1, q2, r_lat, stopping_velocity, stopping_gain):
    """The tracker's whole step in one call: ``resample`` (with the reference pose at ``t0`` as
    the extra query), ``profiles`` and ``lqr_commands``, the same functions in the same order
    (one dispatch instead of four: the step runs at every iteration of every rollout).

    Returns (done, accel m/s^2, steering rate rad/s); ``done`` is False, and nothing is
    computed, when the trajectory's heading jumps by more than pi (``needs_unwrap``): the
    caller then unwraps with numpy and calls the parts (``LQRController.commands``)."""
    if needs_unwrap(heading):
        return False, 0.0, 0.0
    query, xs, ys, hs = resample(t, x, y, heading, start_us, step_us, count, t0, True)
    velocity, curvature = profiles(xs, ys, hs, count, dt, factor, rate_penalty, initial_penalty,
                                   pb_fused, gt_fused)
    accel, steering_rate = lqr_commands(query, xs, ys, hs, count, velocity, curvature, t0, ego_x,
                                        ego_y, ego_heading, v0, steering, dt, n, wheelbase, q_lon,
                                        r_lon, q0, q1, q2, r_lat, stopping_velocity, stopping_gain)
    return True, accel, steering_rate
