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
    FunctionImporter,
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


#: Bounds on what an unpickled scenario may hold. A real ScenarioNet scenario is a few MB of
#: arrays; a hostile pickle can ask for a 10 GB ``bytearray`` or array in a few bytes, or share
#: one list many times over (a "memo bomb": 30 levels of [l, l] describe 2^30 elements for any
#: code that walks them), so sizes are checked while unpickling and the structure is walked
#: once, counting shared objects every time they appear, before any of it is used.
MAX_PICKLE_BYTES = 512 * 1024 * 1024
MAX_ARRAY_BYTES = 256 * 1024 * 1024
MAX_ELEMENTS = 5_000_000
MAX_DEPTH = 32


def _bounded_bytearray(*args):
    if args and isinstance(args[0], int) and not 0 <= args[0] <= MAX_ARRAY_BYTES:
        raise pickle.UnpicklingError(f"bytearray of {args[0]} bytes refused")
    return bytearray(*args)


def _bounded_reconstruct(factory):
    def reconstruct(subtype, shape, dtype, *rest):
        try:
            n = int(np.prod([int(d) for d in shape], dtype=object))
            item = np.dtype(dtype).itemsize if not isinstance(dtype, bytes) else 1
        except (TypeError, ValueError, OverflowError):
            raise pickle.UnpicklingError("array with a malformed shape refused") from None
        if not 0 <= n * max(item, 1) <= MAX_ARRAY_BYTES:
            raise pickle.UnpicklingError(f"array of {n} elements refused")
        return factory(subtype, shape, dtype, *rest)

    return reconstruct


class SafeUnpickler(pickle.Unpickler):
    """Rebuilds numpy arrays, numpy scalars and builtin containers only, of bounded size."""

    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED:
            obj = super().find_class(module, name)
            if (module, name) == ("builtins", "bytearray"):
                return _bounded_bytearray
            if name == "_reconstruct":
                return _bounded_reconstruct(obj)
            return obj
        raise pickle.UnpicklingError(f"refused to load {module}.{name} (not data)")


def check_size(data, limit: int = MAX_ELEMENTS, max_depth: int = MAX_DEPTH) -> None:
    """Walk an unpickled structure once (iteratively), counting every element each time it is
    reached; raise ValueError when it holds more than ``limit`` or nests deeper than
    ``max_depth``. Arrays count their size and are not entered."""
    count = 0
    stack = [(data, 0)]
    while stack:
        obj, depth = stack.pop()
        if depth > max_depth:
            raise ValueError(f"nested deeper than {max_depth} levels")
        if isinstance(obj, np.ndarray):
            count += obj.size
            if obj.dtype == object:
                stack.extend((v, depth + 1) for v in obj.reshape(-1)[:limit])
        elif isinstance(obj, dict):
            count += len(obj)
            stack.extend((v, depth + 1) for v in obj.values())
        elif isinstance(obj, (list, tuple, set, frozenset)):
            count += len(obj)
            stack.extend((v, depth + 1) for v in obj)
        else:
            count += 1
        if count > limit:
            raise ValueError(f"holds more than {limit} elements")


def safe_load(path: Path) -> dict:
    """Read a ScenarioNet pickle with ``SafeUnpickler``; every failure is a DualadError."""
    try:
        size = path.stat().st_size
        if size > MAX_PICKLE_BYTES:
            raise DualadError(f"{path}: {size} bytes; at most {MAX_PICKLE_BYTES} are read")
        data = SafeUnpickler(io.BytesIO(path.read_bytes())).load()
        check_size(data)
    except pickle.UnpicklingError as exc:
        raise DualadError(f"{path}: unsafe or damaged pickle: {exc}") from None
    except (OSError, EOFError, ValueError, TypeError, AttributeError, ImportError,
            IndexError, KeyError, MemoryError, RecursionError, OverflowError) as exc:
        raise DualadError(f"{path}: cannot read the pickle ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or "tracks" not in data or "map_features" not in data:
        raise DualadError(f"{path}: not a ScenarioNet scenario (no 'tracks'/'map_features')")
    _check_layout(data, path)
    return data


def _check_layout(data: dict, path: Path) -> None:
    """The containers the importer walks have the types ScenarioNet writes."""
    for key, kind, name in (("tracks", dict, "a mapping of track id -> track"),
                            ("map_features", dict, "a mapping of feature id -> feature"),
                            ("metadata", dict, "a mapping"),
                            ("dynamic_map_states", dict, "a mapping")):
        v = data.get(key)
        if v is None and key in ("metadata", "dynamic_map_states"):
            continue
        if not isinstance(v, kind):
            raise DualadError(f"{path}: {key}: must be {name}, got {type(v).__name__}")
    for tid, tr in data["tracks"].items():
        if not isinstance(tr, dict) or not isinstance(tr.get("state"), dict):
            raise DualadError(f"{path}: tracks[{str(tid)[:40]}]: must be a mapping with a "
                              "'state' mapping")
    for fid, f in data["map_features"].items():
        if not isinstance(f, dict):
            raise DualadError(f"{path}: map_features[{str(fid)[:40]}]: must be a mapping, got "
                              f"{type(f).__name__}")
    for sid, st in (data.get("dynamic_map_states") or {}).items():
        if not isinstance(st, dict) or not isinstance(st.get("state") or {}, dict):
            raise DualadError(f"{path}: dynamic_map_states[{str(sid)[:40]}]: must be a mapping")


def _state(track: dict, key: str, path: Path, tid: str) -> np.ndarray:
    try:
        return np.asarray(track["state"][key], dtype=float)
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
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
    if pos.ndim != 2 or pos.shape[1] < 2 or not np.isfinite(pos[:, :2]).all():
        raise DualadError(f"{path}: tracks[{sdc}].state.position: must be (T, 2+) finite "
                          "numbers")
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
    # nuPlan: ScenarioNet names a scenario by its nuPlan token (``id`` and
    # ``metadata.scenario_token``); the token itself is the id, so that token lists such as the
    # paper's Hard-55 (``select-hard --from-ids``) match the imported files.
    token = meta.get("scenario_token") if dataset == "nuplan" else None
    scenario_id = str(token or sid) if dataset == "nuplan" else f"{dataset}-{sid}"
    scenario = Scenario(
        id=scenario_id, scenario_type=f"{dataset}_log", timestamps=t, ego=ego,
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


IMPORTER = FunctionImporter("scenarionet", "ScenarioNet pickles (nuScenes, Waymo, ...)",
                            discover, lambda p, cfg, ego_id: import_file(p, cfg))
