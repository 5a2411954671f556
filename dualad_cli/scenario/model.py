"""The scenario model: frozen dataclasses holding numpy arrays (struct of arrays).

Units are SI throughout: metres, seconds, m/s, m/s^2, radians. Time stamps are seconds since the
start of the log (float64). Positions are in one planar map frame per scenario.

Shapes use T for the number of log steps, N for the number of agents, P for polyline points.
Arrays are never mutated after construction; ``io.load_scenario`` validates them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class AgentKind(IntEnum):
    """Agent classes, named as nuPlan's TrackedObjectType where one exists."""

    VEHICLE = 0
    PEDESTRIAN = 1
    BICYCLE = 2
    TRAFFIC_CONE = 3
    BARRIER = 4
    CZONE_SIGN = 5
    GENERIC_OBJECT = 6

    @property
    def label(self) -> str:
        """Lower-case name as written in the JSON log (``vehicle``, ``traffic_cone`` ...)."""
        return self.name.lower()

    @classmethod
    def from_label(cls, label: str) -> "AgentKind":
        return cls[label.upper()]


#: nuPlan's metric groups (collision_utils.py): VRU, vehicles, static objects.
VRU_KINDS = frozenset({AgentKind.PEDESTRIAN, AgentKind.BICYCLE})
VEHICLE_KINDS = frozenset({AgentKind.VEHICLE})
STATIC_KINDS = frozenset(
    {AgentKind.TRAFFIC_CONE, AgentKind.BARRIER, AgentKind.CZONE_SIGN, AgentKind.GENERIC_OBJECT}
)
#: Agents (moving road users); everything else is a static object and is always "stopped".
AGENT_KINDS = frozenset({AgentKind.VEHICLE, AgentKind.PEDESTRIAN, AgentKind.BICYCLE})


class LightStatus(IntEnum):
    """Traffic-light status of a lane connector, as nuPlan's TrafficLightStatusType."""

    GREEN = 0
    YELLOW = 1
    RED = 2
    UNKNOWN = 3


_RED = int(LightStatus.RED)


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Ego vehicle geometry. Defaults: nuPlan's Chrysler Pacifica (nuplan_vehicle_parameters.yaml)."""

    width: float = 2.297
    front_length: float = 4.049  # rear axle -> front bumper
    rear_length: float = 1.127  # rear axle -> rear bumper
    rear_axle_to_center: float = 1.461
    wheelbase: float = 3.089
    height: float = 1.777

    @property
    def length(self) -> float:
        return self.front_length + self.rear_length


@dataclass(frozen=True, slots=True)
class EgoTrack:
    """The ego's logged track. Shapes (T,).

    Pose is the rear axle (x, y in m, heading in rad). Velocity and acceleration are of the rear
    axle in the vehicle frame (x forward, y left), as nuPlan stores them.
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    params: VehicleParams = field(default_factory=VehicleParams)

    @property
    def center_xy(self) -> np.ndarray:
        """Geometric centre of the ego box, shape (T, 2)."""
        d = self.params.rear_axle_to_center
        return np.stack([self.x + d * np.cos(self.heading), self.y + d * np.sin(self.heading)], -1)


@dataclass(frozen=True, slots=True)
class Tracks:
    """All agents of a scenario, struct of arrays. Shapes (T, N); SI units; heading in rad.

    Pose is the box centre; (vx, vy) is the velocity in the map frame. Where ``valid`` is False
    the other arrays hold 0 and must not be read.
    """

    ids: tuple[str, ...]
    kind: np.ndarray  # (N,) int8 AgentKind
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    length: np.ndarray  # (N,)
    width: np.ndarray  # (N,)
    valid: np.ndarray  # (T, N) bool

    @property
    def num_agents(self) -> int:
        return len(self.ids)

    @property
    def num_steps(self) -> int:
        return int(self.valid.shape[0])

    def speed(self) -> np.ndarray:
        """|v|, shape (T, N)."""
        return np.hypot(self.vx, self.vy)

    def sliced(self, steps: slice) -> "Tracks":
        """The same agents over a range of time steps."""
        return Tracks(
            ids=self.ids,
            kind=self.kind,
            x=self.x[steps],
            y=self.y[steps],
            heading=self.heading[steps],
            vx=self.vx[steps],
            vy=self.vy[steps],
            length=self.length,
            width=self.width,
            valid=self.valid[steps],
        )

    @staticmethod
    def empty(num_steps: int) -> "Tracks":
        z = np.zeros((num_steps, 0))
        return Tracks((), np.zeros(0, np.int8), z, z, z, z, z, np.zeros(0), np.zeros(0),
                      np.zeros((num_steps, 0), bool))


@dataclass(frozen=True, slots=True)
class Lane:
    """A lane or a lane connector (a lane inside an intersection).

    Polylines have shape (P, 2) and run in the driving direction. ``speed_limit`` is in m/s, or
    None when the source has none (nuPlan then applies no speed-limit penalty).
    """

    id: str
    centerline: np.ndarray
    left_boundary: np.ndarray
    right_boundary: np.ndarray
    roadblock_id: str
    is_connector: bool = False
    speed_limit: float | None = None
    successors: tuple[str, ...] = ()
    predecessors: tuple[str, ...] = ()
    left_neighbor: str | None = None
    right_neighbor: str | None = None


@dataclass(frozen=True, slots=True)
class StopLine:
    """A stop line polygon (K, 2) guarding a lane connector's entry."""

    id: str
    polygon: np.ndarray
    lane_connector_id: str | None = None


@dataclass(frozen=True, slots=True)
class MapData:
    """The scenario's map. Polygons are (K, 2) exterior rings, not closed (first != last)."""

    lanes: tuple[Lane, ...]
    drivable_areas: tuple[np.ndarray, ...] = ()
    crosswalks: tuple[np.ndarray, ...] = ()
    intersections: tuple[np.ndarray, ...] = ()
    stop_lines: tuple[StopLine, ...] = ()
    #: Car parks and pick-up/drop-off bays: drivable, but not lanes (nuPlan's carpark_areas).
    carpark_areas: tuple[np.ndarray, ...] = ()


@dataclass(frozen=True, slots=True)
class TrafficLights:
    """Status per lane connector per step: ``status`` shape (T, L) int8 LightStatus."""

    lane_connector_ids: tuple[str, ...]
    status: np.ndarray

    @staticmethod
    def none(num_steps: int) -> "TrafficLights":
        return TrafficLights((), np.zeros((num_steps, 0), np.int8))

    def red_connectors(self, step: int) -> tuple[str, ...]:
        """Connectors whose light is RED at ``step`` (called every simulation step)."""
        ids = self.lane_connector_ids
        return tuple(ids[i] for i in np.flatnonzero(self.status[step] == _RED))


@dataclass(frozen=True, slots=True)
class Source:
    """Where a scenario came from, under which licence, and which defaults filled its gaps.

    ``defaults`` lists every value we had to invent (``{"agents.length": "per-kind default"}``),
    so a user can tell recorded from assumed data.
    """

    dataset: str
    original_id: str = ""
    license: str = ""
    defaults: tuple[tuple[str, str], ...] = ()
    notes: str = ""


@dataclass(frozen=True, slots=True)
class LoggedFuture:
    """The log beyond the simulated window: never simulated, never scored.

    nuPlan's scenarios are cut from longer logs, so its expert trajectory and its agents go on
    past the scenario's end; this is that continuation. F steps follow the scenario's last
    time stamp. ``ego`` has shapes (F,) and the scenario's vehicle parameters; ``agents`` has
    the scenario's agent columns (same ids, kinds and sizes), shapes (F, N), invalid where an
    agent is not seen. Agents first seen in the future are not kept: nothing in the simulated
    window could have seen them.
    """

    timestamps: np.ndarray  # (F,) s, strictly increasing, after the scenario's last step
    ego: EgoTrack
    agents: Tracks

    @property
    def num_steps(self) -> int:
        return int(self.timestamps.shape[0])


@dataclass(frozen=True, slots=True)
class Scenario:
    """One recorded (or generated) driving scenario, the unit of a closed-loop job."""

    id: str
    scenario_type: str
    timestamps: np.ndarray  # (T,) s, strictly increasing, nominally 0.1 s apart
    ego: EgoTrack
    agents: Tracks
    map: MapData
    route_roadblock_ids: tuple[str, ...]
    traffic_lights: TrafficLights
    source: Source
    tags: tuple[str, ...] = ()
    #: Goal pose of the mission (x, y, heading) or None.
    mission_goal: tuple[float, float, float] | None = None
    #: The logged continuation past the last step (format v2), or None.
    future: LoggedFuture | None = None

    @property
    def num_steps(self) -> int:
        return int(self.timestamps.shape[0])

    def ego_with_future(self) -> tuple[np.ndarray, EgoTrack]:
        """Time stamps (T + F,) and the logged ego over the window and its future."""
        f = self.future
        if f is None:
            return self.timestamps, self.ego
        e, g = self.ego, f.ego
        cat = {k: np.concatenate([getattr(e, k), getattr(g, k)])
               for k in ("x", "y", "heading", "vx", "vy", "ax", "ay")}
        return np.concatenate([self.timestamps, f.timestamps]), EgoTrack(**cat, params=e.params)

    def agents_with_future(self) -> tuple[np.ndarray, Tracks]:
        """Time stamps (T + F,) and the logged agents over the window and its future."""
        f = self.future
        if f is None:
            return self.timestamps, self.agents
        a, b = self.agents, f.agents
        cat = {k: np.concatenate([getattr(a, k), getattr(b, k)])
               for k in ("x", "y", "heading", "vx", "vy", "valid")}
        return (np.concatenate([self.timestamps, f.timestamps]),
                Tracks(ids=a.ids, kind=a.kind, length=a.length, width=a.width, **cat))

    @property
    def dt(self) -> float:
        """Mean time step (s)."""
        return float(np.mean(np.diff(self.timestamps))) if self.num_steps > 1 else 0.1
