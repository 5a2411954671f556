"""Polynomial trajectory sampling in the Frenet frame, vectorised over all samples.

The Frenetix scheme (Werling et al., "Optimal trajectory generation for dynamic street scenarios
in a Frenet frame"): a longitudinal quartic s(t) for velocity keeping (start state s, s', s'';
end velocity and zero end acceleration at horizon T) and a lateral quintic d(t) (start d, d', d'';
end offset with zero end speed and acceleration). Past its horizon a sample continues at its end
velocity and end offset, so every sample covers the same time grid.

Everything here is array arithmetic: N samples x K time steps in a handful of numpy calls.
"""

from __future__ import annotations

import math

import numpy as np

from dualad_cli.planners.parts import frenetix_eval_kernel as eval_kernel
from dualad_cli.planners.parts import frenetix_kernel as kernel


def quartic_velocity_keeping(s0: float, v0: float, a0: float, v_end: np.ndarray, horizon: np.ndarray,
                             t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s(t), s'(t), s''(t) of quartics, shapes (N, K).

    ``v_end`` (N,) m/s end velocities and ``horizon`` (N,) s; ``t`` (K,) s from now. Coefficients
    solve s'(T) = v_end, s''(T) = 0 given s(0) = s0, s'(0) = v0, s''(0) = a0; for t > T the
    sample moves on at v_end.
    """
    # Two linear conditions on (a3, a4): 3 a3 T^2 + 4 a4 T^3 = v_end - v0 - a0 T and
    # 6 a3 T + 12 a4 T^2 = -a0, with a2 = a0 / 2; the polynomial is evaluated at
    # tt = min(t, T) and the sample drives on at v_end for t - tt (compiled:
    # ``frenetix_eval_kernel.quartic_profiles``, the numpy expressions term by term). Past T
    # the polynomial's own end state holds (s'(T) = v_end, s''(T) = 0) up to rounding.
    shape = (v_end.size, t.size)
    s, ds, dds = np.empty(shape), np.empty(shape), np.empty(shape)
    eval_kernel.quartic_profiles(float(s0), float(v0), float(a0), np.ascontiguousarray(v_end, float),
                                 np.ascontiguousarray(horizon, float), np.ascontiguousarray(t, float),
                                 s, ds, dds)
    return s, ds, dds


def quintic(x0: float, dx0: float, ddx0: float, x_end: np.ndarray, length: np.ndarray,
            u: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """x(u) of quintics with zero end slope and curvature, shape (N, K).

    x(0) = x0, x'(0) = dx0, x''(0) = ddx0, x(U) = x_end, x'(U) = x''(U) = 0 with U = ``length``
    (N,); ``u`` (N, K) or (K,) is clamped to [0, U] (the sample holds x_end beyond U).

    With ``rows`` (N,), ``length`` (R,) and ``u`` (R, K) are given per distinct row, sample n
    using row ``rows[n]``: the same values as ``quintic(..., length[rows], u[rows])``, with the
    powers of u taken once per row (they are most of the work) and the polynomial summed in a
    kernel (``frenetix_kernel.quintic_rows``, the same operations in the same order).
    """
    U = np.maximum(length, 1e-9)[:, None]
    uu = np.minimum(np.broadcast_to(u, np.broadcast_shapes(np.shape(u), U.shape)), U)
    if rows is not None:
        U = U[rows]
    c0, c1, c2 = x0, dx0, 0.5 * ddx0
    # Remaining conditions in the normalised variable: residuals of the cubic part at U.
    r0 = x_end[:, None] - (c0 + c1 * U + c2 * U**2)
    r1 = -(c1 + 2.0 * c2 * U)
    r2 = -2.0 * c2
    c3 = (10.0 * r0 - 4.0 * r1 * U + 0.5 * r2 * U**2) / U**3
    c4 = (-15.0 * r0 + 7.0 * r1 * U - r2 * U**2) / U**4
    c5 = (6.0 * r0 - 3.0 * r1 * U + 0.5 * r2 * U**2) / U**5
    if rows is None:
        return c0 + c1 * uu + c2 * uu**2 + c3 * uu**3 + c4 * uu**4 + c5 * uu**5
    out = np.empty((rows.size, uu.shape[1]))
    kernel.quintic_rows(float(c0), float(c1), float(c2), c3[:, 0].copy(), c4[:, 0].copy(),
                        c5[:, 0].copy(), np.ascontiguousarray(uu), uu**2, uu**3, uu**4, uu**5,
                        rows, out)
    return out


class QuinticGrid:
    """``quintic`` on one fixed parameter grid: lengths U (R,) and ``u`` (K,) or (R, K), as
    ``quintic(..., length, u)`` takes them. The clamped parameter, its powers and those of U
    (numpy's ``**``, most of the work) are taken once; ``evaluate`` gives bitwise
    ``quintic(x0, dx0, ddx0, x_end, length, u)``, the polynomial summed in
    ``frenetix_kernel.quintic_rows``. The time-parametrised lateral profiles use one per job:
    their horizons and time grid never change."""

    def __init__(self, length: np.ndarray, u: np.ndarray):
        U = np.maximum(length, 1e-9)[:, None]
        uu = np.minimum(np.broadcast_to(u, np.broadcast_shapes(np.shape(u), U.shape)), U)
        self.length, self.u = np.array(length, float), np.array(u, float)
        self._U, self._U2, self._U3, self._U4, self._U5 = U, U**2, U**3, U**4, U**5
        self._uu = np.ascontiguousarray(uu)
        self._powers = tuple(np.ascontiguousarray(uu**k) for k in (2, 3, 4, 5))
        self._rows = np.arange(U.shape[0])

    def evaluate(self, x0: float, dx0: float, ddx0: float, x_end: np.ndarray) -> np.ndarray:
        """x(u) (R, K) of the quintics from (x0, dx0, ddx0) to ``x_end`` (R,)."""
        U, U2 = self._U, self._U2
        c0, c1, c2 = x0, dx0, 0.5 * ddx0
        r0 = x_end[:, None] - (c0 + c1 * U + c2 * U2)
        r1 = -(c1 + 2.0 * c2 * U)
        r2 = -2.0 * c2
        c3 = (10.0 * r0 - 4.0 * r1 * U + 0.5 * r2 * U2) / self._U3
        c4 = (-15.0 * r0 + 7.0 * r1 * U - r2 * U2) / self._U4
        c5 = (6.0 * r0 - 3.0 * r1 * U + 0.5 * r2 * U2) / self._U5
        out = np.empty(self._uu.shape)
        kernel.quintic_rows(float(c0), float(c1), float(c2), c3[:, 0].copy(), c4[:, 0].copy(),
                            c5[:, 0].copy(), self._uu, *self._powers, self._rows, out)
        return out


def sample_grid(d_end: np.ndarray, v_end: np.ndarray, horizons: np.ndarray) -> tuple[np.ndarray, ...]:
    """All combinations (N = Nd x Nv x Nt) of end offsets, end velocities and horizons, flat."""
    d, v, h = np.meshgrid(d_end, v_end, horizons, indexing="ij")
    return d.ravel(), v.ravel(), h.ravel()


def third_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """Third derivative (jerk) by finite differences along the last axis, shape (..., K-3)."""
    return np.diff(x, 3, axis=-1) / dt**3


class SampleLayout:
    """The N = D x V x T samples of the Frenetix-style planner and their separable profiles.

    Sample n = (i_d * V + i_v) * T + i_t (end offset, end velocity, horizon). s(t) depends only
    on (end velocity, horizon): the V*T longitudinal profiles are computed once, sample n using
    row ``lon[n]``. In the time-parametrised mode d(t) depends only on (end offset, horizon):
    D*T lateral profiles, sample n using row ``lat[n]``.
    """

    def __init__(self, d_samples: np.ndarray, num_v: int, horizons: np.ndarray):
        self.d_samples, self.num_v, self.horizons = d_samples, num_v, horizons
        nd, nv, nt = d_samples.size, num_v, horizons.size
        n = np.arange(nd * nv * nt)
        self.lon = n % (nv * nt)
        self.lat = (n // (nv * nt)) * nt + n % nt
        self.d_end = d_samples[n // (nv * nt)]
        #: The time-parametrised lateral quintics' grid (horizons x the time grid of the last
        #: call), made on the first call.
        self._lateral_grid: QuinticGrid | None = None
        self._lon_horizons = np.tile(horizons, nv)
        self._v_top, self._v_end = math.nan, np.zeros(0)

    def profiles(self, s0: float, v0: float, a0: float, d0: float, theta: float, v_des: float,
                 t: np.ndarray, low_velocity: bool):
        """s, s', s'' (V*T, K), d ((D*T, K), or (N, K) when ``low_velocity``) and the lateral
        row of every sample (N,), from the Frenet start state (s0, v0, a0 along the path; d0
        and the heading ``theta`` relative to it) over the time grid ``t`` (K,) s.

        In the low-velocity mode d is a function of the distance travelled, d'(0) = tan(theta)
        per metre, so each sample has its own d(t)."""
        nv, nt = self.num_v, self.horizons.size
        # The end velocities of the last call are kept: the desired speed seldom changes.
        top = max(v_des, 0.0)
        if top != self._v_top:
            self._v_top = top
            self._v_end = np.repeat(np.linspace(0.0, top, nv), nt)
        s, ds, dds = quartic_velocity_keeping(s0, v0, a0, self._v_end, self._lon_horizons, t)
        if low_velocity:
            # The distance travelled depends only on the longitudinal profile: per row of s.
            sigma = s - s0
            d = quintic(d0, math.tan(theta), 0.0, self.d_end, sigma[:, -1].copy(), sigma, self.lon)
            d = np.where(sigma[self.lon, -1:] > 1e-3, d, d0)
            lat = np.arange(self.lon.size)
        else:
            grid = self._lateral_grid
            if grid is None or not np.array_equal(grid.u, t):
                grid = self._lateral_grid = QuinticGrid(
                    np.tile(self.horizons, self.d_samples.size), t)
            d = grid.evaluate(d0, v0 * math.sin(theta), a0 * math.sin(theta),
                              np.repeat(self.d_samples, nt))
            lat = self.lat
        return s, ds, dds, d, lat
