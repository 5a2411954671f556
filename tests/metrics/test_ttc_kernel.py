"""The TTC metric's compiled pair loop (``ttc_kernel.pair_ttc``) is bit for bit the numpy code it
replaced (``ttc._pair_ttc_numpy``): every call the score makes on closed-loop rollouts, both
modes, nuPlan's heading and the corrected one, compared with ``==`` (inf where nothing is hit)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dualad_cli.metrics import ttc
from dualad_cli.metrics.score import ScoreConfig, score_rollout
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode

TYPES = ("near_multiple_vehicles", "stopping_with_lead", "pedestrian_behind_parked_vehicle",
         "starting_left_turn", "changing_lane")


@pytest.fixture
def checked(monkeypatch):
    """Counts of the pairs compared and of the samples with a finite TTC."""
    counts = {"pairs": 0, "hits": 0}
    new = ttc._pair_ttc

    def both(ctx, ks, ns, steps):
        got = new(ctx, ks, ns, steps)
        want = ttc._pair_ttc_numpy(ctx, ks, ns, steps)
        assert got.dtype == want.dtype and np.array_equal(got, want)
        counts["pairs"] += ks.size
        counts["hits"] += int(np.isfinite(want).sum())
        return got

    monkeypatch.setattr(ttc, "_pair_ttc", both)
    return counts


@pytest.mark.parametrize("scenario_type", TYPES)
def test_pair_ttc_is_the_numpy_code_on_rollouts(scenario_type, checked):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    for name in ("idm", "log-replay"):
        for mode in (Mode.NON_REACTIVE, Mode.REACTIVE):
            r = rollout(sc, build_planner(name, PlannerContext(sc, mi)), mode=mode, map_index=mi)
            for corrected in (False, True):
                score_rollout(r, mi, dataclasses.replace(ScoreConfig(),
                                                         corrected_ttc_heading=corrected))
    assert checked["pairs"] > 0


def test_pair_ttc_is_the_numpy_code_on_the_busy_road(checked):
    from benchmarks.bench_metrics import bench_rollout

    r = bench_rollout()
    mi = MapIndex(r.scenario.map)
    for corrected in (False, True):
        score_rollout(r, mi, dataclasses.replace(ScoreConfig(), corrected_ttc_heading=corrected))
    assert checked["pairs"] > 1000 and checked["hits"] > 0  # hits were compared, not only misses
