"""Scenes for the planner tests: a straight road that runs through a signalised connector, and
closed-loop helpers (the ego's front gap to an agent, a planner wrapper that applies a cap)."""

from __future__ import annotations

import math

import numpy as np

from dualad_cli.planners.base import Planner
from dualad_cli.scenario.model import LightStatus, MapData, Scenario, Source, TrafficLights
from dualad_cli.sim.state import Observation, Rollout, Trajectory
from tests.factories import (
    DT,
    AgentSpec,
    constant_speed_ego,
    lane_from_centerline,
    tracks_from_specs,
)

#: The connector's entry (m, along +x): the stop position for a red light.
CONNECTOR_START = 50.0
CONNECTOR_END = 70.0


def connector_road_scenario(light: LightStatus | None = LightStatus.RED, *, num_steps: int = 151,
                            ego_speed: float = 10.0, agents: list[AgentSpec] | None = None,
                            road_end: float = 400.0, speed_limit: float = 15.0) -> Scenario:
    """A straight road along +x: lane ``in`` (-50 .. 50), connector ``c`` (50 .. 70) with a
    traffic light of status ``light`` at every step (None: no light), lane ``out`` (70 ..
    ``road_end``). The route runs through all three; the ego's log drives at ``ego_speed``."""

    def line(x0: float, x1: float) -> np.ndarray:
        xs = np.arange(x0, x1 + 1e-9, 1.0)
        return np.stack([xs, np.zeros_like(xs)], -1)

    lanes = (
        lane_from_centerline("in", line(-50.0, CONNECTOR_START), "rb_in", speed_limit=speed_limit,
                             successors=("c",)),
        lane_from_centerline("c", line(CONNECTOR_START, CONNECTOR_END), "rb_c",
                             speed_limit=speed_limit, is_connector=True, successors=("out",),
                             predecessors=("in",)),
        lane_from_centerline("out", line(CONNECTOR_END, road_end), "rb_out",
                             speed_limit=speed_limit, predecessors=("c",)),
    )
    area = np.array([[-50.0, -1.75], [road_end, -1.75], [road_end, 1.75], [-50.0, 1.75]])
    if light is None:
        lights = TrafficLights.none(num_steps)
    else:
        lights = TrafficLights(("c",), np.full((num_steps, 1), int(light), np.int8))
    return Scenario(
        id="connector-road",
        scenario_type="stationary_at_traffic_light_without_lead",
        timestamps=np.arange(num_steps) * DT,
        ego=constant_speed_ego(num_steps, ego_speed),
        agents=tracks_from_specs(agents or [], num_steps),
        map=MapData(lanes=lanes, drivable_areas=(area,)),
        route_roadblock_ids=("rb_in", "rb_c", "rb_out"),
        traffic_lights=lights,
        source=Source(dataset="test-factory", license="CC0-1.0"),
    )


def front_gap(rollout: Rollout, agent: int = 0) -> np.ndarray:
    """Bumper-to-bumper gap (m) along +x from the ego's front to agent ``agent``'s rear, (S,)."""
    p = rollout.params
    front = rollout.ego.x + p.front_length * np.cos(rollout.ego.heading)
    rear = rollout.agents.x[:, agent] - rollout.agents.length[agent] / 2.0
    return rear - front


def ego_speed(rollout: Rollout) -> np.ndarray:
    return np.hypot(rollout.ego.vx, rollout.ego.vy)


class Capped:
    """A planner with a fixed speed cap, as the DualAD upper layer applies one."""

    def __init__(self, planner: Planner, cap: float):
        self.planner, self.cap, self.name = planner, cap, planner.name

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        return self.planner.plan(obs, min(self.cap, speed_cap))

    def reference_path(self) -> np.ndarray | None:
        return self.planner.reference_path()
