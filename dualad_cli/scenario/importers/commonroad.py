"""CommonRoad XML scenarios (formats 2018b and 2020a), parsed with ``xml.etree``.

Files are parsed with ``defusedxml`` (untrusted XML: entity expansion, external entities and
DTD tricks are refused), and every number must be finite.

Read: lanelets (left/right bounds, successors, predecessors, adjacency with driving direction),
speed limits (2018b ``<speedLimit>``, 2020a speed-limit signs R2-1 / 274 / MAX_SPEED in m/s),
traffic lights with cycles (attached to the lanelets after the stop line), intersections, and
obstacles with rectangle shapes and per-step states (position = box centre).

CommonRoad scenarios have no logged ego, only a planning problem (an initial state and a goal).
A recorded vehicle is promoted to ego: ``ego_id`` if given, else the vehicle with the longest
track among those starting within ``EGO_SEARCH_RADIUS`` of the planning problem's initial
position (ties: the nearest). It is removed from the agents, and the log is cut to its track.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
from defusedxml import DefusedXmlException
from defusedxml.ElementTree import parse as safe_parse

from dualad_cli.errors import DualadError
from dualad_cli.scenario.importers.common import (
    FunctionImporter,
    EGO_DEFAULTS,
    ImportConfig,
    complete_map,
    ego_params,
    ego_track_from_center,
    fill_speed_limits,
    lane_from_boundaries,
    make_tracks,
    route_from_ego_path,
    truncate,
)
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, Lane, LightStatus, MapData, Scenario, Source, TrafficLights

LICENSE = "BSD-3-Clause (commonroad-io, TU Munich); trajectories: NGSIM, US DOT FHWA"
#: Vehicles starting within this distance (m) of the planning problem's start may become ego.
EGO_SEARCH_RADIUS = 30.0
#: Speed-limit sign ids: US R2-1, German 274, CommonRoad's MAX_SPEED; values in m/s.
SPEED_SIGNS = ("R2-1", "274", "MAX_SPEED")
KINDS = {
    "car": AgentKind.VEHICLE, "truck": AgentKind.VEHICLE, "bus": AgentKind.VEHICLE,
    "priorityVehicle": AgentKind.VEHICLE, "taxi": AgentKind.VEHICLE,
    "bicycle": AgentKind.BICYCLE, "motorcycle": AgentKind.BICYCLE,
    "pedestrian": AgentKind.PEDESTRIAN,
    "parkedVehicle": AgentKind.VEHICLE, "constructionZone": AgentKind.BARRIER,
    "roadBoundary": AgentKind.BARRIER, "building": AgentKind.GENERIC_OBJECT,
    "pillar": AgentKind.BARRIER, "unknown": AgentKind.GENERIC_OBJECT,
}
COLORS = {"red": LightStatus.RED, "redYellow": LightStatus.RED, "yellow": LightStatus.YELLOW,
          "green": LightStatus.GREEN, "inactive": LightStatus.UNKNOWN}


def _num(el: ET.Element | None, where: str) -> float:
    if el is None or el.text is None:
        raise DualadError(f"{where}: missing number")
    return _float(el.text, where)


def _float(text: str | None, where: str) -> float:
    """A finite number from XML text; anything else is a DualadError naming ``where``."""
    try:
        v = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise DualadError(f"{where}: {str(text)[:40]!r} is not a number") from None
    if not math.isfinite(v):
        raise DualadError(f"{where}: {text.strip()!r} is not a finite number")  # type: ignore[union-attr]
    return v


def _exact(el: ET.Element, tag: str, where: str, default: float | None = None) -> float:
    node = el.find(tag)
    if node is None:
        if default is None:
            raise DualadError(f"{where}: missing <{tag}>")
        return default
    ex = node.find("exact")
    if ex is not None:
        return _num(ex, f"{where}/{tag}")
    lo, hi = node.find("intervalStart"), node.find("intervalEnd")
    if lo is not None and hi is not None:
        return 0.5 * (_num(lo, where) + _num(hi, where))
    return _num(node, f"{where}/{tag}")


def _points(el: ET.Element | None, where: str) -> np.ndarray:
    if el is None:
        raise DualadError(f"{where}: missing")
    pts = [[_num(p.find("x"), where), _num(p.find("y"), where)] for p in el.findall("point")]
    if len(pts) < 2:
        raise DualadError(f"{where}: fewer than 2 points")
    return np.array(pts)


def _state(st: ET.Element, where: str) -> tuple[int, float, float, float, float]:
    pos = st.find("position/point")
    if pos is None:
        raise DualadError(f"{where}: state without an exact position point")
    return (int(round(_exact(st, "time", where))), _num(pos.find("x"), where),
            _num(pos.find("y"), where), _exact(st, "orientation", where),
            _exact(st, "velocity", where, 0.0))


def _lanelets(root: ET.Element, path: Path, cfg: ImportConfig, defaults: list[tuple[str, str]]
              ) -> tuple[list[Lane], dict[str, list[str]]]:
    signs: dict[str, float] = {}
    for s in root.findall("trafficSign"):
        for e in s.findall("trafficSignElement"):
            sid = (e.findtext("trafficSignID") or "").strip()
            val = e.findtext("additionalValue")
            if sid in SPEED_SIGNS and val:
                signs[s.get("id", "")] = _float(val, f"{path}: trafficSign {s.get('id', '')}")
    connectors: set[str] = set()
    for inc in root.iter("incoming"):
        for tag in ("successorsRight", "successorsStraight", "successorsLeft"):
            connectors.update(e.get("ref", "") for e in inc.findall(tag))
    lanes: list[Lane] = []
    light_lanes: dict[str, list[str]] = {}
    for ll in root.findall("lanelet"):
        lid = ll.get("id")
        where = f"{path}: lanelet {lid}"
        if lid is None:
            raise DualadError(f"{path}: lanelet without an id")
        left = _points(ll.find("leftBound"), f"{where}/leftBound")
        right = _points(ll.find("rightBound"), f"{where}/rightBound")
        limit = None
        if ll.find("speedLimit") is not None:
            limit = _num(ll.find("speedLimit"), f"{where}/speedLimit")
        for ref in ll.findall("trafficSignRef"):
            if ref.get("ref") in signs:
                limit = signs[ref.get("ref")]
        nb = {}
        for tag, key in (("adjacentLeft", "left_neighbor"), ("adjacentRight", "right_neighbor")):
            a = ll.find(tag)
            if a is not None and a.get("drivingDir") == "same":
                nb[key] = a.get("ref")
        for ref in ll.findall("trafficLightRef"):
            light_lanes.setdefault(ref.get("ref", ""), []).append(lid)
        lanes.append(lane_from_boundaries(
            lid, left, right, cfg, is_connector=lid in connectors, speed_limit=limit,
            successors=tuple(e.get("ref") for e in ll.findall("successor")),
            predecessors=tuple(e.get("ref") for e in ll.findall("predecessor")), **nb))
    if not lanes:
        raise DualadError(f"{path}: no lanelets")
    lanes = complete_map(lanes, cfg, have_successors=True, have_neighbours=True,
                         defaults=defaults)
    return fill_speed_limits(lanes, cfg, defaults), light_lanes


def _lights(root: ET.Element, light_lanes: dict[str, list[str]], lanes: list[Lane], steps: np.ndarray
            ) -> TrafficLights:
    """Status per step of the connectors after each light's stop line (its lanelet's
    successors), from the light's cycle: phase = (step - timeOffset) mod cycle length, as
    commonroad-io's ``get_state_at_time_step``."""
    by_id = {l.id: l for l in lanes}
    ids, cols = [], []
    for tl in root.findall("trafficLight"):
        cyc = tl.find("cycle")
        if cyc is None:
            continue
        where = f"trafficLight {tl.get('id', '')}/cycle"
        els = [(int(min(_float(e.findtext("duration", "0"), where), 1e6)),
                COLORS.get(e.findtext("color", ""), LightStatus.UNKNOWN))
               for e in cyc.findall("cycleElement")]
        total = sum(d for d, _ in els)
        if total <= 0:
            continue
        offset = int(min(_float(cyc.findtext("timeOffset", "0"), where), 1e6))
        starts = np.cumsum([0] + [d for d, _ in els])
        phase = (steps - offset) % total
        col = np.array([els[int(np.searchsorted(starts, p, side="right") - 1)][1] for p in phase],
                       np.int8)
        if (tl.findtext("active") or "true").strip() == "false":
            col[:] = LightStatus.UNKNOWN
        for lid in light_lanes.get(tl.get("id", ""), []):
            for succ in by_id[lid].successors if lid in by_id else ():
                if succ not in ids:
                    ids.append(succ)
                    cols.append(col)
    if not ids:
        return TrafficLights.none(len(steps))
    return TrafficLights(tuple(ids), np.stack(cols, -1))


def import_file(path: Path, cfg: ImportConfig = ImportConfig(), ego_id: str | None = None
                ) -> Scenario:
    """One CommonRoad XML file; ``ego_id`` picks the recorded vehicle promoted to ego."""
    path = Path(path)
    try:
        root = safe_parse(path).getroot()
    except DefusedXmlException as exc:
        raise DualadError(f"{path}: refused XML construct ({type(exc).__name__}: {exc})") from None
    except (ET.ParseError, OSError) as exc:
        raise DualadError(f"{path}: not readable CommonRoad XML ({exc})") from None
    if root.tag != "commonRoad":
        raise DualadError(f"{path}: root element is <{root.tag}>, expected <commonRoad>")
    dt = _float(root.get("timeStepSize", str(cfg.dt)), f"{path}: timeStepSize")
    if abs(dt - cfg.dt) > 1e-6:
        raise DualadError(f"{path}: timeStepSize {dt} s; only {cfg.dt} s scenarios are supported")
    defaults: list[tuple[str, str]] = []
    lanes, light_lanes = _lanelets(root, path, cfg, defaults)

    # Obstacles: 2020a <dynamicObstacle>/<staticObstacle>, 2018b <obstacle><role>.
    obs = [(o, "dynamic") for o in root.findall("dynamicObstacle")]
    obs += [(o, "static") for o in root.findall("staticObstacle")]
    obs += [(o, (o.findtext("role") or "dynamic").strip()) for o in root.findall("obstacle")]
    tracks: dict[str, dict] = {}
    for o, role in obs:
        oid = o.get("id", "")
        where = f"{path}: obstacle {oid}"
        rect = o.find("shape/rectangle")
        if rect is None:
            continue  # circles and polygons: not boxes
        states = [_state(o.find("initialState"), f"{where}/initialState")] \
            if o.find("initialState") is not None else []
        states += [_state(s, f"{where}/trajectory/state[{k}]")
                   for k, s in enumerate(o.findall("trajectory/state"))]
        if not states:
            raise DualadError(f"{where}: no states")
        tracks[oid] = {
            "kind": KINDS.get((o.findtext("type") or "unknown").strip(), AgentKind.GENERIC_OBJECT),
            "length": _num(rect.find("length"), f"{where}/length"),
            "width": _num(rect.find("width"), f"{where}/width"),
            "states": np.array(states), "static": role == "static",
        }
    pp = root.find("planningProblem/initialState")
    if pp is None:
        raise DualadError(f"{path}: no planningProblem/initialState")
    p0 = np.array(_state(pp, f"{path}: planningProblem")[1:3])
    vehicles = {k: v for k, v in tracks.items() if v["kind"] == AgentKind.VEHICLE
                and not v["static"]}
    if ego_id is None:
        cands = []
        for k, v in vehicles.items():
            d = float(np.hypot(*(v["states"][0, 1:3] - p0)))
            if d <= EGO_SEARCH_RADIUS:
                cands.append((-len(v["states"]), d, k))
        if not cands:
            raise DualadError(f"{path}: no vehicle starts within {EGO_SEARCH_RADIUS} m of the "
                              "planning problem; pass --ego-id")
        ego_id = min(cands)[2]
    elif ego_id not in vehicles:
        raise DualadError(f"{path}: --ego-id {ego_id} is not a dynamic vehicle of this scenario "
                          f"(vehicles: {', '.join(sorted(vehicles))})")
    es = vehicles[ego_id]["states"]
    k0, k1 = int(es[0, 0]), int(es[-1, 0])
    if len(es) != k1 - k0 + 1:
        raise DualadError(f"{path}: obstacle {ego_id} has gaps in its time steps")
    steps = np.arange(k0, k1 + 1)
    T = len(steps)
    t = (steps - k0) * cfg.dt
    params, note = ego_params(vehicles[ego_id]["length"], vehicles[ego_id]["width"])
    ego = ego_track_from_center(es[:, 1], es[:, 2], es[:, 3], t, cfg, params)
    defaults += [("ego", f"recorded vehicle {ego_id} promoted to ego (no logged ego in "
                         "CommonRoad); removed from the agents"), note, *EGO_DEFAULTS]
    ids = [k for k in tracks if k != ego_id]
    N = len(ids)
    arr = {k: np.zeros((T, N)) for k in ("x", "y", "h", "v")}
    valid = np.zeros((T, N), bool)
    for i, k in enumerate(ids):
        s = tracks[k]["states"]
        if tracks[k]["static"]:
            arr["x"][:, i], arr["y"][:, i], arr["h"][:, i] = s[0, 1], s[0, 2], s[0, 3]
            valid[:, i] = True
            continue
        rows = s[:, 0].astype(int) - k0
        ok = (rows >= 0) & (rows < T)
        r = rows[ok]
        arr["x"][r, i], arr["y"][r, i], arr["h"][r, i], arr["v"][r, i] = s[ok, 1:5].T
        valid[r, i] = True
    keep = valid.any(axis=0)
    ids = [k for k, kp in zip(ids, keep) if kp]
    for k in arr:
        arr[k] = arr[k][:, keep]
    valid = valid[:, keep]
    # CommonRoad velocity is the speed along the orientation.
    vx, vy = arr["v"] * np.cos(arr["h"]), arr["v"] * np.sin(arr["h"])
    agents = make_tracks(ids, np.array([tracks[k]["kind"] for k in ids], np.int8), arr["x"],
                         arr["y"], arr["h"], vx, vy, np.array([tracks[k]["length"] for k in ids]),
                         np.array([tracks[k]["width"] for k in ids]), valid)
    map_data = MapData(lanes=tuple(lanes))
    route = route_from_ego_path(MapIndex(map_data), ego.center_xy, ego.heading, cfg)
    lights = _lights(root, light_lanes, lanes, steps)
    # Lanes after a light are the connectors it guards (what the metrics look up).
    guarded = set(lights.lane_connector_ids)
    if guarded:
        lanes = [replace(l, is_connector=True) if l.id in guarded else l for l in lanes]
        map_data = MapData(lanes=tuple(lanes))
    bench = root.get("benchmarkID", path.stem)
    scenario = Scenario(
        id=f"commonroad-{bench}", scenario_type="commonroad_log", timestamps=t, ego=ego,
        agents=agents, map=map_data, route_roadblock_ids=route, traffic_lights=lights,
        source=Source(dataset="commonroad", original_id=bench, license=LICENSE,
                      defaults=tuple(defaults),
                      notes=f"CommonRoad {root.get('commonRoadVersion', '')}; "
                            f"{root.get('source', '')}; ego = obstacle {ego_id}"),
        tags=tuple(sorted(c.tag for c in root.find("scenarioTags") or [])),
        mission_goal=(float(ego.x[-1]), float(ego.y[-1]), float(ego.heading[-1])),
    )
    return truncate(scenario, cfg.max_seconds, cfg.future_seconds)


def discover(src: Path) -> list[Path]:
    if src.is_file():
        return [src]
    return sorted(src.rglob("*.xml"))


__all__ = ["EGO_SEARCH_RADIUS", "discover", "import_file"]


IMPORTER = FunctionImporter("commonroad", "CommonRoad XML scenarios (NGSIM), ego chosen by --ego-id",
                            discover, lambda p, cfg, ego_id: import_file(p, cfg, ego_id=ego_id))
