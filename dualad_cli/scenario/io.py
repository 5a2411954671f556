"""The JSON scenario log, format v2 (v1 files still load): read, write and validate.

One file holds one ``Scenario`` (docs/scenario-format.md describes every field; the structure is
also published as the JSON Schema ``scenario/schema.json``). Data are stored as one array per
track, never one object per time step, so a 150-step, 100-agent log is a few hundred kB and
loads in milliseconds. Floats are rounded to fixed decimals (``PRECISION``) and keys are written
in a fixed order, so equal scenarios give byte-identical files (good for caches and diffs).

Loading checks everything a downstream component would otherwise trip over (non-finite numbers,
ragged arrays, unknown kinds, duplicate ids, dangling references, non-increasing time) and reports
*every* problem with the file and its JSON path, e.g. ``agents[3].x[12]: not a finite number``.
The runtime validator is plain code: it is fast and names the exact place; the JSON Schema is
documentation and a test oracle, not a runtime dependency.

This module writes and reads files; ``decode`` turns a parsed document into a ``Scenario`` while
collecting the problems, and ``format`` holds the constants both share.
"""

from __future__ import annotations

import gzip
import json
import os
import uuid
import zlib
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.scenario.bounds import BoundsError, read_bounded, simulation_problems
from dualad_cli.scenario.decode import decode
# The format's constants and problem report live in ``format``; they are re-exported here, the
# module users import.
from dualad_cli.scenario.format import (  # noqa: F401
    AGENT_FIELDS,
    FORMAT_VERSION,
    LIGHT_CODES,
    LIMITS,
    PARAM_FIELDS,
    POLYGON_GROUPS,
    PRECISION,
    SCENARIO_SUFFIXES,
    ListingLimits,
    NonFinite,
    Precision,
    Problem,
    ScenarioFormatError,
)
from dualad_cli.scenario.model import AgentKind, Lane, Scenario


# =================================================================================== writing
def _floats(a: np.ndarray, decimals: int) -> list:
    """Rounded floats as (nested) Python lists; -0.0 becomes 0.0 so equal values print alike."""
    return (np.round(np.asarray(a, dtype=float), decimals) + 0.0).tolist()


def _intervals(mask: np.ndarray) -> list[list[int]]:
    """Half-open [start, stop) runs of True in a (T,) bool mask, in order."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return [[int(a), int(b)] for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


def _kind_label(k: int) -> str:
    try:
        return AgentKind(int(k)).label
    except ValueError:
        return f"unknown-kind-{int(k)}"  # rejected by validation with a clear path


def _lane_to_dict(lane: Lane) -> dict:
    p = PRECISION
    return {
        "id": lane.id,
        "roadblock_id": lane.roadblock_id,
        "is_connector": bool(lane.is_connector),
        "speed_limit": None if lane.speed_limit is None else round(float(lane.speed_limit), p.speed_limit),
        "centerline": _floats(lane.centerline, p.position),
        "left_boundary": _floats(lane.left_boundary, p.position),
        "right_boundary": _floats(lane.right_boundary, p.position),
        "successors": list(lane.successors),
        "predecessors": list(lane.predecessors),
        "left_neighbor": lane.left_neighbor,
        "right_neighbor": lane.right_neighbor,
    }


def scenario_to_dict(scenario: Scenario) -> dict:
    """The JSON document of a scenario (plain dicts, lists, str, int, float, None).

    Keys come in a fixed order and floats are rounded to ``PRECISION``, so equal scenarios give
    equal documents. Agent samples outside the validity mask are written as null.
    """
    p = PRECISION
    s = scenario
    ego, ag, tl = s.ego, s.agents, s.traffic_lights
    valid = np.asarray(ag.valid, dtype=bool)
    agent_cols: dict[str, np.ndarray] = {}
    decimals = {"x": p.position, "y": p.position, "heading": p.heading, "vx": p.velocity, "vy": p.velocity}
    for f in AGENT_FIELDS:
        col = (np.round(np.asarray(getattr(ag, f), dtype=float), decimals[f]) + 0.0).astype(object)
        if col.shape == valid.shape:
            col[~valid] = None
        agent_cols[f] = col
    agents = []
    for j, aid in enumerate(ag.ids):
        a = {
            "id": aid,
            "kind": _kind_label(ag.kind[j]),
            "length": round(float(ag.length[j]), p.size) + 0.0,
            "width": round(float(ag.width[j]), p.size) + 0.0,
            "valid": _intervals(valid[:, j]),
        }
        for f in AGENT_FIELDS:
            a[f] = agent_cols[f][:, j].tolist()
        agents.append(a)
    status = np.asarray(tl.status)
    # An out-of-range status is written as "?" so that validation names the exact step.
    lights = [
        {"lane_connector_id": cid, "status": "".join(LIGHT_CODES.get(int(v), "?") for v in status[:, i])}
        for i, cid in enumerate(tl.lane_connector_ids)
    ]
    m = s.map
    map_doc: dict[str, Any] = {"lanes": [_lane_to_dict(l) for l in m.lanes]}
    for group in POLYGON_GROUPS:
        map_doc[group] = [_floats(r, p.position) for r in getattr(m, group)]
    map_doc["stop_lines"] = [
        {"id": sl.id, "polygon": _floats(sl.polygon, p.position), "lane_connector_id": sl.lane_connector_id}
        for sl in m.stop_lines
    ]
    goal = None
    if s.mission_goal is not None:
        gx, gy, gh = (float(v) for v in s.mission_goal)
        goal = [round(gx, p.position) + 0.0, round(gy, p.position) + 0.0, round(gh, p.heading) + 0.0]
    return {
        "format_version": FORMAT_VERSION,
        "id": s.id,
        "scenario_type": s.scenario_type,
        "tags": list(s.tags),
        "source": {
            "dataset": s.source.dataset,
            "original_id": s.source.original_id,
            "license": s.source.license,
            "defaults": {k: v for k, v in s.source.defaults},
            "notes": s.source.notes,
        },
        "timestamps": _floats(s.timestamps, p.time),
        "ego": {
            "params": {f: round(float(getattr(ego.params, f)), p.params) + 0.0 for f in PARAM_FIELDS},
            "x": _floats(ego.x, p.position),
            "y": _floats(ego.y, p.position),
            "heading": _floats(ego.heading, p.heading),
            "vx": _floats(ego.vx, p.velocity),
            "vy": _floats(ego.vy, p.velocity),
            "ax": _floats(ego.ax, p.acceleration),
            "ay": _floats(ego.ay, p.acceleration),
        },
        "agents": agents,
        "map": map_doc,
        "route_roadblock_ids": list(s.route_roadblock_ids),
        "traffic_lights": lights,
        "mission_goal": goal,
        **({} if s.future is None else {"future": _future_to_dict(s)}),
    }


def _future_to_dict(s: Scenario) -> dict:
    """The ``future`` section: its time stamps, the ego, the agents seen in it (by id)."""
    p, f = PRECISION, s.future
    e, ag = f.ego, f.agents
    valid = np.asarray(ag.valid, dtype=bool)
    decimals = {"x": p.position, "y": p.position, "heading": p.heading, "vx": p.velocity, "vy": p.velocity}
    agents = []
    for j in np.flatnonzero(valid.any(axis=0)):
        a = {"id": ag.ids[j], "valid": _intervals(valid[:, j])}
        for k in AGENT_FIELDS:
            col = (np.round(np.asarray(getattr(ag, k)[:, j], dtype=float), decimals[k]) + 0.0).astype(object)
            col[~valid[:, j]] = None
            a[k] = col.tolist()
        agents.append(a)
    return {
        "timestamps": _floats(f.timestamps, p.time),
        "ego": {k: _floats(getattr(e, k), p.acceleration if k in ("ax", "ay") else
                           p.heading if k == "heading" else p.velocity if k in ("vx", "vy") else p.position)
                for k in ("x", "y", "heading", "vx", "vy", "ax", "ay")},
        "agents": agents,
    }


def _is_inline(v: Any) -> bool:
    """Arrays without objects inside are written on one line; objects are spread over lines."""
    return not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))


#: One encoder for every inline value (building one per json.dumps call dominates small arrays).
_INLINE = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


def _dumps(v: Any, indent: int = 0) -> str:
    """Deterministic JSON: one key per line, every array on one line; no NaN/inf allowed."""
    if _is_inline(v):
        return _INLINE.encode(v)
    pad, inner = " " * indent, " " * (indent + 1)
    if isinstance(v, dict):
        if not v:
            return "{}"
        body = ",\n".join(f"{inner}{_INLINE.encode(k)}: {_dumps(x, indent + 1)}" for k, x in v.items())
        return "{\n" + body + "\n" + pad + "}"
    body = ",\n".join(inner + _dumps(x, indent + 1) for x in v)
    return "[\n" + body + "\n" + pad + "]"


def scenario_to_bytes(scenario: Scenario, *, file: str = "<scenario>") -> bytes:
    """The file contents of a scenario (uncompressed), after checking it is valid.

    A scenario that ``load_scenario`` would reject is never written: the same checks run here,
    so a broken importer fails where the data are made, not later in a rollout.
    """
    doc = scenario_to_dict(scenario)
    _, problems = decode(doc, file)
    if problems:
        raise ScenarioFormatError(problems)
    return (_dumps(doc) + "\n").encode("ascii")


def save_scenario(scenario: Scenario, path: str | os.PathLike) -> Path:
    """Write a scenario as JSON (gzip-compressed if the name ends in ``.gz``). Returns the path.

    Equal scenarios give byte-identical files (the gzip header carries no name or time). The file
    is written to a temporary name and renamed, so parallel readers never see half a file.
    """
    path = Path(path)
    data = scenario_to_bytes(scenario, file=str(path))
    if path.name.endswith(".gz"):
        data = gzip.compress(data, compresslevel=6, mtime=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A unique hidden name in the same directory (same file system, so the rename is atomic);
    # opened with the default permissions, unlike tempfile's private 0600 files.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(tmp, "xb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


# =================================================================================== reading
class _DuplicateKeys(dict):
    """A JSON object that named some key twice; ``duplicates`` lists those keys.

    Python's json keeps the last value of a repeated key without a word; the validator reports
    it at the object's path instead.
    """

    duplicates: tuple[str, ...] = ()


def _object(pairs: list[tuple[str, Any]]) -> dict:
    d = dict(pairs)
    if len(d) == len(pairs):
        return d
    out = _DuplicateKeys(d)
    seen: set[str] = set()
    out.duplicates = tuple(k for k, _ in pairs if k in seen or seen.add(k))
    return out


def _read_text(path: Path) -> tuple[str | None, list[Problem]]:
    f = str(path)
    try:
        raw = read_bounded(path)
    except FileNotFoundError:
        return None, [Problem(f, "$", "file not found")]
    except IsADirectoryError:
        return None, [Problem(f, "$", "is a directory, not a scenario file")]
    except BoundsError as exc:
        return None, [Problem(f, "$", str(exc))]
    except EOFError:
        return None, [Problem(f, "$", "file is truncated: the gzip stream ends early")]
    except (OSError, zlib.error) as exc:  # gzip.BadGzipFile is an OSError
        return None, [Problem(f, "$", f"cannot read file: {exc}")]
    try:
        return raw.decode("utf-8"), []
    except UnicodeDecodeError as exc:
        return None, [Problem(f, "$", f"not UTF-8 text (byte {exc.start})")]


def _parse_json(text: str, file: str) -> tuple[Any, list[Problem]]:
    try:
        doc = json.loads(text, parse_constant=NonFinite, object_pairs_hook=_object)
    except RecursionError:
        return None, [Problem(file, "$", "nested too deeply to be a scenario file")]
    except json.JSONDecodeError as exc:
        if not text.strip():
            return None, [Problem(file, "$", "file is empty")]
        where = f"line {exc.lineno}, column {exc.colno}"
        # Truncated: the parser failed on the last, cut-off token (a number, literal or string).
        tail = text[exc.pos:].rstrip()
        cut_token = not any(c in tail for c in ',:[]{}" \t\r\n')
        if cut_token or exc.msg.startswith("Unterminated string"):
            return None, [Problem(file, "$", f"file is truncated: JSON ends early at {where} ({exc.msg})")]
        return None, [Problem(file, "$", f"invalid JSON at {where}: {exc.msg}")]
    return doc, []


def _read_document(path: str | os.PathLike) -> tuple[Any, list[Problem]]:
    path = Path(path)
    text, problems = _read_text(path)
    if text is None:
        return None, problems
    return _parse_json(text, str(path))


def validate_file(path: str | os.PathLike, *, runnable: bool = False) -> list[Problem]:
    """Every problem in a scenario file (empty list: the file loads). Never raises on bad data.

    ``runnable`` adds the simulator's conditions (``bounds.simulation_problems``: 10 Hz steps,
    at least 1 s), as ``dualad validate`` and ``dualad run`` apply them.
    """
    doc, problems = _read_document(path)
    if problems:
        return problems
    scenario, problems = decode(doc, str(path))
    if runnable and scenario is not None:
        return simulation_problems(scenario, str(path))
    return problems


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario file (``.json`` or ``.json.gz``).

    Raises ScenarioFormatError (a DualadError) listing every problem with file and JSON path.
    """
    doc, problems = _read_document(path)
    if not problems:
        scenario, problems = decode(doc, str(path))
        if not problems:
            return scenario
    raise ScenarioFormatError(problems)


def scenario_from_dict(doc: Any, *, file: str = "<dict>") -> Scenario:
    """Build a scenario from a parsed JSON document; ScenarioFormatError on any problem."""
    scenario, problems = decode(doc, file)
    if problems:
        raise ScenarioFormatError(problems)
    return scenario


def iter_scenario_files(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Files named directly, plus the ``*.json`` / ``*.json.gz`` files in each directory and
    its sub-folders (``scenario_files_below``).

    Order follows ``paths``; a file named twice is listed once. A missing path is a DualadError.
    """
    out: list[Path] = []
    seen: set[Path] = set()
    for p in map(Path, paths):
        if p.is_dir():
            found = scenario_files_below(p)
        elif p.exists():
            found = [p]
        else:
            raise DualadError(f"{p}: no such file or directory")
        for f in found:
            if f not in seen:
                seen.add(f)
                out.append(f)
    return out


def scenario_files_below(folder: Path) -> list[Path]:
    """The scenario files in ``folder`` and every sub-folder, sorted by their path below it.

    Hidden files and folders (a leading ``.``) are skipped, symbolic links to folders are not
    followed (no loops), and only regular files are listed (a FIFO would block the reader).
    """
    found: list[Path] = []
    for root, dirs, files in os.walk(folder, followlinks=False):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in files:
            f = Path(root) / name
            if name.endswith(SCENARIO_SUFFIXES) and not name.startswith(".") and f.is_file():
                found.append(f)
    return sorted(found, key=lambda f: f.relative_to(folder).parts)
