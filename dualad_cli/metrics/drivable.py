"""drivable_area_compliance (B.2): no ego corner ever more than 0.3 m off the drivable area.

A corner is outside when it is in no lane or connector (corner assignment, B.0) and not inside
the DRIVABLE_AREA union. An outside corner is forgiven when it is within the tolerance of the
ego centre's own lanes or of the drivable area. The in/distance tests run on all S x 4 corners
in one shapely call each; only the (rare) outside corners look at the centre's lane polygons.
"""

from __future__ import annotations

import numpy as np
import shapely

from dualad_cli.metrics.context import MetricContext, MetricResult

NAME = "drivable_area_compliance"


def far_corners(ctx: MetricContext) -> tuple[np.ndarray, np.ndarray]:
    """(far (S, 4) bool, outside distance (S, 4) m, 0 inside and inf with no drivable area)."""
    mi, tol = ctx.map_index, ctx.cfg.drivable_tolerance_m
    s = ctx.ego.t.shape[0]
    pts = ctx.ego.corners.reshape(-1, 2)
    no_lane = np.array([len(e) == 0 for frame in ctx.lanes.corners for e in frame], bool)
    outside = no_lane.copy()
    if outside.any():  # only corners in no lane can be outside
        outside[outside] = ~mi.in_drivable_area(pts[outside])
    dist = np.zeros(pts.shape[0])
    far = np.zeros(pts.shape[0], bool)
    idx = np.flatnonzero(outside)
    if idx.size:
        d = mi.distance_to_drivable(pts[idx])
        d = np.where(np.isnan(d), np.inf, d)  # empty drivable area: no distance, "None"
        dist[idx] = d
        forgiven = d < tol
        for j, i in enumerate(idx):
            centre = ctx.lanes.center[i // 4]
            if not forgiven[j] and centre:
                dc = shapely.distance(mi.lane_polygons[list(centre)], shapely.Point(pts[i]))
                forgiven[j] = bool(np.min(dc) < tol)
        far[idx] = ~forgiven
    return far.reshape(s, 4), dist.reshape(s, 4)


def drivable_area_compliance(ctx: MetricContext) -> MetricResult:
    """1 unless some corner at some sample is far outside (the violation latches), else 0."""
    far, dist = far_corners(ctx)
    bad = far.any(1)
    t = ctx.ego.t
    stats = {
        "max_corner_offroad_m": float(dist.max()) if dist.size else 0.0,
        "n_offroad_samples": float(bad.sum()),
        "first_offroad_s": float(t[np.argmax(bad)] - t[0]) if bad.any() else np.nan,
    }
    return MetricResult(NAME, 0.0 if bad.any() else 1.0, stats)
