"""Golden hand-built scenes for every edge of the nuPlan score the spec names."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dualad_cli.metrics.comfort import COMFORT_SIGNALS, ego_is_comfortable
from dualad_cli.metrics.context import MetricContext
from dualad_cli.metrics.direction import driving_direction_compliance, window_samples
from dualad_cli.metrics.drivable import drivable_area_compliance
from dualad_cli.metrics.progress import ego_is_making_progress, ego_progress_along_expert_route
from dualad_cli.metrics.score import (METRIC_NAMES, ScoreConfig, combine, mean_by_type, mean_score,
                                      score_rollout, to_percent)
from dualad_cli.metrics.speed_limit import speed_limit_compliance
from dualad_cli.metrics.ttc import time_to_collision_within_bound, ttc_series
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, MapData
from tests.factories import DT, AgentSpec, straight_road_map, straight_road_scenario
from tests.metrics.helpers import ego_history, log_rollout, make_rollout, road_rollout

CONE = dict(kind=AgentKind.TRAFFIC_CONE, length=0.5, width=0.5)


def ctx_of(rollout) -> MetricContext:
    return MetricContext.build(rollout, MapIndex(rollout.scenario.map))


# ----------------------------------------------------------------------------- collisions
def test_front_collision_with_a_vehicle_zeroes_the_score() -> None:
    r = log_rollout(straight_road_scenario([AgentSpec("lead", 40.0, speed=5.0)]))
    s = score_rollout(r)
    assert s.metrics["no_ego_at_fault_collisions"] == 0.0
    assert s.stats["n_at_fault_collisions_vehicle"] == 1
    assert s.score == 0.0


def test_one_cone_halves_the_collision_multiplier() -> None:
    r = log_rollout(straight_road_scenario([AgentSpec("c1", 30.0, **CONE)]))
    s = score_rollout(r)
    assert s.metrics["no_ego_at_fault_collisions"] == 0.5
    assert s.stats["n_at_fault_collisions_object"] == 1


def test_two_cones_zero_the_collision_multiplier() -> None:
    r = log_rollout(straight_road_scenario([AgentSpec("c1", 30.0, **CONE),
                                            AgentSpec("c2", 60.0, **CONE)]))
    assert score_rollout(r).metrics["no_ego_at_fault_collisions"] == 0.0


def test_being_rear_ended_in_lane_is_not_at_fault() -> None:
    r = log_rollout(straight_road_scenario([AgentSpec("chaser", -20.0, speed=15.0)]))
    s = score_rollout(r)
    assert s.stats["n_collisions"] == 1
    assert s.metrics["no_ego_at_fault_collisions"] == 1.0
    assert s.metrics["time_to_collision_within_bound"] == 1.0  # a car behind is not considered


def test_lateral_contact_is_at_fault_only_across_lanes() -> None:
    # A faster car alongside overlaps the ego's left side by 5 cm from the first sample on.
    def side_swipe(ego_y: float) -> float:
        spec = AgentSpec("side", 0.0, y0=2.1 + ego_y, speed=12.0)
        r = road_rollout(np.arange(150) * 1.0, y=ego_y, v=10.0, agents=[spec])
        s = score_rollout(r)
        assert s.stats["n_collisions"] == 1
        return s.metrics["no_ego_at_fault_collisions"]

    assert side_swipe(0.0) == 1.0  # ego inside lane 0: lateral contact, not at fault
    assert side_swipe(1.0) == 0.0  # ego straddling lanes 0 and 1: at fault


# ----------------------------------------------------------------------------- direction
@pytest.mark.parametrize("backwards_m, expected", [(1.9, 1.0), (2.1, 0.5), (6.1, 0.0)])
def test_backwards_driving_within_one_second(backwards_m: float, expected: float) -> None:
    x = np.concatenate([np.full(50, 10.0), 10.0 - np.linspace(0, backwards_m, 11)[1:],
                        np.full(50, 10.0 - backwards_m)])
    res = driving_direction_compliance(ctx_of(road_rollout(x, v=0.0)))
    assert res.score == expected
    assert res.stats["max_backward_m"] == pytest.approx(backwards_m)


def test_direction_window_is_ten_steps_at_ten_hertz_and_nine_when_slower() -> None:
    assert window_samples(np.arange(150) * 0.1, 1.0) == 10
    assert window_samples(np.arange(150) * 0.1001, 1.0) == 9


# ----------------------------------------------------------------------------- speed limit
def test_speed_limit_worked_example() -> None:
    # 149 samples (14.8 s); 30 of them 1 m/s above the 15 m/s limit -> 1 - 3 / (2.23 * 14.8).
    v = np.full(149, 10.0)
    v[40:70] = 16.0
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * DT)])
    res = speed_limit_compliance(ctx_of(road_rollout(x, v=v)))
    assert res.score == pytest.approx(1 - 3.0 / (2.23 * 14.8))
    assert round(res.score, 3) == 0.909
    assert res.stats["max_overspeed_mps"] == pytest.approx(1.0)


def test_no_speed_limit_means_no_penalty() -> None:
    sc = straight_road_scenario(num_steps=50, ego_speed=30.0, speed_limit=None)
    assert speed_limit_compliance(ctx_of(log_rollout(sc))).score == 1.0


# ----------------------------------------------------------------------------- comfort
def _comfort(**signals) -> tuple[float, int]:
    n = signals.pop("n", 30)
    t = np.arange(n) * DT
    kw = {k: (v(t) if callable(v) else v) for k, v in signals.items()}
    r = road_rollout(np.arange(n) * 1.0, v=10.0, **kw)
    res = ego_is_comfortable(ctx_of(r))
    return res.score, int(res.stats["comfort_failing_signal"])


LON, LAT, JERK, LON_JERK, YAW_ACC, YAW_RATE = range(6)


@pytest.mark.parametrize("signals, failing", [
    (dict(ax=2.39), None), (dict(ax=2.41), LON),
    (dict(ax=-4.04), None), (dict(ax=-4.06), LON),
    (dict(ay=4.88), None), (dict(ay=4.90), LAT),
    (dict(ay=lambda t: 8.36 * t, n=6), None), (dict(ay=lambda t: 8.38 * t, n=6), JERK),
    (dict(ax=lambda t: 4.12 * t, n=6), None), (dict(ax=lambda t: 4.14 * t, n=6), LON_JERK),
    (dict(heading=lambda t: 0.5 * 1.92 * t**2, n=5), None),
    (dict(heading=lambda t: 0.5 * 1.94 * t**2, n=5), YAW_ACC),
    (dict(heading=lambda t: 0.94 * t), None), (dict(heading=lambda t: 0.96 * t), YAW_RATE),
])
def test_comfort_bounds_just_inside_and_just_outside(signals: dict, failing: int | None) -> None:
    score, first = _comfort(**signals)
    assert score == (1.0 if failing is None else 0.0)
    assert first == (-1 if failing is None else failing), COMFORT_SIGNALS


def test_nuplan_center_acceleration_adds_yaw_terms() -> None:
    # ax = 1.5 alone is comfortable; with omega = 0.9 rad/s nuPlan adds d*omega^2 = 1.18 m/s^2.
    assert _comfort(ax=1.5)[0] == 1.0
    t = np.arange(30) * DT
    r = road_rollout(np.arange(30) * 1.0, v=10.0, ax=1.5, yaw_rate=0.9, heading=0.0 * t)
    assert ego_is_comfortable(ctx_of(r)).score == 0.0
    fixed = MetricContext.build(r, MapIndex(r.scenario.map), ScoreConfig(corrected_center_accel=True))
    assert ego_is_comfortable(fixed).score == 1.0


# ----------------------------------------------------------------------------- TTC
@pytest.mark.parametrize("gap_m, expected_ttc, score", [(8.5, 0.9, 0.0), (9.5, 1.0, 1.0)])
def test_ttc_point_nine_fails_and_one_second_passes(gap_m, expected_ttc, score) -> None:
    # Ego at 10 m/s; a stopped car whose rear is gap_m ahead of the ego's front bumper.
    front = 4.049
    spec = AgentSpec("stopped", front + gap_m + 2.25)
    r = road_rollout(np.zeros(3), v=10.0, agents=[spec])
    ctx = ctx_of(r)
    assert ttc_series(ctx)[0] == pytest.approx(expected_ttc)
    assert time_to_collision_within_bound(ctx).score == score


def test_ttc_moves_tracks_along_box_heading_unless_corrected() -> None:
    # A car ahead whose box points across the road but which moves away along +x.
    sc = straight_road_scenario([AgentSpec("odd", 12.0, speed=10.0)], num_steps=4)
    r = road_rollout(np.zeros(3), v=10.0, agents=None)
    agents = sc.agents.sliced(slice(0, 3))
    agents = replace(agents, heading=np.full_like(agents.heading, np.pi))
    r = make_rollout(sc, r.ego, agents)
    mi = MapIndex(sc.map)
    assert ttc_series(MetricContext.build(r, mi))[0] < 1.0  # box heading: head-on
    fixed = MetricContext.build(r, mi, ScoreConfig(corrected_ttc_heading=True))
    assert ttc_series(fixed)[0] > 1.0


# ----------------------------------------------------------------------------- progress
def test_progress_ratio_floor_of_two_metres() -> None:
    sc = straight_road_scenario(num_steps=51, ego_speed=0.3)  # expert moves 1.5 m
    r = make_rollout(sc, ego_history(np.zeros(50), v=0.0))
    res = ego_progress_along_expert_route(ctx_of(r))
    assert res.stats["expert_progress_m"] == pytest.approx(1.5)
    assert res.score == 1.0  # max(0, 2) / max(1.5, 2)


@pytest.mark.parametrize("ego_m, ratio, making", [(10.0, 0.5, 1.0), (3.0, 0.15, 0.0),
                                                   (1.0, 0.1, 0.0), (-3.0, 0.0, 0.0)])
def test_progress_ratio_and_making_progress(ego_m, ratio, making) -> None:
    sc = straight_road_scenario(num_steps=101, ego_speed=2.0)  # expert: 20 m
    r = make_rollout(sc, ego_history(np.linspace(0.0, ego_m, 100)))
    ctx = ctx_of(r)
    assert ego_progress_along_expert_route(ctx).score == pytest.approx(ratio)
    assert ego_is_making_progress(ctx).score == making


def test_empty_expert_route_gives_full_progress() -> None:
    # The only lane lies 500 m to the side: the expert is never on a lane.
    off = [0.0, 500.0]
    far = MapData(lanes=tuple(
        replace(l, centerline=l.centerline + off, left_boundary=l.left_boundary + off,
                right_boundary=l.right_boundary + off) for l in straight_road_map(1).lanes))
    sc = replace(straight_road_scenario(num_steps=51), map=far)
    r = make_rollout(sc, ego_history(np.zeros(50), v=0.0))
    res = ego_progress_along_expert_route(ctx_of(r))
    assert res.score == 1.0 and res.stats["expert_progress_m"] == 0.0
    assert ego_is_making_progress(ctx_of(r)).score == 1.0


# ----------------------------------------------------------------------------- drivable area
@pytest.mark.parametrize("off_m, score", [(0.2, 1.0), (0.4, 0.0)])
def test_corner_off_road_within_tolerance(off_m: float, score: float) -> None:
    # The road's right edge is y = -1.75; the ego's right corners sit off_m beyond it.
    y = -1.75 - off_m + 2.297 / 2
    r = road_rollout(np.arange(40) * 1.0, y=y, v=10.0)
    assert drivable_area_compliance(ctx_of(r)).score == score


# ----------------------------------------------------------------------------- combination
def test_worked_example_combination() -> None:
    scores = {"no_ego_at_fault_collisions": 1.0, "drivable_area_compliance": 1.0,
              "ego_is_making_progress": 1.0, "driving_direction_compliance": 0.5,
              "ego_progress_along_expert_route": 0.8, "time_to_collision_within_bound": 1.0,
              "speed_limit_compliance": 0.9, "ego_is_comfortable": 0.0}
    assert combine(scores) == pytest.approx(0.39375)


def test_none_metric_leaves_the_combination() -> None:
    scores = {n: 1.0 for n in METRIC_NAMES} | {"ego_is_comfortable": None,
                                               "speed_limit_compliance": 0.5}
    assert combine(scores) == pytest.approx((5 + 5 + 4 * 0.5) / 14)


def test_aggregation_is_the_plain_mean_and_per_type_means() -> None:
    rows = [("a", 1.0), ("a", 0.0), ("a", 0.5), ("b", 0.2)]
    assert mean_score(s for _, s in rows) == pytest.approx(0.425)
    assert mean_by_type(rows) == pytest.approx({"a": 0.5, "b": 0.2})
    assert to_percent(0.425) == pytest.approx(42.5)


def test_log_replay_on_a_clear_road_scores_full() -> None:
    # The ego has N - 1 samples, so it makes 149 of the expert's 150 m (nuPlan).
    s = score_rollout(log_rollout(straight_road_scenario()))
    assert s.metrics["ego_progress_along_expert_route"] == pytest.approx(149 / 150)
    assert s.score == pytest.approx((5 * 149 / 150 + 5 + 4 + 2) / 16)
    assert set(s.metrics) == set(METRIC_NAMES)
