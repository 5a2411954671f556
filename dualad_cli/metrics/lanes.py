"""Lane / lane-connector assignment of the ego centre and corners (nuPlan route_extractor, B.0).

nuPlan assigns poses to map objects statefully: a pose keeps the previous pose's objects if it is
still inside them (or inside the single previous object's successors) and only otherwise asks
the map. We keep that walk (it decides which of two overlapping lanes the ego is "in"), but all
point-in-polygon tests come from one batched STRtree query over every point of the rollout.

Lanes are referred to by their index in ``MapIndex.lanes``; an entry is a tuple of indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from dualad_cli.scenario.map_index import MapIndex

Entry = tuple[int, ...]


@dataclass(frozen=True, slots=True)
class LaneGraph:
    """Integer view of the lane graph: outgoing / incoming lane indices per lane index."""

    outgoing: tuple[frozenset[int], ...]
    incoming: tuple[frozenset[int], ...]
    is_connector: np.ndarray  # (L,) bool

    @staticmethod
    def of(mi: MapIndex) -> "LaneGraph":
        out = tuple(frozenset(mi.index_of[s] for s in mi.outgoing[lid]) for lid in mi.lane_ids)
        inc = tuple(frozenset(mi.index_of[p] for p in mi.incoming[lid]) for lid in mi.lane_ids)
        return LaneGraph(out, inc, mi.is_connector)


def containment(mi: MapIndex, points: np.ndarray) -> list[frozenset[int]]:
    """For each point (M, 2) the lanes whose polygon strictly contains it; one STRtree query."""
    return [frozenset(c) for c in mi.lanes_containing(points)]


def map_lookup(graph: LaneGraph, inside: frozenset[int]) -> Entry:
    """nuPlan's get_current_route_objects: the (one) lane containing the point, else every
    lane connector containing it, else nothing.

    nuPlan's map errors when two lanes contain a point; overlapping lanes happen in converted
    logs, so we take the lowest index instead.
    """
    lanes = sorted(i for i in inside if not graph.is_connector[i])
    if lanes:
        return (lanes[0],)
    return tuple(sorted(inside))


def with_candidates(graph: LaneGraph, inside: frozenset[int], candidates: Entry) -> Entry:
    """Candidates that contain the point; else, for a single candidate, its successors that do."""
    kept = tuple(c for c in candidates if c in inside)
    if not kept and len(candidates) == 1:
        kept = tuple(sorted(graph.outgoing[candidates[0]] & inside))
    return kept


def _remove_extra_connectors(graph: LaneGraph, route: list[Entry]) -> list[Entry]:
    """nuPlan's backward pass: several connectors are reduced to the one the ego ends up in."""
    out = list(route)
    for i in range(len(out) - 2, -1, -1):
        cur, nxt = route[i], out[i + 1]
        if len(cur) <= 1:
            continue
        if len(cur) > len(nxt) and all(o in cur for o in nxt):
            out[i] = nxt
        if nxt and not graph.is_connector[nxt[0]]:
            keep = tuple(c for c in cur if c in graph.incoming[nxt[0]])
            if keep:
                out[i] = keep
    return out


def route_entries(mi: MapIndex, graph: LaneGraph, points: np.ndarray,
                  inside: list[frozenset[int]] | None = None,
                  proximity_m: float = 5.0) -> list[Entry]:
    """nuPlan's get_route over points (M, 2), in order: one entry (lane indices) per point."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if inside is None:
        inside = containment(mi, points)
    in_intersection = shapely.contains(mi.intersection_area, shapely.points(points))
    route: list[Entry] = []
    cur: Entry = ()
    for i, ins in enumerate(inside):
        if cur:
            cur = with_candidates(graph, ins, cur)
        if not cur:
            cur = map_lookup(graph, ins)
            prev = route[-1] if route else ()
            # A pose that slips out of its connector into an unrelated one (or into the bare
            # intersection) keeps the previous connector while it is still close to it.
            if (i > 1 and prev and graph.is_connector[prev[0]]
                    and ((cur and graph.is_connector[cur[0]]) or (not cur and in_intersection[i]))):
                d = shapely.distance(mi.lane_polygons[list(prev)], shapely.Point(points[i]))
                near = tuple(p for p, di in zip(prev, d) if di < proximity_m)
                if near:
                    cur = near
        route.append(cur)
    return _remove_extra_connectors(graph, route)


def simplify_route(route: list[Entry]) -> list[Entry]:
    """nuPlan's get_route_simplified: non-empty entries that share no lane with the last kept."""
    out: list[Entry] = []
    for e in route:
        if e and (not out or not set(e) & set(out[-1])):
            out.append(e)
    return out


def corner_entries(graph: LaneGraph, inside: list[list[frozenset[int]]]) -> list[tuple[Entry, ...]]:
    """nuPlan's extract_corners_route. ``inside[s][c]``: lanes containing corner c at sample s.

    The candidates of a frame are the objects that any corner occupied in the previous frame.
    Quirk kept: on frame 1 objects found by map query join the current candidate set.
    """
    frames: list[tuple[Entry, ...]] = []
    cand: list[int] = []
    # Both look-ups are pure functions of their arguments, and consecutive frames repeat them:
    # each distinct one is computed once per rollout.
    kept: dict[tuple[frozenset[int], Entry], Entry] = {}
    found: dict[frozenset[int], Entry] = {}
    for s, corners in enumerate(inside):
        nxt: list[int] = []
        entries = []
        for ins in corners:
            e: Entry = ()
            if cand:
                key = (ins, tuple(cand))
                e = kept.get(key)
                if e is None:
                    e = kept[key] = with_candidates(graph, ins, key[1])
            if not e:
                e = found.get(ins)
                if e is None:
                    e = found[ins] = map_lookup(graph, ins)
                if s == 1:
                    cand += [o for o in e if o not in cand]
            nxt += [o for o in e if o not in nxt]
            entries.append(e)
        frames.append(tuple(entries))
        cand = nxt
    return frames


def common_or_connected(graph: LaneGraph, corners: tuple[Entry, ...]) -> frozenset[int] | None:
    """nuPlan's extract_common_or_connecting_route_objs for corners (FL, RL, RR, FR).

    Returns the empty set when every corner is off-lane, None when the corners are split over
    unconnected objects (or partly off-lane), else the shared or connecting objects.
    """
    empty = [len(c) == 0 for c in corners]
    if all(empty):
        return frozenset()
    if any(empty):
        return None
    fl, rl, rr, fr = (set(c) for c in corners)
    common = fl & rl & rr & fr
    if common:
        return frozenset(common)

    def out_of(s: set[int]) -> set[int]:
        return set().union(*(graph.outgoing[i] for i in s))

    def in_of(s: set[int]) -> set[int]:
        return set().union(*(graph.incoming[i] for i in s))

    rr_fwd, rl_fwd = rr | out_of(rr), rl | out_of(rl)
    if not ((rl & rr_fwd) | (rr & rl_fwd)):
        return None
    a = (fl | in_of(fl)) & rr_fwd
    b = (fr | in_of(fr)) & rl_fwd
    return frozenset(a & b) or None


@dataclass(frozen=True, slots=True)
class LaneAssignment:
    """The B.0 assignment of one rollout, shared by the metrics. S = number of samples.

    ``center``: per sample the lanes of the ego centre (nuPlan get_route).
    ``corners``: per sample a 4-tuple (FL, RL, RR, FR) of corner entries.
    ``in_lane``: (S,) bool, the ego box inside one lane or one connected lane chain (T_in_lane).
    """

    center: tuple[Entry, ...]
    corners: tuple[tuple[Entry, ...], ...]
    in_lane: np.ndarray

    @staticmethod
    def compute(mi: MapIndex, center_xy: np.ndarray, corners_xy: np.ndarray,
                proximity_m: float = 5.0) -> "LaneAssignment":
        """``center_xy`` (S, 2) and ``corners_xy`` (S, 4, 2) in nuPlan's corner order."""
        s = center_xy.shape[0]
        graph = LaneGraph.of(mi)
        pts = np.concatenate([center_xy[:, None, :], corners_xy], axis=1).reshape(-1, 2)
        inside = containment(mi, pts)  # one query for all S x 5 points
        c_inside = inside[0::5]
        k_inside = [inside[5 * i + 1: 5 * i + 5] for i in range(s)]
        center = route_entries(mi, graph, center_xy, c_inside, proximity_m)
        corners = corner_entries(graph, k_inside)
        in_lane = np.zeros(s, bool)
        prev = None
        res: frozenset[int] | None = None
        for i, c in enumerate(corners):
            # nuPlan recomputes only when the corner assignment changed.
            if i == 0 or c != prev:
                res = common_or_connected(graph, c)
            in_lane[i] = bool(res)
            prev = c
        return LaneAssignment(tuple(center), tuple(corners), in_lane)
