"""Build Rollouts by hand for metric tests: ego arrays + agent specs -> Rollout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dualad_cli.scenario.model import (AgentKind, EgoTrack, MapData, Scenario, Source, Tracks,
                                       TrafficLights, VehicleParams)
from dualad_cli.sim.state import EgoHistory, Mode, Rollout
from tests.factories import DT, AgentSpec, straight_road_scenario

#: nuPlan's own metric test scenes, vendored with their Apache-2.0 licence (origin: README.md there).
FIXTURES = Path(__file__).resolve().parent / "nuplan_fixtures"


def ego_history(x, y=0.0, heading=0.0, v=None, *, ax=0.0, ay=0.0, yaw_rate=0.0, yaw_accel=0.0,
                t=None) -> EgoHistory:
    """Ego history from rear-axle arrays (S,); scalars broadcast. ``v`` defaults to the finite
    difference of x, y (m/s)."""
    x = np.asarray(x, float)
    s = x.size
    t = np.arange(s) * DT if t is None else np.asarray(t, float)
    b = lambda a: np.broadcast_to(np.asarray(a, float), (s,)).copy()  # noqa: E731
    y, heading = b(y), b(heading)
    if v is None:
        v = np.hypot(np.gradient(x, t), np.gradient(y, t)) if s > 1 else np.zeros(s)
    z = np.zeros(s)
    return EgoHistory(t, x, y, heading, b(v), z, b(ax), b(ay), z, b(yaw_rate), b(yaw_accel))


def make_rollout(scenario: Scenario, ego: EgoHistory, agents: Tracks | None = None,
                 mode: Mode = Mode.NON_REACTIVE) -> Rollout:
    s = len(ego)
    if agents is None:
        agents = scenario.agents.sliced(slice(0, s))
    return Rollout(scenario, "test", mode, ego, agents, ((),) * s, {})


def log_rollout(scenario: Scenario) -> Rollout:
    """The ego replays its log: S = N - 1 samples (nuPlan)."""
    e, s = scenario.ego, scenario.num_steps - 1
    return make_rollout(scenario, ego_history(e.x[:s], e.y[:s], e.heading[:s], e.vx[:s],
                                              t=scenario.timestamps[:s]))


def road_rollout(x, y=0.0, heading=0.0, v=None, agents: list[AgentSpec] | None = None,
                 **kw) -> Rollout:
    """A rollout on the factory's straight road with the given ego arrays and agents."""
    x = np.asarray(x, float)
    sc = straight_road_scenario(agents, num_steps=x.size + 1)
    return make_rollout(sc, ego_history(x, y, heading, v, **kw))


# ----------------------------------------------------------------------------- nuPlan scenes
_KINDS = {"vehicles": AgentKind.VEHICLE, "pedestrians": AgentKind.PEDESTRIAN,
          "bicycles": AgentKind.BICYCLE, "genericobjects": AgentKind.GENERIC_OBJECT}


def load_scene(rel: str) -> dict:
    return json.loads((FIXTURES / rel).read_text())


def scene_rollout(scene: dict) -> Rollout:
    """A Rollout with one sample per ego state of a nuPlan metric scene and no map.

    As nuPlan's test helper builds them: ego from the rear axle with the Pacifica, yaw rate and
    yaw acceleration 0; agents move along their box heading at ``speed``.
    """
    states = [scene["ego"], *scene.get("ego_future_states", [])]
    worlds = [scene["world"], *scene.get("world_future_states", [])][: len(states)]
    s = len(states)
    t = np.array([st["time_us"] for st in states], float) / 1e6
    pose = np.array([st["pose"] for st in states], float)
    vel = np.array([st["velocity"] for st in states], float)
    acc = np.array([st["acceleration"] for st in states], float)
    z = np.zeros(s)
    ego = EgoHistory(t, pose[:, 0], pose[:, 1], pose[:, 2], vel[:, 0], vel[:, 1], acc[:, 0],
                     acc[:, 1], z, z, z)
    ids: list[str] = []
    kinds: dict[str, AgentKind] = {}
    for w in worlds:
        for cat, kind in _KINDS.items():
            for o in w.get(cat, []):
                key = f"{cat}:{o['id']}"
                if key not in kinds:
                    ids.append(key)
                    kinds[key] = kind
    n = len(ids)
    arr = {k: np.zeros((s, n)) for k in ("x", "y", "heading", "vx", "vy")}
    length, width = np.zeros(n), np.zeros(n)
    valid = np.zeros((s, n), bool)
    for k, w in enumerate(worlds):
        for cat in _KINDS:
            for o in w.get(cat, []):
                j = ids.index(f"{cat}:{o['id']}")
                px, py, ph = o["box"]["pose"]
                width[j], length[j] = o["box"]["size"]
                arr["x"][k, j], arr["y"][k, j], arr["heading"][k, j] = px, py, ph
                arr["vx"][k, j] = o["speed"] * np.cos(ph)
                arr["vy"][k, j] = o["speed"] * np.sin(ph)
                valid[k, j] = True
    tracks = Tracks(tuple(ids), np.array([int(kinds[i]) for i in ids], np.int8), arr["x"],
                    arr["y"], arr["heading"], arr["vx"], arr["vy"], length, width, valid)
    log = EgoTrack(pose[:, 0], pose[:, 1], pose[:, 2], vel[:, 0], vel[:, 1], acc[:, 0], acc[:, 1],
                   VehicleParams())
    sc = Scenario("nuplan-scene", "test", t, log, tracks, MapData(lanes=()), (),
                  TrafficLights.none(s), Source("nuplan-devkit metric fixture"))
    return Rollout(sc, "test", Mode.NON_REACTIVE, ego, tracks, ((),) * s, {})


# ----------------------------------------------------------------------------- rigid motion
def _rot(xy: np.ndarray, c: float, s: float, dx: float, dy: float) -> np.ndarray:
    xy = np.asarray(xy, float)
    return np.stack([c * xy[..., 0] - s * xy[..., 1] + dx, s * xy[..., 0] + c * xy[..., 1] + dy], -1)


def moved_rollout(r: Rollout, dx: float, dy: float, theta: float) -> Rollout:
    """The same rollout with the whole scene (map, expert, ego, agents) rotated by ``theta``
    about the origin and shifted by (dx, dy). Vehicle-frame quantities are unchanged."""
    from dataclasses import replace

    c, s = np.cos(theta), np.sin(theta)
    mv = lambda a: _rot(a, c, s, dx, dy)  # noqa: E731
    sc = r.scenario
    lanes = tuple(replace(l, centerline=mv(l.centerline), left_boundary=mv(l.left_boundary),
                          right_boundary=mv(l.right_boundary)) for l in sc.map.lanes)
    m = replace(sc.map, lanes=lanes, drivable_areas=tuple(mv(a) for a in sc.map.drivable_areas),
                intersections=tuple(mv(a) for a in sc.map.intersections))
    exy = mv(np.stack([sc.ego.x, sc.ego.y], -1))
    log = replace(sc.ego, x=exy[:, 0], y=exy[:, 1], heading=sc.ego.heading + theta)

    def move_tracks(t: Tracks) -> Tracks:
        xy = mv(np.stack([t.x, t.y], -1))
        vxy = _rot(np.stack([t.vx, t.vy], -1), c, s, 0.0, 0.0)
        keep = t.valid
        return replace(t, x=np.where(keep, xy[..., 0], 0), y=np.where(keep, xy[..., 1], 0),
                       heading=np.where(keep, t.heading + theta, 0),
                       vx=np.where(keep, vxy[..., 0], 0), vy=np.where(keep, vxy[..., 1], 0))

    sc2 = replace(sc, map=m, ego=log, agents=move_tracks(sc.agents))
    e = r.ego
    pxy = mv(np.stack([e.x, e.y], -1))
    ego = replace(e, x=pxy[:, 0], y=pxy[:, 1], heading=e.heading + theta)
    return replace(r, scenario=sc2, ego=ego, agents=move_tracks(r.agents))
