"""ScenarioNet scenario descriptions (nuScenes, Waymo, nuPlan, AV2, Lyft in one format).

A file is a pickled dict: ``tracks`` (per object: ``type``, ``state`` arrays of shape (T, ...),
``metadata``), ``map_features`` (lanes with centreline ``polyline`` and optional ``polygon``,
road lines, crosswalks), ``dynamic_map_states`` (traffic lights) and ``metadata`` (``sdc_id``,
``dataset``, ``ts``). Pickles can run code, so they are read with ``SafeUnpickler``, which
rebuilds only numpy arrays and builtin containers and refuses anything else.

Source quirks handled here:
* nuScenes stores the ego's length and width swapped (1.73 x 4.08): detected (length < width)
  and fixed, and recorded in ``Source.defaults``.
* nuScenes lanes carry a placeholder ``speed_limit_kmh`` of 100 on lane connectors and nothing
  on lanes: the stated default is used instead.
* nuScenes and nuPlan ego poses are the rear axle (their ego frames' origin); for other datasets
  ScenarioNet's ego position is the box centre and is shifted back by 1.461 m.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.scenario.importers.common import (
    EGO_DEFAULTS,
    ImportConfig,
    complete_map,
    ego_track_from_center,
    ego_track_from_rear_axle,
    ego_params,
    fill_box_defaults,
    fit_connectors,
    fill_speed_limits,
    half_widths_in_polygon,
    lane_from_centerline,
    make_tracks,
    resample_ring,
    route_from_ego_path,
    truncate,
)
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, Lane, LightStatus, MapData, Scenario, Source, TrafficLights

LICENSES = {
    "nuscenes": "CC BY-NC-SA 4.0 (nuScenes, (c) Motional)",
    "waymo": "Waymo Open Dataset License (non-commercial)",
    "nuplan": "CC BY-NC-SA 4.0 (nuPlan, (c) Motional)",
    "av2": "CC BY-NC-SA 4.0 (Argoverse 2, (c) Argo AI)",
    "argoverse2": "CC BY-NC-SA 4.0 (Argoverse 2, (c) Argo AI)",
    "lyft": "CC BY-NC-SA 4.0 (Lyft Level 5)",
}
#: Datasets whose ego pose is the rear axle (nuScenes, nuPlan: ego-frame origin at the rear axle).
REAR_AXLE_DATASETS = frozenset({"nuscenes", "nuplan"})

KINDS = {
    "VEHICLE": AgentKind.VEHICLE,
    "PEDESTRIAN": AgentKind.PEDESTRIAN,
    "CYCLIST": AgentKind.BICYCLE,
    "TRAFFIC_CONE": AgentKind.TRAFFIC_CONE,
    "TRAFFIC_BARRIER": AgentKind.BARRIER,
    "TRAFFIC_OBJECT": AgentKind.GENERIC_OBJECT,
}
LIGHTS = {
    "LANE_STATE_STOP": LightStatus.RED, "LANE_STATE_ARROW_STOP": LightStatus.RED,
    "LANE_STATE_FLASHING_STOP": LightStatus.RED,
    "LANE_STATE_CAUTION": LightStatus.YELLOW, "LANE_STATE_ARROW_CAUTION": LightStatus.YELLOW,
    "LANE_STATE_FLASHING_CAUTION": LightStatus.YELLOW,
    "LANE_STATE_GO": LightStatus.GREEN, "LANE_STATE_ARROW_GO": LightStatus.GREEN,
}
#: ScenarioNet's own index files in a dataset folder, not scenarios.
INDEX_FILES = ("dataset_summary.pkl", "dataset_mapping.pkl")

_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("builtins", "dict"), ("builtins", "list"), ("builtins", "tuple"), ("builtins", "set"),
    ("builtins", "frozenset"), ("builtins", "bytearray"), ("builtins", "complex"),
    ("collections", "OrderedDict"), ("_codecs", "encode"),
}


class SafeUnpickler(pickle.Unpickler):
    """Rebuilds numpy arrays, numpy scalars and builtin containers only."""

    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refused to load {module}.{name} (not data)")


def safe_load(path: Path) -> dict:
    """Read a ScenarioNet pickle with ``SafeUnpickler``; every failure is a DualadError."""
    try:
        data = SafeUnpickler(io.BytesIO(path.read_bytes())).load()
    except pickle.UnpicklingError as exc:
        raise DualadError(f"{path}: unsafe or damaged pickle: {exc}") from None
    except (OSError, EOFError, ValueError, TypeError, AttributeError, ImportError,
            IndexError, KeyError) as exc:
        raise DualadError(f"{path}: cannot read the pickle ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or "tracks" not in data or "map_features" not in data:
        raise DualadError(f"{path}: not a ScenarioNet scenario (no 'tracks'/'map_features')")
    return data


def _state(track: dict, key: str, path: Path, tid: str) -> np.ndarray:
    try:
        return np.asarray(track["state"][key], dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise DualadError(f"{path}: tracks[{tid}].state.{key}: missing or not numeric ({exc})") \
            from None


def _lanes(features: dict, path: Path, cfg: ImportConfig, defaults: list[tuple[str, str]]
           ) -> tuple[list[Lane], list[np.ndarray], list[np.ndarray], bool, bool]:
    lanes: list[Lane] = []
    areas: list[np.ndarray] = []
    crosswalks: list[np.ndarray] = []
    have_succ = have_nb = False
    no_polygon = 0
    for fid, f in features.items():
        typ = str(f.get("type", ""))
        where = f"{path}: map_features[{fid}]"
        if typ.startswith("LANE") and typ != "LANE_BIKE_LANE":
            try:
                c = np.asarray(f["polyline"], dtype=float)[:, :2]
            except (KeyError, ValueError, IndexError) as exc:
                raise DualadError(f"{where}.polyline: bad centreline ({exc})") from None
            if len(c) < 2:
                continue
            poly = f.get("polygon")
            if poly is not None and len(poly) >= 3:
                ring = resample_ring(np.asarray(poly, float))
                hw = half_widths_in_polygon(c, ring, cfg)
                areas.append(ring)
                connector = False
            else:
                hw = cfg.default_lane_width / 2.0
                no_polygon += 1
                # nuScenes: lanes without a polygon are the lane connectors.
                connector = True
            succ = tuple(str(s) for s in f.get("exit_lanes", ()) or ())
            pred = tuple(str(s) for s in f.get("entry_lanes", ()) or ())
            have_succ |= bool(succ or pred)
            nb = {}
            for side in ("left_neighbor", "right_neighbor"):
                v = f.get(side)
                if isinstance(v, (list, tuple)) and v:
                    v = v[0].get("feature_id") if isinstance(v[0], dict) else v[0]
                if v not in (None, [], ()):
                    nb[side] = str(v)
                    have_nb = True
            lanes.append(lane_from_centerline(str(fid), c, hw, cfg, is_connector=connector,
                                              successors=succ, predecessors=pred, **nb))
        elif typ == "CROSSWALK" and f.get("polygon") is not None:
            crosswalks.append(resample_ring(np.asarray(f["polygon"], float)))
    if no_polygon:
        defaults.append(("map.lanes.boundaries",
                         f"{no_polygon} lane connectors without a polygon: width interpolated "
                         "between the lanes they join, ends joined to them"))
    return lanes, areas, crosswalks, have_succ, have_nb


def _traffic_lights(states: dict, lane_ids: set[str], T: int) -> TrafficLights:
    ids, cols = [], []
    for sid, s in (states or {}).items():
        lane = str(s.get("lane", sid))
        obj = (s.get("state") or {}).get("object_state")
        if lane not in lane_ids or obj is None:
            continue
        col = np.full(T, LightStatus.UNKNOWN, np.int8)
        for k, v in enumerate(list(obj)[:T]):
            col[k] = LIGHTS.get(str(v), LightStatus.UNKNOWN)
        ids.append(lane)
        cols.append(col)
    if not ids:
        return TrafficLights.none(T)
    return TrafficLights(tuple(ids), np.stack(cols, -1))


def import_file(path: Path, cfg: ImportConfig = ImportConfig()) -> Scenario:
    """One ScenarioNet ``.pkl`` scenario."""
    path = Path(path)
    data = safe_load(path)
    meta = data.get("metadata") or {}
    dataset = str(meta.get("dataset", "unknown")).lower()
    sdc = str(meta.get("sdc_id", "ego"))
    tracks = data["tracks"]
    if sdc not in tracks:
        raise DualadError(f"{path}: metadata.sdc_id {sdc!r} is not among the tracks")
    defaults: list[tuple[str, str]] = []
    ego_raw = tracks[sdc]
    pos = _state(ego_raw, "position", path, sdc)
    T = pos.shape[0]
    ts = np.asarray(meta.get("ts", np.arange(T) * cfg.dt), float)
    if ts.shape != (T,) or np.any(np.diff(ts) <= 0):
        raise DualadError(f"{path}: metadata.ts is not {T} increasing time stamps")
    t = ts - ts[0]
    ego_valid = _state(ego_raw, "valid", path, sdc).astype(bool).reshape(T)
    if not ego_valid.all():
        # The ego must exist at every step of a closed-loop log.
        raise DualadError(f"{path}: tracks[{sdc}] is invalid at {int((~ego_valid).sum())} steps")
    heading = _state(ego_raw, "heading", path, sdc).reshape(T)
    el = _state(ego_raw, "length", path, sdc).reshape(-1)
    ew = _state(ego_raw, "width", path, sdc).reshape(-1)
    el, ew = float(np.nanmedian(el)), float(np.nanmedian(ew))
    if el < ew:
        defaults.append(("ego.length,ego.width",
                         f"swapped in the source ({el:.2f} x {ew:.2f}); fixed so that "
                         "length >= width"))
        el, ew = ew, el
    params, note = ego_params(el, ew)
    defaults.append(note)
    if dataset in REAR_AXLE_DATASETS:
        ego = ego_track_from_rear_axle(pos[:, 0], pos[:, 1], heading, t, cfg, params)
    else:
        ego = ego_track_from_center(pos[:, 0], pos[:, 1], heading, t, cfg, params)
        defaults.append(("ego.x,ego.y", f"box centre shifted {params.rear_axle_to_center:.3f} m "
                                        "back to the rear axle"))
    defaults.extend(EGO_DEFAULTS)

    others = [k for k in tracks if k != sdc]
    N = len(others)
    arr = {k: np.zeros((T, N)) for k in ("x", "y", "h", "vx", "vy")}
    valid = np.zeros((T, N), bool)
    length, width = np.full(N, np.nan), np.full(N, np.nan)
    kind = np.zeros(N, np.int8)
    for i, tid in enumerate(others):
        tr = tracks[tid]
        p = _state(tr, "position", path, tid)
        if p.shape[0] != T:
            raise DualadError(f"{path}: tracks[{tid}].state.position has {p.shape[0]} steps, "
                              f"expected {T}")
        v = _state(tr, "valid", path, tid).reshape(T).astype(bool)
        vel = _state(tr, "velocity", path, tid).reshape(T, -1)
        arr["x"][:, i], arr["y"][:, i] = p[:, 0], p[:, 1]
        arr["h"][:, i] = _state(tr, "heading", path, tid).reshape(T)
        arr["vx"][:, i], arr["vy"][:, i] = vel[:, 0], vel[:, 1]
        valid[:, i] = v
        if v.any():
            length[i] = float(np.median(_state(tr, "length", path, tid).reshape(-1)[v]))
            width[i] = float(np.median(_state(tr, "width", path, tid).reshape(-1)[v]))
        kind[i] = KINDS.get(str(tr.get("type", "")), AgentKind.GENERIC_OBJECT)
    length, width, filled = fill_box_defaults(kind, length, width)
    if filled.any():
        defaults.append(("agents.length,agents.width",
                         f"per-kind defaults for {int(filled.sum())} tracks without sizes"))
    # Boxes of non-vehicles are kept as they are; a box wider than long is turned by 90 deg only
    # for vehicles, where the heading is along the longer side.
    agents = make_tracks([str(o) for o in others], kind, arr["x"], arr["y"], arr["h"], arr["vx"],
                         arr["vy"], length, width, valid)

    lanes, areas, crosswalks, have_succ, have_nb = _lanes(data["map_features"], path, cfg,
                                                          defaults)
    if not lanes:
        raise DualadError(f"{path}: the map has no lanes")
    lanes = complete_map(lanes, cfg, have_successors=have_succ, have_neighbours=have_nb,
                         defaults=defaults)
    lanes = fit_connectors(lanes, {l.id for l in lanes if l.is_connector}, cfg)
    lanes = fill_speed_limits(lanes, cfg, defaults)
    map_data = MapData(lanes=tuple(lanes), drivable_areas=tuple(areas),
                       crosswalks=tuple(crosswalks))
    route = route_from_ego_path(MapIndex(map_data), ego.center_xy, ego.heading, cfg)
    lights = _traffic_lights(data.get("dynamic_map_states") or {}, {l.id for l in lanes}, T)
    sid = str(data.get("id", path.stem))
    scenario = Scenario(
        id=f"{dataset}-{sid}", scenario_type=f"{dataset}_log", timestamps=t, ego=ego,
        agents=agents, map=map_data, route_roadblock_ids=route, traffic_lights=lights,
        source=Source(dataset=f"{dataset} (ScenarioNet)", original_id=sid,
                      license=LICENSES.get(dataset, "see the source dataset's licence"),
                      defaults=tuple(defaults),
                      notes=f"ScenarioNet {data.get('version', '')}; map {meta.get('map', '')}"),
        mission_goal=(float(ego.x[-1]), float(ego.y[-1]), float(ego.heading[-1])),
    )
    return truncate(scenario, cfg.max_seconds, cfg.future_seconds)


def discover(src: Path) -> list[Path]:
    """ScenarioNet scenario pickles at ``src`` (a file, or every ``*.pkl`` under a folder)."""
    if src.is_file():
        return [src]
    return sorted(p for p in src.rglob("*.pkl") if p.name not in INDEX_FILES)


__all__ = ["SafeUnpickler", "discover", "import_file", "safe_load"]
