"""Small hand-built scenes for tests: a straight multi-lane road, agents with simple motions.

Every factory returns a valid ``Scenario``. Lanes run along +x; lane k's centreline is at
y = k * lane_width (lane 0 is the ego's, lane 1 is to its left). One roadblock holds all lanes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualad_cli.scenario.model import (
    AgentKind,
    EgoTrack,
    Lane,
    MapData,
    Scenario,
    Source,
    Tracks,
    TrafficLights,
    VehicleParams,
)

DT = 0.1


@dataclass(frozen=True)
class AgentSpec:
    """An agent moving at constant speed along +x (or any heading), or standing still."""

    id: str
    x0: float
    y0: float = 0.0
    speed: float = 0.0
    heading: float = 0.0
    kind: AgentKind = AgentKind.VEHICLE
    length: float = 4.5
    width: float = 2.0
    #: Steps during which the agent exists (start, stop); None = the whole log.
    valid_steps: tuple[int, int] | None = None


def straight_lane(lane_id: str, y: float, length: float, width: float = 3.5,
                  speed_limit: float | None = 15.0, roadblock: str = "rb0",
                  x0: float = -50.0, spacing: float = 1.0) -> Lane:
    xs = np.arange(x0, x0 + length + 1e-9, spacing)
    c = np.stack([xs, np.full_like(xs, y)], -1)
    return Lane(
        id=lane_id,
        centerline=c,
        left_boundary=c + [0.0, width / 2],
        right_boundary=c - [0.0, width / 2],
        roadblock_id=roadblock,
        speed_limit=speed_limit,
    )


def straight_road_map(num_lanes: int = 2, length: float = 400.0, lane_width: float = 3.5,
                      speed_limit: float | None = 15.0) -> MapData:
    lanes = []
    for k in range(num_lanes):
        lanes.append(straight_lane(f"lane{k}", k * lane_width, length, lane_width, speed_limit))
    lanes = [
        Lane(**{**{f: getattr(l, f) for f in l.__dataclass_fields__},
                "left_neighbor": f"lane{k + 1}" if k + 1 < num_lanes else None,
                "right_neighbor": f"lane{k - 1}" if k > 0 else None})
        for k, l in enumerate(lanes)
    ]
    y_lo, y_hi = -lane_width / 2, (num_lanes - 0.5) * lane_width
    area = np.array([[-50.0, y_lo], [-50.0 + length, y_lo], [-50.0 + length, y_hi], [-50.0, y_hi]])
    return MapData(lanes=tuple(lanes), drivable_areas=(area,))


def constant_speed_ego(num_steps: int, speed: float, x0: float = 0.0, y0: float = 0.0,
                       heading: float = 0.0) -> EgoTrack:
    t = np.arange(num_steps) * DT
    return EgoTrack(
        x=x0 + speed * t * np.cos(heading),
        y=y0 + speed * t * np.sin(heading),
        heading=np.full(num_steps, heading),
        vx=np.full(num_steps, speed),
        vy=np.zeros(num_steps),
        ax=np.zeros(num_steps),
        ay=np.zeros(num_steps),
        params=VehicleParams(),
    )


def tracks_from_specs(specs: list[AgentSpec], num_steps: int) -> Tracks:
    if not specs:
        return Tracks.empty(num_steps)
    t = np.arange(num_steps)[:, None] * DT
    h = np.array([s.heading for s in specs])[None, :]
    v = np.array([s.speed for s in specs])[None, :]
    x = np.array([s.x0 for s in specs])[None, :] + v * t * np.cos(h)
    y = np.array([s.y0 for s in specs])[None, :] + v * t * np.sin(h)
    valid = np.ones((num_steps, len(specs)), bool)
    for j, s in enumerate(specs):
        if s.valid_steps is not None:
            valid[:, j] = False
            valid[s.valid_steps[0]:s.valid_steps[1], j] = True
    zero = ~valid
    def masked(a):
        a = np.broadcast_to(a, (num_steps, len(specs))).astype(float).copy()
        a[zero] = 0.0
        return a
    return Tracks(
        ids=tuple(s.id for s in specs),
        kind=np.array([int(s.kind) for s in specs], np.int8),
        x=masked(x), y=masked(y), heading=masked(np.broadcast_to(h, x.shape)),
        vx=masked(v * np.cos(h)), vy=masked(v * np.sin(h)),
        length=np.array([s.length for s in specs], float),
        width=np.array([s.width for s in specs], float),
        valid=valid,
    )


def straight_road_scenario(agents: list[AgentSpec] | None = None, *, num_steps: int = 151,
                           ego_speed: float = 10.0, num_lanes: int = 2,
                           speed_limit: float | None = 15.0, scenario_id: str = "straight",
                           scenario_type: str = "following_lane_with_lead") -> Scenario:
    """A straight road; the ego's log drives lane 0 at constant ``ego_speed`` from x = 0."""
    return Scenario(
        id=scenario_id,
        scenario_type=scenario_type,
        timestamps=np.arange(num_steps) * DT,
        ego=constant_speed_ego(num_steps, ego_speed),
        agents=tracks_from_specs(agents or [], num_steps),
        map=straight_road_map(num_lanes, speed_limit=speed_limit),
        route_roadblock_ids=("rb0",),
        traffic_lights=TrafficLights.none(num_steps),
        source=Source(dataset="test-factory", license="CC0-1.0"),
    )


def lane_from_centerline(lane_id: str, centerline: np.ndarray, roadblock: str, *,
                         width: float = 3.5, speed_limit: float | None = 15.0,
                         is_connector: bool = False, successors: tuple[str, ...] = (),
                         predecessors: tuple[str, ...] = ()) -> Lane:
    """A lane whose boundaries are the centreline (P, 2) offset by +-width/2 along its normals."""
    c = np.asarray(centerline, float)
    tangent = np.gradient(c, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], -1)  # points left of the driving direction
    return Lane(id=lane_id, centerline=c, left_boundary=c + normal * width / 2,
                right_boundary=c - normal * width / 2, roadblock_id=roadblock,
                is_connector=is_connector, speed_limit=speed_limit,
                successors=successors, predecessors=predecessors)


def intersection_scenario(num_steps: int = 151) -> Scenario:
    """A signalised T-junction that uses every field of the scenario model.

    The ego approaches along +x on ``in0`` (x from -100 to 0), then the junction: connector ``c0``
    goes straight to ``out0``, connector ``c1`` turns left on a 20 m arc onto ``out1`` (north,
    x = 20). ``c0`` shows green, then yellow, then red; ``c1`` red, then unknown. A stop line
    guards the junction entry; a crosswalk lies across ``out0``. Agents: a lead car, a
    pedestrian that appears and leaves (invalid samples), a cyclist, and one static object of
    each static kind. The ego has non-default vehicle parameters and a mission goal.
    """
    from dualad_cli.scenario.model import LightStatus, StopLine  # kept local: this file is append-only

    xs_in = np.linspace(-100.0, 0.0, 51)
    theta = np.linspace(0.0, np.pi / 2, 16)
    lanes = (
        lane_from_centerline("in0", np.stack([xs_in, np.zeros_like(xs_in)], -1), "rb_in",
                             speed_limit=13.4112, successors=("c0", "c1")),
        lane_from_centerline("c0", np.stack([np.linspace(0, 20, 11), np.zeros(11)], -1), "rb_junction",
                             speed_limit=None, is_connector=True, successors=("out0",),
                             predecessors=("in0",)),
        lane_from_centerline("c1", np.stack([20 * np.sin(theta), 20 - 20 * np.cos(theta)], -1),
                             "rb_junction", speed_limit=8.0, is_connector=True,
                             successors=("out1",), predecessors=("in0",)),
        lane_from_centerline("out0", np.stack([np.linspace(20, 120, 51), np.zeros(51)], -1), "rb_out",
                             predecessors=("c0",)),
        lane_from_centerline("out1", np.stack([np.full(51, 20.0), np.linspace(20, 120, 51)], -1),
                             "rb_north", predecessors=("c1",)),
    )
    square = lambda x0, y0, x1, y1: np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)
    map_data = MapData(
        lanes=lanes,
        drivable_areas=(square(-100, -1.75, 0, 1.75), square(20, -1.75, 120, 1.75),
                        square(18.25, 20, 21.75, 120)),
        crosswalks=(square(30, -1.75, 34, 1.75),),
        intersections=(square(0, -1.75, 21.75, 20),),
        stop_lines=(StopLine("sl0", square(-1.0, -1.75, 0.0, 1.75), "c0"),
                    StopLine("sl1", square(-1.0, -1.75, 0.0, 1.75), None)),
        carpark_areas=(square(-60, -12, -40, -4),),
    )
    green, yellow = 50, 30
    status = np.empty((num_steps, 2), np.int8)
    status[:, 0] = LightStatus.RED
    status[:green, 0] = LightStatus.GREEN
    status[green:green + yellow, 0] = LightStatus.YELLOW
    status[:, 1] = LightStatus.RED
    status[num_steps // 2:, 1] = LightStatus.UNKNOWN
    agents = [
        AgentSpec("lead", -20.0, speed=6.0),
        AgentSpec("ped", 32.0, -4.0, speed=1.2, heading=np.pi / 2, kind=AgentKind.PEDESTRIAN,
                  length=0.6, width=0.6, valid_steps=(20, 90)),
        AgentSpec("bike", -60.0, 1.0, speed=4.0, kind=AgentKind.BICYCLE, length=1.8, width=0.6,
                  valid_steps=(0, 120)),
        AgentSpec("cone", 60.0, 1.5, kind=AgentKind.TRAFFIC_CONE, length=0.4, width=0.4),
        AgentSpec("barrier", 70.0, -1.5, kind=AgentKind.BARRIER, length=2.0, width=0.5),
        AgentSpec("sign", 80.0, -2.5, kind=AgentKind.CZONE_SIGN, length=0.6, width=0.3,
                  valid_steps=(100, num_steps)),
        AgentSpec("box", 90.0, 0.5, heading=0.3, kind=AgentKind.GENERIC_OBJECT, length=1.0, width=1.0),
    ]
    params = VehicleParams(width=1.852, front_length=3.8, rear_length=1.0, rear_axle_to_center=1.4,
                           wheelbase=2.9, height=1.5)
    ego = constant_speed_ego(num_steps, 8.0, x0=-40.0)
    ego = EgoTrack(x=ego.x, y=ego.y, heading=ego.heading, vx=ego.vx, vy=ego.vy,
                   ax=np.linspace(0.0, -1.5, num_steps), ay=np.full(num_steps, 0.05), params=params)
    return Scenario(
        id="junction-0001",
        scenario_type="traversing_intersection",
        timestamps=np.arange(num_steps) * DT + 1.5,
        ego=ego,
        agents=tracks_from_specs(agents, num_steps),
        map=map_data,
        route_roadblock_ids=("rb_in", "rb_junction", "rb_out"),
        traffic_lights=TrafficLights(("c0", "c1"), status),
        source=Source(dataset="test-factory", original_id="orig/42", license="CC0-1.0",
                      defaults=(("agents.length", "per-kind default"), ("ego.params", "hand-set")),
                      notes="hand-built"),
        tags=("junction", "signalised"),
        mission_goal=(20.0, 110.0, np.pi / 2),
    )
