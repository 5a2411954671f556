"""The closed-loop rollout: nuPlan's simulation loop (spec C.1) over one scenario.

``rollout(scenario, planner, mode=...)`` steps on the log's own timestamps. For a log of N steps
the planner is called at iterations 0 .. N-2 and the ego is propagated while i + 1 < N - 1, so the
rollout holds S = N - 1 samples, exactly as nuPlan's history (the last log step is never
simulated). The integration step is t[i+1] - t[i], jitter included.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Scenario
from dualad_cli.sim.agents import AgentModel, IDMAgentsConfig, LogReplayAgents, ReactiveAgents
from dualad_cli.sim.controller import Controller, build_controller
from dualad_cli.sim.state import EgoHistory, EgoState, Mode, Observation, Rollout

if TYPE_CHECKING:  # the planners package imports every planner; keep the engine independent
    from dualad_cli.planners.base import Planner

#: Earlier ego states handed to the planner (nuPlan: a 2 s buffer of 22 samples incl. the current).
HISTORY_LENGTH = 21


def initial_ego_state(scenario: Scenario) -> EgoState:
    """The log's ego at step 0: rear-axle pose, vx, vy, ax, ay; steering and yaw terms 0."""
    e = scenario.ego
    return EgoState(t=float(scenario.timestamps[0]), x=float(e.x[0]), y=float(e.y[0]),
                    heading=float(e.heading[0]), vx=float(e.vx[0]), vy=float(e.vy[0]),
                    ax=float(e.ax[0]), ay=float(e.ay[0]))


def build_agents(scenario: Scenario, mode: Mode, num_samples: int,
                 map_index: MapIndex | None = None,
                 cfg: IDMAgentsConfig | None = None) -> AgentModel:
    """Log replay for NR-CLS; nuPlan's IDM agents for R-CLS (builds a MapIndex if none given)."""
    if Mode(mode) is Mode.REACTIVE:
        return ReactiveAgents(scenario, map_index or MapIndex(scenario.map), num_samples, cfg)
    return LogReplayAgents(scenario, num_samples)


def rollout(scenario: Scenario, planner: Planner, *, mode: Mode,
            controller: str | Controller = "lqr", map_index: MapIndex | None = None,
            agents_cfg: IDMAgentsConfig | None = None) -> Rollout:
    """Simulate ``planner`` in closed loop on ``scenario`` and record S = N - 1 samples.

    Each iteration i: the planner gets an ``Observation`` (ego_i; the agents at i; the lights at
    i; up to 21 earlier ego states, oldest first). Our logs carry no ego states before step 0,
    so unlike nuPlan's pre-filled 2 s buffer the history starts empty and holds only what has
    been simulated. Then, while i + 1 < N - 1, the controller moves the ego to t[i+1] and the
    agents step to i + 1 reacting to ego_i (nuPlan updates the observation before the buffer).

    ``planner_info``: when the planner exposes ``last_info: dict[str, float]`` after ``plan()``,
    every key becomes an (S,) array, NaN at samples where the key was absent.
    """
    mode = Mode(mode)
    n = scenario.num_steps
    if n < 2:
        raise DualadError(f"scenario {scenario.id!r}: a rollout needs at least 2 log steps, got {n}")
    num_samples = n - 1
    ctrl = build_controller(controller, scenario.ego.params) if isinstance(controller, str) else controller
    agents = build_agents(scenario, mode, num_samples, map_index, agents_cfg)
    times = scenario.timestamps
    lights = scenario.traffic_lights
    light_ids = lights.lane_connector_ids
    status = lights.status

    ego = initial_ego_state(scenario)
    states: list[EgoState] = []
    history: deque[EgoState] = deque(maxlen=HISTORY_LENGTH)
    red_per_step: list[tuple[str, ...]] = []
    info: dict[str, np.ndarray] = {}
    for i in range(num_samples):
        red = lights.red_connectors(i) if light_ids else ()
        tl = tuple(zip(light_ids, (int(s) for s in status[i]))) if light_ids else ()
        obs = Observation(step=i, t=float(times[i]), ego=ego, agents=agents.view(i),
                          history=tuple(history), red_connectors=red, traffic_lights=tl)
        trajectory = planner.plan(obs)
        states.append(ego)
        red_per_step.append(red)
        step_info = getattr(planner, "last_info", None)
        if step_info:
            for key, value in step_info.items():
                col = info.get(key)
                if col is None:
                    col = info[key] = np.full(num_samples, np.nan)
                col[i] = float(value) if value is not None else math.nan
        if i + 1 < num_samples:
            t_next = float(times[i + 1])
            next_ego = ctrl.step(ego, trajectory, t_next)
            agents.advance(i, ego, t_next - float(times[i]))
            history.append(ego)
            ego = next_ego

    return Rollout(
        scenario=scenario,
        planner=getattr(planner, "name", type(planner).__name__),
        mode=mode,
        ego=EgoHistory.from_states(states),
        agents=agents.tracks(),
        red_connectors=tuple(red_per_step),
        planner_info=info,
    )
