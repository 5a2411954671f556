"""The rule-based reference advisor: highest speed keeping gap and TTC to conflicting agents."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.reasoning.encoder import select_agents
from dualad_cli.reasoning.rules import RulesConfig, conflict_mask, safe_speed
from dualad_cli.scenario.model import AgentKind
from tests.reasoning.scenes import PARAMS, STRAIGHT_PATH, agent, observation

CFG = RulesConfig()


def sel(agents):
    return select_agents(observation(agents), STRAIGHT_PATH, PARAMS)


def expected(room: float, v_lead: float) -> float:
    """The two rules of the module docstring, written out for one lead."""
    b, tau = CFG.decel, CFG.headway
    v_gap = -b * tau + math.sqrt((b * tau) ** 2 + 2 * b * (room + v_lead ** 2 / (2 * b)))
    v_ttc = v_lead + room / CFG.ttc_min
    return min(v_gap, v_ttc, CFG.v_max)


def test_clear_road_allows_the_top_of_the_range():
    assert safe_speed(sel([])) == 15.0
    assert safe_speed(sel([agent("side", 10.0, 7.0, speed=8.0)])) == 15.0  # two lanes over
    assert safe_speed(sel([agent("behind", -8.0, 0.0, speed=12.0)])) == 15.0  # slowing won't help


def test_a_stopped_car_ahead_gives_the_gap_and_ttc_limited_speed():
    room = 15.0 - PARAMS.length / 2 - 4.5 / 2 - CFG.min_gap
    assert safe_speed(sel([agent("stopped", 15.0, 0.0)])) == pytest.approx(expected(room, 0.0))
    assert expected(room, 0.0) < 4.0


def test_a_slower_lead_allows_more_than_a_stopped_one_and_the_nearest_binds():
    room = 25.0 - PARAMS.length / 2 - 4.5 / 2 - CFG.min_gap
    moving = safe_speed(sel([agent("lead", 25.0, 0.0, speed=6.0)]))
    assert moving == pytest.approx(expected(room, 6.0))
    assert moving > safe_speed(sel([agent("lead", 25.0, 0.0)]))
    both = safe_speed(sel([agent("far", 40.0, 0.0), agent("near", 25.0, 0.0, speed=6.0)]))
    assert both == pytest.approx(min(moving, safe_speed(sel([agent("far", 40.0, 0.0)]))))


def test_crossing_agents_conflict_only_when_they_reach_the_corridor_in_time():
    walking_in = agent("ped", 12.0, -5.0, speed=1.5, heading=math.pi / 2,
                       kind=AgentKind.PEDESTRIAN, length=0.6, width=0.6)
    walking_away = agent("ped2", 12.0, -5.0, speed=1.5, heading=-math.pi / 2,
                         kind=AgentKind.PEDESTRIAN, length=0.6, width=0.6)
    slow_far = agent("ped3", 12.0, -20.0, speed=1.0, heading=math.pi / 2,
                     kind=AgentKind.PEDESTRIAN, length=0.6, width=0.6)
    np.testing.assert_array_equal(conflict_mask(sel([walking_in, walking_away, slow_far])),
                                  [True, False, False])
    assert safe_speed(sel([walking_in])) < 5.0


def test_an_oncoming_car_in_the_ego_lane_stops_the_ego():
    assert safe_speed(sel([agent("wrong_way", 30.0, 0.0, speed=10.0, heading=math.pi)])) == 0.0
