"""The score's per-scenario memo (the expert's chain and progress, kept per MapIndex): rollouts
scored with one shared MapIndex, in any order, get exactly the scores and statistics of each
rollout scored alone with a fresh MapIndex (the memo cold)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.metrics import progress
from dualad_cli.metrics.score import ScoreConfig, score_rollout
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode


def same_score(a, b) -> bool:
    eq = lambda x, y: x == y or (x is not None and y is not None and math.isnan(x)  # noqa: E731
                                 and math.isnan(y))
    return (eq(a.score, b.score) and a.metrics.keys() == b.metrics.keys()
            and all(eq(a.metrics[k], b.metrics[k]) for k in a.metrics)
            and a.stats.keys() == b.stats.keys() and all(eq(a.stats[k], b.stats[k]) for k in a.stats))


@pytest.mark.parametrize("scenario_type", ["starting_left_turn", "changing_lane"])
def test_shared_map_index_scores_equal_fresh_ones(scenario_type):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    shared = MapIndex(sc.map)
    rollouts = [rollout(sc, build_planner(name, PlannerContext(sc, shared)), mode=mode,
                        map_index=shared)
                for name in ("log-replay", "idm") for mode in (Mode.NON_REACTIVE, Mode.REACTIVE)]
    alone = [score_rollout(r, MapIndex(sc.map)) for r in rollouts]
    for order in (rollouts, rollouts[::-1]):
        for r in order:
            assert same_score(score_rollout(r, shared), alone[rollouts.index(r)])
    assert len(progress._EXPERT[shared]) == 1  # one expert route, computed once
    # Another connector proximity is another memo entry, with its own (cold) result.
    cfg = ScoreConfig(connector_proximity_m=0.5)
    assert same_score(score_rollout(rollouts[1], shared, cfg),
                      score_rollout(rollouts[1], MapIndex(sc.map), cfg))
    assert len(progress._EXPERT[shared]) == 2


def test_the_memo_is_keyed_on_the_expert_and_bounded():
    sc = generate_scenario("changing_lane", seed=0, index=0)
    mi = MapIndex(sc.map)
    cfg = ScoreConfig()
    xy = sc.ego.center_xy
    for k in range(progress.EXPERT_MEMO_SIZE + 3):
        moved = xy[: len(xy) - k]  # a shorter expert route: its own chain and progress
        chain, expert = progress.expert_progress(mi, moved, cfg)
        want = progress.walk_progress(progress.expert_chain(mi, moved, cfg), moved).sum()
        assert expert == float(want) and len(chain.polygons) > 0
    assert len(progress._EXPERT[mi]) == progress.EXPERT_MEMO_SIZE
    assert np.array_equal(xy, sc.ego.center_xy)  # the caller's array is untouched
