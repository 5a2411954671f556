"""The built-in suite's scenario types and the assembly of one scenario from its random stream.

Scenario ``index`` of a suite with ``seed`` is drawn from ``SeedSequence([seed, index])``. A draw
whose expert finds no safe plan, or whose defining event does not happen, is redrawn from the same
stream (deterministically).
"""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.scenario import synth_corridor, synth_junction, synth_reactive
from dualad_cli.scenario.future import split_future
from dualad_cli.scenario.model import Scenario, Source, VehicleParams
from dualad_cli.scenario.synth_agents import AgentSet, build_tracks
from dualad_cli.scenario.synth_expert import collides, plan_expert
from dualad_cli.scenario.synth_scene import (
    DT, SUITE_CFG, SUITE_VERSION, T_ALL, T_N, TIME, Redraw, Scene,
)

CHALLENGE_TYPES = (
    "starting_left_turn", "starting_right_turn",
    "starting_straight_traffic_light_intersection_traversal", "stopping_with_lead",
    "high_lateral_acceleration", "high_magnitude_speed", "low_magnitude_speed",
    "traversing_pickup_dropoff", "waiting_for_pedestrian_to_cross", "behind_long_vehicle",
    "stationary_in_traffic", "near_multiple_vehicles", "changing_lane", "following_lane_with_lead",
)
CRITICAL_TYPES = (
    "pedestrian_behind_parked_vehicle", "jaywalker", "short_gap_cut_in",
    "lead_vehicle_hard_braking", "unprotected_left_turn_oncoming", "cyclist_merging",
    "red_light_runner", "blocked_lane",
)
#: Critical types whose danger survives nuPlan's reactive rule (every vehicle present at t0 is
#: re-simulated by IDM, pedestrians and static objects are replayed): the conflict comes from
#: right of way that IDM agents do not yield, or from replayed pedestrians behind replayed
#: obstacles, not from a scripted vehicle event (docs/scenarios.md).
REACTIVE_TYPES = (
    "unprotected_left_turn_oncoming_stream", "crossing_traffic_with_priority",
    "left_turn_from_minor_road", "merging_into_priority_stream", "pedestrian_behind_parked_truck",
    "pedestrian_group_crossing", "give_way_vehicle_at_junction", "pedestrian_crossing_against_signal",
)
SCENARIO_TYPES = CHALLENGE_TYPES + CRITICAL_TYPES + REACTIVE_TYPES


def _builder(name: str) -> Callable[[np.random.Generator], Scene]:
    for module in (synth_corridor, synth_junction, synth_reactive):
        fn = getattr(module, f"t_{name}", None)
        if fn is not None:
            return fn
    raise LookupError(f"no builder for scenario type {name!r}")


BUILDERS: dict[str, Callable[[np.random.Generator], Scene]] = {
    name: _builder(name) for name in SCENARIO_TYPES
}


# --------------------------------------------------------------------------------- assembly
def scenario_id(scenario_type: str, seed: int, index: int) -> str:
    return f"synth-{scenario_type}-{seed}-{index:05d}"


def _finish(sc: Scene, scenario_type: str, sid: str) -> Scenario | None:
    params = VehicleParams()
    front = AgentSet([p for p in sc.agents.vehicles if not p.follows_ego], sc.agents.walkers,
                     sc.agents.statics)
    tracks0 = build_tracks(front, T_ALL, DT)
    found = plan_expert(sc.paths, sc.s0, sc.v0, tracks0, sc.lines, DT, params)
    if found is None:
        return None
    idx, ego = found
    tracks = build_tracks(sc.agents, T_ALL, DT, ego=ego) if len(front.vehicles) != len(sc.agents.vehicles) else tracks0
    if tracks is not tracks0 and collides(ego, tracks):
        return None
    path = sc.paths[idx]
    # The mission goal lies 20 m beyond where the expert ends (future included), on its path.
    s_end = path.project(np.array([[ego.x[-1], ego.y[-1]]]), 2.0)[0][0]
    gx, gy, gh, _ = path.pose(np.array([min(path.length - 1.0, s_end + 20.0)]))
    scen = Scenario(
        id=sid, scenario_type=scenario_type, timestamps=np.round(TIME, 6), ego=ego, agents=tracks,
        map=sc.map, route_roadblock_ids=tuple(sc.route), traffic_lights=sc.lights,
        source=Source(dataset=SUITE_CFG.dataset, original_id=sid, license=SUITE_CFG.license,
                      notes=f"dualad built-in suite {SUITE_VERSION}"),
        tags=("synthetic", *sc.tags),
        mission_goal=(float(gx[0]), float(gy[0]), float(np.arctan2(np.sin(gh[0]), np.cos(gh[0])))),
    )
    scen = split_future(scen, T_N, None)
    if sc.check is not None and not sc.check(scen, idx):
        return None
    return scen


def generate_scenario(scenario_type: str, seed: int, index: int) -> Scenario:
    """Scenario ``index`` of the suite with ``seed``: the same inputs give the same scenario."""
    if scenario_type not in BUILDERS:
        raise DualadError(f"unknown scenario type {scenario_type!r}; known: {', '.join(SCENARIO_TYPES)}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    sid = scenario_id(scenario_type, seed, index)
    for _ in range(SUITE_CFG.max_attempts):
        try:
            sc = BUILDERS[scenario_type](rng)
        except Redraw:
            continue
        scen = _finish(sc, scenario_type, sid)
        if scen is not None:
            return scen
    raise DualadError(f"scenario type {scenario_type!r} (seed {seed}, index {index}): no valid draw "
                      f"in {SUITE_CFG.max_attempts} attempts")


def parse_types(types: Iterable[str] | str | None) -> tuple[str, ...]:
    """Scenario types from a list or a comma-separated string; None = all types."""
    if types is None:
        return SCENARIO_TYPES
    items = [t.strip() for t in (types.split(",") if isinstance(types, str) else types) if t.strip()]
    unknown = [t for t in items if t not in BUILDERS]
    if unknown or not items:
        raise DualadError(f"--types: unknown scenario type(s) {', '.join(unknown) or '(none given)'}; "
                          f"known: {', '.join(SCENARIO_TYPES)}")
    return tuple(dict.fromkeys(items))
