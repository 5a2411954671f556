"""Arc length of the closest point of a polyline: GEOS's ``project`` (shapely's
``line_locate_point``) re-done bit for bit, batched over points.

nuPlan projects with shapely, and our scores must match it to the last digit, so this follows
GEOS's LengthIndexOfPoint::indexOfFromStart exactly: for every segment, in order, the distance
of the point to the segment (Distance::pointToSegment); the first segment with the smallest
distance wins (strict <); the measure is the sum of the lengths of the segments before it,
accumulated in order, plus the projection factor clamped to [0, 1] times its length
(segmentNearestMeasure). Every float operation is the one GEOS performs, in its order, so the
results are identical (tests compare them with shapely on exact ties, vertices, degenerate
segments, random points and the scoring's own inputs). The walk is one compiled loop
(``locate_kernel.locate``).
"""

from __future__ import annotations

import numpy as np

from dualad_cli.metrics.locate_kernel import locate


def locate_on_line(line_xy: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Arc length (M,) m along the polyline ``line_xy`` (V, 2) of the closest point to each of
    ``points`` (M, 2): exactly ``shapely.line_locate_point(LineString(line_xy), points)``."""
    line = np.ascontiguousarray(line_xy, dtype=float).reshape(-1, 2)
    pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    m = pts.shape[0]
    if line.shape[0] < 2 or m == 0:
        return np.zeros(m)
    out = np.empty(m)
    locate(line, pts, out)
    return out
