"""scipy's not-a-knot ``CubicSpline`` of a 2-D path, without scipy's per-call overhead.

Lattice-IDM smooths its chosen path at every step: a cubic spline through ~50 knots (x, y in
arc length), sampled with its first derivative every 0.1 m. With scipy that is ~0.6 ms per step,
nearly all of it Python around a few microseconds of arithmetic (``prepare_input``'s array-API
conversions and checks, run twice, ``moveaxis``, ``PPoly``'s validation, ``solve_banded``'s).

This module does the same arithmetic as scipy 1.17's code path for ``CubicSpline(x, y, axis=0)``
with the default ``bc_type='not-a-knot'`` and real ``y`` of shape (n, 2), n >= 4:

1. ``CubicSpline.__init__``: the tridiagonal system of the knot derivatives, built with the same
   IEEE operations in the same order as its numpy expressions (``_system``);
2. ``scipy.linalg.solve_banded((1, 1), ...)``, which for one lower and one upper band calls
   LAPACK's ``?gtsv``: called here directly, with the same diagonals and right-hand side;
3. ``CubicHermiteSpline.__init__``: the power-basis coefficients of each piece; and
   ``PPoly.__call__`` (``_ppoly.evaluate``): each sample's piece and its polynomial, summed term
   by term in ``evaluate``'s order, for the value and the first derivative (``_evaluate``).

The elementwise operations (+, -, *, /) are correctly rounded in numpy, in scipy's compiled
evaluation (built without FMA) and in numba (which does not contract without ``fastmath``), so
the result is bitwise scipy's (``tests/planners/test_cubic_spline.py`` checks it with ``==``).
The checks that make scipy raise (non-finite input, x not strictly increasing, a singular
system, non-finite derivatives) raise the same ``ValueError`` / ``LinAlgError`` here. Three
knots (a parabola, solved with a dense ``solve``) and fewer go to scipy itself.
Compiled once per machine (``cache=True``); ``nogil=True`` as the other kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dgtsv


@njit(cache=True, nogil=True)
def _system(x, y):
    """The not-a-knot tridiagonal system of ``CubicSpline`` for knots ``x`` (n,) and values
    ``y`` (n, 2), n >= 4: a status (0 fine; 1, 2, 3: ``prepare_input`` would raise for
    non-finite ``x``, non-finite ``y``, ``x`` not strictly increasing), the sub-, main and
    super-diagonal ``dl`` (n-1,), ``d`` (n,), ``du`` (n-1,) (``solve_banded``'s ``ab[2, :-1]``,
    ``ab[1]``, ``ab[0, 1:]``) and the right-hand side ``b`` (n, 2)."""
    n = x.size
    dl, d, du = np.empty(n - 1), np.empty(n), np.empty(n - 1)
    b = np.empty((n, 2))
    for i in range(n):
        if not math.isfinite(x[i]):
            return 1, dl, d, du, b
    for i in range(n):
        if not (math.isfinite(y[i, 0]) and math.isfinite(y[i, 1])):
            return 2, dl, d, du, b
    dx = np.empty(n - 1)
    for i in range(n - 1):
        dx[i] = x[i + 1] - x[i]
        if not dx[i] > 0:
            return 3, dl, d, du, b
    slope = np.empty((n - 1, 2))
    for i in range(n - 1):
        for j in range(2):
            slope[i, j] = (y[i + 1, j] - y[i, j]) / dx[i]
    for i in range(1, n - 1):
        d[i] = 2 * (dx[i - 1] + dx[i])          # A[1, 1:-1] = 2 * (dx[:-1] + dx[1:])
        du[i] = dx[i - 1]                       # A[0, 2:] = dx[:-1]
        dl[i - 1] = dx[i]                       # A[-1, :-2] = dx[1:]
        for j in range(2):
            # b[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
            b[i, j] = 3 * (dx[i] * slope[i - 1, j] + dx[i - 1] * slope[i, j])
    # Not-a-knot at the start: A[1, 0] = dx[1], A[0, 1] = x[2] - x[0] = d,
    # b[0] = ((dxr[0] + 2*d) * dxr[1] * slope[0] + dxr[0]**2 * slope[1]) / d.
    d[0] = dx[1]
    dd = x[2] - x[0]
    du[0] = dd
    for j in range(2):
        b[0, j] = ((dx[0] + 2 * dd) * dx[1] * slope[0, j] + (dx[0] * dx[0]) * slope[1, j]) / dd
    # And at the end: A[1, -1] = dx[-2], A[-1, -2] = x[-1] - x[-3] = d,
    # b[-1] = (dxr[-1]**2 * slope[-2] + (2*d + dxr[-1]) * dxr[-2] * slope[-1]) / d.
    d[n - 1] = dx[n - 3]
    dd = x[n - 1] - x[n - 3]
    dl[n - 2] = dd
    for j in range(2):
        b[n - 1, j] = ((dx[n - 2] * dx[n - 2]) * slope[n - 3, j]
                       + (2 * dd + dx[n - 2]) * dx[n - 3] * slope[n - 2, j]) / dd
    return 0, dl, d, du, b


@njit(cache=True, nogil=True)
def _evaluate(x, y, m, q, out, dout):
    """Values ``out`` (Q, 2) and first derivatives ``dout`` (Q, 2) at ``q`` (Q,) of the cubic
    Hermite spline with knots ``x`` (n,), values ``y`` (n, 2) and knot derivatives ``m`` (n, 2):
    ``CubicHermiteSpline``'s coefficients and ``_ppoly.evaluate`` for nu = 0 and 1 with
    ``extrapolate=True`` (``CubicSpline``'s default: a sample beyond an end takes the end piece,
    a NaN sample gives NaN). False, with nothing written, when ``m`` is not finite
    (``CubicHermiteSpline`` raises then)."""
    n = x.size
    for i in range(n):
        if not (math.isfinite(m[i, 0]) and math.isfinite(m[i, 1])):
            return False
    c = np.empty((4, n - 1, 2))
    for i in range(n - 1):
        dxi = x[i + 1] - x[i]
        for j in range(2):
            slope = (y[i + 1, j] - y[i, j]) / dxi
            t = (m[i, j] + m[i + 1, j] - 2 * slope) / dxi
            c[0, i, j] = t / dxi
            c[1, i, j] = (slope - m[i, j]) / dxi - t
            c[2, i, j] = m[i, j]
            c[3, i, j] = y[i, j]
    a, bnd = x[0], x[n - 1]
    interval = 0
    for ip in range(q.size):
        xval = q[ip]
        # find_interval with extrapolate=True: below a the first piece, above b the last one.
        if not (a <= xval <= bnd):
            if xval < a:
                interval = 0
            elif xval > bnd:
                interval = n - 2
            else:  # NaN
                for j in range(2):
                    out[ip, j] = math.nan
                    dout[ip, j] = math.nan
                continue
        elif xval == bnd:
            interval = n - 2
        else:
            # The piece with x[i] <= xval < x[i + 1] (unique: x strictly increasing).
            while xval < x[interval]:
                interval -= 1
            while xval >= x[interval + 1]:
                interval += 1
        h = xval - x[interval]
        for j in range(2):
            # nu = 0: res = 0; z = 1; res += c[3] z; z *= h; res += c[2] z; ... (evaluate's loop)
            z = 1.0
            res = 0.0
            res = res + c[3, interval, j] * z
            z *= h
            res = res + c[2, interval, j] * z
            z *= h
            res = res + c[1, interval, j] * z
            z *= h
            res = res + c[0, interval, j] * z
            out[ip, j] = res
            # nu = 1: the constant term is skipped; prefactors 1, 2, 3.
            z = 1.0
            res = 0.0
            res = res + c[2, interval, j] * z
            z *= h
            res = res + c[1, interval, j] * z * 2.0
            z *= h
            res = res + c[0, interval, j] * z * 3.0
            dout[ip, j] = res
    return True


#: ``prepare_input``'s messages by ``_system``'s status.
_PREPARE_ERRORS = {1: "`x` must contain only finite values.", 2: "`y` must contain only finite values.",
                   3: "`x` must be strictly increasing sequence."}


def spline_with_derivative(x: np.ndarray, y: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(CubicSpline(x, y, axis=0)(q), CubicSpline(x, y, axis=0)(q, 1))``, bitwise.

    ``x`` (n,) knots (float64, finite, strictly increasing), ``y`` (n, 2) float64 values, ``q``
    (Q,) sample points. Returns the values and the first derivatives, each (Q, 2)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    q = np.ascontiguousarray(q, dtype=np.float64)
    n = x.size
    if x.ndim != 1 or y.shape != (n, 2) or n < 4:
        from scipy.interpolate import CubicSpline  # here: scipy.interpolate costs a worker ~0.4 s

        spline = CubicSpline(x, y, axis=0)
        return spline(q), spline(q, 1)
    status, dl, d, du, b = _system(x, y)
    if status:
        raise ValueError(_PREPARE_ERRORS[status])
    _, _, _, m, info = dgtsv(dl, d, du, b, True, True, True, True)
    if info > 0:
        raise LinAlgError("singular matrix")
    if info < 0:
        raise ValueError(f"illegal value in {-info}-th argument of internal gbsv/gtsv")
    out, dout = np.empty((q.size, 2)), np.empty((q.size, 2))
    if not _evaluate(x, y, np.ascontiguousarray(m), q, out, dout):
        raise ValueError("`dydx` must contain only finite values.")  # CubicHermiteSpline's check
    return out, dout
