"""Simulation state passed between the engine, the planners and the metrics.

``EgoState`` mirrors nuPlan's EgoState: rear-axle pose, rear-axle velocity and acceleration in the
vehicle frame, steering, yaw rate and yaw acceleration. ``Observation`` is what a planner sees at
one step (nuPlan's PlannerInput). ``Trajectory`` is what it returns. ``Rollout`` is the recorded
closed-loop history that the metrics score.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from dualad_cli.scenario.model import Scenario, Tracks, VehicleParams


class Mode(str, Enum):
    """Closed-loop challenge: agents replay the log (NR-CLS) or are driven by IDM (R-CLS)."""

    NON_REACTIVE = "nr"
    REACTIVE = "r"


@dataclass(frozen=True, slots=True)
class EgoState:
    """Ego at one instant. Pose is the rear axle; (vx, vy), (ax, ay) in the vehicle frame."""

    t: float
    x: float
    y: float
    heading: float
    vx: float = 0.0
    vy: float = 0.0
    ax: float = 0.0
    ay: float = 0.0
    steering: float = 0.0  # tire steering angle (rad)
    steering_rate: float = 0.0  # rad/s
    yaw_rate: float = 0.0  # rad/s
    yaw_accel: float = 0.0  # rad/s^2

    @property
    def speed(self) -> float:
        """|rear-axle velocity| (m/s)."""
        return float(np.hypot(self.vx, self.vy))

    def center(self, params: VehicleParams) -> tuple[float, float]:
        d = params.rear_axle_to_center
        return (self.x + d * np.cos(self.heading), self.y + d * np.sin(self.heading))

    def center_velocity(self, params: VehicleParams) -> tuple[float, float]:
        """Velocity of the box centre in the vehicle frame: rear velocity + omega x offset."""
        return (self.vx, self.vy + self.yaw_rate * params.rear_axle_to_center)


@dataclass(frozen=True, slots=True)
class AgentsView:
    """The agents visible at one step (valid ones only). Shapes (M,).

    ``index`` maps each row back to the column of ``Scenario.agents`` (stable agent identity).
    """

    index: np.ndarray  # (M,) int
    ids: tuple[str, ...]
    kind: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    length: np.ndarray
    width: np.ndarray

    @staticmethod
    def from_tracks(tracks: Tracks, step: int) -> "AgentsView":
        idx = np.flatnonzero(tracks.valid[step])
        return AgentsView(
            index=idx,
            ids=tuple(tracks.ids[i] for i in idx),
            kind=tracks.kind[idx],
            x=tracks.x[step, idx],
            y=tracks.y[step, idx],
            heading=tracks.heading[step, idx],
            vx=tracks.vx[step, idx],
            vy=tracks.vy[step, idx],
            length=tracks.length[idx],
            width=tracks.width[idx],
        )

    def __len__(self) -> int:
        return int(self.index.shape[0])


@dataclass(frozen=True, slots=True)
class Observation:
    """What a planner receives at one 0.1 s step.

    ``history`` holds up to 21 earlier ego states (2 s buffer, oldest first) followed by nothing:
    the current state is ``ego``. ``red_connectors`` lists lane connectors whose light is RED now.
    """

    step: int
    t: float
    ego: EgoState
    agents: AgentsView
    history: tuple[EgoState, ...]
    red_connectors: tuple[str, ...]
    #: Traffic light status of every controlled connector now: (connector id, LightStatus).
    traffic_lights: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A planned trajectory. Shapes (K,), K >= 2: absolute time (s), rear-axle pose, speed (m/s).

    The LQR tracker reads only poses (as nuPlan's does); ``v`` is for perfect tracking and logs.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    v: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def at(self, t: float) -> tuple[float, float, float, float]:
        """Pose and speed linearly interpolated at time t (clamped); heading via unwrap."""
        hd = np.unwrap(self.heading)
        return (
            float(np.interp(t, self.t, self.x)),
            float(np.interp(t, self.t, self.y)),
            float(np.interp(t, self.t, hd)),
            float(np.interp(t, self.t, self.v)),
        )


@dataclass(frozen=True, slots=True)
class EgoHistory:
    """Simulated ego over S samples, struct of arrays, shapes (S,); same fields as EgoState."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    steering: np.ndarray
    yaw_rate: np.ndarray
    yaw_accel: np.ndarray

    @staticmethod
    def from_states(states: list[EgoState]) -> "EgoHistory":
        def col(name: str) -> np.ndarray:
            return np.array([getattr(s, name) for s in states], dtype=float)

        return EgoHistory(*(col(n) for n in
                            ("t", "x", "y", "heading", "vx", "vy", "ax", "ay", "steering",
                             "yaw_rate", "yaw_accel")))

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, slots=True)
class Rollout:
    """A recorded closed-loop simulation: S = N-1 samples for a log of N steps (nuPlan).

    ``agents`` covers the same S steps with the scenario's agent columns: in reactive mode the
    IDM-driven vehicles carry their simulated states, bicycles and deleted agents are invalid.
    ``planner_info`` holds per-step diagnostics from the planner (e.g. the language-model cap).
    """

    scenario: Scenario
    planner: str
    mode: Mode
    ego: EgoHistory
    agents: Tracks
    red_connectors: tuple[tuple[str, ...], ...]  # per sample
    planner_info: dict[str, np.ndarray]

    @property
    def params(self) -> VehicleParams:
        return self.scenario.ego.params
