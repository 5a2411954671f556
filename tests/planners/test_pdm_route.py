"""tuplan's iteration-0 route correction (planners/parts/pdm_route.py)."""

from __future__ import annotations

import pytest

from dualad_cli.planners.parts.pdm_route import bfs_roadblocks, corrected_route
from dualad_cli.scenario.map_index import MapIndex
from tests.planners.originals import DATA, load

#: A junction J with two sibling connectors L (left) and S (straight); L leads round a block
#: (A, B) back to the roadblock P before J.
GRAPH = {"P": ["L", "S"], "L": ["A"], "A": ["B"], "B": ["P"], "S": ["Q"], "Q": []}


def test_bfs_finds_the_way_round_the_block_between_two_sibling_connectors():
    assert bfs_roadblocks(GRAPH, "L", "S") == ["L", "A", "B", "P", "S"]


def test_bfs_gives_up_beyond_its_depth():
    assert bfs_roadblocks(GRAPH, "L", "S", max_depth=4) is None
    assert bfs_roadblocks(GRAPH, "S", "P") is None  # no way back


def test_a_later_parent_at_the_same_depth_overwrites_the_earlier_one():
    # Two ways of equal depth to T: via X (queued first) and via Y; tuplan's parent table keeps
    # the last writer, so the path goes through Y.
    graph = {"S": ["X", "Y"], "X": ["T"], "Y": ["T"], "T": []}
    assert bfs_roadblocks(graph, "S", "T") == ["S", "Y", "T"]


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "nuscenes_scenarionet").is_dir(), reason="nuScenes logs not in ../shared/data")
def test_scene_0655_route_gets_the_loop_and_the_centreline_window_ends_before_the_last_junction(tmp_path):
    from dualad_cli.scenario.importers.batch import import_source

    report = import_source("scenarionet", DATA / "nuscenes_scenarionet", tmp_path)
    sc = load(next(d.output for d in report.done if d.scenario.id == "nuscenes-scene-0655"))
    route = corrected_route(MapIndex(sc.map), sc.route_roadblock_ids)
    assert len(sc.route_roadblock_ids) == 12 and len(route) == 32
    # Dijkstra aims at the 30th roadblock: the one before the route's two final connectors.
    assert route[29] == sc.route_roadblock_ids[9]
    assert route[30:] == sc.route_roadblock_ids[10:]
