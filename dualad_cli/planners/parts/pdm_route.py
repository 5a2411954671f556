"""tuplan_garage's iteration-0 route correction (``route_utils.route_roadblock_correction``, the
part that fires on our logs): consecutive route roadblocks that are not linked are bridged by a
forward breadth-first search over the roadblock graph (``BreadthFirstSearchRoadBlock``).

Why it matters: a log's route may list two sibling connectors of one junction one after the
other (nuscenes-scene-0655: the left-turn and the straight connector out of the same roadblock).
The first does not lead to the second, so the search finds a way round the block back to the
junction and inserts it (27 roadblocks there). tuplan then drops the repeated ids keeping the
first (``_load_route_dicts``) and its Dijkstra aims at the last roadblock of a 30-roadblock window
(``_get_discrete_centerline``): with the longer route that is an earlier roadblock, and the
centreline ends there (35 m short of the route's end on 0655, where the ego stops).

Not reproduced, as the originals' rollouts show they did not act on our maps: the off-route start
fix (the log's ego starts on its route) and the loop cut (``remove_route_loops`` only looks at
objects of class ``NuPlanRoadBlockConnector``; on 0655 it would cut the inserted loop and turn the
centreline left, which tuplan's rollout does not do).
"""

from __future__ import annotations

from collections import deque

from dualad_cli.scenario.map_index import MapIndex

#: tuplan's forward search depth (``search_depth_forward``).
SEARCH_DEPTH = 30
#: Queue entries after which a search gives up as "not found" (tuplan's search keeps no visited
#: set, so on a dense graph the queue grows as the number of paths; ours stops it).
MAX_QUEUE = 200_000


def roadblock_successors(map_index: MapIndex) -> dict[str, list[str]]:
    """Roadblock id -> the roadblocks its lanes lead into, in lane then successor order (the
    roadblock graph of nuPlan's ``outgoing_edges``)."""
    rb_of = [lane.roadblock_id for lane in map_index.lanes]
    out: dict[str, list[str]] = {}
    for rb, lanes in map_index.roadblock_lanes.items():
        nxt: list[str] = []
        for i in lanes:
            for lid in map_index.outgoing.get(map_index.lane_ids[i], ()):
                r = rb_of[map_index.index_of[lid]]
                if r not in nxt:
                    nxt.append(r)
        out[rb] = nxt
    return out


def bfs_roadblocks(successors: dict[str, list[str]], start: str, target: str,
                   max_depth: int = SEARCH_DEPTH) -> list[str] | None:
    """tuplan's ``BreadthFirstSearchRoadBlock.search`` forward: the roadblock ids from ``start``
    to ``target`` (both included), or None. As there: no visited set, levels separated by a
    marker, the depth checked before the goal, and a later parent at the same depth overwrites
    an earlier one (the path follows the last writer)."""
    queue: deque[str | None] = deque([start, None])
    parent: dict[tuple[str, int], str | None] = {(start, 1): None}
    depth = 1
    while queue:
        cur = queue.popleft()
        if depth > max_depth:
            return None
        if cur is None:
            depth += 1
            queue.append(None)
            if queue[0] is None:
                return None
            continue
        if cur == target:
            path, d = [cur], depth
            while parent[(path[-1], d)] is not None:
                path.append(parent[(path[-1], d)])  # type: ignore[arg-type]
                d -= 1
            return path[::-1]
        for nxt in successors.get(cur, ()):
            queue.append(nxt)
            parent[(nxt, depth + 1)] = cur
        if len(queue) > MAX_QUEUE:
            return None
    return None


def corrected_route(map_index: MapIndex, route_roadblock_ids: tuple[str, ...]) -> tuple[str, ...]:
    """The route as tuplan plans on it: unlinked consecutive roadblocks bridged (the search's
    inner roadblocks inserted when it finds a path of 3 or more), then repeated ids dropped
    keeping the first (``_load_route_dicts``). A route with nothing to bridge, or with ids the
    map does not know, is returned as it is (the planner then plans exactly as without the
    correction)."""
    route = list(dict.fromkeys(route_roadblock_ids))
    known = map_index.roadblock_lanes
    if len(route) < 2 or not all(r in known for r in route):
        return tuple(route_roadblock_ids)
    succ = roadblock_successors(map_index)
    bridges: dict[int, list[str]] = {}
    for i in range(len(route) - 1):
        if route[i + 1] in succ[route[i]]:
            continue
        path = bfs_roadblocks(succ, route[i], route[i + 1])
        if path is not None and len(path) >= 3:
            bridges[i] = path[1:-1]
    if not bridges:
        return tuple(route_roadblock_ids)
    offset = 1
    for i, inner in bridges.items():
        route[i + offset:i + offset] = inner
        offset += len(inner)
    return tuple(dict.fromkeys(route))
