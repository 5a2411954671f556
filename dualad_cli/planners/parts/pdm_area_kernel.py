"""Compiled point-in-polygon tests of the PDM scorer's drivable-area flags (``area_flags``).

``PDMScorer.area_flags`` asks, for every corner, centre and rear axle of the 15 x 41 simulated
states, which lanes, car parks and intersections contain it: with shapely that is a few
thousand point geometries, tree queries and prepared-polygon tests per call. Here each point is
tested against the bounding boxes of the few polygons of the call, then against the segments of
the polygon's rings that span the point's y (a band index built once per map).

The test is GEOS's: ``contains(polygon, point)`` is true when the point lies in the polygon's
interior, which GEOS decides with its ray-crossing counter (``RayCrossingCounter::countSegment``,
reproduced step by step in ``_count_segment``) over every segment of every ring: a point on a
segment or a vertex is on the boundary (not contained), otherwise the parity of the upward
crossings of the ray to +x decides. Segments whose y-range misses the point's y change neither
the count nor the boundary flag, so only the band's segments are visited. GEOS's orientation
predicate (``Orientation::index``) returns the exact sign of the orientation determinant (a
floating-point filter, then double-double arithmetic); ``_orientation`` returns the exact sign
too: the same filter, then an exact expansion sum of the determinant's error-free products.
Polygons are those of ``geometry.ring_polygon`` and shapely's unions: valid, so the parity over
all rings (holes and parts included) is GEOS's interior test.
``tests/planners/test_pdm_area_kernel.py`` compares the flags with shapely's with ``==``.

Table layout (``AreaTable``): geometry g's ring segments are rows ``seg_off[g]:seg_off[g + 1]``
of ``seg`` (S, 4) x1, y1, x2, y2; ``bbox`` (G, 4) x_min, y_min, x_max, y_max; its y bands are
``band_off[g]:band_off[g + 1]`` of the CSR ``band_start`` (into ``band_seg``), with band
origin ``band_y0[g]`` and inverse height ``band_inv[g]``.
"""

from __future__ import annotations

import numpy as np
import shapely
from numba import njit

from dualad_cli.fp_kernels import fma

#: GEOS's DP_SAFE_EPSILON of its orientation filter (CGAlgorithmsDD).
_DP_SAFE_EPSILON = 1e-15


@njit(cache=True, nogil=True, inline="always")
def _two_sum(a, b):
    """a + b = s + e exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, nogil=True)
def _exact_sign(terms, n):
    """Sign (-1, 0, 1) of the exact sum of terms[:n] (Shewchuk's grow-expansion: the
    components are nonoverlapping and of increasing magnitude, so the largest nonzero one
    carries the sign)."""
    e = np.zeros(n + 1)
    m = 0
    for i in range(n):
        q = terms[i]
        for j in range(m):
            q, e[j] = _two_sum(q, e[j])
        e[m] = q
        m += 1
    for j in range(m - 1, -1, -1):
        if e[j] > 0.0:
            return 1
        if e[j] < 0.0:
            return -1
    return 0


@njit(cache=True, nogil=True)
def _orientation(p1x, p1y, p2x, p2y, qx, qy):
    """GEOS's ``Orientation::index(p1, p2, q)``: 1 when q lies left of p1 -> p2, -1 right, 0 on
    the line; the exact sign. GEOS's filter first (``orientationIndexFilter``, the same float
    operations), then ``_orientation_exact``."""
    detleft = (p1x - qx) * (p2y - qy)
    detright = (p1y - qy) * (p2x - qx)
    det = detleft - detright
    if detleft > 0.0:
        if detright <= 0.0:
            return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
        detsum = detleft + detright
    elif detleft < 0.0:
        if detright >= 0.0:
            return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
        detsum = -detleft - detright
    else:
        return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
    errbound = _DP_SAFE_EPSILON * detsum
    if det >= errbound or -det >= errbound:
        return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
    return _orientation_exact(p1x, p1y, p2x, p2y, qx, qy)


@njit(cache=True, nogil=True)
def _orientation_exact(p1x, p1y, p2x, p2y, qx, qy):
    """The exact sign of (p2x - p1x)(qy - p2y) - (p2y - p1y)(qx - p2x): each difference as
    hi + lo (two-sum), each product of two such as four products, each product as two doubles
    (fma's remainder), their sum's sign from an exact expansion."""
    ax, axl = _two_sum(p2x, -p1x)
    ay, ayl = _two_sum(p2y, -p1y)
    bx, bxl = _two_sum(qx, -p2x)
    by, byl = _two_sum(qy, -p2y)
    terms = np.empty(16)
    k = 0
    for u, v, sgn in ((ax, by, 1.0), (ax, byl, 1.0), (axl, by, 1.0), (axl, byl, 1.0),
                      (ay, bx, -1.0), (ay, bxl, -1.0), (ayl, bx, -1.0), (ayl, bxl, -1.0)):
        p = u * v
        terms[k] = sgn * p
        terms[k + 1] = sgn * fma(u, v, -p)
        k += 2
    return _exact_sign(terms, 16)


@njit(cache=True, nogil=True, inline="always")
def _count_segment(px, py, x1, y1, x2, y2):
    """GEOS's ``RayCrossingCounter::countSegment`` for the point (px, py) and the segment
    (x1, y1) -> (x2, y2): -1 when the point is on the segment, 1 when the segment crosses the
    ray from the point to +x (upward edges include their start, downward edges their end),
    else 0."""
    if x1 < px and x2 < px:
        return 0
    if px == x2 and py == y2:
        return -1
    if y1 == py and y2 == py:
        lo, hi = (x1, x2) if x1 <= x2 else (x2, x1)
        return -1 if lo <= px <= hi else 0
    if (y1 > py and y2 <= py) or (y2 > py and y1 <= py):
        orient = _orientation(x1, y1, x2, y2, px, py)
        if orient == 0:
            return -1
        if y2 < y1:
            orient = -orient
        return 1 if orient == 1 else 0
    return 0


@njit(cache=True, nogil=True, inline="always")
def _in_box(g, px, py, bbox):
    """Whether (px, py) lies inside geometry ``g``'s open bounding box, which holds its interior.
    (The callers test it before ``_contains``.)"""
    return bbox[g, 0] < px < bbox[g, 2] and bbox[g, 1] < py < bbox[g, 3]


@njit(cache=True, nogil=True, inline="always")
def _contains(g, px, py, seg, seg_off, band_off, band_start, band_seg, band_y0, band_inv):
    """Whether geometry ``g`` of the table contains (px, py), a point inside its bounding box
    (``_in_box``), in its interior (GEOS's contains)."""
    nb = band_off[g + 1] - band_off[g]
    b = min(max(int((py - band_y0[g]) * band_inv[g]), 0), nb - 1)
    row = band_off[g] + b
    crossings = 0
    for i in range(band_start[row], band_start[row + 1]):
        k = seg_off[g] + band_seg[i]
        c = _count_segment(px, py, seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3])
        if c < 0:
            return False
        crossings += c
    return crossings % 2 == 1


@njit(cache=True, nogil=True)
def _band_fill(seg, seg_off, band_off, band_y0, band_inv, band_start, band_seg, count_only):
    """The y-band CSR of every geometry: band b of geometry g lists the segments whose y-range
    meets the band (the band of y is int((y - y0) * inv), clamped). With ``count_only`` the
    band sizes are written to ``band_start[row + 1]``; else the segments are filled in."""
    fill = band_start[:-1].copy()
    for g in range(seg_off.size - 1):
        nb = band_off[g + 1] - band_off[g]
        for k in range(seg_off[g], seg_off[g + 1]):
            ylo, yhi = min(seg[k, 1], seg[k, 3]), max(seg[k, 1], seg[k, 3])
            b0 = min(max(int((ylo - band_y0[g]) * band_inv[g]), 0), nb - 1)
            b1 = min(max(int((yhi - band_y0[g]) * band_inv[g]), 0), nb - 1)
            for b in range(b0, b1 + 1):
                row = band_off[g] + b
                if count_only:
                    band_start[row + 1] += 1
                else:
                    band_seg[fill[row]] = k - seg_off[g]
                    fill[row] += 1


class AreaTable:
    """The rings of a list of shapely geometries, flat, with per-geometry boxes and y bands
    (the layout of the module docstring). Built once per map. Only polygon parts are kept:
    the tests are GEOS's for tables whose geometries are all ``polygonal``."""

    def __init__(self, geoms):
        geoms = np.asarray(geoms, dtype=object)
        #: Whether every geometry is a polygon, a multipolygon or empty: only then is the ring
        #: parity GEOS's interior (a collection's line parts have interior points of their own).
        kinds = shapely.get_type_id(geoms)
        self.polygonal = bool(np.all((kinds == 3) | (kinds == 6) | shapely.is_empty(geoms)))
        # Every ring of every polygon part, in geometry order (shapely's vectorised accessors).
        parts, part_of = shapely.get_parts(geoms, return_index=True)
        poly = shapely.get_type_id(parts) == 3
        parts, part_of = parts[poly], part_of[poly]
        rings, ring_of = shapely.get_rings(parts, return_index=True)
        coords, coord_of = shapely.get_coordinates(rings, return_index=True)
        same = coord_of[:-1] == coord_of[1:]  # consecutive vertices of one ring: a segment
        self.seg = np.ascontiguousarray(np.hstack([coords[:-1][same], coords[1:][same]]))
        geom_of = part_of[ring_of[coord_of[:-1][same]]]
        nseg = np.bincount(geom_of, minlength=len(geoms)).astype(np.int64)
        self.seg_off = np.concatenate([[0], np.cumsum(nseg)]).astype(np.int64)
        bbox = np.asarray(shapely.bounds(geoms), dtype=float).reshape(-1, 4)
        bbox[nseg == 0] = (np.inf, np.inf, -np.inf, -np.inf)
        self.bbox = np.ascontiguousarray(bbox)
        # About four segments per band; one band for a geometry without segments.
        nb = np.clip(nseg // 4, 1, 4096)
        self.band_off = np.concatenate([[0], np.cumsum(nb)]).astype(np.int64)
        span = np.where(nseg > 0, bbox[:, 3] - bbox[:, 1], 0.0)
        self.band_y0 = np.where(nseg > 0, bbox[:, 1], 0.0)
        self.band_inv = np.where(span > 0.0, nb / np.where(span > 0.0, span, 1.0), 0.0)
        start = np.zeros(int(self.band_off[-1]) + 1, dtype=np.int64)
        _band_fill(self.seg, self.seg_off, self.band_off, self.band_y0, self.band_inv, start,
                   np.zeros(0, np.int64), True)
        self.band_start = np.cumsum(start)
        self.band_seg = np.empty(int(self.band_start[-1]), dtype=np.int64)
        _band_fill(self.seg, self.seg_off, self.band_off, self.band_y0, self.band_inv,
                   self.band_start, self.band_seg, False)

    def args(self) -> tuple:
        return (self.seg, self.seg_off, self.bbox, self.band_off, self.band_start, self.band_seg,
                self.band_y0, self.band_inv)

    def candidates(self, ids: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """The geometries of ``ids`` whose bounding box meets the points' (M, 2) one."""
        if len(pts) == 0 or len(ids) == 0:
            return ids[:0]
        keep = np.empty(len(ids), np.bool_)
        boxes_meet_bounds(np.ascontiguousarray(ids, dtype=np.int64), np.ascontiguousarray(pts, dtype=float),
                          self.bbox, keep)
        return ids[keep]


@njit(cache=True, nogil=True)
def boxes_meet_bounds(ids, pts, bbox, keep):
    """``keep`` (K,): whether the box ``bbox[ids[k]]`` meets the bounding box of ``pts`` (M, 2),
    M > 0, as numpy's ``lo, hi = pts.min(0), pts.max(0)`` and ``(b[:, 0] <= hi[0]) & (b[:, 2] >=
    lo[0]) & (b[:, 1] <= hi[1]) & (b[:, 3] >= lo[1])`` decide it (a NaN point makes a bound NaN:
    no box meets)."""
    x0, x1, y0, y1 = pts[0, 0], pts[0, 0], pts[0, 1], pts[0, 1]
    nan = False
    for i in range(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        if np.isnan(x) or np.isnan(y):
            nan = True
            break
        x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y)
    for k in range(ids.size):
        b = bbox[ids[k]]
        keep[k] = not nan and b[0] <= x1 and b[2] >= x0 and b[1] <= y1 and b[3] >= y0


@njit(cache=True, nogil=True)
def contains_any(pts, cand, seg, seg_off, bbox, band_off, band_start, band_seg, band_y0, band_inv,
                 out):
    """``out`` (M,) |= whether some geometry of ``cand`` contains each point of ``pts`` (M, 2)."""
    for i in range(pts.shape[0]):
        if out[i]:
            continue
        px, py = pts[i, 0], pts[i, 1]
        for gi in range(cand.size):
            g = cand[gi]
            if _in_box(g, px, py, bbox) and _contains(g, px, py, seg, seg_off, band_off, band_start,
                                                      band_seg, band_y0, band_inv):
                out[i] = True
                break


@njit(cache=True, nogil=True)
def corner_flags(corners, cand, seg, seg_off, bbox, band_off, band_start, band_seg, band_y0,
                 band_inv, multiple, off_area):
    """Per state, from its four corners (N, 4, 2) and the polygons ``cand`` of the drivable-area
    map: ``multiple`` (N,) the corners lie in more than one polygon and no polygon holds all
    four; ``off_area`` (N,) a corner lies in none (``area_flags``' lane flags)."""
    covered = np.zeros(4, np.bool_)
    for n in range(corners.shape[0]):
        touched = 0
        all_four = False
        covered[:] = False
        for gi in range(cand.size):
            g = cand[gi]
            inside = 0
            for c in range(4):
                px, py = corners[n, c, 0], corners[n, c, 1]
                if _in_box(g, px, py, bbox) and _contains(g, px, py, seg, seg_off, band_off,
                                                          band_start, band_seg, band_y0, band_inv):
                    inside += 1
                    covered[c] = True
            if inside > 0:
                touched += 1
            if inside == 4:  # every corner covered, one polygon holds all: both flags are decided
                all_four = True
                break
        multiple[n] = touched > 1 and not all_four
        off_area[n] = not (covered[0] and covered[1] and covered[2] and covered[3])


# ---------------------------------------------------------------------------- polygon meets boxes
@njit(cache=True, nogil=True, inline="always")
def _segments_meet(ax, ay, bx, by, cx, cy, dx, dy):
    """Whether segments a-b and c-d share a point (GEOS's ``RobustLineIntersector``: envelopes,
    then exact orientations; collinear segments with meeting envelopes overlap)."""
    if max(ax, bx) < min(cx, dx) or max(cx, dx) < min(ax, bx) \
            or max(ay, by) < min(cy, dy) or max(cy, dy) < min(ay, by):
        return False
    o1 = _orientation(ax, ay, bx, by, cx, cy)
    o2 = _orientation(ax, ay, bx, by, dx, dy)
    if (o1 > 0 and o2 > 0) or (o1 < 0 and o2 < 0):
        return False
    o3 = _orientation(cx, cy, dx, dy, ax, ay)
    o4 = _orientation(cx, cy, dx, dy, bx, by)
    return not ((o3 > 0 and o4 > 0) or (o3 < 0 and o4 < 0))


@njit(cache=True, nogil=True)
def polygon_meets_boxes(seg, boxes, out):
    """``shapely.intersects(polygon, box)`` for the boxes (K, 4, 2) into ``out`` (K,) bool; the
    polygon given by its ring segments ``seg`` (S, 4) x1, y1, x2, y2 (every ring, closed).

    The exact predicate, which is GEOS's (its prepared-polygon ``intersects``: a box vertex in
    the polygon, a box edge meeting a ring segment, or a polygon vertex in the box, each decided
    with exact orientations): True when a box edge meets a ring segment (``_segments_meet``);
    else, with no boundary contact, when the box's first corner is inside the polygon (ring
    parity, ``_count_segment``) or a ring vertex is inside the box. Ring segments are visited by
    y bands (about four segments per band), only those of the bands the box's y-range spans."""
    n_seg = seg.shape[0]
    if n_seg == 0:
        out[:] = False
        return
    x_lo, y_lo = np.inf, np.inf
    x_hi, y_hi = -np.inf, -np.inf
    for k in range(n_seg):
        x_lo, x_hi = min(x_lo, seg[k, 0], seg[k, 2]), max(x_hi, seg[k, 0], seg[k, 2])
        y_lo, y_hi = min(y_lo, seg[k, 1], seg[k, 3]), max(y_hi, seg[k, 1], seg[k, 3])
    nb = min(max(n_seg // 4, 1), 4096)
    inv = nb / (y_hi - y_lo) if y_hi > y_lo else 0.0
    start = np.zeros(nb + 1, np.int64)
    for k in range(n_seg):
        b0 = min(max(int((min(seg[k, 1], seg[k, 3]) - y_lo) * inv), 0), nb - 1)
        b1 = min(max(int((max(seg[k, 1], seg[k, 3]) - y_lo) * inv), 0), nb - 1)
        for b in range(b0, b1 + 1):
            start[b + 1] += 1
    for b in range(nb):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    band = np.empty(start[nb], np.int64)
    for k in range(n_seg):
        b0 = min(max(int((min(seg[k, 1], seg[k, 3]) - y_lo) * inv), 0), nb - 1)
        b1 = min(max(int((max(seg[k, 1], seg[k, 3]) - y_lo) * inv), 0), nb - 1)
        for b in range(b0, b1 + 1):
            band[fill[b]] = k
            fill[b] += 1
    for i in range(boxes.shape[0]):
        bx_lo, by_lo = np.inf, np.inf
        bx_hi, by_hi = -np.inf, -np.inf
        for c in range(4):
            bx_lo, bx_hi = min(bx_lo, boxes[i, c, 0]), max(bx_hi, boxes[i, c, 0])
            by_lo, by_hi = min(by_lo, boxes[i, c, 1]), max(by_hi, boxes[i, c, 1])
        out[i] = False
        if bx_hi < x_lo or bx_lo > x_hi or by_hi < y_lo or by_lo > y_hi:
            continue
        b0 = min(max(int((by_lo - y_lo) * inv), 0), nb - 1)
        b1 = min(max(int((by_hi - y_lo) * inv), 0), nb - 1)
        hit = False
        for b in range(b0, b1 + 1):
            for j in range(start[b], start[b + 1]):
                k = band[j]
                for c in range(4):
                    e = (c + 1) % 4
                    if _segments_meet(boxes[i, c, 0], boxes[i, c, 1], boxes[i, e, 0], boxes[i, e, 1],
                                      seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3]):
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        if not hit:
            # No boundary contact: the box lies inside the polygon, or holds a ring, or neither.
            px, py = boxes[i, 0, 0], boxes[i, 0, 1]
            crossings = 0
            b = min(max(int((py - y_lo) * inv), 0), nb - 1)  # the band holding every segment
            for j in range(start[b], start[b + 1]):  # whose y-range spans py
                k = band[j]
                crossings += _count_segment(px, py, seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3])
            hit = crossings % 2 == 1
        if not hit:
            # A ring inside the box has its vertices in the box's y-range, so in its bands.
            for b in range(b0, b1 + 1):
                for j in range(start[b], start[b + 1]):
                    k = band[j]
                    qx, qy = seg[k, 0], seg[k, 1]
                    if qx < bx_lo or qx > bx_hi or qy < by_lo or qy > by_hi:
                        continue
                    crossings = 0
                    for c in range(4):
                        e = (c + 1) % 4
                        crossings += _count_segment(qx, qy, boxes[i, c, 0], boxes[i, c, 1],
                                                    boxes[i, e, 0], boxes[i, e, 1])
                    if crossings % 2 == 1:
                        hit = True
                        break
                if hit:
                    break
        out[i] = hit


def ring_segments(polygon) -> np.ndarray:
    """The segments (S, 4) x1, y1, x2, y2 of every ring of a shapely (multi)polygon."""
    if shapely.get_type_id(polygon) == 3 and shapely.get_num_interior_rings(polygon) == 0:
        coords = shapely.get_coordinates(polygon)
        return np.ascontiguousarray(np.hstack([coords[:-1], coords[1:]]))
    rings = shapely.get_rings(shapely.get_parts(polygon))
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    same = ring_of[:-1] == ring_of[1:]
    return np.ascontiguousarray(np.hstack([coords[:-1][same], coords[1:][same]]))
