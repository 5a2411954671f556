"""Spatial index over a scenario map: lane polygons, baselines, the lane graph, drivable area.

Built once per job (``MapIndex(scenario.map)``) and shared by planners, the simulator and the
metrics, so no component rebuilds polygons. Queries take arrays of points and use shapely 2's
STRtree with predicates on arrays.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import shapely
from shapely import STRtree

from dualad_cli.geometry import Polyline, ring_polygon
from dualad_cli.scenario.model import Lane, MapData


def lane_polygon(lane: Lane) -> shapely.Polygon:
    """The lane's area: left boundary forward, right boundary backward."""
    ring = np.vstack([lane.left_boundary, lane.right_boundary[::-1]])
    poly = ring_polygon(ring)
    if poly.is_empty or poly.area < 1e-3:
        poly = shapely.LineString(lane.centerline).buffer(1.75, cap_style="flat")
    return poly


class MapIndex:
    """Lookups over one ``MapData``. Lane indices follow ``map.lanes`` order."""

    def __init__(self, map_data: MapData):
        self.map = map_data
        self.lanes: tuple[Lane, ...] = map_data.lanes
        self.lane_ids: tuple[str, ...] = tuple(l.id for l in self.lanes)
        self.index_of: dict[str, int] = {lid: i for i, lid in enumerate(self.lane_ids)}
        self.baselines: tuple[Polyline, ...] = tuple(Polyline.from_xy(l.centerline) for l in self.lanes)
        self.lane_polygons: np.ndarray = np.array([lane_polygon(l) for l in self.lanes], dtype=object)
        self.lane_tree = STRtree(self.lane_polygons)
        self._lanes_prepared = False  # prepared on the first point query (points_within_lanes)
        self.is_connector = np.array([l.is_connector for l in self.lanes], dtype=bool)
        self.speed_limits = np.array(
            [np.nan if l.speed_limit is None else l.speed_limit for l in self.lanes], dtype=float
        )
        outgoing: dict[str, list[str]] = {lid: [] for lid in self.lane_ids}
        incoming: dict[str, list[str]] = {lid: [] for lid in self.lane_ids}
        # Successor and predecessor lists may be given on one side only; take their union.
        for l in self.lanes:
            for s in l.successors:
                if s in outgoing and s not in outgoing[l.id]:
                    outgoing[l.id].append(s)
                if s in incoming and l.id not in incoming[s]:
                    incoming[s].append(l.id)
            for p in l.predecessors:
                if p in outgoing and l.id not in outgoing[p]:
                    outgoing[p].append(l.id)
                if p in outgoing and p not in incoming[l.id]:
                    incoming[l.id].append(p)
        self.outgoing: dict[str, tuple[str, ...]] = {k: tuple(v) for k, v in outgoing.items()}
        self.incoming: dict[str, tuple[str, ...]] = {k: tuple(v) for k, v in incoming.items()}
        rb: dict[str, list[int]] = {}
        for i, l in enumerate(self.lanes):
            rb.setdefault(l.roadblock_id, []).append(i)
        self.roadblock_lanes: dict[str, tuple[int, ...]] = {k: tuple(v) for k, v in rb.items()}

    # ----------------------------------------------------------------------------- polygons
    @cached_property
    def roadblock_polygons(self) -> dict[str, shapely.Geometry]:
        """Union of each roadblock's lane polygons."""
        return {
            rb: shapely.union_all(self.lane_polygons[list(idx)])
            for rb, idx in self.roadblock_lanes.items()
        }

    @cached_property
    def drivable_area(self) -> shapely.Geometry:
        """nuPlan's DRIVABLE_AREA: road surface, intersections, car parks, and every lane."""
        rings = [*self.map.drivable_areas, *self.map.intersections, *self.map.carpark_areas]
        parts = [ring_polygon(r) for r in rings] + list(self.lane_polygons)
        area = shapely.union_all(np.array(parts, dtype=object)) if parts else shapely.Polygon()
        shapely.prepare(area)
        return area

    @cached_property
    def intersection_area(self) -> shapely.Geometry:
        polys = [ring_polygon(r) for r in self.map.intersections]
        area = shapely.union_all(np.array(polys, dtype=object)) if polys else shapely.Polygon()
        shapely.prepare(area)
        return area

    # ----------------------------------------------------------------------------- queries
    def points_within_lanes(self, points: shapely.Geometry | np.ndarray) -> np.ndarray:
        """(point, lane) index pairs (2, H) of the points (M,) geometries or (M, 2) strictly
        inside lane polygons: exactly ``lane_tree.query(points, predicate="within")``, pairs in
        the same order.

        The tree's bounding-box candidates are tested with the lane polygons prepared (GEOS's
        indexed point-in-area locator): the same exact predicate without a walk over every
        vertex of a long lane for every point (lanes of real maps have hundreds of vertices)."""
        pts = points if (isinstance(points, np.ndarray) and points.dtype == object) else \
            shapely.points(np.asarray(points, dtype=float).reshape(-1, 2))
        hits = self.lane_tree.query(pts)
        if not self._lanes_prepared:
            shapely.prepare(self.lane_polygons)
            self._lanes_prepared = True
        return hits[:, shapely.contains(self.lane_polygons[hits[1]], pts[hits[0]])]

    def lanes_containing(self, points: np.ndarray) -> list[list[int]]:
        """For each point (M, 2), the lane indices whose polygon strictly contains it."""
        pts = shapely.points(np.asarray(points, dtype=float).reshape(-1, 2))
        hits = self.points_within_lanes(pts)
        out: list[list[int]] = [[] for _ in range(len(pts))]
        for p, l in zip(hits[0], hits[1]):
            out[int(p)].append(int(l))
        return out

    def nearest_lane(self, point: np.ndarray) -> int:
        """Index of the lane polygon nearest to a point (2,)."""
        return int(self.lane_tree.nearest(shapely.Point(point)))

    def in_drivable_area(self, points: np.ndarray) -> np.ndarray:
        """Whether each point (M, 2) lies strictly inside the drivable area. Shape (M,) bool."""
        pts = shapely.points(np.asarray(points, dtype=float).reshape(-1, 2))
        return shapely.contains_properly(self.drivable_area, pts)

    def distance_to_drivable(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) from each point (M, 2) to the drivable area (0 inside). Shape (M,)."""
        pts = shapely.points(np.asarray(points, dtype=float).reshape(-1, 2))
        return shapely.distance(self.drivable_area, pts)

    def route_lanes(self, roadblock_ids: tuple[str, ...]) -> list[int]:
        """All lane indices of the given roadblocks, in route order."""
        out: list[int] = []
        for rb in roadblock_ids:
            out.extend(self.roadblock_lanes.get(rb, ()))
        return out
