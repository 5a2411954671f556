"""Compiled Savitzky-Golay pieces of the PDM scorer's comfort (``pdm_scorer._savgol``).

``metrics.comfort.savgol_rows`` is scipy's ``savgol_filter(..., mode="interp")`` bit for bit:
scipy's ``convolve1d`` for the interior, a least-squares fit per edge (LAPACK's gelsd) and
scipy's ``polyval`` for the edge values. The comfort of 15 proposals calls it eight times per
planning step on (15, 41) rows, where the per-call overhead of ``convolve1d`` and the dozen
small numpy operations of the edge evaluation dominate. Here:

* ``correlate_rows`` is scipy's ``NI_Correlate1D`` loop (``ndimage/src/ni_filters.c``) as it
  runs for ``convolve1d(x, w, mode="constant")``: the weights reversed, the origin shifted for
  an even length, samples outside the row 0 (cval), and the loop scipy picks: for an odd
  length whose weights are symmetric (or antisymmetric) within DBL_EPSILON, the centre term
  and then the pairs (x[i - j] + x[i + j]) w[-j] (resp. minus), else the plain sum starting
  from the last tap. The same operations in the same order, so the same bits; only the
  outputs the edges do not overwrite are computed.
* ``edge_values`` is scipy's ``_fit_edge`` evaluation: Horner from v = 0 (``polyval``), then
  / delta ** deriv.

The fit itself stays with LAPACK (``metrics.comfort._edge_poly``). ``tests/planners/
test_pdm_kernels.py`` compares the result with scipy's ``savgol_filter`` with ``==``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: C's DBL_EPSILON, scipy's symmetry tolerance.
_DBL_EPSILON = float(np.finfo(float).eps)


def correlate_plan(weights: np.ndarray) -> tuple[np.ndarray, int, int]:
    """``convolve1d``'s arguments for ``NI_Correlate1D``: the reversed weights (contiguous),
    the origin (-1 for an even length, else 0) and scipy's symmetry flag (1 symmetric, -1
    antisymmetric, 0 neither; only odd lengths are tested)."""
    fw = np.ascontiguousarray(np.asarray(weights, dtype=float)[::-1])
    origin = -1 if len(fw) % 2 == 0 else 0
    size = len(fw)
    size1 = size // 2
    symmetric = 0
    if size & 1:
        symmetric = 1
        for i in range(1, size // 2 + 1):
            if abs(fw[i + size1] - fw[size1 - i]) > _DBL_EPSILON:
                symmetric = 0
                break
        if symmetric == 0:
            symmetric = -1
            for i in range(1, size // 2 + 1):
                if abs(fw[size1 + i] + fw[size1 - i]) > _DBL_EPSILON:
                    symmetric = 0
                    break
    return fw, origin, symmetric


@njit(cache=True, nogil=True)
def correlate_rows(x, fw, origin, symmetric, lo, hi, y):
    """``convolve1d(x, w, axis=-1, mode="constant")`` of rows ``x`` (P, T) at outputs
    lo .. hi - 1 into ``y`` (P, T); ``fw``, ``origin``, ``symmetric`` from ``correlate_plan``.
    scipy's loop over its line buffer (the row between cval 0 paddings): output l reads the
    row around l - origin, the far taps first."""
    size = fw.size
    size1 = size // 2
    size2 = size - size1 - 1
    n = x.shape[1]
    pad = size + 1
    buf = np.zeros(n + 2 * pad)
    for p in range(x.shape[0]):
        for i in range(n):
            buf[pad + i] = x[p, i]
        for ll in range(lo, hi):
            c = ll - origin + pad
            if symmetric > 0:
                acc = buf[c] * fw[size1]
                for jj in range(-size1, 0):
                    acc += (buf[c + jj] + buf[c - jj]) * fw[size1 + jj]
            elif symmetric < 0:
                acc = buf[c] * fw[size1]
                for jj in range(-size1, 0):
                    acc += (buf[c + jj] - buf[c - jj]) * fw[size1 + jj]
            else:
                acc = buf[c + size2] * fw[size1 + size2]
                for jj in range(-size1, size2):
                    acc += buf[c + jj] * fw[size1 + jj]
            y[p, ll] = acc


@njit(cache=True, nogil=True)
def edge_values(c, start, i_start, i_stop, scale, y):
    """The polynomials ``c`` (D, P) (highest power first) at i_start .. i_stop - 1, counted from
    the window's ``start``, by Horner from 0 (scipy's ``polyval``), / ``scale`` (delta **
    deriv), into ``y[:, i_start:i_stop]`` (P, T)."""
    for p in range(c.shape[1]):
        for i in range(i_start, i_stop):
            u = float(i - start)
            v = 0.0
            for j in range(c.shape[0]):
                v = v * u + c[j, p]
            y[p, i] = v / scale
