"""Scenes for the simulator tests: a signalised junction and small planners.

The junction is one straight road along +x cut by a lane connector with a traffic light:
``in`` (x -50..50), connector ``cx`` (x 50..70, light), ``out`` (x 70..400).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from dualad_cli.scenario.model import LightStatus, MapData, Scenario, TrafficLights
from dualad_cli.sim.state import Observation, Trajectory
from tests.factories import AgentSpec, straight_lane, straight_road_scenario

DT = 0.1


def junction_map() -> MapData:
    lane_in = replace(straight_lane("in", 0.0, 100.0, x0=-50.0, roadblock="rb_in"), successors=("cx",))
    conn = replace(straight_lane("cx", 0.0, 20.0, x0=50.0, roadblock="rb_cx", speed_limit=None),
                   is_connector=True, successors=("out",), predecessors=("in",))
    lane_out = replace(straight_lane("out", 0.0, 330.0, x0=70.0, roadblock="rb_out"), predecessors=("cx",))
    return MapData(lanes=(lane_in, conn, lane_out))


def junction_scenario(agents: list[AgentSpec], light: np.ndarray, *, ego_x0: float = -45.0,
                      num_steps: int = 151) -> Scenario:
    """The junction with the ego parked at ``ego_x0`` and the light status (T,) of ``cx``."""
    base = straight_road_scenario(agents, num_steps=num_steps, ego_speed=0.0, num_lanes=1)
    ego = replace(base.ego, x=base.ego.x + ego_x0)
    lights = TrafficLights(("cx",), np.asarray(light, np.int8).reshape(-1, 1))
    return replace(base, ego=ego, map=junction_map(), traffic_lights=lights,
                   route_roadblock_ids=("rb_in", "rb_cx", "rb_out"))


def light_schedule(num_steps: int, green_from: int | None) -> np.ndarray:
    """RED until ``green_from`` (exclusive), then GREEN; None = red throughout."""
    s = np.full(num_steps, int(LightStatus.RED))
    if green_from is not None:
        s[green_from:] = int(LightStatus.GREEN)
    return s


class StandStill:
    """Plans to stay where the ego is (8 s, 0.5 s spacing, v = 0)."""

    name = "stand-still"

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        e = obs.ego
        t = obs.t + np.arange(17) * 0.5
        return Trajectory(t, np.full(17, e.x), np.full(17, e.y), np.full(17, e.heading), np.zeros(17))

    def reference_path(self):
        return None


class ConstantVelocity:
    """Drives straight ahead along the current heading at ``speed`` m/s (8 s, 0.5 s spacing)."""

    name = "constant-velocity"

    def __init__(self, speed: float = 10.0):
        self.speed = speed
        self.calls: list[Observation] = []

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        self.calls.append(obs)
        e = obs.ego
        dt = np.arange(17) * 0.5
        d = self.speed * dt
        return Trajectory(obs.t + dt, e.x + d * math.cos(e.heading), e.y + d * math.sin(e.heading),
                          np.full(17, e.heading), np.full(17, self.speed))

    def reference_path(self):
        return None


class LoggedEgo:
    """The logged ego from the current step on (the expert), padded at constant velocity."""

    name = "logged-ego"

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.last_info: dict[str, float] = {}

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        sc, i = self.scenario, obs.step
        e = sc.ego
        t = sc.timestamps[i:]
        x, y, h, v = e.x[i:], e.y[i:], np.unwrap(e.heading[i:]), e.vx[i:]
        pad = np.arange(1, 81) * DT
        self.last_info = {"step_seen": float(i), "ego_speed": float(obs.ego.vx)}
        return Trajectory(np.concatenate([t, t[-1] + pad]),
                          np.concatenate([x, x[-1] + v[-1] * pad * np.cos(h[-1])]),
                          np.concatenate([y, y[-1] + v[-1] * pad * np.sin(h[-1])]),
                          np.concatenate([h, np.full(pad.size, h[-1])]),
                          np.concatenate([v, np.full(pad.size, v[-1])]))

    def reference_path(self):
        return None
