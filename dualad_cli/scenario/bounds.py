"""Bounds on scenario files: what a reader accepts beyond the format's structure.

The decoder (``decode``) checks structure and types; this module adds the limits that keep a
hostile or broken file from hanging, exhausting memory or failing deep inside a rollout, each
reported as a ``Problem`` with its JSON path (docs/scenario-format.md, "Bounds"):

* reading: regular files only (a FIFO would block), at most ``FileBounds.max_bytes`` on disk
  and after gzip decompression (a 500 kB gzip bomb would otherwise inflate to gigabytes);
* ids and names: non-empty where they identify something, at most ``max_id_chars``
  characters, printable (no control characters, line or paragraph separators, lone
  surrogates: they break the results CSV and terminals);
* physical ranges: coordinates, times, speeds, accelerations, sizes and speed limits within
  ``PhysicalBounds`` (1e308 coordinates pass "finite" but overflow geometry);
* geometry: lanes whose centreline has a length and runs the way their boundaries run,
  polygons with an area (self-intersections are repaired where polygons are used);
* simulation (``simulation_problems``, applied by ``dualad validate`` and ``dualad run``): the
  simulator steps at 10 Hz, so a log must have 0.1 s steps and last at least 1 s.
"""

from __future__ import annotations

import gzip
import io
import os
import stat
from dataclasses import dataclass

import numpy as np

from dualad_cli.scenario.format import POLYGON_GROUPS, Problem
from dualad_cli.scenario.model import Scenario


class BoundsError(Exception):
    """A file that must not be read (too large, not a regular file); the message says why."""


@dataclass(frozen=True, slots=True)
class FileBounds:
    """Limits of a scenario file. A 150-step log with 100 agents and a city map is a few MB."""

    #: Bytes on disk and after decompression.
    max_bytes: int = 256 * 1024 * 1024
    #: Characters of a scenario, agent, lane or roadblock id (nuPlan tokens: 16 hex digits).
    max_id_chars: int = 256


@dataclass(frozen=True, slots=True)
class PhysicalBounds:
    """Ranges of physical values (SI units). Wide enough for any real log: UTM northings are
    below 1e7 m, the fastest road vehicles below 100 m/s."""

    position: float = 1e7      # |x|, |y| (m)
    time: float = 1e6          # |t| (s)
    speed: float = 150.0       # |vx|, |vy| (m/s)
    acceleration: float = 200.0  # |ax|, |ay| (m/s^2)
    heading: float = 1e3       # |heading| (rad); headings are normally wrapped to (-pi, pi]
    size: float = 100.0        # box lengths and widths, ego geometry (m)
    speed_limit: float = 100.0  # lane speed limits (m/s, 360 km/h)
    #: A lane centreline shorter than this is degenerate (m).
    min_lane_length: float = 0.01
    #: A polygon with less area is degenerate (m^2).
    min_polygon_area: float = 1e-4


@dataclass(frozen=True, slots=True)
class SimulationBounds:
    """What the simulator can step: nuPlan's 10 Hz, for at least one second."""

    dt: float = 0.1
    dt_tolerance: float = 1e-3
    min_steps: int = 11


FILE = FileBounds()
PHYSICAL = PhysicalBounds()
SIMULATION = SimulationBounds()


# =================================================================================== reading
def read_bounded(path: os.PathLike | str, bounds: FileBounds | None = None) -> bytes:
    """The bytes of a scenario file (decompressed for ``.gz``), refusing what it must not read.

    Raises BoundsError for a non-regular file or one over ``max_bytes`` (before or after
    decompression), FileNotFoundError / IsADirectoryError / OSError as ``open`` does.
    """
    bounds = bounds or FILE
    # O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer.
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(str(path))
        if not stat.S_ISREG(st.st_mode):
            raise BoundsError("not a regular file (a FIFO, socket or device); refused")
        if st.st_size > bounds.max_bytes:
            raise BoundsError(f"file is {st.st_size} bytes; at most {bounds.max_bytes} are read")
        raw = fh.read(bounds.max_bytes + 1)
    if str(path).endswith(".gz"):
        with gzip.GzipFile(fileobj=io.BytesIO(raw)) as gz:
            raw = gz.read(bounds.max_bytes + 1)
        if len(raw) > bounds.max_bytes:
            raise BoundsError(f"decompresses to more than {bounds.max_bytes} bytes; refused")
    return raw


# =================================================================================== checks
def _text_problem(value: str, what: str, required: bool, bounds: FileBounds) -> str | None:
    if not value:
        return f"{what} is empty" if required else None
    if len(value) > bounds.max_id_chars:
        return f"{what} has {len(value)} characters; at most {bounds.max_id_chars}"
    if not value.isprintable():
        bad = next(c for c in value if not c.isprintable())
        return (f"{what} holds the unprintable character U+{ord(bad):04X} (control "
                "characters, line separators and lone surrogates are not allowed)")
    return None


def scenario_problems(sc: Scenario, file: str, phys: PhysicalBounds = PHYSICAL,
                      bounds: FileBounds = FILE) -> list[Problem]:
    """Bounds a decoded scenario must meet (ids, physical ranges, geometry); [] when it does."""
    out: list[Problem] = []

    def fail(path: str, message: str) -> None:
        out.append(Problem(file, path, message))

    for path, value, what, required in (("id", sc.id, "the scenario id", True),
                                        ("scenario_type", sc.scenario_type, "the type", False)):
        msg = _text_problem(value, what, required, bounds)
        if msg:
            fail(path, msg)
    for i, tag in enumerate(sc.tags):
        msg = _text_problem(tag, "the tag", False, bounds)
        if msg:
            fail(f"tags[{i}]", msg)
    for group, ids in (("agents", sc.agents.ids), ("map.lanes", [l.id for l in sc.map.lanes])):
        for i, v in enumerate(ids):
            msg = _text_problem(v, "the id", True, bounds)
            if msg:
                fail(f"{group}[{i}].id", msg)
                break  # one per group: a generated file repeats its mistake everywhere

    def limit(path: str, values: np.ndarray, bound: float, what: str) -> None:
        a = np.abs(np.asarray(values, float))
        if a.size and not (a <= bound).all():
            idx = np.flatnonzero(~(a.reshape(-1) <= bound))
            fail(path, f"{len(idx)} {what} values beyond +-{bound:g}, e.g. "
                       f"{float(np.asarray(values, float).reshape(-1)[idx[0]]):g}")

    limit("timestamps", sc.timestamps, phys.time, "time (s)")
    e = sc.ego
    for f in ("x", "y"):
        limit(f"ego.{f}", getattr(e, f), phys.position, "position (m)")
    for f in ("vx", "vy"):
        limit(f"ego.{f}", getattr(e, f), phys.speed, "speed (m/s)")
    for f in ("ax", "ay"):
        limit(f"ego.{f}", getattr(e, f), phys.acceleration, "acceleration (m/s^2)")
    limit("ego.heading", e.heading, phys.heading, "heading (rad)")
    p = e.params
    limit("ego.params", np.array([p.width, p.front_length, p.rear_length, p.rear_axle_to_center,
                                  p.wheelbase, p.height]), phys.size, "size (m)")
    ag = sc.agents
    if ag.num_agents:
        for f in ("x", "y"):
            limit(f"agents.{f}", getattr(ag, f), phys.position, "position (m)")
        for f in ("vx", "vy"):
            limit(f"agents.{f}", getattr(ag, f), phys.speed, "speed (m/s)")
        limit("agents.heading", ag.heading, phys.heading, "heading (rad)")
        limit("agents.length", ag.length, phys.size, "size (m)")
        limit("agents.width", ag.width, phys.size, "size (m)")
    if sc.mission_goal is not None:
        limit("mission_goal", np.array(sc.mission_goal[:2]), phys.position, "position (m)")
    out.extend(_map_problems(sc, file, phys))
    return out


def _map_problems(sc: Scenario, file: str, phys: PhysicalBounds) -> list[Problem]:
    from dualad_cli.geometry import ring_polygon

    out: list[Problem] = []
    for i, lane in enumerate(sc.map.lanes):
        p = f"map.lanes[{i}]"
        pts = np.concatenate([lane.centerline, lane.left_boundary, lane.right_boundary])
        if not (np.abs(pts) <= phys.position).all():
            out.append(Problem(file, p, f"points beyond +-{phys.position:g} m"))
            continue
        if lane.speed_limit is not None and not lane.speed_limit <= phys.speed_limit:
            out.append(Problem(file, f"{p}.speed_limit", f"{lane.speed_limit:g} m/s is beyond "
                                                         f"{phys.speed_limit:g} m/s"))
        c = lane.centerline
        seg = np.hypot(*np.diff(c, axis=0).T).sum()
        if seg < phys.min_lane_length:
            out.append(Problem(file, f"{p}.centerline", f"degenerate: {seg:g} m long"))
            continue
        d = c[-1] - c[0]
        for side in ("left_boundary", "right_boundary"):
            b = getattr(lane, side)
            db = b[-1] - b[0]
            # Compared only where both are straight enough to have a direction.
            if np.hypot(*db) > 0.5 * np.hypot(*d) > 0 and float(d @ db) < 0:
                out.append(Problem(file, f"{p}.centerline", f"runs against the {side} "
                                                            "(reversed centreline or boundary)"))
                break
    rings: list[tuple[str, np.ndarray]] = []
    for group in POLYGON_GROUPS:
        rings += [(f"map.{group}[{i}]", r) for i, r in enumerate(getattr(sc.map, group))]
    rings += [(f"map.stop_lines[{i}].polygon", s.polygon) for i, s in enumerate(sc.map.stop_lines)
              if s.polygon is not None]
    for p, r in rings:
        if not (np.abs(r) <= phys.position).all():
            out.append(Problem(file, p, f"points beyond +-{phys.position:g} m"))
    if out or not rings:
        return out
    # Self-intersecting rings are common in real maps and are repaired where they are used
    # (``geometry.ring_polygon``); what is refused is a ring with no area left after repair.
    area = np.array([ring_polygon(np.asarray(r, float)).area for _, r in rings])
    for (p, _), a in zip(rings, area):
        if not a >= phys.min_polygon_area:
            out.append(Problem(file, p, f"degenerate polygon (area {a:g} m^2 after repairing "
                                        "self-intersections)"))
    return out


def simulation_problems(sc: Scenario, file: str, sim: SimulationBounds = SIMULATION
                        ) -> list[Problem]:
    """What keeps the simulator from stepping a scenario: steps other than 0.1 s, or fewer
    than ``min_steps`` steps. Logs at other rates are resampled by the importers; a file
    written by hand must be too (docs/scenario-format.md)."""
    out: list[Problem] = []
    n = sc.num_steps
    if n < sim.min_steps:
        out.append(Problem(file, "timestamps", f"{n} time steps; the simulator needs at least "
                                               f"{sim.min_steps} ({(sim.min_steps - 1) * sim.dt:g} s"
                                               f" at {1 / sim.dt:g} Hz)"))
    dt = np.diff(sc.timestamps)
    bad = np.flatnonzero(np.abs(dt - sim.dt) > sim.dt_tolerance)
    if len(bad):
        out.append(Problem(file, f"timestamps[{int(bad[0]) + 1}]",
                           f"step of {float(dt[bad[0]]):g} s ({len(bad)} steps are not "
                           f"{sim.dt:g} s): the simulator steps at {1 / sim.dt:g} Hz; resample "
                           "the log to 0.1 s steps"))
    return out


__all__ = ["FILE", "PHYSICAL", "SIMULATION", "BoundsError", "FileBounds", "PhysicalBounds",
           "SimulationBounds", "read_bounded", "scenario_problems", "simulation_problems"]
