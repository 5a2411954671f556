"""The profile fits of tuplan_garage's batch LQR tracker (``batch_lqr_utils.py``), as they run.

PDM-Closed simulates its proposals with tuplan's own batch re-implementation of nuPlan's LQR
tracker (``BatchLQRTracker``). Its curvature fit is nuPlan's, but its velocity fit is not quite:
tuplan's ``_make_banded_difference_matrix`` fills the +1 band first and then writes the -1 band
over columns 0 .. n-1, which erases every +1 but the last row's::

    banded_matrix[:, 1:] = eye
    banded_matrix[:, :-1] = -eye

So where nuPlan (``tracker_utils.py``, the simulation's controller, ``sim.controller``) penalises
the jerk, jerk_penalty * sum_j (a_{j+1} - a_j)^2, tuplan's proposals are fitted with
jerk_penalty * (sum_{j < M-3} a_j^2 + (a_{M-2} - a_{M-3})^2): the accelerations themselves. The
fitted speeds then lag a sharp change of the IDM's acceleration (the first step's -3 m/s^2 from
the zero lead, a lead braking), and the simulated proposals end up to centimetres away from
nuPlan-fitted ones: enough to flip a drivable-area, TTC or comfort check at the margin.

The least-squares problem is tuplan's: unknowns x = (v0, a_0 .. a_{M-2}), data the M pose
displacements. Its normal matrix A^T A + jerk_penalty R^T R does not depend on the data (each
displacement's two rows carry cos(h) and sin(h), whose squares sum to 1), so its pseudo-inverse
is computed once per (M, dt, penalty); the data enter through A^T y, the displacements projected
on the headings. The curvature fit is nuPlan's (tridiagonal in the curvature profile, as
``sim.controller``), fed with these speeds.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit
from scipy.linalg.lapack import dgtsv


@lru_cache(maxsize=16)
def _velocity_fit_inverse(m: int, dt: float, jerk_penalty: float) -> np.ndarray:
    """pinv(A^T A + jerk_penalty R^T R) (M, M) of tuplan's velocity fit for M displacements;
    read-only, shared. A^T A is taken with heading 0 (it is the same for every heading)."""
    a = np.tril(np.full((m, m), dt * dt))  # the x rows: dt^2 for a_0 .. a_{i-1} ...
    a[:, 0] = dt  # ... and dt for v0
    a[0, 1:] = 0.0
    banded = np.zeros((m - 2, m - 1))
    eye = np.eye(m - 2)
    banded[:, 1:] = eye
    banded[:, :-1] = -eye  # tuplan's order: overwrites the +1 band but the last row's
    r = np.hstack([np.zeros((m - 2, 1)), banded])
    inv = np.linalg.pinv(a.T @ a + jerk_penalty * (r.T @ r))
    inv.setflags(write=False)
    return inv


def _curvature_profile(dpsi: np.ndarray, velocity: np.ndarray, dt: float, rate_penalty: float,
                       initial_penalty: float) -> np.ndarray:
    """nuPlan's (and tuplan's) curvature fit for one proposal, solved for the curvature profile
    (M,) 1/m: sum_k (dpsi_k - dt v_k c_k)^2 + rate_penalty sum_j ((c_{j+1} - c_j) / dt)^2 +
    initial_penalty c_0^2, a tridiagonal system (the same LAPACK call as ``sim.controller``)."""
    m = dpsi.shape[0]
    w = velocity * dt
    mu = rate_penalty / (dt * dt)
    diag = w * w + 2.0 * mu
    if m == 1:
        diag[0] = w[0] * w[0] + initial_penalty
    else:
        diag[0] += initial_penalty - mu
        diag[-1] -= mu
    off = np.full(max(m - 1, 0), -mu)
    return dgtsv(off, diag, off, w * dpsi)[3]


def tuplan_profiles(poses: np.ndarray, dt: float, jerk_penalty: float, rate_penalty: float,
                    initial_penalty: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (P, M) m/s and curvature (P, M) 1/m profiles of P pose sequences (P, M+1, 3)
    rear axle, as tuplan's ``get_velocity_curvature_profiles_with_derivatives_from_poses``."""
    num_p, num_k, _ = poses.shape
    m = num_k - 1
    d = np.diff(poses, axis=1)
    hd = poses[:, :-1, 2]
    proj = np.cos(hd) * d[..., 0] + np.sin(hd) * d[..., 1]  # (P, M) displacements on the headings
    tail = np.cumsum(proj[:, ::-1], axis=1)[:, ::-1]  # sum over i >= j
    aty = np.concatenate([dt * tail[:, :1], dt * dt * tail[:, 1:]], axis=1)  # A^T y (P, M)
    x = aty @ _velocity_fit_inverse(m, dt, jerk_penalty).T
    velocity = x[:, :1] + np.concatenate([np.zeros((num_p, 1)), np.cumsum(x[:, 1:] * dt, axis=1)], axis=1)
    dpsi = np.arctan2(np.sin(d[..., 2]), np.cos(d[..., 2]))  # tuplan's normalize_angle
    if m < 2:
        curvature = np.stack([_curvature_profile(dpsi[i], velocity[i], dt, rate_penalty, initial_penalty)
                              for i in range(num_p)])
        return velocity, curvature
    curvature = np.empty((num_p, m))  # the P tridiagonal solves in one compiled call
    curvature_profiles(np.ascontiguousarray(dpsi), np.ascontiguousarray(velocity), dt, rate_penalty,
                       initial_penalty, curvature)
    return velocity, curvature


@njit(cache=True, nogil=True)
def _dgtsv(dl, d, du, b):
    """LAPACK's ``dgtsv`` for one right-hand side, in place (reference LAPACK's NRHS = 1
    branch operation for operation: Gaussian elimination with partial pivoting, then the back
    substitution). On a zero pivot it stops where LAPACK returns (INFO > 0), leaving ``b`` as
    LAPACK leaves it. ``dl``, ``du`` (N-1,), ``d``, ``b`` (N,)."""
    n = d.size
    for i in range(n - 2):
        if abs(d[i]) >= abs(dl[i]):
            if d[i] != 0.0:
                fact = dl[i] / d[i]
                d[i + 1] = d[i + 1] - fact * du[i]
                b[i + 1] = b[i + 1] - fact * b[i]
            else:
                return
            dl[i] = 0.0
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            dl[i] = du[i + 1]
            du[i + 1] = -fact * dl[i]
            du[i] = temp
            temp = b[i]
            b[i] = b[i + 1]
            b[i + 1] = temp - fact * b[i + 1]
    if n > 1:
        i = n - 2
        if abs(d[i]) >= abs(dl[i]):
            if d[i] != 0.0:
                fact = dl[i] / d[i]
                d[i + 1] = d[i + 1] - fact * du[i]
                b[i + 1] = b[i + 1] - fact * b[i]
            else:
                return
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            du[i] = temp
            temp = b[i]
            b[i] = b[i + 1]
            b[i + 1] = temp - fact * b[i + 1]
    if d[n - 1] == 0.0:
        return
    b[n - 1] = b[n - 1] / d[n - 1]
    if n > 1:
        b[n - 2] = (b[n - 2] - du[n - 2] * b[n - 1]) / d[n - 2]
    for i in range(n - 3, -1, -1):
        b[i] = (b[i] - du[i] * b[i + 1] - dl[i] * b[i + 2]) / d[i]


@njit(cache=True, nogil=True)
def curvature_profiles(dpsi, velocity, dt, rate_penalty, initial_penalty, out):
    """``_curvature_profile`` of every row (P, M), M >= 2, into ``out`` (P, M): the same
    system (the same float operations) solved by ``_dgtsv``, LAPACK's dgtsv step by step."""
    num_p, m = dpsi.shape
    mu = rate_penalty / (dt * dt)
    d = np.empty(m)
    dl = np.empty(m - 1)
    du = np.empty(m - 1)
    for p in range(num_p):
        for k in range(m):
            w = velocity[p, k] * dt
            d[k] = w * w + 2.0 * mu
            out[p, k] = w * dpsi[p, k]
        d[0] += initial_penalty - mu
        d[m - 1] -= mu
        dl[:] = -mu
        du[:] = -mu
        _dgtsv(dl, d, du, out[p])
