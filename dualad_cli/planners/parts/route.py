"""The route-following path: a chain of lanes through the route roadblocks, as one polyline.

nuPlan's IDM planner plans its path once, at the first call (``idm_planner.py``,
``breadth_first_search.py``), reproduced by ``nuplan_starting_lane`` and ``nuplan_bfs_chain``:
the starting edge is the first interior edge of route roadblocks 0 and 1 that contains the ego
centre (else the nearest one), and a breadth-first search over outgoing edges restricted to the
route's lanes counts a route as found only when it reaches the last route roadblock at depth =
the number of route roadblocks (one less when the start lies in roadblock 1); otherwise the
chain ends at the last edge queued, and where an edge is queued twice at one depth the later
parent wins. The path is the concatenation of the chain's baselines.

``plan_route`` is our lenient variant (any depth, first parent, deepest edge, heading-matched
start), used by the Frenetix-style planner and by ``idm:route_search=lenient``. Two additions,
both because our scenarios are cut from logs whose route may end early:
the chain is extended along successors (straightest first) until it covers ``min_length`` metres
beyond the ego, so an 8 s horizon never runs off the path; and when several lanes contain the ego
centre (overlapping connectors in an intersection) the one whose heading matches the ego's wins
instead of the first one listed. ``routable_roadblocks`` drops the side branches a logged route
may list (roadblocks from which its last roadblock cannot be reached), for planners that choose
their start from the route's roadblocks each step.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import shapely

from dualad_cli.errors import DualadError
from dualad_cli.geometry import Polyline, wrap_angle
from dualad_cli.planners.parts.exact_project_kernel import project_on_path
from dualad_cli.scenario.map_index import MapIndex


@dataclass(frozen=True, slots=True)
class RoutePath:
    """A followed lane chain. ``path`` runs through the lane centrelines (centre poses).

    ``lane_s`` (L, 2) holds, for each lane of ``lane_ids``, the arc-length interval [start, end]
    (m) it covers on ``path``; red-light connectors become obstacles over these intervals.
    ``speed_limit`` is the first lane's limit (m/s) or None.
    """

    lane_ids: tuple[str, ...]
    path: Polyline
    lane_s: np.ndarray
    speed_limit: float | None

    def poses(self) -> np.ndarray:
        """Path poses (P, 3): x, y, heading (rad)."""
        return np.column_stack([self.path.xy, self.path.heading])

    def lane_interval(self, lane_id: str) -> tuple[float, float] | None:
        try:
            k = self.lane_ids.index(lane_id)
        except ValueError:
            return None
        return float(self.lane_s[k, 0]), float(self.lane_s[k, 1])


def _lane_heading_at(map_index: MapIndex, lane: int, point: np.ndarray) -> float:
    """Heading (rad) of a lane's baseline at the projection of ``point`` (2,)."""
    line = map_index.baselines[lane]
    _, _, seg = line.project(point[None])
    return float(line.heading[seg[0]])


def starting_lane(map_index: MapIndex, route_roadblock_ids: tuple[str, ...],
                  center: np.ndarray, heading: float, footprint: shapely.Geometry) -> int:
    """Index of the lane the route plan starts from.

    Candidates are the lanes of route roadblocks 0 and 1 (nuPlan); among those containing the ego
    centre the best heading match wins, otherwise the lane polygon nearest to the ego footprint.
    Falls back to every lane of the map when the route names no known roadblock.
    """
    cand = map_index.route_lanes(route_roadblock_ids[:2])
    if not cand:
        cand = list(range(len(map_index.lanes)))
    if not cand:
        raise DualadError("the scenario map has no lanes: the route planner has nothing to follow")
    containing = [l for l in map_index.lanes_containing(center[None])[0] if l in set(cand)]
    if containing:
        err = [abs(float(wrap_angle(_lane_heading_at(map_index, l, center) - heading)))
               for l in containing]
        return containing[int(np.argmin(err))]
    dist = shapely.distance(map_index.lane_polygons[cand], footprint)
    return cand[int(np.argmin(dist))]


def search_route(map_index: MapIndex, start: int, route_roadblock_ids: tuple[str, ...]) -> list[int]:
    """Breadth-first search over outgoing edges restricted to the route's lanes.

    Returns the lane chain from ``start`` to the first lane reached in the last route roadblock,
    or, if that roadblock cannot be reached, to the deepest lane expanded (nuPlan's fallback).
    """
    lanes = map_index.lanes
    candidates = set(map_index.route_lanes(route_roadblock_ids))
    goal_rb = route_roadblock_ids[-1] if route_roadblock_ids else None
    if goal_rb is None or lanes[start].roadblock_id == goal_rb:
        return [start]
    parent: dict[int, int] = {start: -1}
    queue: deque[int] = deque([start])
    deepest = start
    while queue:
        cur = queue.popleft()
        deepest = cur
        if lanes[cur].roadblock_id == goal_rb:
            break
        for nxt_id in map_index.outgoing[lanes[cur].id]:
            nxt = map_index.index_of[nxt_id]
            if nxt in candidates and nxt not in parent:
                parent[nxt] = cur
                queue.append(nxt)
    chain = [deepest]
    while parent[chain[-1]] >= 0:
        chain.append(parent[chain[-1]])
    return chain[::-1]


def nuplan_starting_lane(map_index: MapIndex, route_roadblock_ids: tuple[str, ...],
                         center: np.ndarray, footprint: shapely.Geometry) -> int:
    """nuPlan's ``IDMPlanner._get_starting_edge``: over the lanes of route roadblocks 0 and 1 in
    order, the first whose polygon contains the ego centre (2,), else the first of minimal
    polygon distance to the ego footprint."""
    cand = map_index.route_lanes(route_roadblock_ids[:2])
    if not cand:
        raise DualadError("the route names no roadblock of the map: the IDM planner has no path")
    inside = set(map_index.lanes_containing(np.asarray(center, float)[None])[0])
    for lane in cand:
        if lane in inside:
            return lane
    dist = shapely.distance(map_index.lane_polygons[cand], footprint)
    return cand[int(np.argmin(dist))]


#: Edges queued before nuPlan's search is given up (its queue keeps duplicates, so a dense lane
#: graph can grow it fast; real routes queue a few hundred).
MAX_BFS_QUEUED = 200_000


def nuplan_bfs_chain(map_index: MapIndex, start: int,
                     route_roadblock_ids: tuple[str, ...]) -> tuple[list[int], bool]:
    """nuPlan's ``BreadthFirstSearch.search`` from ``start``: (lane chain, found).

    Level-order search over outgoing edges restricted to the lanes of the route roadblocks, with
    nuPlan's queue (duplicates kept, a None marker between depths) and parents keyed by
    (edge, depth), a later parent overwriting an earlier one. The goal is an edge of the last
    route roadblock at depth = len(route) (len(route) - 1 when the start lies in roadblock 1).
    Not found: the chain ends at the last edge queued.
    """
    lanes = map_index.lanes
    candidates = set(map_index.route_lanes(route_roadblock_ids))
    rbs = route_roadblock_ids
    offset = 1 if len(rbs) > 1 and lanes[start].roadblock_id == rbs[1] else 0
    target_depth = len(rbs[offset:])
    goal_rb = rbs[-1] if rbs else None
    queue: deque[int | None] = deque([start, None])
    parent: dict[tuple[int, int], int | None] = {(start, 1): None}
    end_edge, end_depth, depth, found = start, 1, 1, False
    queued = 0
    while queue:
        cur = queue.popleft()
        if depth > target_depth:
            break
        if cur is None:
            depth += 1
            queue.append(None)
            if queue[0] is None:
                break
            continue
        if lanes[cur].roadblock_id == goal_rb and depth == target_depth:
            end_edge, end_depth, found = cur, depth, True
            break
        for nxt_id in map_index.outgoing[lanes[cur].id]:
            nxt = map_index.index_of[nxt_id]
            if nxt in candidates:
                queue.append(nxt)
                parent[(nxt, depth + 1)] = cur
                end_edge, end_depth = nxt, depth + 1
                queued += 1
        if queued > MAX_BFS_QUEUED:
            raise DualadError(f"route search: more than {MAX_BFS_QUEUED} lanes queued "
                              f"({len(rbs)} route roadblocks); the lane graph loops")
    chain = [end_edge]
    d = end_depth
    while parent[(chain[-1], d)] is not None:
        chain.append(parent[(chain[-1], d)])
        d -= 1
    return chain[::-1], found


def discrete_path_xy(map_index: MapIndex, chain: list[int], keep_last_vertex: bool) -> np.ndarray:
    """The chain's baseline vertices concatenated (P, 2), as nuPlan's IDM path.

    nuPlan's ``create_path_from_se2`` drops the last vertex (its repeated-state mask has one
    entry fewer than the states and ``zip`` stops there), so the path, and the free-road lead at
    its end, stop one baseline vertex short of the route's end; ``keep_last_vertex`` keeps it."""
    xy = np.vstack([map_index.lanes[l].centerline for l in chain])
    if not keep_last_vertex and len(xy) > 2:
        xy = xy[:-1]
    return xy


def straightest_successor(map_index: MapIndex, lane: int, exclude: set[int]) -> int | None:
    """The successor whose baseline starts with the smallest heading change (nuPlan's IDM agents
    prefer the straightest edge too); None at a dead end."""
    end_heading = float(map_index.baselines[lane].heading[-1])
    best, best_err = None, np.inf
    for nxt_id in map_index.outgoing[map_index.lanes[lane].id]:
        nxt = map_index.index_of[nxt_id]
        if nxt in exclude:
            continue
        err = abs(float(wrap_angle(map_index.baselines[nxt].heading[0] - end_heading)))
        if err < best_err:
            best, best_err = nxt, err
    return best


def chain_path(map_index: MapIndex, chain: list[int]) -> RoutePath:
    """Concatenate the chain's centrelines into one path and record each lane's interval."""
    pieces = [map_index.lanes[l].centerline for l in chain]
    path = Polyline.from_xy(np.vstack(pieces))
    lengths = np.array([map_index.baselines[l].length for l in chain])
    # Interval ends follow the concatenated baselines; junction points are shared so the sum of
    # lane lengths equals the path length up to the removed duplicates.
    ends = np.minimum(np.cumsum(lengths), path.length)
    starts = np.concatenate([[0.0], ends[:-1]])
    limit = map_index.lanes[chain[0]].speed_limit
    return RoutePath(tuple(map_index.lanes[l].id for l in chain), path,
                     np.column_stack([starts, ends]), limit)


def plan_route(map_index: MapIndex, route_roadblock_ids: tuple[str, ...], center: np.ndarray,
               heading: float, footprint: shapely.Geometry, min_length: float) -> RoutePath:
    """The route path for an ego at ``center`` (2,) with ``heading`` (rad).

    ``min_length`` (m): the path is extended along successors until it reaches at least this far
    beyond the ego's projection (or a dead end), so a planner's horizon stays on the path.
    """
    start = starting_lane(map_index, route_roadblock_ids, center, heading, footprint)
    chain = search_route(map_index, start, route_roadblock_ids)
    return chain_path(map_index, extend_chain(map_index, chain, center, min_length))


def extend_chain(map_index: MapIndex, chain: list[int], center: np.ndarray,
                 min_length: float) -> list[int]:
    """``chain`` extended in place along the straightest successors until it reaches at least
    ``min_length`` (m) beyond the projection of ``center`` (2,) on its first lane, or a dead end.

    Logs are cut short and so are their routes; extending keeps a planner's horizon on the road.
    """
    s_ego, _, _ = map_index.baselines[chain[0]].project(np.asarray(center, float)[None])
    ahead = sum(map_index.baselines[l].length for l in chain) - float(s_ego[0])
    used = set(chain)
    while ahead < min_length:
        nxt = straightest_successor(map_index, chain[-1], used)
        if nxt is None:
            break
        chain.append(nxt)
        used.add(nxt)
        ahead += map_index.baselines[nxt].length
    return chain


def extend_ends(path: Polyline, z: np.ndarray, s: np.ndarray, d: np.ndarray) -> None:
    """Frenet coordinates beyond the path's ends, in place: points whose projection clamps to
    the first (last) point are measured along the first (last) segment's straight extension.

    A clamped projection measures the distance to the end point, and its sign flips across the
    path's axis; a box behind the path start would then straddle the corridor in (s, d) though
    it is nowhere near it. On the extension, s < 0 (s > length) and d is the perpendicular offset.
    """
    for end, seg in ((0.0, 0), (path.length, len(path.xy) - 2)):
        at = np.abs(s - end) < 1e-9
        if not at.any():
            continue
        u = complex(*(path.xy[seg + 1] - path.xy[seg]))
        u /= abs(u) if abs(u) > 0 else 1.0
        rel = (z[at] - complex(*path.xy[0 if seg == 0 else -1])) * u.conjugate()
        s[at], d[at] = end + rel.real, rel.imag


def distinct_cells(flat: np.ndarray, n_cells: int) -> np.ndarray:
    """The distinct values of ``flat`` (int64 cell indices in [0, n_cells)), sorted: exactly
    ``np.unique(flat)``, as a mark per cell and its flatnonzero (linear in the cells; the
    indices repeat many times and their sort or hash cost tens of ms a path)."""
    marked = np.zeros(n_cells, np.bool_)
    marked[flat] = True
    return np.flatnonzero(marked)


class PathProjector:
    """Fast Frenet coordinates on one fixed path, for per-step use by planners.

    ``Polyline.project`` compares every point with every segment, O(M x P); a planner calling it
    150 times a rollout with 50 agents would spend milliseconds there, and even a KD-tree query
    costs tens of microseconds per call. Instead a raster over the band within ``band`` metres
    of the path stores each cell's nearest path vertex (built once); a point looks its cell up
    and is projected onto the segments around that vertex, the nearest winning. With vertices
    and cells ``spacing`` apart this is exact for points in the band of a smooth path (the cell
    centre's nearest vertex is at most two vertices from the point's). Points outside the band
    get ``d = inf`` and ``s = nan``: they are too far from the path to meet any corridor.

    ``path`` must be evenly spaced at about ``spacing`` (``resample_polyline``).
    """

    #: Segments evaluated around the looked-up vertex k: k-2 .. k+1 (vertices k-2 .. k+2).
    _OFFSETS = np.arange(-2, 2)

    def __init__(self, path: Polyline, spacing: float, band: float):
        from scipy.spatial import cKDTree  # scipy is a core dependency; needed at build only

        self.path = path
        xy = path.xy
        # Per-segment data, padded by two copies of the first and one of the last segment so
        # that the offsets around any vertex index stay in range without clipping. Points are
        # complex numbers (x + iy): half the numpy calls of separate x and y arrays, and the
        # per-call cost here is the number of numpy calls, not their size.
        a = xy[:-1, 0] + 1j * xy[:-1, 1]
        ab = (xy[1:, 0] - xy[:-1, 0]) + 1j * (xy[1:, 1] - xy[:-1, 1])
        pad = lambda v: np.concatenate([v[:1], v[:1], v, v[-1:]])  # noqa: E731
        self._a, self._ab = pad(a), pad(ab)
        self._len = np.maximum(np.abs(self._ab), 1e-9)
        self._len2 = self._len * self._len
        self._s0 = pad(path.s[:-1])
        self._heading = pad(path.heading[:-1])
        # Cell size: the vertex spacing, coarsened if the band's bounding box would be huge.
        lo, hi = xy.min(0) - band, xy.max(0) + band
        cell = spacing
        while np.prod(np.ceil((hi - lo) / cell) + 2) > 4e6:
            cell *= 2.0
        # One border cell of -1 on every side: clamped look-ups of outside points land there.
        self._origin, self._cell = lo - cell, cell
        self._shape = tuple(int(n) + 2 for n in np.ceil((hi - lo) / cell))
        grid = np.full(self._shape, -1, dtype=np.int64)
        # Cells to label: the whole box when it is small (straight roads), else the cells
        # around every m-th vertex, with the reach widened by the skipped stretch so that the
        # band stays covered; either way each labelled cell gets its exact nearest vertex.
        m = max(1, int(band / cell))
        reach = int(np.ceil((band + 0.5 * m * spacing) / cell)) + 1
        around = int(np.ceil(len(xy) / m)) * (2 * reach + 1) ** 2
        if np.prod(self._shape) <= around:
            cx, cy = (g.ravel() for g in np.meshgrid(np.arange(self._shape[0]),
                                                    np.arange(self._shape[1]), indexing="ij"))
        else:
            base = np.floor((xy[::m] - self._origin) / cell).astype(np.int64)
            off = np.arange(-reach, reach + 1)
            ix = (base[:, 0, None, None] + off[None, :, None]).clip(1, self._shape[0] - 2)
            iy = (base[:, 1, None, None] + off[None, None, :]).clip(1, self._shape[1] - 2)
            ix, iy = np.broadcast_arrays(ix, iy)
            flat = distinct_cells(ix.ravel() * self._shape[1] + iy.ravel(),
                                  self._shape[0] * self._shape[1])
            cx, cy = np.divmod(flat, self._shape[1])
        centres = self._origin + (np.column_stack([cx, cy]) + 0.5) * cell
        dist, k = cKDTree(xy).query(centres, distance_upper_bound=band)
        inside = np.isfinite(dist)
        # Stored shifted by the padding (2) so that k + offsets indexes the padded arrays.
        grid[cx[inside], cy[inside]] = np.minimum(k[inside], len(xy) - 2) + 2
        self._grid = grid
        self._max_ix, self._max_iy = self._shape[0] - 1, self._shape[1] - 1
        self._kernel_args: tuple | None = None

    def kernel_args(self) -> tuple:
        """The raster and padded segment arrays as ``idm_kernel.corner_frenet`` takes them:
        grid, origin x, origin y, cell, largest cell indices, segment start (re, im), direction
        (re, im), length, squared length, start arc length, heading, the path's length. Built once,
        then cached."""
        if self._kernel_args is None:
            c = np.ascontiguousarray
            self._kernel_args = (
                self._grid, float(self._origin[0]), float(self._origin[1]), float(self._cell),
                int(self._max_ix), int(self._max_iy), c(self._a.real), c(self._a.imag),
                c(self._ab.real), c(self._ab.imag), self._len, self._len2, self._s0, self._heading,
                float(self.path.length))
        return self._kernel_args

    def project_complex(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``project`` for points given as complex numbers x + iy, shape (M,)."""
        ix = ((z.real - self._origin[0]) / self._cell).astype(np.int64)
        iy = ((z.imag - self._origin[1]) / self._cell).astype(np.int64)
        k = self._grid[np.minimum(np.maximum(ix, 0), self._max_ix),
                       np.minimum(np.maximum(iy, 0), self._max_iy)]
        far = k < 0
        seg = np.maximum(k, 2)[:, None] + self._OFFSETS  # (M, 4) into the padded arrays
        ap = z[:, None] - self._a[seg]
        ab = self._ab[seg]
        t = np.minimum(np.maximum((ap * ab.conj()).real / self._len2[seg], 0.0), 1.0)
        r = ap - t * ab
        d2 = r.real * r.real + r.imag * r.imag
        rows = np.arange(len(z))
        j = np.argmin(d2, axis=1)
        best = seg[rows, j]
        s = self._s0[best] + t[rows, j] * self._len[best]
        # Im(conj(ab) r) > 0: the point lies left of the segment.
        d = np.copysign(np.sqrt(d2[rows, j]), (ab[rows, j].conj() * r[rows, j]).imag)
        heading = self._heading[best]
        extend_ends(self.path, z, s, d)
        if far.any():
            s[far], d[far], heading[far] = np.nan, np.inf, np.nan
        return s, d, heading

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arc length ``s`` (M,) m, signed lateral offset ``d`` (M,) m (positive left), and the
        heading (M,) rad of the path at the projection, for points (M, 2). Beyond the path's
        ends s and d continue along its end segments (``extend_ends``). Points outside the band
        have s = nan, d = inf, heading = nan."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        return self.project_complex(pts[:, 0] + 1j * pts[:, 1])


class ExactProjector:
    """``PathProjector``'s interface over an exact projection: ``Polyline.project`` (every
    segment) and ``extend_ends``, compiled (``exact_project_kernel``); no set-up cost.

    For paths rebuilt at every step (the lattice planner's), where a raster would cost more to
    build than it saves; fine for paths of ~100 segments.
    """

    def __init__(self, path: Polyline):
        self.path = path

    def project_complex(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, d (M,) and the nearest segment's heading of the points ``z`` (M,) complex:
        ``Polyline.project`` and ``extend_ends``, compiled (``exact_project_kernel``)."""
        z = np.ascontiguousarray(z, complex)
        s, d, k = np.empty(z.size), np.empty(z.size), np.empty(z.size, np.int64)
        project_on_path(self.path.xy, self.path.s, z, s, d, k)
        return s, d, self.path.heading[k]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        return self.project_complex(pts[:, 0] + 1j * pts[:, 1])


def routable_roadblocks(map_index: MapIndex, route_roadblock_ids: tuple[str, ...]) -> tuple[str, ...]:
    """The route roadblocks that lie on a way to the last one, in route order.

    A logged route may list side branches: every connector roadblock out of a junction, say,
    though the ego took one. A lane planner that starts from "the first route roadblock under
    the ego" then starts in a branch that leads off the route wherever two connectors overlap.
    Kept are the roadblocks from which the last route roadblock is reachable over lanes of the
    route (backward search along incoming edges). When the first known roadblock cannot reach
    the last one (a broken route: a gap in the map or the log), the route is returned unchanged,
    since there is no way to tell branches from the pieces of the route.
    """
    known = [rb for rb in route_roadblock_ids if rb in map_index.roadblock_lanes]
    if len(known) < 2:
        return tuple(known)
    on_route = set(map_index.route_lanes(tuple(known)))
    reach = set(map_index.roadblock_lanes[known[-1]])
    queue = deque(reach)
    while queue:
        cur = queue.popleft()
        for prev_id in map_index.incoming[map_index.lanes[cur].id]:
            prev = map_index.index_of[prev_id]
            if prev in on_route and prev not in reach:
                reach.add(prev)
                queue.append(prev)
    reached = {map_index.lanes[i].roadblock_id for i in reach}
    if known[0] not in reached:
        return tuple(known)
    return tuple(rb for rb in known if rb in reached)
