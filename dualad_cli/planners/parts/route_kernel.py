"""The exact projection of a point onto ``route.PathProjector``'s path, as its numpy code
computes it, for the compiled kernels of IDM, Frenetix and PDM-Closed (``idm_kernel``,
``frenetix_kernel``, ``pdm_kernels``), which are each ``==``-tested against the numpy code.

The helper is inlined into its callers, and numba's on-disk cache of a caller does not notice a
change in this file: whoever edits it must clear the kernels' ``__pycache__`` folders (as for
``dualad_cli.fp_kernels``).
"""

from __future__ import annotations

from numba import njit

from dualad_cli.fp_kernels import cmul


@njit(cache=True, nogil=True, inline="always")
def nearest_of_four(zr, zi, base, a_re, a_im, ab_re, ab_im, seg_len2):
    """The nearest of the four padded segments ``base - 2 .. base + 1`` around a raster cell's
    vertex to the point (zr, zi) (m); the first smallest distance wins (np.argmin). Segment j
    starts at (a_re[j], a_im[j]) with direction (ab_re[j], ab_im[j]) and squared length
    seg_len2[j] (m^2), as ``PathProjector.kernel_args`` holds them. Returns (j, squared distance
    (m^2), clamped parameter t in [0, 1], residual re, residual im), the products rounded as
    numpy's complex loop (``cmul``)."""
    best_j = -1
    best_d2 = best_t = best_rr = best_ri = 0.0
    for j in range(base - 2, base + 2):
        apr, api = zr - a_re[j], zi - a_im[j]
        dot, _ = cmul(apr, api, ab_re[j], -ab_im[j])  # (ap * conj(ab)).real
        t = min(max(dot / seg_len2[j], 0.0), 1.0)
        tr, ti = cmul(t, 0.0, ab_re[j], ab_im[j])  # t * ab, t cast to t + 0i
        rr, ri = apr - tr, api - ti
        d2 = rr * rr + ri * ri
        if best_j < 0 or d2 < best_d2:
            best_j, best_d2, best_t, best_rr, best_ri = j, d2, t, rr, ri
    return best_j, best_d2, best_t, best_rr, best_ri
