"""Decoding a parsed scenario document into a ``Scenario``, checking everything on the way.

Every problem is collected with its JSON path (``agents[3].x[12]: not a finite number``) rather
than raised at the first one, so a user sees the whole list at once. ``io`` reads the file and
calls ``decode``; the writer never needs this module.
"""

from __future__ import annotations

import itertools
import json
from typing import Any

import numpy as np

from dualad_cli.scenario.bounds import scenario_problems
from dualad_cli.scenario.format import (
    AGENT_FIELDS,
    AGENT_KEYS,
    EGO_FIELDS,
    EGO_KEYS,
    FUTURE_AGENT_KEYS,
    FUTURE_KEYS,
    KIND_FROM_LABEL,
    LANE_KEYS,
    LIGHT_FROM_CODE,
    LIGHT_KEYS,
    LIMITS,
    MAP_KEYS,
    MIN_POLYGON_POINTS,
    MIN_POLYLINE_POINTS,
    NonFinite,
    PARAM_FIELDS,
    POLYGON_GROUPS,
    READABLE_VERSIONS,
    SOURCE_KEYS,
    STOP_LINE_KEYS,
    TOP_KEYS,
    Problem,
)
from dualad_cli.scenario.model import (
    EgoTrack,
    Lane,
    LoggedFuture,
    MapData,
    Scenario,
    Source,
    StopLine,
    Tracks,
    TrafficLights,
    VehicleParams,
)


# =================================================================================== validation
def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    if not key or not key.isprintable():
        # A key with a newline or other control character (or an empty one) is shown quoted
        # and escaped, so every problem stays on one line that names the file.
        key = json.dumps(key)
    return f"{path}.{key}" if path else key


def _type_name(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, NonFinite):
        return v
    if isinstance(v, dict):
        return "an object"
    return {bool: "a boolean", int: "a number", float: "a number", str: "a string",
            list: "an array", dict: "an object"}.get(type(v), type(v).__name__)


_NUM_TYPES = frozenset({int, float})
_NUM_OR_NULL = frozenset({int, float, type(None)})


class _Reader:
    """Walks a JSON document, converting to arrays and collecting problems with their paths."""

    def __init__(self, file: str):
        self.file = file
        self.problems: list[Problem] = []

    def fail(self, path: str, message: str) -> None:
        self.problems.append(Problem(self.file, path or "$", message))

    # ---------------------------------------------------------------- structure
    def _typed(self, parent: dict, key: str, path: str, kind: type, name: str,
               required: bool) -> Any:
        """``parent[key]`` if present and of ``kind``; otherwise report it and return None."""
        p = _join(path, key)
        if key not in parent:
            if required:
                self.fail(p, "missing required key")
            return None
        v = parent[key]
        if not isinstance(v, kind):
            self.fail(p, f"must be {name}, got {_type_name(v)}")
            return None
        return v

    def obj(self, parent: dict, key: str, path: str, *, required: bool = True) -> dict | None:
        return self._typed(parent, key, path, dict, "an object", required)

    def keys(self, d: dict, allowed: tuple[str, ...], required: tuple[str, ...], path: str) -> None:
        """Unknown keys are errors (they are usually typos); missing and repeated keys too."""
        for k in getattr(d, "duplicates", ()):
            self.fail(_join(path, k), "key appears more than once in this object")
        for k in d:
            if k not in allowed:
                self.fail(_join(path, k), "unknown key")
        for k in required:
            if k not in d:
                self.fail(_join(path, k), "missing required key")

    def array(self, parent: dict, key: str, path: str, *, required: bool = True) -> list | None:
        return self._typed(parent, key, path, list, "an array", required)

    def objects(self, parent: dict, key: str, path: str, allowed: tuple[str, ...],
                required: tuple[str, ...]) -> list[tuple[str, dict]]:
        """An optional array of objects: (path, object) for each well-formed element."""
        items = self.array(parent, key, path, required=False) or []
        out = []
        for i, v in enumerate(items):
            p = _join(_join(path, key), i)
            if not isinstance(v, dict):
                self.fail(p, f"must be an object, got {_type_name(v)}")
                continue
            self.keys(v, allowed, required, p)
            out.append((p, v))
        return out

    # ---------------------------------------------------------------- scalars
    def string(self, parent: dict, key: str, path: str, *, required: bool = True,
               nullable: bool = False, default: str | None = "") -> str | None:
        p = _join(path, key)
        if key not in parent:
            if required:
                self.fail(p, "missing required key")
            return default
        v = parent[key]
        if v is None and nullable:
            return None
        if not isinstance(v, str) or isinstance(v, NonFinite):
            self.fail(p, f"must be a string{' or null' if nullable else ''}, got {_type_name(v)}")
            return default
        return v

    def strings(self, parent: dict, key: str, path: str, *, required: bool = False) -> tuple[str, ...]:
        items = self.array(parent, key, path, required=required)
        if items is None:
            return ()
        bad = [i for i, v in enumerate(items) if not isinstance(v, str) or isinstance(v, NonFinite)]
        for i in bad:
            self.fail(_join(_join(path, key), i), f"must be a string, got {_type_name(items[i])}")
        return tuple(items) if not bad else ()

    def number(self, parent: dict | list, key: str | int, path: str, *, required: bool = True,
               nullable: bool = False, positive: bool = False) -> float | None:
        p = _join(path, key)
        if isinstance(parent, dict) and key not in parent:
            if required:
                self.fail(p, "missing required key")
            return None
        v = parent[key]
        if v is None and nullable:
            return None
        if type(v) not in _NUM_TYPES or not np.isfinite(float(v)):
            self.fail(p, "not a finite number" if type(v) in _NUM_TYPES or isinstance(v, NonFinite)
                      else f"must be a number{' or null' if nullable else ''}, got {_type_name(v)}")
            return None
        if positive and not v > 0:
            self.fail(p, f"must be positive, got {v}")
            return None
        return float(v)

    # ---------------------------------------------------------------- arrays of numbers
    def report_each(self, path: str, idx: np.ndarray, message: str) -> None:
        """Report the bad elements ``idx`` of the array at ``path``: the first few, then a count."""
        for i in idx[: LIMITS.per_array]:
            self.fail(_join(path, int(i)), message)
        if len(idx) > LIMITS.per_array:
            self.fail(path, f"... and {len(idx) - LIMITS.per_array} more elements: {message}")

    def series(self, parent: dict, key: str, path: str, length: int | None,
               valid: np.ndarray | None = None) -> np.ndarray | None:
        """A per-step array of numbers, shape (T,) float64.

        With ``valid`` (T,) bool, samples must be numbers where valid and null elsewhere; the
        result holds 0.0 at invalid steps (the model's convention).
        """
        items = self.array(parent, key, path)
        p = _join(path, key)
        if items is None:
            return None
        if length is not None and len(items) != length:
            self.fail(p, f"has {len(items)} values, expected {length} (one per time step)")
            return None
        types = set(map(type, items))
        arr = None
        if types <= (_NUM_OR_NULL if valid is not None else _NUM_TYPES):
            try:
                arr = np.array(items, dtype=float)
            except (OverflowError, ValueError):
                arr = None
        if arr is not None:
            # A dict built in code may hold float NaN, so nulls are found by identity, not isnan.
            null = (np.fromiter((v is None for v in items), bool, len(items)) if type(None) in types
                    else np.zeros(len(items), bool))
            nonfinite = ~null & ~np.isfinite(arr)
            other = np.zeros(len(items), bool)
        else:
            null = np.fromiter((v is None for v in items), bool, len(items))
            other = np.fromiter((type(v) not in _NUM_OR_NULL and not isinstance(v, NonFinite)
                                 for v in items), bool, len(items))
            nonfinite = np.fromiter((isinstance(v, NonFinite) or (type(v) in _NUM_TYPES and not
                                     _finite(v)) for v in items), bool, len(items))
        want = np.ones(len(items), bool) if valid is None else valid
        misplaced = null != ~want  # null where a number is due, or a number where null is due
        if nonfinite.any() or other.any() or misplaced.any():
            self.report_each(p, np.flatnonzero(nonfinite), "not a finite number")
            self.report_each(p, np.flatnonzero(other), "must be a number")
            if valid is None:
                self.report_each(p, np.flatnonzero(null), "must be a number, got null")
            else:
                self.report_each(p, np.flatnonzero(null & want), "missing value (null) at a valid step")
                self.report_each(p, np.flatnonzero(~null & ~other & ~nonfinite & ~want),
                             "must be null: the agent is not valid at this step")
            return None
        if arr is None:
            return None
        if valid is not None:
            arr[null] = 0.0
        return arr

    def points(self, parent: dict | list, key: str | int, path: str, min_points: int) -> np.ndarray | None:
        """A polyline or polygon ring: array of [x, y] pairs, shape (P, 2) float64."""
        p = _join(path, key)
        if isinstance(parent, dict):
            if key not in parent:
                self.fail(p, "missing required key")
                return None
        v = parent[key]
        if not isinstance(v, list):
            self.fail(p, f"must be an array of [x, y] points, got {_type_name(v)}")
            return None
        # set(map(...)) runs in C: far faster than a generator over thousands of points. The
        # flat list of coordinates converts several times faster than the nested one (numpy
        # then skips discovering the shape of every pair), with the same float per number.
        shape_ok = set(map(type, v)) <= {list} and set(map(len, v)) <= {2}
        flat = list(itertools.chain.from_iterable(v)) if shape_ok else []
        if shape_ok and set(map(type, flat)) <= _NUM_TYPES:
            try:
                arr = np.array(flat, dtype=float).reshape(-1, 2)
            except (OverflowError, ValueError):
                arr = None
            if arr is not None:
                bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
                self.report_each(p, bad, "not a finite point")
                if len(bad):
                    return None
                if len(arr) < min_points:
                    what = "polyline" if min_points == MIN_POLYLINE_POINTS else "polygon"
                    self.fail(p, f"a {what} needs at least {min_points} points, got {len(arr)}")
                    return None
                return arr
        bad_shape = [i for i, q in enumerate(v) if not (type(q) is list and len(q) == 2)]
        self.report_each(p, np.array(bad_shape, int), "must be a point [x, y]")
        bad_num = [i for i, q in enumerate(v) if type(q) is list and len(q) == 2
                   and not all(type(c) in _NUM_TYPES and _finite(c) for c in q)]
        self.report_each(p, np.array(bad_num, int), "not a finite point")
        return None

    def unique(self, ids: list[tuple[str, str]], what: str) -> set[str]:
        """Report repeated ids; ``ids`` holds (path, id). Returns the set of ids."""
        first: dict[str, str] = {}
        for p, i in ids:
            if i in first:
                self.fail(p, f"duplicate {what} id {i!r} (first at {first[i]})")
            else:
                first[i] = p
        return set(first)


def _finite(v: int | float) -> bool:
    try:
        return bool(np.isfinite(float(v)))
    except OverflowError:
        return False


# =================================================================================== decoding
def decode(doc: Any, file: str) -> tuple[Scenario | None, list[Problem]]:
    """Check a parsed document and build the Scenario if nothing is wrong."""
    r = _Reader(file)
    if not isinstance(doc, dict):
        r.fail("$", f"the document must be a JSON object, got {_type_name(doc)}")
        return None, r.problems
    version = doc.get("format_version")
    if "format_version" not in doc:
        r.fail("format_version", "missing required key")
        return None, r.problems
    if type(version) is not int or version not in READABLE_VERSIONS:
        r.fail("format_version", f"unsupported format version {version!r}: this dualad reads versions "
                                 f"{', '.join(map(str, READABLE_VERSIONS))}")
        return None, r.problems
    # Migration: v1 is v2 without the logged future, so a v1 file must not carry one.
    r.keys(doc, TOP_KEYS if version >= 2 else tuple(k for k in TOP_KEYS if k != "future"), (), "")

    sid = r.string(doc, "id", "")
    scenario_type = r.string(doc, "scenario_type", "")
    tags = r.strings(doc, "tags", "")
    source = _decode_source(r, doc)

    ts_items = doc.get("timestamps")
    num_steps = len(ts_items) if isinstance(ts_items, list) else None
    timestamps = r.series(doc, "timestamps", "", None)
    if timestamps is not None:
        if len(timestamps) == 0:
            r.fail("timestamps", "must hold at least one time step")
        steps = np.flatnonzero(np.diff(timestamps) <= 0)
        r.report_each("timestamps", steps + 1, "not increasing: must be later than the previous timestamp")

    ego = _decode_ego(r, doc, num_steps)
    agents = _decode_agents(r, doc, num_steps)
    map_data, lane_ids, roadblocks = _decode_map(r, doc)

    route = r.strings(doc, "route_roadblock_ids", "")
    if roadblocks is not None:
        for i, rb in enumerate(route):
            if rb not in roadblocks:
                r.fail(f"route_roadblock_ids[{i}]", f"roadblock {rb!r} is not in the map "
                                                    "(no lane has this roadblock_id)")
    lights = _decode_lights(r, doc, num_steps, lane_ids)

    goal = None
    if doc.get("mission_goal") is not None:
        g = doc["mission_goal"]
        if not (isinstance(g, list) and len(g) == 3):
            r.fail("mission_goal", "must be [x, y, heading] or null")
        else:
            vals = [r.number(g, i, "mission_goal") for i in range(3)]
            if all(c is not None for c in vals):
                goal = (vals[0], vals[1], vals[2])

    future = _decode_future(r, doc, timestamps, agents, ego) if version >= 2 else None

    if r.problems:
        return None, r.problems
    scenario = Scenario(
        id=sid,
        scenario_type=scenario_type,
        timestamps=timestamps,
        ego=ego,
        agents=agents,
        map=map_data,
        route_roadblock_ids=route,
        traffic_lights=lights,
        source=source,
        tags=tags,
        mission_goal=goal,
        future=future,
    )
    # Bounds beyond the structure (ids, physical ranges, geometry): scenario/bounds.py.
    problems = scenario_problems(scenario, file)
    return (None, problems) if problems else (scenario, [])


def _decode_source(r: _Reader, doc: dict) -> Source | None:
    src = r.obj(doc, "source", "")
    if src is None:
        return None
    r.keys(src, SOURCE_KEYS, ("dataset",), "source")
    defaults: list[tuple[str, str]] = []
    d = r.obj(src, "defaults", "source", required=False) or {}
    r.keys(d, tuple(d), (), "source.defaults")
    for k, v in d.items():
        if isinstance(v, str) and not isinstance(v, NonFinite):
            defaults.append((k, v))
        else:
            r.fail(f"source.defaults.{k}", f"must be a string, got {_type_name(v)}")
    return Source(
        dataset=r.string(src, "dataset", "source", required=False),
        original_id=r.string(src, "original_id", "source", required=False),
        license=r.string(src, "license", "source", required=False),
        defaults=tuple(defaults),
        notes=r.string(src, "notes", "source", required=False),
    )


def _decode_ego(r: _Reader, doc: dict, num_steps: int | None) -> EgoTrack | None:
    ego = r.obj(doc, "ego", "")
    if ego is None:
        return None
    r.keys(ego, EGO_KEYS, (), "ego")
    arrays = {f: r.series(ego, f, "ego", num_steps) for f in EGO_FIELDS}
    params = VehicleParams()
    pd = r.obj(ego, "params", "ego", required=False)
    if pd is not None:
        r.keys(pd, PARAM_FIELDS, (), "ego.params")
        vals = {f: r.number(pd, f, "ego.params", positive=True) for f in PARAM_FIELDS}
        params = VehicleParams(**{f: (getattr(params, f) if v is None else v) for f, v in vals.items()})
    if any(a is None for a in arrays.values()):
        return None
    return EgoTrack(**arrays, params=params)


def _decode_agents(r: _Reader, doc: dict, num_steps: int | None) -> Tracks | None:
    items = r.objects(doc, "agents", "", AGENT_KEYS, AGENT_KEYS)
    ids, kinds, lengths, widths, masks = [], [], [], [], []
    for p, a in items:
        aid = r.string(a, "id", p, required=False, default=None)
        ids.append((_join(p, "id"), aid))
        kind = r.string(a, "kind", p, required=False, default=None)
        if kind is not None and kind not in KIND_FROM_LABEL:
            r.fail(_join(p, "kind"), f"unknown kind {kind!r}; expected one of {', '.join(KIND_FROM_LABEL)}")
        kinds.append(KIND_FROM_LABEL.get(kind, -1))
        lengths.append(r.number(a, "length", p, required=False, positive=True))
        widths.append(r.number(a, "width", p, required=False, positive=True))
        masks.append(_decode_valid(r, a, p, num_steps))
    r.unique([(p, i) for p, i in ids if i is not None], "agent")
    if num_steps is None:
        return None
    if not items:
        return Tracks.empty(num_steps)
    cols = {f: _agent_field(r, items, f, num_steps, masks) for f in AGENT_FIELDS}
    if r.problems or any(c is None for c in cols.values()):
        return None
    return Tracks(
        ids=tuple(i for _, i in ids),
        kind=np.array(kinds, np.int8),
        x=cols["x"], y=cols["y"], heading=cols["heading"], vx=cols["vx"], vy=cols["vy"],
        length=np.array(lengths, float), width=np.array(widths, float),
        valid=np.stack(masks, axis=1),
    )


def _agent_field(r: _Reader, items: list[tuple[str, dict]], field: str, num_steps: int,
                 masks: list[np.ndarray | None]) -> np.ndarray | None:
    """One per-step field of all agents as a (T, N) array, 0.0 where an agent is not valid.

    The common case (every agent well formed) converts all N arrays in one numpy call and checks
    them at once; only when that finds something wrong are agents checked one by one, to name
    each bad sample.
    """
    lists = [a.get(field) for _, a in items]
    if all(m is not None for m in masks) and all(type(v) is list and len(v) == num_steps for v in lists):
        if set(map(type, itertools.chain.from_iterable(lists))) <= _NUM_OR_NULL:
            try:
                arr = np.array(lists, dtype=float).T  # (T, N); null -> NaN
            except (OverflowError, ValueError):
                arr = None
            if arr is not None:
                valid = np.stack(masks, axis=1)
                # Valid samples must be finite numbers, the others null (NaN here). A float NaN
                # at an invalid step can only come from a dict built in code, and is discarded.
                if np.isfinite(arr[valid]).all() and np.isnan(arr[~valid]).all():
                    arr[~valid] = 0.0
                    return arr
    for (p, a), mask in zip(items, masks):
        if field in a and mask is not None:
            r.series(a, field, p, num_steps, valid=mask)
    return None


def _decode_valid(r: _Reader, a: dict, path: str, num_steps: int | None) -> np.ndarray | None:
    """The validity mask, stored as sorted, disjoint half-open step intervals [start, stop)."""
    items = r.array(a, "valid", path, required=False)
    p = _join(path, "valid")
    if items is None or num_steps is None:
        return None
    mask = np.zeros(num_steps, bool)
    prev_stop = 0
    ok = True
    for i, iv in enumerate(items):
        q = _join(p, i)
        if not (isinstance(iv, list) and len(iv) == 2 and all(type(b) is int for b in iv)):
            r.fail(q, "must be a step interval [start, stop] of two integers")
            ok = False
            continue
        start, stop = iv
        if not 0 <= start < stop <= num_steps:
            r.fail(q, f"interval [{start}, {stop}] must satisfy 0 <= start < stop <= {num_steps} "
                      "(the number of time steps)")
            ok = False
            continue
        if start < prev_stop:
            r.fail(q, "intervals must be sorted and must not overlap")
            ok = False
        mask[start:stop] = True
        prev_stop = stop
    return mask if ok else None


def _decode_lane(r: _Reader, p: str, d: dict) -> Lane | None:
    lid = r.string(d, "id", p, required=False, default=None)
    rb = r.string(d, "roadblock_id", p, required=False, default=None)
    is_conn = d.get("is_connector", False)
    if type(is_conn) is not bool:
        r.fail(_join(p, "is_connector"), f"must be true or false, got {_type_name(is_conn)}")
    limit = r.number(d, "speed_limit", p, required=False, nullable=True, positive=True)
    lines = {k: r.points(d, k, p, MIN_POLYLINE_POINTS)
             for k in ("centerline", "left_boundary", "right_boundary")}
    succ = r.strings(d, "successors", p)
    pred = r.strings(d, "predecessors", p)
    left = r.string(d, "left_neighbor", p, required=False, nullable=True, default=None)
    right = r.string(d, "right_neighbor", p, required=False, nullable=True, default=None)
    if any(v is None for v in lines.values()) or lid is None or rb is None:
        return None
    return Lane(id=lid, centerline=lines["centerline"], left_boundary=lines["left_boundary"],
                right_boundary=lines["right_boundary"], roadblock_id=rb, is_connector=bool(is_conn),
                speed_limit=limit, successors=succ, predecessors=pred,
                left_neighbor=left, right_neighbor=right)


def _decode_map(r: _Reader, doc: dict) -> tuple[MapData | None, set[str] | None, set[str] | None]:
    """The map, plus its lane ids and roadblock ids (None when the lanes could not be read)."""
    m = r.obj(doc, "map", "")
    if m is None:
        return None, None, None
    r.keys(m, MAP_KEYS, ("lanes",), "map")
    lane_items = r.objects(m, "lanes", "map", LANE_KEYS,
                           ("id", "roadblock_id", "centerline", "left_boundary", "right_boundary"))
    lanes = [(p, d, _decode_lane(r, p, d)) for p, d in lane_items]
    lane_ids = r.unique([(_join(p, "id"), d["id"]) for p, d in lane_items if isinstance(d.get("id"), str)],
                        "lane")
    roadblocks = {d["roadblock_id"] for _, d in lane_items if isinstance(d.get("roadblock_id"), str)}
    # References are checked on the raw dicts so a lane with a bad polyline still gets them checked.
    for p, d, _ in lanes:
        for key in ("successors", "predecessors"):
            refs = d.get(key)
            for i, ref in enumerate(refs if isinstance(refs, list) else []):
                if isinstance(ref, str) and ref not in lane_ids:
                    r.fail(f"{p}.{key}[{i}]", f"lane {ref!r} is not in the map")
        for key in ("left_neighbor", "right_neighbor"):
            ref = d.get(key)
            if isinstance(ref, str) and ref not in lane_ids:
                r.fail(f"{p}.{key}", f"lane {ref!r} is not in the map")
    groups = {}
    for group in POLYGON_GROUPS:
        rings = r.array(m, group, "map", required=False) or []
        groups[group] = tuple(r.points(rings, i, f"map.{group}", MIN_POLYGON_POINTS)
                              for i in range(len(rings)))
    stop_lines = []
    sl_items = r.objects(m, "stop_lines", "map", STOP_LINE_KEYS, ("id", "polygon"))
    for p, d in sl_items:
        sid = r.string(d, "id", p, required=False, default=None)
        poly = r.points(d, "polygon", p, MIN_POLYGON_POINTS) if "polygon" in d else None
        conn = r.string(d, "lane_connector_id", p, required=False, nullable=True, default=None)
        if conn is not None and conn not in lane_ids:
            r.fail(_join(p, "lane_connector_id"), f"lane connector {conn!r} is not in the map")
        stop_lines.append(StopLine(id=sid, polygon=poly, lane_connector_id=conn))
    r.unique([(_join(p, "id"), d["id"]) for p, d in sl_items if isinstance(d.get("id"), str)], "stop line")
    if r.problems:
        return None, lane_ids, roadblocks
    return MapData(lanes=tuple(l for _, _, l in lanes), stop_lines=tuple(stop_lines),
                   **groups), lane_ids, roadblocks


def _decode_lights(r: _Reader, doc: dict, num_steps: int | None,
                   lane_ids: set[str] | None) -> TrafficLights | None:
    items = r.objects(doc, "traffic_lights", "", LIGHT_KEYS, LIGHT_KEYS)
    ids, rows = [], []
    for p, d in items:
        cid = r.string(d, "lane_connector_id", p, required=False, default=None)
        ids.append((_join(p, "lane_connector_id"), cid))
        if cid is not None and lane_ids is not None and cid not in lane_ids:
            r.fail(_join(p, "lane_connector_id"), f"lane connector {cid!r} is not in the map")
        status = r.string(d, "status", p, required=False, default=None)
        if status is None or num_steps is None:
            continue
        sp = _join(p, "status")
        if len(status) != num_steps:
            r.fail(sp, f"has {len(status)} steps, expected {num_steps} (one letter per time step)")
            continue
        codes = np.frombuffer(status.encode("utf-32-le"), dtype=np.uint32) if status else np.zeros(0, np.uint32)
        known = np.isin(codes, [ord(c) for c in LIGHT_FROM_CODE])
        bad = np.flatnonzero(~known)
        r.report_each(sp, bad, f"unknown status letter; expected one of "
                               f"{', '.join(LIGHT_FROM_CODE)} (green, yellow, red, unknown)")
        if not len(bad):
            lut = np.zeros(128, np.int8)
            for c, s in LIGHT_FROM_CODE.items():
                lut[ord(c)] = s
            rows.append(lut[codes])
    r.unique([(p, i) for p, i in ids if i is not None], "traffic-light lane connector")
    if num_steps is None or len(rows) != len(items):
        return None
    if not items:
        return TrafficLights.none(num_steps)
    return TrafficLights(tuple(i for _, i in ids), np.stack(rows, axis=1))


def _decode_future(r: _Reader, doc: dict, timestamps: np.ndarray | None, agents: Tracks | None,
                   ego: EgoTrack | None) -> LoggedFuture | None:
    """The optional logged future (format v2): F steps after the window, agents by id."""
    fut = r.obj(doc, "future", "", required=False)
    if fut is None:
        return None
    r.keys(fut, FUTURE_KEYS, FUTURE_KEYS, "future")
    ts = r.series(fut, "timestamps", "future", None)
    if ts is None:
        return None
    f = len(ts)
    if f == 0:
        r.fail("future.timestamps", "must hold at least one time step")
        return None
    r.report_each("future.timestamps", np.flatnonzero(np.diff(ts) <= 0) + 1,
                  "not increasing: must be later than the previous timestamp")
    if timestamps is not None and len(timestamps) and not ts[0] > timestamps[-1]:
        r.fail("future.timestamps[0]", f"must be later than the last timestamp {timestamps[-1]}: "
                                       "the future starts after the simulated window")
    ego_doc = r.obj(fut, "ego", "future")
    ego_arrays = {}
    if ego_doc is not None:
        r.keys(ego_doc, EGO_FIELDS, EGO_FIELDS, "future.ego")
        ego_arrays = {k: r.series(ego_doc, k, "future.ego", f) for k in EGO_FIELDS if k in ego_doc}
    items = r.objects(fut, "agents", "future", FUTURE_AGENT_KEYS, FUTURE_AGENT_KEYS)
    known = {aid: j for j, aid in enumerate(agents.ids)} if agents is not None else None
    cols, masks = [], []
    for p, a in items:
        aid = r.string(a, "id", p, required=False, default=None)
        if aid is not None and known is not None and aid not in known:
            r.fail(_join(p, "id"), f"agent {aid!r} is not in the agents list (the future only "
                                   "continues agents of the simulated window)")
        cols.append(known.get(aid, -1) if known is not None else -1)
        masks.append(_decode_valid(r, a, p, f))
    r.unique([(_join(p, "id"), a["id"]) for p, a in items if isinstance(a.get("id"), str)], "future agent")
    fields = {k: _agent_field(r, items, k, f, masks) for k in AGENT_FIELDS} if items else {}
    if (r.problems or agents is None or ego is None or ego_doc is None
            or any(v is None for v in ego_arrays.values())):
        return None
    n = agents.num_agents
    full = {k: np.zeros((f, n)) for k in AGENT_FIELDS}
    valid = np.zeros((f, n), bool)
    if items:
        idx = np.array(cols, int)
        for k in AGENT_FIELDS:
            full[k][:, idx] = fields[k]
        valid[:, idx] = np.stack(masks, axis=1)
    return LoggedFuture(
        timestamps=ts,
        ego=EgoTrack(**ego_arrays, params=ego.params),
        agents=Tracks(ids=agents.ids, kind=agents.kind, length=agents.length, width=agents.width,
                      valid=valid, **full),
    )
