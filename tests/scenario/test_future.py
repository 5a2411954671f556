"""The logged future (format v2): written, read, migrated from v1, cut by one rule."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from dualad_cli.scenario.future import split_future
from dualad_cli.scenario.importers.common import truncate
from dualad_cli.scenario.io import (
    ScenarioFormatError,
    load_scenario,
    save_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from dualad_cli.scenario.synth import SUITE_CFG, generate_scenario
from tests.factories import AgentSpec, straight_road_scenario


def _long_scene(num_steps: int = 231):
    agents = [AgentSpec("lead", 40.0, speed=8.0), AgentSpec("late", 90.0, valid_steps=(160, 231)),
              AgentSpec("gone", 20.0, 0.0, speed=0.0, valid_steps=(0, 120))]
    return straight_road_scenario(agents, num_steps=num_steps)


def test_the_cut_keeps_the_window_and_the_rest_as_future():
    full = _long_scene()
    sc = split_future(full, 151, 8.0)
    assert sc.num_steps == 151 and sc.future.num_steps == 80
    assert np.array_equal(sc.future.timestamps, full.timestamps[151:])
    assert np.array_equal(sc.future.ego.x, full.ego.x[151:])
    # Agents seen only after the cut are dropped; the others keep their columns.
    assert sc.agents.ids == sc.future.agents.ids == ("lead", "gone")
    assert np.array_equal(sc.future.agents.x[:, 0], full.agents.x[151:, 0])
    assert not sc.future.agents.valid[:, 1].any()


def test_max_seconds_keeps_eight_seconds_of_what_it_cuts_as_future():
    sc = truncate(_long_scene(), 10.0)
    assert sc.num_steps == 101
    assert sc.future.timestamps[0] == pytest.approx(10.1)
    assert sc.future.timestamps[-1] == pytest.approx(18.0)
    assert truncate(_long_scene(), 10.0, None).future.num_steps == 130


def test_a_future_survives_a_round_trip(tmp_path):
    sc = split_future(_long_scene(), 151, None)
    back = load_scenario(save_scenario(sc, tmp_path / "s.json"))
    assert back.future.num_steps == 80
    assert np.allclose(back.future.ego.x, sc.future.ego.x, atol=5e-4)
    assert np.array_equal(back.future.agents.valid, sc.future.agents.valid)
    assert np.allclose(back.future.agents.x, sc.future.agents.x, atol=5e-4)
    assert back.future.ego.params == sc.ego.params


def test_the_generator_writes_eight_seconds_of_future_that_continue_the_log():
    sc = generate_scenario("following_lane_with_lead", 0, 0)
    assert sc.num_steps == SUITE_CFG.num_steps and sc.future.num_steps == SUITE_CFG.future_steps
    # The future continues the ego's drive without a jump (one 0.1 s step at most ~3 m).
    step = np.hypot(sc.future.ego.x[0] - sc.ego.x[-1], sc.future.ego.y[0] - sc.ego.y[-1])
    assert step == pytest.approx(0.1 * sc.ego.vx[-1], abs=0.05)


def test_a_version_1_file_still_loads_without_a_future(tmp_path):
    doc = scenario_to_dict(straight_road_scenario(num_steps=20))
    doc["format_version"] = 1
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(doc))
    assert load_scenario(path).future is None


def test_a_version_1_file_with_a_future_is_rejected():
    doc = scenario_to_dict(split_future(_long_scene(), 151, None))
    doc["format_version"] = 1
    with pytest.raises(ScenarioFormatError, match="future: unknown key"):
        scenario_from_dict(doc)


@pytest.mark.parametrize("edit, where, message", [
    (lambda d: d["future"]["agents"][0].__setitem__("id", "ghost"), "future.agents[0].id",
     "not in the agents list"),
    (lambda d: d["future"]["timestamps"].__setitem__(0, 14.0), "future.timestamps[0]",
     "must be later than the last timestamp"),
    (lambda d: d["future"]["ego"]["x"].pop(), "future.ego.x", "has 79 values, expected 80"),
    (lambda d: d["future"].pop("ego"), "future.ego", "missing required key"),
])
def test_a_broken_future_is_reported_at_its_place(edit, where, message):
    doc = scenario_to_dict(split_future(_long_scene(), 151, None))
    edit(doc)
    with pytest.raises(ScenarioFormatError) as err:
        scenario_from_dict(doc, file="s.json")
    assert any(p.json_path == where and message in p.message for p in err.value.problems), err.value


def test_a_scenario_without_future_writes_no_future_key():
    doc = scenario_to_dict(dataclasses.replace(split_future(_long_scene(), 151, None), future=None))
    assert "future" not in doc
