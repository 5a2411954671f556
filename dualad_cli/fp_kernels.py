"""Two float primitives the compiled kernels share to round as numpy does on this kind of
machine: ``fma`` (a * b + c rounded once) and ``cmul`` (a complex product as numpy's array loop
rounds it: its SIMD loop computes ``re = fma(ar, br, -(ai bi))``, ``im = fma(ar, bi, ai br)``; a
real times a complex array is a complex product with a zero imaginary part, which ``fma``
rounds like a plain product).

Used by the kernels of the controller (``sim.controller_kernel``) and of the planners
(``planners.parts.{idm_kernel,frenetix_kernel,pdm_kernels,pdm_area_kernel}``), each of which is
``==``-tested against the numpy code it replaced. Both are inlined into their callers, and
numba's on-disk cache of a caller does not notice a change in this file: they are fixed
definitions (the LLVM intrinsic and numpy's rounding), and whoever edits them must clear the
kernels' ``__pycache__`` folders.
"""

from __future__ import annotations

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
