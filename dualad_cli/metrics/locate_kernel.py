"""Compiled GEOS ``project`` for the scoring (``metrics.locate.locate_on_line``).

GEOS's LengthIndexOfPoint::indexOfFromStart walks every segment for every point; as one
compiled loop that is microseconds per point on lane baselines and route chains of a few
hundred vertices, where the k-d tree pruning it replaces cost two tree builds per call.
``cache=True`` stores the machine code next to this file; ``nogil=True`` lets threads share it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dualad_cli.fp_kernels import segment_distance


# error_model="numpy": a degenerate closest segment divides 0 by 0, which must give NaN (and
# land on the segment's end below), as in numpy and GEOS, not raise ZeroDivisionError.
@njit(cache=True, nogil=True, error_model="numpy")
def locate(line, pts, out):
    """Arc length (m) along ``line`` (V, 2), V >= 2, of the closest point to each of ``pts``
    (M, 2), into ``out`` (M,): shapely's ``line_locate_point`` bit for bit.

    Per point: Distance::pointToSegment to every segment; the smallest wins, the first among
    equals (GEOS's in-order strict <); the measure is the in-order sum of the lengths of the
    segments before it plus LineSegment::projectionFactor (0 at the start point, 1 at the end
    point), clamped to [0, 1], times its length (segmentNearestMeasure).

    Work saved, results unchanged: the segment starts are summed once per call, the search
    starts from the previous point's segment (consecutive poses are close), and a segment whose
    bounding box is farther than the best distance so far (with a relative margin of 1e-9 far
    above the rounding of either distance) cannot win and is skipped.
    """
    nseg = line.shape[0] - 1
    start = np.empty(nseg)
    seg_len = np.empty(nseg)
    acc = 0.0
    for k in range(nseg):
        lx, ly = line[k, 0] - line[k + 1, 0], line[k, 1] - line[k + 1, 1]
        ln = np.sqrt(lx * lx + ly * ly)
        start[k] = acc
        seg_len[k] = ln
        acc += ln
    prev = 0
    for i in range(pts.shape[0]):
        px, py = pts[i, 0], pts[i, 1]
        best_k = prev
        best = segment_distance(px, py, line[prev, 0], line[prev, 1], line[prev + 1, 0],
                                 line[prev + 1, 1])
        if best != best:  # NaN coordinates: the plain in-order scan decides
            best, best_k = np.inf, 0
        for k in range(nseg):
            ax, ay, bx, by = line[k, 0], line[k, 1], line[k + 1, 0], line[k + 1, 1]
            gx = max(min(ax, bx) - px, 0.0, px - max(ax, bx))
            gy = max(min(ay, by) - py, 0.0, py - max(ay, by))
            reach = best * (1.0 + 1e-9) + 1e-100
            if gx * gx + gy * gy > reach * reach:
                continue
            d = segment_distance(px, py, ax, ay, bx, by)
            if d < best or (d == best and k < best_k):
                best, best_k = d, k
        prev = best_k
        ax, ay = line[best_k, 0], line[best_k, 1]
        bx, by = line[best_k + 1, 0], line[best_k + 1, 1]
        if px == ax and py == ay:
            f = 0.0
        elif px == bx and py == by:
            f = 1.0
        else:
            dx, dy = bx - ax, by - ay
            f = ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)
        # f <= 0: the start; f <= 1: inside; else (also NaN, a degenerate segment): the end.
        if f <= 0.0:
            out[i] = start[best_k]
        elif f <= 1.0:
            out[i] = start[best_k] + f * seg_len[best_k]
        else:
            out[i] = start[best_k] + seg_len[best_k]
