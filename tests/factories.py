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
