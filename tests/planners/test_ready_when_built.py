"""Frenetix, Lattice-IDM, IDM and PDM-Closed are ready when their factory returns (DESIGN: "Planners are
ready when their factory returns"): route, path and projector exist before the first ``plan``,
and the first ``plan`` does no routing of its own."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.planners import frenetix, idm, lattice_idm, pdm_closed
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import initial_ego_state
from dualad_cli.sim.state import AgentsView, Observation
from tests.planners.scenes import connector_road_scenario


def _first_observation(scene) -> Observation:
    return Observation(step=0, t=float(scene.timestamps[0]), ego=initial_ego_state(scene),
                       agents=AgentsView.from_tracks(scene.agents, 0), history=(),
                       red_connectors=scene.traffic_lights.red_connectors(0))


def _forbid(monkeypatch, module, *names):
    def fail(*_a, **_k):
        raise AssertionError("routing during plan(): the planner was not ready when built")

    for name in names:
        monkeypatch.setattr(module, name, fail)


@pytest.mark.parametrize("name, module, routing", [
    ("idm", idm, ("starting_lane", "search_route", "chain_path", "connector_intervals")),
    ("frenetix", frenetix, ("plan_route", "RoadCheck", "connector_intervals")),
    ("pdm-closed", pdm_closed, ("starting_lane", "dijkstra_chain", "chain_path", "baseline_path",
                                "connector_intervals")),
])
def test_route_planners_route_in_the_factory(name, module, routing, monkeypatch):
    scene = connector_road_scenario(None)
    planner = build_planner(name, PlannerContext(scene, MapIndex(scene.map)))
    path = planner.reference_path()
    assert path is not None and path.shape[1] == 3 and len(path) >= 2
    if name != "pdm-closed":  # PDM-Closed keeps its lane chain as paths, not as a route object
        assert planner.route.lane_ids[0] == "in"
    _forbid(monkeypatch, module, *routing)
    traj = planner.plan(_first_observation(scene))
    assert np.all(np.isfinite(traj.x)) and np.array_equal(planner.reference_path(), path)


def test_lattice_idm_has_its_start_chains_when_built(monkeypatch):
    scene = connector_road_scenario(None)
    planner = build_planner("lattice-idm", PlannerContext(scene, MapIndex(scene.map)))
    assert planner._chains, "no lane chain built in the factory"
    built = {k: list(v) for k, v in planner._chains.items()}
    _forbid(monkeypatch, lattice_idm, "resample_polyline")
    planner.plan(_first_observation(scene))
    assert {k: list(v) for k, v in planner._chains.items()} == built
