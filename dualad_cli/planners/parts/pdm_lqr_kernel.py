"""Compiled step of PDM-Closed's batch LQR tracker and kinematic bicycle (``simulate_proposals``).

``simulate_proposals`` advances the 15 proposals 40 steps; as array code each step is ~60 numpy
calls on arrays of 15 x 10, as a compiled loop a few microseconds. The kernel performs the
floating-point operations of the numpy step it replaces (kept in
``tests/planners/reference/pdm_closed_v1.py``) in the same order, so the simulated states are
identical bit for bit (``tests/planners/test_pdm_kernels.py``): the horizon sums are numpy's
pairwise sums (8 partial sums for 8 to 128 terms), the exclusive sums numpy's running sums.
``tan`` of the steering angle is handed in, computed by numpy, because numpy's ``tan`` rounds
differently from numba's on this class of machine (SIMD libraries); ``sin``, ``cos``, ``sqrt``
and ``%`` agree.

Units: m, rad, s, m/s, m/s^2. Shapes: P proposals, ``poses`` (P, T+1, 3) rear-axle reference,
``sin_h``, ``cos_h`` (P, T+1) of its heading, ``velocity``, ``curvature`` (P, T) the fitted
profiles; the state ``x, y, h, v, a, delta`` (P,) is updated in place.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualad_cli.fp_kernels import pairwise_sum, svml_tan8

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True)
def _wrap(a):
    """``geometry.wrap_angle``: into [-pi, pi)."""
    return (a + _PI) % _TWO_PI - _PI


@njit(cache=True, nogil=True)
def lqr_step(i, n, dt, wheelbase, q_lon, r_lon, q0, q1, q2, r_lat, stop_v, stop_gain, tau_a, tau_s,
             max_steer, poses, sin_h, cos_h, velocity, curvature, tan_delta, x, y, h, v, a, delta, out,
             tracker_wheelbase):
    """Step ``i`` of every proposal: the LQR commands over a horizon of ``n`` steps of ``dt``
    (speed reference profile[min(i + n, last)], curvatures profile[i .. i + n - 1] clamped),
    then the bicycle (lags, Euler). ``tan_delta`` (P,) is numpy's tan of ``delta``. The new
    x, y, h, v, a are also written to ``out[:, :, i + 1]`` (5, P, T+1). The LQR's lateral model
    uses ``tracker_wheelbase`` (m), the bicycle ``wheelbase`` (m): tuplan's tracker keeps its
    default vehicle while its bicycle takes the ego's."""
    num_p = x.size
    m = velocity.shape[1]
    big_b = n * dt
    b2 = n * dt
    pk = np.empty(n)
    qk = np.empty(n)
    t0 = np.empty(n)
    t1 = np.empty(n)
    t2 = np.empty(n)
    t3 = np.empty(n)
    t4 = np.empty(n)
    for p in range(num_p):
        ex, ey = x[p] - poses[p, i, 0], y[p] - poses[p, i, 1]
        e_lat = -ex * sin_h[p, i] + ey * cos_h[p, i]
        e_hd = _wrap(h[p] - poses[p, i, 2])
        v_ref = velocity[p, min(i + n, m - 1)]
        accel = -(big_b * q_lon * (v[p] - v_ref)) / (big_b * q_lon * big_b + r_lon)
        # Running sums as np.cumsum: q_excl = cumsum(q) - q, and likewise for q k dt and g.
        c_q, c_qk, c_g = 0.0, 0.0, 0.0
        for k in range(n):
            kdt = k * dt
            vk = v[p] + kdt * accel
            pk[k] = vk * dt
            qk[k] = vk * dt / tracker_wheelbase
            qkdt = qk[k] * kdt
            gk = -vk * curvature[p, min(i + k, m - 1)] * dt
            c_q += qk[k]
            c_qk += qkdt
            c_g += gk
            t0[k] = pk[k] * (c_q - qk[k])  # p * q_excl
            t1[k] = pk[k] * (c_qk - qkdt)  # p * b1_excl
            t2[k] = qkdt
            t3[k] = pk[k] * (c_g - gk)  # p * g1_excl
            t4[k] = gk
        a01, a12 = pairwise_sum(pk, n), pairwise_sum(qk, n)
        a02 = pairwise_sum(t0, n)
        b0 = pairwise_sum(t1, n)
        b1 = pairwise_sum(t2, n)
        g0, g1 = pairwise_sum(t3, n), pairwise_sum(t4, n)
        e0 = e_lat + a01 * e_hd + a02 * delta[p] + g0
        e1 = _wrap(e_hd + a12 * delta[p] + g1)
        e2 = _wrap(delta[p])
        steer_rate = -(b0 * q0 * e0 + b1 * q1 * e1 + b2 * q2 * e2) / (
            b0 * q0 * b0 + b1 * q1 * b1 + b2 * q2 * b2 + r_lat)
        if v_ref <= stop_v and v[p] <= stop_v:
            accel = -stop_gain * (v[p] - v_ref)
            steer_rate = 0.0
        a[p] = a[p] + dt / (dt + tau_a) * (accel - a[p])
        d_ideal = delta[p] + dt * steer_rate
        d_lag = delta[p] + dt / (dt + tau_s) * (d_ideal - delta[p])
        rate = (d_lag - delta[p]) / dt
        x[p] = x[p] + v[p] * np.cos(h[p]) * dt
        y[p] = y[p] + v[p] * np.sin(h[p]) * dt
        h[p] = _wrap(h[p] + v[p] * tan_delta[p] / wheelbase * dt)
        v[p] = v[p] + a[p] * dt
        delta[p] = min(max(delta[p] + rate * dt, -max_steer), max_steer)
        out[0, p, i + 1], out[1, p, i + 1], out[2, p, i + 1] = x[p], y[p], h[p]
        out[3, p, i + 1], out[4, p, i + 1] = v[p], a[p]


@njit(cache=True, nogil=True)
def lqr_run(m, n, dt, wheelbase, q_lon, r_lon, q0, q1, q2, r_lat, stop_v, stop_gain, tau_a, tau_s,
            max_steer, poses, sin_h, cos_h, velocity, curvature, tan_buf, tan_delta, x, y, h, v, a,
            delta, out, tracker_wheelbase):
    """The ``m`` steps of ``lqr_step`` in one call (``tracker_wheelbase`` as there), numpy's
    ``tan(delta)`` before each from numpy's own SVML routine (``fp_kernels.svml_tan8``: only
    when ``svml_exact()``).
    ``tan_buf``, ``tan_delta``: scratch arrays of P rounded up to a multiple of 8, ``tan_buf``'s
    padding 0."""
    num_p = x.size
    for i in range(m):
        for p in range(num_p):
            tan_buf[p] = delta[p]
        for j in range(0, tan_buf.size, 8):
            svml_tan8(tan_buf, tan_delta, j)
        lqr_step(i, n, dt, wheelbase, q_lon, r_lon, q0, q1, q2, r_lat, stop_v, stop_gain, tau_a,
                 tau_s, max_steer, poses, sin_h, cos_h, velocity, curvature, tan_delta, x, y, h, v,
                 a, delta, out, tracker_wheelbase)
