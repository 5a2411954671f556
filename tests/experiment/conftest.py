"""Fixtures for the runner tests: two small scenes on disk and planners registered for a test."""

from __future__ import annotations

import pytest

from dualad_cli.planners import base
from dualad_cli.scenario.io import save_scenario
from tests.factories import AgentSpec, straight_road_scenario

#: 6 s logs keep a job well under a second.
NUM_STEPS = 61


@pytest.fixture(scope="session")
def two_scenes(tmp_path_factory):
    """A folder with two valid scenes: a slower lead car ahead, and an empty road."""
    d = tmp_path_factory.mktemp("scenes")
    save_scenario(straight_road_scenario([AgentSpec("lead", 25.0, speed=6.0)], num_steps=NUM_STEPS,
                                         scenario_id="lead", scenario_type="following_lane_with_lead"),
                  d / "lead.json")
    save_scenario(straight_road_scenario(num_steps=NUM_STEPS, scenario_id="empty",
                                         scenario_type="on_straight_road"), d / "empty.json")
    return d


@pytest.fixture
def register_planner():
    """Register a planner factory for one test only; the registry is restored afterwards so
    contract tests over every registered planner never see it."""
    added: list[str] = []

    def add(name, factory):
        base.register(name)(factory)
        added.append(name)

    yield add
    for name in added:
        base._REGISTRY.pop(name, None)
