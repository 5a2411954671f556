"""Planar geometry shared by the simulator, the planners, the metrics and the encoder.

Everything is vectorised: functions take arrays of any leading shape. Angles are radians; lengths
metres. Shapely 2's array functions build polygons in one call, never in a Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Map angles into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def unwrap_angle(a: np.ndarray) -> np.ndarray:
    """nuPlan's unwrap: successive differences are brought within [-pi, pi]."""
    a = np.asarray(a, dtype=float)
    if a.size < 2:
        return a.copy()
    d = np.diff(a)
    corr = -2.0 * np.pi * np.cumsum(np.round(d / (2.0 * np.pi)))
    return np.concatenate([a[:1], a[1:] + corr])


def box_corners(x, y, heading, length, width) -> np.ndarray:
    """Corners of oriented boxes in nuPlan's order FL, RL, RR, FR. Shape (..., 4, 2).

    (x, y) is the box centre; all inputs broadcast against each other.
    """
    x, y, heading, length, width = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (x, y, heading, length, width))
    )
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = length / 2.0, width / 2.0
    # Local offsets (forward, left) of FL, RL, RR, FR.
    lon = np.stack([hl, -hl, -hl, hl], -1)
    lat = np.stack([hw, hw, -hw, -hw], -1)
    cx = x[..., None] + lon * c[..., None] - lat * s[..., None]
    cy = y[..., None] + lon * s[..., None] + lat * c[..., None]
    return np.stack([cx, cy], -1)


def box_polygons(x, y, heading, length, width) -> np.ndarray:
    """Shapely polygons of oriented boxes, one per broadcast element (object array)."""
    return shapely.polygons(box_corners(x, y, heading, length, width))


def ring_polygon(ring: np.ndarray) -> shapely.Polygon:
    """A valid shapely polygon from an exterior ring (K, 2); self-intersections are repaired."""
    poly = shapely.Polygon(ring)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
        if poly.geom_type != "Polygon":
            polys = [g for g in getattr(poly, "geoms", [poly]) if g.geom_type == "Polygon"]
            poly = max(polys, key=lambda g: g.area) if polys else shapely.Polygon()
    return poly


@dataclass(frozen=True, slots=True)
class Polyline:
    """A path with arc length. ``xy`` (P, 2), ``s`` (P,) cumulative arc length from 0 (m),
    ``heading`` (P,) the heading of the segment leaving each point (the last repeats).

    Consecutive duplicate points are removed at construction (``Polyline.from_xy``).
    """

    xy: np.ndarray
    s: np.ndarray
    heading: np.ndarray

    @staticmethod
    def from_xy(xy: np.ndarray) -> "Polyline":
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if len(xy) > 1:
            step = np.hypot(*np.diff(xy, axis=0).T)
            keep = np.concatenate([[True], step > 1e-9])
            xy = xy[keep]
        if len(xy) == 1:
            xy = np.vstack([xy, xy + [1e-3, 0.0]])
        d = np.diff(xy, axis=0)
        seg = np.hypot(d[:, 0], d[:, 1])
        s = np.concatenate([[0.0], np.cumsum(seg)])
        hd = np.arctan2(d[:, 1], d[:, 0])
        heading = np.concatenate([hd, hd[-1:]])
        return Polyline(xy, s, heading)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def interpolate(self, s: np.ndarray | float) -> np.ndarray:
        """Poses (x, y, heading) at arc lengths ``s`` clipped to [0, length]. Shape (..., 3)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        seg = self.s[i + 1] - self.s[i]
        f = np.where(seg > 0, (s - self.s[i]) / np.where(seg > 0, seg, 1.0), 0.0)
        p = self.xy[i] + f[..., None] * (self.xy[i + 1] - self.xy[i])
        return np.concatenate([p, self.heading[i][..., None]], -1)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frenet coordinates of points (M, 2): arc length ``s`` (M,), signed lateral offset
        ``d`` (M,) (positive = left of the path), and the index of the nearest segment (M,).

        Each point is projected onto every segment with the parameter clamped to [0, 1] and the
        closest projection wins, as the DualAD reference's Frenet helper does.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        # Separate x and y (M, S) arrays: a dozen plain ufunc calls, cheaper than (M, S, 2)
        # temporaries and einsum for the few hundred segments and points of a typical call.
        ax, ay = self.xy[:-1, 0], self.xy[:-1, 1]
        bx, by = self.xy[1:, 0] - ax, self.xy[1:, 1] - ay
        seg_len2 = np.maximum(bx * bx + by * by, 1e-12)
        dx = pts[:, :1] - ax
        dy = pts[:, 1:] - ay
        t = (dx * bx + dy * by) / seg_len2
        np.clip(t, 0.0, 1.0, out=t)
        ex = dx - t * bx
        ey = dy - t * by
        dist2 = ex * ex + ey * ey
        k = np.argmin(dist2, axis=1)
        rows = np.arange(len(pts))
        tk = t[rows, k]
        s = self.s[k] + tk * np.sqrt(seg_len2[k])
        rx, ry = ex[rows, k], ey[rows, k]  # point minus its projection
        cross = bx[k] * ry - by[k] * rx
        d = np.sign(cross) * np.sqrt(dist2[rows, k])
        return s, d, k

    def substring(self, s0: float, s1: float) -> np.ndarray:
        """Points (Q, 2) of the path between arc lengths s0 <= s1 (clipped), ends included."""
        s0, s1 = float(np.clip(s0, 0, self.length)), float(np.clip(s1, 0, self.length))
        inner = self.xy[(self.s > s0) & (self.s < s1)]
        ends = self.interpolate(np.array([s0, s1]))[:, :2]
        return np.vstack([ends[:1], inner, ends[1:]])

    def linestring(self) -> shapely.LineString:
        return shapely.LineString(self.xy)


def resample_polyline(xy: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a polyline (P, 2) at (nearly) even arc-length spacing; ends kept. Shape (Q, 2)."""
    line = Polyline.from_xy(xy)
    n = max(2, int(np.ceil(line.length / spacing)) + 1)
    return line.interpolate(np.linspace(0.0, line.length, n))[:, :2]
