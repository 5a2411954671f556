"""Argoverse 2: motion-forecasting scenarios and sensor-dataset logs, with their vector maps.

* Motion forecasting: ``scenario_<id>.parquet`` (one row per track and step, 10 Hz) and
  ``log_map_archive_<id>.json``. The ``AV`` track is the ego; tracks carry no box sizes, so
  sizes are per-type defaults (recorded in ``Source.defaults``).
* Sensor logs: ``annotations*.feather`` (3D cuboids in the ego frame of each sweep),
  ``city_SE3_egovehicle.feather`` (ego poses, ~200 Hz) and the map JSON. Cuboids are moved into
  the city frame with the ego pose at their sweep, then resampled to an exact 10 Hz grid.

AV2's ego-vehicle frame has its origin at the centre of the rear axle, so ego poses are rear-axle
poses already (no 1.461 m shift). Agent positions are box centres.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import shapely

from dualad_cli.errors import DualadError
from dualad_cli.scenario.importers.common import (
    FunctionImporter,
    BOX_DEFAULTS,
    EGO_DEFAULTS,
    ImportConfig,
    complete_map,
    ego_params,
    ego_track_from_rear_axle,
    fill_speed_limits,
    finite_difference_velocity,
    interp_angle,
    lane_from_boundaries,
    make_tracks,
    resample_ring,
    resample_times,
    route_from_ego_path,
    truncate,
)
from dualad_cli.scenario.map_index import MapIndex, lane_polygon
from dualad_cli.scenario.model import (
    AgentKind,
    Lane,
    MapData,
    Scenario,
    Source,
    TrafficLights,
)

LICENSE = "CC BY-NC-SA 4.0 (Argoverse 2, (c) 2022 Argo AI, LLC)"

#: Motion-forecasting object types -> kinds.
MF_KINDS = {
    "vehicle": AgentKind.VEHICLE, "bus": AgentKind.VEHICLE,
    "pedestrian": AgentKind.PEDESTRIAN,
    "cyclist": AgentKind.BICYCLE, "motorcyclist": AgentKind.BICYCLE,
    "riderless_bicycle": AgentKind.BICYCLE,
    "construction": AgentKind.BARRIER,
    "static": AgentKind.GENERIC_OBJECT, "background": AgentKind.GENERIC_OBJECT,
    "unknown": AgentKind.GENERIC_OBJECT,
}
#: Type-specific sizes where the kind default is far off (AV2 sensor-cuboid median BUS 11.58 x 2.94).
MF_SIZE_OVERRIDES = {"bus": (11.6, 2.9)}

#: Sensor-dataset cuboid categories -> kinds (anything else: GENERIC_OBJECT).
SENSOR_KINDS = {
    **{c: AgentKind.VEHICLE for c in (
        "REGULAR_VEHICLE", "LARGE_VEHICLE", "BUS", "BOX_TRUCK", "TRUCK", "TRUCK_CAB",
        "VEHICULAR_TRAILER", "SCHOOL_BUS", "ARTICULATED_BUS", "RAILED_VEHICLE",
        "MESSAGE_BOARD_TRAILER")},
    **{c: AgentKind.PEDESTRIAN for c in (
        "PEDESTRIAN", "STROLLER", "WHEELCHAIR", "OFFICIAL_SIGNALER", "DOG")},
    **{c: AgentKind.BICYCLE for c in (
        "BICYCLE", "BICYCLIST", "MOTORCYCLE", "MOTORCYCLIST", "WHEELED_DEVICE", "WHEELED_RIDER")},
    "CONSTRUCTION_CONE": AgentKind.TRAFFIC_CONE,
    "CONSTRUCTION_BARREL": AgentKind.BARRIER, "BOLLARD": AgentKind.BARRIER,
    "MOBILE_PEDESTRIAN_CROSSING_SIGN": AgentKind.CZONE_SIGN,
    "SIGN": AgentKind.GENERIC_OBJECT, "STOP_SIGN": AgentKind.GENERIC_OBJECT,
}
#: Lane types kept as lanes: bike lanes are not for cars (the drivable-area polygons cover them).
VEHICLE_LANE_TYPES = ("VEHICLE", "BUS")


def _xy(points: list[dict], where: str) -> np.ndarray:
    try:
        return np.array([[p["x"], p["y"]] for p in points], dtype=float)
    except (KeyError, TypeError) as exc:
        raise DualadError(f"{where}: bad point list ({exc})") from None


def load_map(path: Path, cfg: ImportConfig, defaults: list[tuple[str, str]]) -> MapData:
    """Lanes, drivable areas, crosswalks and (derived) intersections of an AV2 map JSON."""
    try:
        raw = json.loads(path.read_text())
        segs = raw["lane_segments"]
        areas = raw.get("drivable_areas", {})
        xings = raw.get("pedestrian_crossings", {})
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DualadError(f"{path}: not an Argoverse 2 map JSON ({exc})") from None
    lanes: list[Lane] = []
    for key, s in segs.items():
        where = f"{path}: lane_segments[{key}]"
        if s.get("lane_type", "VEHICLE") not in VEHICLE_LANE_TYPES:
            continue
        try:
            lane = lane_from_boundaries(
                str(s["id"]), _xy(s["left_lane_boundary"], where), _xy(s["right_lane_boundary"],
                                                                        where), cfg,
                is_connector=bool(s.get("is_intersection", False)),
                successors=tuple(str(i) for i in s.get("successors") or ()),
                predecessors=tuple(str(i) for i in s.get("predecessors") or ()),
                left_neighbor=None if s.get("left_neighbor_id") is None else str(s["left_neighbor_id"]),
                right_neighbor=None if s.get("right_neighbor_id") is None else str(s["right_neighbor_id"]),
            )
        except KeyError as exc:
            raise DualadError(f"{where}: missing field {exc}") from None
        lanes.append(lane)
    if not lanes:
        raise DualadError(f"{path}: the map has no vehicle lanes")
    ids = {l.id for l in lanes}
    # Neighbour links to dropped (bike) lanes would dangle.
    lanes = [replace(l, left_neighbor=l.left_neighbor if l.left_neighbor in ids else None,
                     right_neighbor=l.right_neighbor if l.right_neighbor in ids else None)
             for l in lanes]
    lanes = complete_map(lanes, cfg, have_successors=True, have_neighbours=True, defaults=defaults)
    lanes = fill_speed_limits(lanes, cfg, defaults)
    drivable = tuple(resample_ring(_xy(a["area_boundary"], f"{path}: drivable_areas[{k}]"))
                     for k, a in areas.items())
    crosswalks = []
    for k, c in xings.items():
        e1, e2 = _xy(c["edge1"], f"{path}: crossing {k}"), _xy(c["edge2"], f"{path}: crossing {k}")
        crosswalks.append(np.vstack([e1[0], e1[-1], e2[-1], e2[0]]))
    # AV2 has no intersection polygons; the union of the intersection lanes stands in.
    conn = [lane_polygon(l) for l in lanes if l.is_connector]
    inter: list[np.ndarray] = []
    if conn:
        u = shapely.union_all(np.array(conn, dtype=object)).buffer(0.5).buffer(-0.5)
        for g in getattr(u, "geoms", [u]):
            if g.geom_type == "Polygon" and not g.is_empty:
                inter.append(np.asarray(g.exterior.coords)[:-1])
    return MapData(lanes=tuple(lanes), drivable_areas=drivable, crosswalks=tuple(crosswalks),
                   intersections=tuple(inter))


def _find(folder: Path, pattern: str) -> Path:
    hits = sorted(folder.glob(pattern))
    if not hits:
        raise DualadError(f"{folder}: no file matching {pattern!r}")
    return hits[0]


def _finish(scenario_id: str, original_id: str, t: np.ndarray, ego, agents, map_data: MapData,
            defaults: list[tuple[str, str]], notes: str, cfg: ImportConfig) -> Scenario:
    index = MapIndex(map_data)
    route = route_from_ego_path(index, ego.center_xy, ego.heading, cfg)
    defaults.extend(EGO_DEFAULTS)
    scenario = Scenario(
        id=scenario_id, scenario_type="av2_log", timestamps=t, ego=ego, agents=agents,
        map=map_data, route_roadblock_ids=route, traffic_lights=TrafficLights.none(len(t)),
        source=Source(dataset="argoverse2", original_id=original_id, license=LICENSE,
                      defaults=tuple(defaults), notes=notes),
        mission_goal=(float(ego.x[-1]), float(ego.y[-1]), float(ego.heading[-1])),
    )
    return truncate(scenario, cfg.max_seconds, cfg.future_seconds)


# ------------------------------------------------------------------------ motion forecasting
def import_motion_forecasting(folder: Path, cfg: ImportConfig = ImportConfig()) -> Scenario:
    """One AV2 motion-forecasting scenario folder (parquet + map JSON)."""
    import pyarrow.parquet as pq

    pq_path = _find(folder, "scenario_*.parquet")
    try:
        df = pq.read_table(pq_path).to_pandas()
        need = ["track_id", "object_type", "timestep", "position_x", "position_y", "heading",
                "velocity_x", "velocity_y"]
        missing = [c for c in need if c not in df.columns]
    except Exception as exc:  # pyarrow raises many types for a damaged file
        raise DualadError(f"{pq_path}: cannot read the parquet file ({exc})") from None
    if missing:
        raise DualadError(f"{pq_path}: missing columns {missing}")
    defaults: list[tuple[str, str]] = []
    map_data = load_map(_find(folder, "log_map_archive_*.json"), cfg, defaults)
    steps = df["timestep"].to_numpy(int)
    T = int(steps.max()) + 1
    t = np.arange(T) * cfg.dt  # AV2 forecasting scenarios are sampled at exactly 10 Hz
    av = df[df["track_id"] == "AV"].sort_values("timestep")
    if len(av) != T:
        raise DualadError(f"{pq_path}: the AV track covers {len(av)} of {T} steps")
    params, note = ego_params()
    defaults.append(note)
    ego = ego_track_from_rear_axle(av["position_x"].to_numpy(), av["position_y"].to_numpy(),
                                   av["heading"].to_numpy(), t, cfg, params)
    rest = df[df["track_id"] != "AV"]
    ids = sorted(rest["track_id"].unique().tolist())
    col = {k: i for i, k in enumerate(ids)}
    N = len(ids)
    ci = rest["track_id"].map(col).to_numpy(int)
    ti = rest["timestep"].to_numpy(int)
    arr = {k: np.zeros((T, N)) for k in ("x", "y", "h", "vx", "vy")}
    for k, c in (("x", "position_x"), ("y", "position_y"), ("h", "heading"),
                 ("vx", "velocity_x"), ("vy", "velocity_y")):
        arr[k][ti, ci] = rest[c].to_numpy(float)
    valid = np.zeros((T, N), bool)
    valid[ti, ci] = True
    first_type = rest.groupby("track_id")["object_type"].first()
    types = [str(first_type[i]) for i in ids]
    kind = np.array([MF_KINDS.get(ty, AgentKind.GENERIC_OBJECT) for ty in types], np.int8)
    size = np.array([MF_SIZE_OVERRIDES.get(ty, BOX_DEFAULTS[AgentKind(k)])
                     for ty, k in zip(types, kind)]).reshape(N, 2)
    defaults.append(("agents.length,agents.width",
                     "per-kind defaults (AV2 forecasting tracks carry no box sizes)"))
    agents = make_tracks(ids, kind, arr["x"], arr["y"], arr["h"], arr["vx"], arr["vy"],
                         size[:, 0], size[:, 1], valid)
    return _finish(f"av2-mf-{folder.name[:8]}", folder.name, t, ego, agents, map_data, defaults,
                   "Argoverse 2 motion-forecasting scenario", cfg)


# ------------------------------------------------------------------------ sensor logs
def _read_feather(path: Path, columns: tuple[str, ...]):
    """A feather table as a DataFrame, with the columns the importer needs."""
    import pyarrow.feather as pf

    try:
        df = pf.read_table(path).to_pandas()
    except Exception as exc:  # pyarrow raises many types for a damaged file
        raise DualadError(f"{path}: cannot read the feather file ({exc})") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise DualadError(f"{path}: missing columns {missing}")
    return df


def _yaw_from_quat(qw, qx, qy, qz) -> np.ndarray:
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def import_sensor_log(folder: Path, cfg: ImportConfig = ImportConfig()) -> Scenario:
    """One AV2 sensor-dataset log folder (annotations, ego poses, map JSON)."""
    ann_path = _find(folder, "annotations*.feather")
    pose_path = folder / "city_SE3_egovehicle.feather"
    ann = _read_feather(ann_path, ("timestamp_ns", "track_uuid", "category", "length_m",
                                   "width_m", "qw", "qx", "qy", "qz", "tx_m", "ty_m"))
    poses = _read_feather(pose_path, ("timestamp_ns", "qw", "qx", "qy", "qz", "tx_m", "ty_m"))
    poses = poses.sort_values("timestamp_ns")
    defaults: list[tuple[str, str]] = []
    map_data = load_map(_find(folder, "log_map_archive_*.json"), cfg, defaults)
    # The ego's own cuboid (annotations_with_ego) gives its size and must not become an agent.
    own = ann[ann["category"] == "EGO_VEHICLE"]
    params, note = ego_params(*(float(own[c].median()) for c in ("length_m", "width_m"))) \
        if len(own) else ego_params()
    defaults.append(note)
    ann = ann[ann["category"] != "EGO_VEHICLE"]
    sweeps = np.unique(ann["timestamp_ns"].to_numpy(np.int64))
    if len(sweeps) < 2:
        raise DualadError(f"{ann_path}: fewer than two annotated sweeps")
    t0 = sweeps[0]
    ts = (sweeps - t0) * 1e-9
    t = resample_times(ts, cfg.dt)
    pt = (poses["timestamp_ns"].to_numpy(np.int64) - t0) * 1e-9
    if pt[0] > 1e-3 or pt[-1] < ts[-1] - 1e-3:
        raise DualadError(f"{pose_path}: ego poses do not cover the annotated sweeps")
    pyaw = _yaw_from_quat(*(poses[c].to_numpy(float) for c in ("qw", "qx", "qy", "qz")))
    px, py = poses["tx_m"].to_numpy(float), poses["ty_m"].to_numpy(float)
    # Ego pose at each sweep (to move the cuboids) and on the 10 Hz grid (the ego track).
    sx, sy, syaw = np.interp(ts, pt, px), np.interp(ts, pt, py), interp_angle(ts, pt, pyaw)
    ego = ego_track_from_rear_axle(np.interp(t, pt, px), np.interp(t, pt, py),
                                   interp_angle(t, pt, pyaw), t, cfg, params)
    ids = sorted(ann["track_uuid"].unique().tolist())
    col = {k: i for i, k in enumerate(ids)}
    S, N = len(sweeps), len(ids)
    si = np.searchsorted(sweeps, ann["timestamp_ns"].to_numpy(np.int64))
    ci = ann["track_uuid"].map(col).to_numpy(int)
    lx, ly = ann["tx_m"].to_numpy(float), ann["ty_m"].to_numpy(float)
    lyaw = _yaw_from_quat(*(ann[c].to_numpy(float) for c in ("qw", "qx", "qy", "qz")))
    c, s = np.cos(syaw[si]), np.sin(syaw[si])
    gx = np.zeros((S, N)); gy = np.zeros((S, N)); gh = np.zeros((S, N))
    sv = np.zeros((S, N), bool)
    gx[si, ci] = sx[si] + c * lx - s * ly
    gy[si, ci] = sy[si] + s * lx + c * ly
    gh[si, ci] = syaw[si] + lyaw
    sv[si, ci] = True
    # Resample sweeps -> 10 Hz grid: linear between two consecutive sweeps that both hold the
    # track (vectorised over agents).
    j = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, S - 2)
    f = np.clip((t - ts[j]) / (ts[j + 1] - ts[j]), 0.0, 1.0)[:, None]
    exact0, exact1 = f[:, 0] < 1e-6, f[:, 0] > 1 - 1e-6
    valid = np.where(exact0[:, None], sv[j], np.where(exact1[:, None], sv[j + 1],
                                                      sv[j] & sv[j + 1]))
    lerp = lambda a: a[j] + f * (a[j + 1] - a[j])  # noqa: E731
    dh = np.angle(np.exp(1j * (gh[j + 1] - gh[j])))
    x, y, h = lerp(gx), lerp(gy), gh[j] + f * dh
    x = np.where(exact1[:, None], gx[j + 1], x)
    y = np.where(exact1[:, None], gy[j + 1], y)
    vx, vy = finite_difference_velocity(x, y, valid, t)
    cat = ann.groupby("track_uuid")["category"].first()
    kind = np.array([SENSOR_KINDS.get(str(cat[i]), AgentKind.GENERIC_OBJECT) for i in ids],
                    np.int8)
    med = ann.groupby("track_uuid")[["length_m", "width_m"]].median()
    length = med.loc[ids, "length_m"].to_numpy(float)
    width = med.loc[ids, "width_m"].to_numpy(float)
    defaults.append(("agents.vx,agents.vy", "finite differences of the cuboid centres"))
    agents = make_tracks(ids, kind, x, y, h, vx, vy, length, width, valid)
    return _finish(f"av2-log-{folder.name[:8]}", folder.name, t, ego, agents, map_data,
                   defaults, "Argoverse 2 sensor-dataset log (annotations resampled to 10 Hz)",
                   cfg)


def discover(src: Path) -> list[Path]:
    """Scenario folders under ``src`` (itself or any sub-folder)."""
    folders = [src] if src.is_dir() else [src.parent]
    if src.is_dir():
        folders += sorted(p for p in src.rglob("*") if p.is_dir())
    return [f for f in folders
            if any(f.glob("scenario_*.parquet")) or (f / "city_SE3_egovehicle.feather").exists()]


def import_folder(folder: Path, cfg: ImportConfig = ImportConfig()) -> Scenario:
    """Import whichever AV2 scenario kind ``folder`` holds."""
    if (folder / "city_SE3_egovehicle.feather").exists():
        return import_sensor_log(folder, cfg)
    if any(folder.glob("scenario_*.parquet")):
        return import_motion_forecasting(folder, cfg)
    raise DualadError(f"{folder}: neither an AV2 forecasting scenario nor a sensor log")


__all__ = ["LICENSE", "discover", "import_folder", "import_motion_forecasting",
           "import_sensor_log", "load_map"]


IMPORTER = FunctionImporter("av2", "Argoverse 2 motion-forecasting or sensor logs (a folder per log)",
                            discover, lambda p, cfg, ego_id: import_folder(p, cfg))
