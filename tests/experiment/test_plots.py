"""Scene pictures: written as PNG, deterministic, with the simulated ego when given."""

from __future__ import annotations

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.experiment.plots import plot_scenario
from dualad_cli.scenario.model import AgentKind
from tests.factories import AgentSpec, straight_road_scenario

PNG = b"\x89PNG\r\n\x1a\n"


def _scene():
    return straight_road_scenario([AgentSpec("lead", 30.0, speed=5.0),
                                   AgentSpec("ped", 60.0, 5.0, kind=AgentKind.PEDESTRIAN,
                                             length=0.7, width=0.7)], num_steps=51)


def test_the_same_scene_gives_the_same_png_bytes(tmp_path):
    a = plot_scenario(_scene(), tmp_path / "a.png")
    b = plot_scenario(_scene(), tmp_path / "b.png")
    assert a.read_bytes()[:8] == PNG
    assert a.read_bytes() == b.read_bytes()


def test_a_rollout_adds_the_simulated_ego_path(tmp_path):
    from dualad_cli.planners.base import PlannerContext, build_planner
    from dualad_cli.scenario.map_index import MapIndex
    from dualad_cli.sim.engine import rollout
    from dualad_cli.sim.state import Mode

    sc = _scene()
    index = MapIndex(sc.map)
    ro = rollout(sc, build_planner("idm", PlannerContext(sc, index)), mode=Mode.NON_REACTIVE,
                 controller="perfect", map_index=index)
    plain = plot_scenario(sc, tmp_path / "plain.png", map_index=index)
    with_sim = plot_scenario(sc, tmp_path / "sim.png", rollout=ro, map_index=index)
    assert with_sim.read_bytes()[:8] == PNG
    assert with_sim.read_bytes() != plain.read_bytes()


def test_a_step_outside_the_log_is_a_clean_error(tmp_path):
    with pytest.raises(DualadError, match="plot step 99 outside the log"):
        plot_scenario(_scene(), tmp_path / "x.png", step=99)
