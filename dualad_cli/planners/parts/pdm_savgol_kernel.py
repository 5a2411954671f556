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

* ``comfort_rows`` is the whole of ``pdm_scorer.comfort_tuplan`` in one call: the unwrap, the
  eight filters, the 8-decimal roundings and the bounds, with each edge fit the very LAPACK
  call ``metrics.comfort._edge_poly`` makes (``_dgelsd``: scipy's ``cython_lapack.dgelsd``, the
  same matrices, column layout, workspace sizes and rcond). The fits are not batched across
  signals: OpenBLAS's result for a column depends on the other columns of the call (measured:
  window 41, 2,946 of 24,000 columns differ between 15- and 60-column calls), not on the
  arrays' alignment (0 of 4,200 with 8-byte offsets).

``tests/planners/test_pdm_kernels.py`` compares the results with scipy's ``savgol_filter`` and
the numpy comfort chain with ``==``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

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


# ---------------------------------------------------------------------------- the whole comfort
# The edge fits are LAPACK's gelsd, the very routine ``scipy.linalg.lstsq`` (and so
# ``metrics.comfort._edge_poly``) runs: scipy's ``cython_lapack.dgelsd``, called from the kernel
# with the same matrices, column layout, workspace sizes and rcond as the f2py wrapper passes,
# so the same bits, without the wrapper's and ``_edge_poly``'s per-call Python work.
_GELSD_SYMBOL = "dualad_scipy_dgelsd"


def _register_gelsd() -> None:
    """Make scipy's LAPACK dgelsd known to the JIT linker under ``_GELSD_SYMBOL``."""
    import llvmlite.binding as llvm
    from numba.extending import get_cython_function_address

    llvm.add_symbol(_GELSD_SYMBOL, get_cython_function_address("scipy.linalg.cython_lapack", "dgelsd"))


_register_gelsd()


@intrinsic
def _dgelsd(typingctx, ints, a, b, s, rcond, work, iwork):
    """LAPACK ``dgelsd(m, n, nrhs, a, lda, b, ldb, s, rcond, rank, work, lwork, iwork, info)``;
    ``ints`` int32 (8,): m, n, nrhs, lda, ldb, lwork, rank (out), info (out); ``rcond`` (1,);
    ``a``, ``b``, ``s``, ``work`` float64 and ``iwork`` int32 C arrays (Fortran order inside)."""

    def codegen(context, builder, signature, args):
        from llvmlite import ir
        from numba.core import cgutils

        i8p = ir.IntType(8).as_pointer()
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p] * 14),
                                            _GELSD_SYMBOL)
        ptr = [builder.bitcast(context.make_array(ty)(context, builder, val).data, i8p)
               for ty, val in zip(signature.args, args)]
        ip = context.make_array(signature.args[0])(context, builder, args[0]).data

        def i(k):
            return builder.bitcast(builder.gep(ip, [ir.Constant(ir.IntType(64), k)]), i8p)

        builder.call(fn, [i(0), i(1), i(2), ptr[1], i(3), ptr[2], i(4), ptr[3], ptr[4], i(6), ptr[5],
                          i(5), ptr[6], i(7)])
        return context.get_dummy_value()

    return types.void(ints, a, b, s, rcond, work, iwork), codegen


@njit(cache=True, nogil=True)
def _edge_fit(x, start, w, nc, deriv, design, colscale, lwork, liwork, rcond, coef):
    """``metrics.comfort._edge_poly(x, start, start + w, nc - 1, deriv)`` into ``coef``
    (max(nc - deriv, 1), P): gelsd of the design (w, nc) (C order; handed over in Fortran order
    as f2py does) with the rows' windows as right-hand sides, the solution / the column scales,
    then scipy's ``_polyder``. Returns 0, or 1 when ``_edge_poly`` would not take its plain
    path (non-finite input, gelsd's info, a rank below nc): the caller then runs it."""
    num_p = x.shape[0]
    b = np.empty(num_p * w)
    for p in range(num_p):
        for i in range(w):
            v = x[p, start + i]
            if not np.isfinite(v):
                return 1
            b[p * w + i] = v
    a = np.empty(nc * w)
    for j in range(nc):
        for i in range(w):
            a[j * w + i] = design[i, j]
    s = np.empty(nc)
    work = np.empty(lwork)
    iwork = np.empty(liwork, np.int32)
    ints = np.array([w, nc, num_p, w, w, lwork, 0, 0], np.int32)
    rc = np.array([rcond])
    _dgelsd(ints, a, b, s, rc, work, iwork)
    if ints[7] != 0 or ints[6] != nc:
        return 1
    if nc <= deriv:
        coef[:] = 0.0
        return 0
    for j in range(nc - deriv):
        for p in range(num_p):
            c = b[p * w + j] / colscale[j]
            for k in range(deriv):
                c *= float(nc - k - 1 - j)
            coef[j, p] = c
    return 0


@njit(cache=True, nogil=True)
def _savgol_into(x, k, windows, orders, derivs, origins, syms, scales, fws, fw_off, designs,
                 d_off, colscales, lworks, liworks, rconds, y):
    """``pdm_scorer._savgol`` of rows ``x`` (P, T) with plan ``k`` into ``y`` (P, T). Returns
    ``_edge_fit``'s status."""
    n = x.shape[1]
    w, nc, deriv = windows[k], orders[k] + 1, derivs[k]
    half = w // 2
    correlate_rows(x, fws[fw_off[k]:fw_off[k + 1]], origins[k], syms[k], half, n - half, y)
    design = designs[d_off[k]:d_off[k] + w * nc].reshape(w, nc)
    cs = colscales[k, :nc]
    coef = np.empty((max(nc - deriv, 1), x.shape[0]))
    if _edge_fit(x, 0, w, nc, deriv, design, cs, lworks[k], liworks[k], rconds[k], coef):
        return 1
    edge_values(coef, 0, 0, half, scales[k], y)
    if n != w and _edge_fit(x, n - w, w, nc, deriv, design, cs, lworks[k], liworks[k], rconds[k], coef):
        return 1
    edge_values(coef, n - w, n - half, n, scales[k], y)
    return 0


@njit(cache=True, nogil=True)
def _round8(y):
    """numpy's ``round(y, 8)`` in place: rint(y * 1e8) / 1e8."""
    for p in range(y.shape[0]):
        for i in range(y.shape[1]):
            y[p, i] = np.rint(y[p, i] * 1e8) / 1e8


@njit(cache=True, nogil=True)
def comfort_rows(ax, ay0, mag, heading, bounds, windows, orders, derivs, origins, syms, scales, fws,
                 fw_off, designs, d_off, colscales, lworks, liworks, rconds, sig, out):
    """``pdm_scorer.comfort_tuplan`` of P proposals into ``out`` (P,) (1.0 comfortable, else 0.0):
    ``ax``, ``mag`` (|(ax, ay)|, numpy's hypot) and ``heading`` (P, T); ``ay0`` the first
    state's lateral acceleration; ``bounds`` (7,): min and max lon accel, max |lat accel|,
    |jerk|, |lon jerk|, |yaw accel|, |yaw rate|. The plans (``comfort_plan``): 0 the whole-horizon
    acceleration, 1 the 8-sample one, 2 the jerk, 3 the yaw rate, 4 the yaw acceleration.
    ``sig`` (6, P, T) receives the rounded signals: lon accel, lat accel, jerk, lon jerk, yaw
    rate, yaw accel. Returns 0, or 1 when a fit left the plain path (``out`` is then not
    written)."""
    num_p, n = ax.shape
    plan = (windows, orders, derivs, origins, syms, scales, fws, fw_off, designs, d_off, colscales,
            lworks, liworks, rconds)
    ay = np.zeros((num_p, n))
    ay[:, 0] = ay0
    hd = np.empty((num_p, n))  # geometry.unwrap_angle of each row
    two_pi = 2.0 * np.pi
    for p in range(num_p):
        hd[p, 0] = heading[p, 0]
        total = 0.0
        for i in range(1, n):
            total += np.rint((heading[p, i] - heading[p, i - 1]) / two_pi)
            hd[p, i] = heading[p, i] + -two_pi * total
    lon, lat, jm, jl, yr, ya = sig[0], sig[1], sig[2], sig[3], sig[4], sig[5]
    tmp = np.empty((num_p, n))
    if _savgol_into(ax, 0, *plan, lon) or _savgol_into(ay, 0, *plan, lat):
        return 1
    if _savgol_into(mag, 1, *plan, tmp):
        return 1
    _round8(tmp)
    if _savgol_into(tmp, 2, *plan, jm) or _savgol_into(ax, 1, *plan, tmp):
        return 1
    _round8(tmp)
    if _savgol_into(tmp, 2, *plan, jl) or _savgol_into(hd, 3, *plan, yr) or _savgol_into(hd, 4, *plan, ya):
        return 1
    for y in (lon, lat, jm, jl, yr, ya):
        _round8(y)
    for p in range(num_p):
        ok = True
        for i in range(n):
            if not (lon[p, i] > bounds[0] and lon[p, i] < bounds[1] and abs(lat[p, i]) < bounds[2]
                    and abs(jm[p, i]) < bounds[3] and abs(jl[p, i]) < bounds[4]
                    and abs(ya[p, i]) < bounds[5] and abs(yr[p, i]) < bounds[6]):
                ok = False
                break
        out[p] = 1.0 if ok else 0.0
    return 0
