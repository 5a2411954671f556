"""Arc length of the closest point of a polyline: GEOS's ``project`` (shapely's
``line_locate_point``) re-done in numpy, bit for bit, batched over points.

nuPlan projects with shapely, and our scores must match it to the last digit, so this follows
GEOS's LengthIndexOfPoint::indexOfFromStart exactly: for every segment, in order, the distance
of the point to the segment (Distance::pointToSegment); the first segment with the smallest
distance wins (strict <); the measure is the sum of the lengths of the segments before it,
accumulated in order, plus the projection factor clamped to [0, 1] times its length
(segmentNearestMeasure). Every float operation is the one GEOS performs, in its order, so the
results are identical (tests compare them with shapely on exact ties, vertices, degenerate
segments and random points). GEOS walks every segment for every point; here k-d tree queries
leave only the few segments that can be the closest, a large gain on long lane
baselines (hundreds of vertices) and the 150 poses of a rollout.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _segment_distance(px, py, ax, ay, bx, by, same):
    """Distance::pointToSegment of points to segments (A, B), elementwise (shapes broadcast)."""
    dxb, dyb = bx - ax, by - ay
    len2 = dxb * dxb + dyb * dyb
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ((px - ax) * dxb + (py - ay) * dyb) / len2
        s = ((ay - py) * dxb - (ax - px) * dyb) / len2
    dax, day = px - ax, py - ay
    dbx, dby = px - bx, py - by
    d_a = np.sqrt(dax * dax + day * day)
    d_b = np.sqrt(dbx * dbx + dby * dby)
    inner = np.abs(s) * np.sqrt(len2)
    out = np.where(r <= 0.0, d_a, np.where(r >= 1.0, d_b, inner))
    return np.where(same, d_a, out)


def locate_on_line(line_xy: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Arc length (M,) m along the polyline ``line_xy`` (V, 2) of the closest point to each of
    ``points`` (M, 2): exactly ``shapely.line_locate_point(LineString(line_xy), points)``.

    Only segments that can be the closest are evaluated: those within (a hair more than) the
    distance to the nearest vertex, which bounds the closest segment's distance from above,
    found with two k-d tree queries. Exact ties among them resolve to the first segment."""
    line = np.asarray(line_xy, dtype=float).reshape(-1, 2)
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    m = pts.shape[0]
    if line.shape[0] < 2 or m == 0:
        return np.zeros(m)
    a, b = line[:-1], line[1:]
    # Coordinate::distance: sqrt(dx * dx + dy * dy); segment start measures summed in order.
    dl = a - b
    seg_len = np.sqrt(dl[:, 0] * dl[:, 0] + dl[:, 1] * dl[:, 1])
    start = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    # The closest segment lies within the distance U to the nearest vertex, so its midpoint
    # lies within U + half the longest segment: a k-d tree ball query finds every segment GEOS
    # could pick. The margins cover the rounding of the distances (relative 1e-16 each).
    upper, _ = cKDTree(line).query(pts)
    reach = upper * (1.0 + 1e-9) + 1e-9 + 0.5 * float(seg_len.max()) * (1.0 + 1e-9)
    hits = cKDTree(0.5 * (a + b)).query_ball_point(pts, reach)
    pi = np.repeat(np.arange(m), [len(h) for h in hits])
    k = np.fromiter((j for h in hits for j in h), dtype=np.int64, count=pi.size)
    px, py = pts[pi, 0], pts[pi, 1]
    ax, ay, bx, by = a[k, 0], a[k, 1], b[k, 0], b[k, 1]
    dist = _segment_distance(px, py, ax, ay, bx, by, (ax == bx) & (ay == by))
    # Per point, the smallest distance, the first segment among equals (GEOS's strict <).
    order = np.lexsort((k, dist, pi))
    first = order[np.r_[True, pi[order][1:] != pi[order][:-1]]]
    pi, k = pi[first], k[first]
    qx, qy, ax, ay, bx, by = px[first], py[first], ax[first], ay[first], bx[first], by[first]
    # LineSegment::projectionFactor: 0 at p0, 1 at p1, else the dot product over len2.
    dx, dy = bx - ax, by - ay
    with np.errstate(divide="ignore", invalid="ignore"):
        f = ((qx - ax) * dx + (qy - ay) * dy) / (dx * dx + dy * dy)
    f = np.where((qx == ax) & (qy == ay), 0.0, np.where((qx == bx) & (qy == by), 1.0, f))
    # segmentNearestMeasure: start if f <= 0; start + f * length if f <= 1; else start + length
    # (NaN, a degenerate segment, fails both tests and lands there too).
    s0, ln = start[k], seg_len[k]
    out = np.empty(m)
    out[pi] = np.where(f <= 0.0, s0, np.where(f <= 1.0, s0 + f * ln, s0 + ln))
    return out
