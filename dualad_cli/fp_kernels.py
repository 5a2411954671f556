"""Float primitives the compiled kernels share to round as numpy (or GEOS) does on this kind
of machine: ``fma`` (a * b + c rounded once), ``cmul`` (a complex product as numpy's array loop
rounds it: its SIMD loop computes ``re = fma(ar, br, -(ai bi))``, ``im = fma(ar, bi, ai br)``; a
real times a complex array is a complex product with a zero imaginary part, which ``fma``
rounds like a plain product), ``pairwise_sum`` (numpy's summation order), ``segment_distance``
(GEOS's point-to-segment distance) and, where numpy exports them, its SVML ``pow`` and ``tan``.

Used by the kernels of the controller (``sim.controller_kernel``), of the metrics
(``metrics.locate_kernel``) and of the planners (``planners.parts.*_kernel*``), each of which is
``==``-tested against the numpy or GEOS code it replaced. They are inlined into their callers,
and numba's on-disk cache of a caller does not notice a change in this file: they are fixed
definitions (the LLVM intrinsic, numpy's and GEOS's rounding), and whoever edits them must clear
the kernels' ``__pycache__`` folders."""

from __future__ import annotations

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


@njit(cache=True, nogil=True, inline="always")
def pairwise_sum(t, n):
    """``np.sum`` of t[:n] (1-D float64) as numpy's pairwise summation computes it (n < 8: in
    order; up to 128: eight interleaved partial sums, combined as a tree, then the remainder in
    order). Longer rows would need numpy's recursive blocks: refused."""
    if n < 8:
        r = 0.0
        for i in range(n):
            r += t[i]
        return r
    if n > 128:
        raise ValueError("row longer than numpy's pairwise block")
    r0, r1, r2, r3, r4, r5, r6, r7 = t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7]
    i = 8
    while i < n - (n % 8):
        r0 += t[i]
        r1 += t[i + 1]
        r2 += t[i + 2]
        r3 += t[i + 3]
        r4 += t[i + 4]
        r5 += t[i + 5]
        r6 += t[i + 6]
        r7 += t[i + 7]
        i += 8
    r = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        r += t[i]
        i += 1
    return r


@njit(cache=True, nogil=True, inline="always")
def segment_distance(px, py, ax, ay, bx, by):
    """GEOS's Distance::pointToSegment (m): the start point's distance for a degenerate segment
    or a projection parameter r <= 0, the end point's for r >= 1, else |s| sqrt(len2)."""
    dax, day = px - ax, py - ay
    d_a = np.sqrt(dax * dax + day * day)
    if ax == bx and ay == by:
        return d_a
    dxb, dyb = bx - ax, by - ay
    len2 = dxb * dxb + dyb * dyb
    r = ((px - ax) * dxb + (py - ay) * dyb) / len2
    if r <= 0.0:
        return d_a
    if r >= 1.0:
        dbx, dby = px - bx, py - by
        return np.sqrt(dbx * dbx + dby * dby)
    s = ((ay - py) * dxb - (ax - px) * dyb) / len2
    return np.abs(s) * np.sqrt(len2)


# ---------------------------------------------------------------------------- numpy's SVML
# On an AVX-512 machine numpy evaluates float64 ``power`` and ``tan`` with the SVML routines
# it links in (``__svml_pow8_ha``, ``__svml_tan8_ha``: 8 lanes, each lane independent) and
# exports from its umath module. Calling those very routines from a kernel gives numpy's bits,
# which numba's libm calls do not; ``svml_exact()`` says whether this numpy does so here (its
# dispatch runs the AVX-512 loops, the symbols exist and a probe agrees with numpy), and a
# kernel that uses ``svml_pow8`` / ``svml_tan8`` must only be called when it returns True.
_SVML_SYMBOLS = ("__svml_pow8_ha", "__svml_tan8_ha")
_SVML_TARGETS = {"AVX512_SKX", "X86_V4"}


def _register_svml() -> bool:
    """Make numpy's SVML routines known to the JIT linker; False when this numpy lacks them."""
    import ctypes

    import llvmlite.binding as llvm

    try:
        import numpy._core._multiarray_umath as umath

        lib = ctypes.CDLL(umath.__file__)
        addresses = {name: ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
                     for name in _SVML_SYMBOLS}
    except (ImportError, OSError, AttributeError):
        return False
    for name, address in addresses.items():
        llvm.add_symbol(name, address)
    return True


def _svml_intrinsic(symbol: str, num_inputs: int):
    """An intrinsic ``f(*inputs, out, i)`` storing symbol(inputs[i:i + 8]) into out[i:i + 8]
    (float64 C arrays; the caller keeps i + 8 within every array)."""

    def codegen(context, builder, signature, args):
        from llvmlite import ir
        from numba.core import cgutils

        vec = ir.VectorType(ir.DoubleType(), 8)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vec, [vec] * num_inputs),
                                            symbol)
        ptrs = [builder.bitcast(builder.gep(context.make_array(ty)(context, builder, val).data,
                                            [args[-1]]), vec.as_pointer())
                for ty, val in zip(signature.args[:-1], args[:-1])]
        result = builder.call(fn, [builder.load(p, align=8) for p in ptrs[:num_inputs]])
        builder.store(result, ptrs[num_inputs], align=8)
        return context.get_dummy_value()

    if num_inputs == 2:
        def typer(typingctx, x, y, out, i):
            return types.void(x, y, out, i), codegen
    else:
        def typer(typingctx, x, out, i):
            return types.void(x, out, i), codegen
    typer.__name__ = symbol.strip("_")
    return intrinsic(typer)


#: out[i:i + 8] = numpy.power(x[i:i + 8], y[i:i + 8]) (float64), only when ``svml_exact()``.
svml_pow8 = _svml_intrinsic("__svml_pow8_ha", 2)
#: out[i:i + 8] = numpy.tan(x[i:i + 8]) (float64), only when ``svml_exact()``.
svml_tan8 = _svml_intrinsic("__svml_tan8_ha", 1)


@njit(cache=True, nogil=True)
def _svml_probe(x, y, pw, tn):
    for i in range(0, x.size, 8):
        svml_pow8(x, y, pw, i)
        svml_tan8(x, tn, i)


_SVML_STATE: list[bool] = []


def svml_exact() -> bool:
    """True when ``svml_pow8`` / ``svml_tan8`` give numpy's float64 power and tan here: numpy's
    dispatch runs its AVX-512 loops for both, it exports the routines, and 4,096 probe values
    (speed ratios, exponents, angles, specials) agree bit for bit. Checked once per process."""
    if not _SVML_STATE:
        _SVML_STATE.append(_check_svml())
    return _SVML_STATE[0]


def _check_svml() -> bool:
    import numpy as np

    try:  # numpy >= 2.0 reports its dispatch; older ones do not, so the kernels are not used
        from numpy.lib.introspect import opt_func_info
    except ImportError:
        return False
    info = opt_func_info(func_name="^power$|^tan$", signature="float64")
    current = {loops.get("current") for func in info.values() for loops in func.values()}
    if len(info) != 2 or not current <= _SVML_TARGETS or not _register_svml():
        return False
    rng = np.random.default_rng(16)
    x = np.concatenate([rng.uniform(0.0, 10.0, 2048), rng.uniform(-4.0, 4.0, 2040),
                        [0.0, -0.0, 1.0, 10.0, 1e-300, 0.5, np.pi / 2, 1e6]])
    y = np.concatenate([np.full(2048, 10.0), rng.uniform(-3.0, 12.0, 2040), np.full(8, 10.0)])
    x[2048:4088] = np.abs(x[2048:4088])
    pw, tn = np.empty_like(x), np.empty_like(x)
    _svml_probe(x, y, pw, tn)
    return bool(np.array_equal(pw, x ** y) and np.array_equal(tn, np.tan(x)))
