"""Hand-built observations for the upper layer's tests: the ego centre at the origin, heading +x."""

from __future__ import annotations

import math

import numpy as np

from dualad_cli.scenario.model import AgentKind, VehicleParams
from dualad_cli.sim.state import AgentsView, EgoState, Observation, Trajectory

PARAMS = VehicleParams()
#: A straight reference path along +x through the ego, (P, 3) x, y, heading.
STRAIGHT_PATH = np.stack([np.arange(-50.0, 300.0, 0.5), np.zeros(700), np.zeros(700)], -1)


def agent(id: str, s: float, d: float, *, speed: float = 0.0, heading: float = 0.0,
          kind: AgentKind = AgentKind.VEHICLE, length: float = 4.5, width: float = 2.0) -> dict:
    """An agent with its centre at (s, d) in the ego-centred frame, moving along ``heading``."""
    return dict(id=id, x=s, y=d, speed=speed, heading=heading, kind=int(kind), length=length,
                width=width)


def observation(agents: list[dict], *, ego_speed: float = 10.0, step: int = 0) -> Observation:
    """The ego's centre at (0, 0) heading 0 (its rear axle 1.461 m behind), driving ego_speed."""
    n = len(agents)
    col = lambda k, dt=float: np.array([a[k] for a in agents], dtype=dt)  # noqa: E731
    h = col("heading")
    v = col("speed")
    view = AgentsView(
        index=np.arange(n), ids=tuple(a["id"] for a in agents), kind=col("kind", np.int8),
        x=col("x"), y=col("y"), heading=h, vx=v * np.cos(h), vy=v * np.sin(h),
        length=col("length"), width=col("width"))
    ego = EgoState(t=0.1 * step, x=-PARAMS.rear_axle_to_center, y=0.0, heading=0.0, vx=ego_speed)
    return Observation(step, 0.1 * step, ego, view, (), ())


class RecordingPlanner:
    """Stands in for a bottom-layer planner: records the cap it is given at every step and
    returns a constant-speed straight plan capped by it."""

    name = "recorder"

    def __init__(self, path: np.ndarray | None = STRAIGHT_PATH, speed: float = 12.0):
        self.path = path
        self.speed = speed
        self.caps: list[float] = []
        self.last_info = {"lead_gap": 5.0}

    def reference_path(self):
        return self.path

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        self.caps.append(speed_cap)
        v = max(0.0, min(self.speed, speed_cap))
        t = obs.t + np.arange(17) * 0.5
        return Trajectory(t, obs.ego.x + v * (t - obs.t), np.zeros(17), np.zeros(17),
                          np.full(17, v))


def drive(planner, steps: int, agents: list[dict] | None = None) -> None:
    """Call ``planner.plan`` for ``steps`` steps on the same scene."""
    for k in range(steps):
        planner.plan(observation(agents or [], step=k))
