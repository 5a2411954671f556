"""Every real log in the shared data imports into a valid scenario that the simulator can run
and that log replay scores well on (the importers' quality bar)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from dualad_cli.geometry import box_corners, wrap_angle
from dualad_cli.scenario.importers.batch import FORMATS
from dualad_cli.scenario.importers.common import ImportConfig
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Scenario
from tests.importers.conftest import real_inputs

INPUTS = real_inputs()
IDS = [f"{fmt}:{p.name}" for fmt, p in INPUTS]
#: nuPlan's drivable_area_compliance tolerance (max_violation_threshold), m.
DRIVABLE_TOLERANCE = 0.3
#: nuPlan's log replay scores ~94 NR-CLS on Val14; our real scenes must average at least this.
MIN_MEAN_LOG_REPLAY = 0.90

pytestmark = pytest.mark.skipif(not INPUTS, reason="shared real data (../shared/data) not found")


@cache
def imported(fmt: str, path: Path) -> tuple[Scenario, MapIndex]:
    sc = FORMATS[fmt][1](path, ImportConfig(), None)
    return sc, MapIndex(sc.map)


@pytest.mark.parametrize(("fmt", "path"), INPUTS, ids=IDS)
def test_import_writes_a_file_that_validates(fmt, path, tmp_path):
    from dualad_cli.scenario.io import load_scenario, save_scenario, validate_file

    sc, _ = imported(fmt, path)
    out = save_scenario(sc, tmp_path / f"{sc.id}.json")
    assert validate_file(out) == []
    back = load_scenario(out)
    assert back.num_steps == sc.num_steps and back.agents.ids == sc.agents.ids
    assert sc.source.license, "the source licence travels with every scenario"
    assert np.allclose(np.diff(sc.timestamps), 0.1, atol=1e-6), "10 Hz from t = 0"
    assert sc.timestamps[0] == 0.0


@pytest.mark.parametrize(("fmt", "path"), INPUTS, ids=IDS)
def test_ego_stays_in_the_drivable_area_and_in_its_lanes(fmt, path):
    sc, index = imported(fmt, path)
    e = sc.ego
    c = e.center_xy
    corners = box_corners(c[:, 0], c[:, 1], e.heading, e.params.length, e.params.width)
    far = index.distance_to_drivable(corners.reshape(-1, 2)) >= DRIVABLE_TOLERANCE
    assert not far.any(), f"{int(far.sum())} ego corners off the drivable area"
    on_lane = [bool(h) for h in index.lanes_containing(c)]
    assert all(on_lane), f"ego centre outside every lane at steps {np.flatnonzero(~np.array(on_lane))}"


@pytest.mark.parametrize(("fmt", "path"), INPUTS, ids=IDS)
def test_route_follows_the_logged_ego(fmt, path):
    sc, index = imported(fmt, path)
    assert sc.route_roadblock_ids, "a route is derived from the ego path"
    route_lanes = index.route_lanes(sc.route_roadblock_ids)
    start = index.lanes_containing(sc.ego.center_xy[:1])[0]
    assert set(start) & set(route_lanes), "the route starts where the ego starts"
    # The ego's own track is never left among the agents: nothing sits on the ego all log long.
    a = sc.agents
    if a.num_agents:
        d = np.hypot(a.x - sc.ego.center_xy[:, :1], a.y - sc.ego.center_xy[:, 1:])
        overlap = (d < 1.0) & a.valid
        assert not (overlap.mean(axis=0) > 0.5).any()


@pytest.mark.parametrize(("fmt", "path"), INPUTS, ids=IDS)
def test_ego_kinematics_match_the_logged_path(fmt, path):
    sc, _ = imported(fmt, path)
    e = sc.ego
    step = np.hypot(np.diff(e.x), np.diff(e.y)) / np.diff(sc.timestamps)
    # Rear-axle longitudinal speed agrees with the distance travelled per step.
    assert np.median(np.abs(0.5 * (e.vx[1:] + e.vx[:-1]) - step)) < 0.3
    # The heading points along the motion whenever the ego moves.
    moving = step > 2.0
    if moving.any():
        motion = np.arctan2(np.diff(e.y), np.diff(e.x))[moving]
        assert np.max(np.abs(wrap_angle(motion - e.heading[:-1][moving]))) < np.radians(15)


@pytest.mark.parametrize(("fmt", "path"), INPUTS, ids=IDS)
@pytest.mark.parametrize("planner", ["idm", "log-replay"])
def test_closed_loop_rollouts_complete_in_both_modes(fmt, path, planner):
    from dualad_cli.planners.base import PlannerContext, build_planner
    from dualad_cli.sim.engine import rollout
    from dualad_cli.sim.state import Mode

    sc, index = imported(fmt, path)
    for mode in Mode:
        # Perfect tracking keeps this fast; the LQR tracker is exercised by the score test below.
        ro = rollout(sc, build_planner(planner, PlannerContext(sc, index)), mode=mode,
                     controller="perfect", map_index=index)
        assert len(ro.ego) == sc.num_steps - 1
        assert np.isfinite(ro.ego.x).all() and np.isfinite(ro.ego.y).all()


def _log_replay_nr_cls(fmt: str, path: Path, controller: str) -> float:
    from dualad_cli.metrics.score import score_rollout
    from dualad_cli.planners.base import PlannerContext, build_planner
    from dualad_cli.sim.engine import rollout
    from dualad_cli.sim.state import Mode

    sc, index = imported(fmt, path)
    ro = rollout(sc, build_planner("log-replay", PlannerContext(sc, index)),
                 mode=Mode.NON_REACTIVE, controller=controller, map_index=index)
    return score_rollout(ro, index).score


def test_log_replay_scores_at_least_90_nr_cls_on_average():
    scores = {f"{fmt}:{p.name}": _log_replay_nr_cls(fmt, p, "perfect") for fmt, p in INPUTS}
    mean = float(np.mean(list(scores.values())))
    assert mean >= MIN_MEAN_LOG_REPLAY, f"mean {mean:.3f}; per scene {scores}"


def test_log_replay_through_the_lqr_tracker_also_scores_at_least_90_on_average():
    """nuPlan's own figure (~94 NR-CLS on Val14) is log replay through the two-stage LQR
    controller; the tracker smooths the recorded jitter, so the bar holds here too."""
    scores = {f"{fmt}:{p.name}": _log_replay_nr_cls(fmt, p, "lqr") for fmt, p in INPUTS}
    mean = float(np.mean(list(scores.values())))
    assert mean >= MIN_MEAN_LOG_REPLAY, f"mean {mean:.3f}; per scene {scores}"
