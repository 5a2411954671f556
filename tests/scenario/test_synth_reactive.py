"""The reactive types keep their danger under nuPlan's reactive rule.

nuPlan's R-CLS re-simulates every vehicle present at t0 with IDM and replays pedestrians and
static objects, so a scripted vehicle event vanishes. Each type in ``REACTIVE_TYPES`` must
still bring the ego (here the IDM planner, which yields to nothing it cannot see in its lane)
into conflict in reactive mode: a failed TTC or an at-fault collision, closest to the type's
conflicting road user, and for vehicles with that road user driven by the reactive IDM agents.
Where the type is built to end in a collision (a failed TTC alone still scores 69, above the
Hard-55 threshold of 50), the draw shows an at-fault collision in reactive mode.
"""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind
from dualad_cli.scenario.synth import REACTIVE_TYPES, SCENARIO_TYPES, generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode

#: (type, which draw of the type, id prefix of the road user it conflicts with, whether the
#: draw ends in an at-fault collision in reactive mode).
CASES = [
    ("unprotected_left_turn_oncoming_stream", 0, "oncoming", True),
    ("crossing_traffic_with_priority", 0, "cross", True),
    ("left_turn_from_minor_road", 0, "cross", True),
    ("merging_into_priority_stream", 5, "stream", False),
    ("pedestrian_behind_parked_truck", 3, "ped", True),
    ("pedestrian_group_crossing", 0, "ped", True),
    ("give_way_vehicle_at_junction", 1, "giveway", True),
    ("pedestrian_crossing_against_signal", 0, "ped", True),
]


def test_every_reactive_type_is_covered():
    assert {c[0] for c in CASES} == set(REACTIVE_TYPES)


def _index(scenario_type: str, draw: int) -> int:
    return SCENARIO_TYPES.index(scenario_type) + draw * len(SCENARIO_TYPES)


@pytest.mark.parametrize("scenario_type, draw, prefix, collides", CASES)
def test_the_danger_happens_with_the_reactive_agents(scenario_type, draw, prefix, collides):
    sc = generate_scenario(scenario_type, 0, _index(scenario_type, draw))
    mi = MapIndex(sc.map)
    ro = rollout(sc, build_planner("idm", PlannerContext(sc, mi)), mode=Mode.REACTIVE, map_index=mi)
    result = score_rollout(ro, mi)
    assert result.metrics["time_to_collision_within_bound"] == 0.0, result.metrics
    if collides:
        assert result.metrics["no_ego_at_fault_collisions"] == 0.0, result.metrics
        assert 100 * result.score < 50.0

    # The road user the ego comes closest to is the type's conflicting one ...
    centre = np.stack([ro.ego.x, ro.ego.y], 1) + sc.ego.params.rear_axle_to_center * np.stack(
        [np.cos(ro.ego.heading), np.sin(ro.ego.heading)], 1)
    d = np.hypot(ro.agents.x - centre[:, :1], ro.agents.y - centre[:, 1:2])
    d[~ro.agents.valid] = np.inf
    step, col = np.unravel_index(np.argmin(d), d.shape)
    assert sc.agents.ids[col].startswith(prefix), sc.agents.ids[col]
    assert d[step, col] < 8.0  # centres: bumper to bumper within about 3 m
    # ... and a vehicle is driven by the reactive agents there, not replayed from the log.
    if sc.agents.kind[col] == AgentKind.VEHICLE:
        moved = np.hypot(ro.agents.x[:, col] - sc.agents.x[:-1, col], ro.agents.y[:, col] - sc.agents.y[:-1, col])
        assert moved[ro.agents.valid[:, col]].max() > 0.05


def test_the_reactive_types_are_safe_for_the_expert_in_the_log():
    for scenario_type, draw, _, _ in CASES:
        sc = generate_scenario(scenario_type, 0, _index(scenario_type, draw))
        mi = MapIndex(sc.map)
        ro = rollout(sc, build_planner("log-replay", PlannerContext(sc, mi)), mode=Mode.NON_REACTIVE,
                     controller="perfect", map_index=mi)
        assert score_rollout(ro, mi).metrics["no_ego_at_fault_collisions"] == 1.0, scenario_type


def test_the_give_way_vehicle_waits_in_the_log_and_drives_on_when_reactive():
    """The danger of give_way_vehicle_at_junction comes from nuPlan's reactive rule itself: the
    logged vehicle stops at its line (the IDM planner drives through safely in NR-CLS), the
    re-simulated one has no give-way rule and enters the box while the ego is there."""
    sc = generate_scenario("give_way_vehicle_at_junction", 0, _index("give_way_vehicle_at_junction", 1))
    mi = MapIndex(sc.map)
    j = sc.agents.ids.index("giveway")
    assert sc.agents.speed()[:, j].min() < 0.5  # it stands in the log
    scores = {}
    for mode in (Mode.NON_REACTIVE, Mode.REACTIVE):
        ro = rollout(sc, build_planner("idm", PlannerContext(sc, mi)), mode=mode, map_index=mi)
        scores[mode] = score_rollout(ro, mi).metrics["no_ego_at_fault_collisions"]
        if mode is Mode.REACTIVE:
            assert np.hypot(ro.agents.vx[:, j], ro.agents.vy[:, j])[ro.agents.valid[:, j]].min() > 2.0
    assert scores == {Mode.NON_REACTIVE: 1.0, Mode.REACTIVE: 0.0}
