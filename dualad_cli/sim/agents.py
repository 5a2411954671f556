"""Background agents of the closed loop: log replay (NR-CLS) and reactive IDM vehicles (R-CLS).

Both models share one small interface used by the engine:

* ``view(step) -> AgentsView``: the agents the planner sees at an iteration;
* ``advance(step, ego, dt)``: move the world from iteration ``step`` to ``step + 1``, reacting to
  the ego state *at* ``step`` (nuPlan updates the observation before appending ego_{i+1});
* ``tracks() -> Tracks``: everything recorded, with the scenario's agent columns.

The reactive model follows nuPlan's IDM agents (spec C.5) with state as arrays over agents: paths
are padded (K, G) arrays resampled at an even arc-length spacing, stored once per route change.
A step is one pass of compiled kernels (``sim.agents_kernel``): every agent's leader over every
obstacle, the IDM update, the new pose and the recorded box. Per-agent Python work happens only
at spawning, when a route is extended (once every few seconds per agent; a route held at a red
light is asked again only when a light changes) and when an agent is deleted.

Simplifications against nuPlan's sequential per-agent update, all documented where they act:

* all agents move at once and see each other's footprints from the previous step (nuPlan updates
  agents one after another, so later agents see earlier agents' new footprints);
* another agent's headway-extended footprint is its box lengthened forward along its heading by
  v * headway (nuPlan extends it along the agent's path);
* the leader search tests boxes against the path-to-go corridor in the path's Frenet frame, exact
  for a locally straight corridor; the gap is the arc-length distance from the agent's projected
  footprint front to the obstacle's nearest extent (nuPlan: polygon distance);
* the corridor is examined up to ``corridor_horizon`` ahead; the free-road gap still uses the full
  remaining path.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import shapely

from dualad_cli.errors import DualadError
from dualad_cli.geometry import Polyline, box_polygons, wrap_angle
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, EgoTrack, LightStatus, Scenario, Tracks
from dualad_cli.sim import agents_kernel as kernel
from dualad_cli.sim.agents_state import (AgentBodies, AgentPaths, AgentRoutes, EgoBox, IDMState, KernelViews,
                                         LaneLights, OpenLoopObstacles, StepState, kernel_views, lane_lights,
                                         open_loop_obstacles, rows_kept)
from dualad_cli.sim.state import AgentsView, EgoState

#: Classes replayed from the log in the reactive simulation (nuPlan idm_agents_observation.yaml:
#: open_loop_detections_types). BICYCLE is neither reactive nor open-loop, so it is absent.
OPEN_LOOP_KINDS = (AgentKind.PEDESTRIAN, AgentKind.BARRIER, AgentKind.CZONE_SIGN,
                   AgentKind.TRAFFIC_CONE, AgentKind.GENERIC_OBJECT)


@dataclass(frozen=True, slots=True)
class IDMAgentsConfig:
    """Constants of the reactive agents, with their source.

    nuPlan: ``nuplan/planning/script/config/simulation/observation/idm_agents_observation.yaml``
    and ``.../observation/idm/idm_policy.py``, ``idm_agent.py``.
    """

    #: Target speed when the lane has no speed limit (nuPlan: 10 m/s).
    target_velocity: float = 10.0
    #: IDM minimum gap s0 (nuPlan: 1.0 m).
    min_gap_to_lead_agent: float = 1.0
    #: IDM time headway T (nuPlan: 1.5 s).
    headway_time: float = 1.5
    #: IDM maximum acceleration a (nuPlan: 1.0 m/s^2).
    accel_max: float = 1.0
    #: IDM comfortable deceleration b, also the braking clip (nuPlan: 2.0 m/s^2).
    decel_max: float = 2.0
    #: IDM acceleration exponent (nuPlan idm_policy.py: 4).
    exponent: float = 4.0
    #: Route is extended while less than this + v_target * headway is left (nuPlan: 20 m).
    minimum_path_length: float = 20.0
    #: Agents farther than this from the ego centre are deleted for good (nuPlan: 100 m).
    radius: float = 100.0
    #: Length of an agent's route deque (nuPlan idm_agent.py: 5 segments).
    max_route_segments: int = 5
    #: Arc-length spacing of the resampled agent paths (ours: 1 m keeps corner cutting < 1 cm
    #: for lane radii above 10 m).
    path_resolution: float = 1.0
    #: Every n-th path point bounds the corridor segments of the leader search (ours: 2 m chords).
    corridor_stride: int = 2
    #: How far along the path-to-go obstacles are searched (ours; nuPlan: the whole path-to-go).
    corridor_horizon: float = 120.0
    #: Skip the corridor test of an obstacle that cannot pass it: its centre lies farther than
    #: half_w + its circumradius outside the corridor's bounding box (ours; exact, it only saves
    #: work; False tests every agent x obstacle pair).
    leader_prefilter: bool = True
    #: Slack (m) of that bound against rounding; it only ever tests more pairs (ours).
    prefilter_slack: float = 1e-6

    def __post_init__(self) -> None:
        if self.path_resolution <= 0.0 or self.corridor_stride < 1:
            raise DualadError("IDM agents: path_resolution must be > 0 and corridor_stride >= 1, got "
                              f"{self.path_resolution} and {self.corridor_stride}")


class AgentModel(Protocol):
    def view(self, step: int) -> AgentsView: ...

    def advance(self, step: int, ego: EgoState, dt: float) -> None: ...

    def tracks(self) -> Tracks: ...


class LogReplayAgents:
    """Non-reactive agents (spec C.6): every class replayed from the log; they ignore the ego."""

    def __init__(self, scenario: Scenario, num_samples: int):
        self._log = log = scenario.agents
        self._num_samples = num_samples
        self._views: dict[bytes, tuple] = {}
        # x, y, heading, vx, vy side by side (T, 5, N): a run's views are one gather, not five.
        self._dynamic = np.stack([log.x, log.y, log.heading, log.vx, log.vy], axis=1)
        # The steps where the set of visible agents changes (a run of steps between two such
        # starts sees the same columns): (R,) increasing, the first 0.
        valid = log.valid
        changes = np.flatnonzero((valid[1:] != valid[:-1]).any(1)) + 1 if valid.shape[0] else np.empty(0, np.int64)
        self._run_starts = np.concatenate([[0], changes]).astype(np.int64)
        self._run: tuple[int, int, np.ndarray, np.ndarray, tuple] | None = None

    def _run_of(self, step: int) -> tuple[int, int, np.ndarray, np.ndarray, tuple]:
        """(first step, end step, columns (M,), poses (end - first, 5, M), static fields) of the
        run of steps with the visible columns of ``step``: one gather serves the whole run."""
        starts = self._run_starts
        r = int(np.searchsorted(starts, step, side="right")) - 1
        first = int(starts[r])
        end = int(starts[r + 1]) if r + 1 < starts.size else self._dynamic.shape[0]
        idx = np.flatnonzero(self._log.valid[first])
        block = self._dynamic[first:end][:, :, idx]
        return first, end, idx, block, _static_fields(self._views, self._log, idx)

    def view(self, step: int) -> AgentsView:
        run = self._run
        if run is None or not run[0] <= step < run[1]:
            if not 0 <= step < self._dynamic.shape[0]:
                raise IndexError(f"step {step} outside the log's {self._dynamic.shape[0]} steps")
            run = self._run = self._run_of(step)
        first, _, idx, block, (ids, kind, length, width) = run
        x, y, heading, vx, vy = block[step - first]
        return AgentsView(index=idx, ids=ids, kind=kind, x=x, y=y, heading=heading, vx=vx, vy=vy,
                          length=length, width=width)

    def advance(self, step: int, ego: EgoState, dt: float) -> None:
        """Nothing to do: the log already holds every future state."""

    def tracks(self) -> Tracks:
        return self._log.sliced(slice(0, self._num_samples))


def _agents_view(cache: dict[bytes, tuple], log: Tracks, idx: np.ndarray, x, y, heading, vx, vy
                 ) -> AgentsView:
    """An ``AgentsView`` of columns ``idx``; ids, kinds and sizes are built once per set of
    visible columns (it changes only when an agent appears or leaves), not at every step."""
    ids, kind, length, width = _static_fields(cache, log, idx)
    return AgentsView(index=idx, ids=ids, kind=kind, x=x, y=y, heading=heading, vx=vx, vy=vy,
                      length=length, width=width)


def _static_fields(cache: dict[bytes, tuple], log: Tracks, idx: np.ndarray) -> tuple:
    """(ids, kind, length, width) of columns ``idx``, built once per set of columns (read-only
    arrays: shared by every view with these columns)."""
    key = idx.tobytes()
    static = cache.get(key)
    if static is None:
        static = (tuple(log.ids[i] for i in idx.tolist()), log.kind[idx], log.length[idx], log.width[idx])
        for arr in static[1:]:
            arr.setflags(write=False)
        cache[key] = static
    return static


# ----------------------------------------------------------------------------------- map cache
class _LaneCache:
    """Per-map data of the reactive agents: resampled baselines, curvature at the lane start."""

    def __init__(self, map_index: MapIndex, spacing: float):
        self.paths: list[Polyline] = [_resampled(b.xy, spacing) for b in map_index.baselines]
        self.start_curvature = np.array([_start_curvature(p) for p in self.paths])
        self.outgoing: list[np.ndarray] = [
            np.array([map_index.index_of[s] for s in map_index.outgoing[lid]], dtype=int)
            for lid in map_index.lane_ids
        ]
        self.dead_end = np.array([o.size == 0 for o in self.outgoing], dtype=bool)
        self.stop_lines: dict[int, np.ndarray] = {}
        for sl in map_index.map.stop_lines:
            if sl.lane_connector_id in map_index.index_of:
                idx = map_index.index_of[sl.lane_connector_id]
                prev = self.stop_lines.get(idx)
                pts = np.asarray(sl.polygon, dtype=float).reshape(-1, 2)
                self.stop_lines[idx] = pts if prev is None else np.vstack([prev, pts])
        # Every path padded with its last point to the longest one, once per map, so that the
        # paths of any set of lanes are one gather: points ``xy`` (L, G, 2) and ``z`` (L, G)
        # complex, arc lengths ``s`` and headings ``hd`` (L, G), point counts ``n`` (L,).
        self.n = np.array([len(p.s) for p in self.paths], dtype=np.int64)
        g = int(self.n.max()) if self.n.size else 2
        self.xy = np.empty((self.n.size, g, 2))
        self.s = np.empty((self.n.size, g))
        self.hd = np.empty((self.n.size, g))
        for q, p in enumerate(self.paths):
            m = len(p.s)
            self.xy[q, :m], self.xy[q, m:] = p.xy, p.xy[-1]
            self.s[q, :m], self.s[q, m:] = p.s, p.s[-1]
            self.hd[q, :m], self.hd[q, m:] = p.heading, p.heading[-1]
        self.z = self.xy[..., 0] + 1j * self.xy[..., 1]

    def _padded(self, lanes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Points (Q, G, 2), arc lengths (Q, G), headings (Q, G) and point counts (Q,) of the
        paths of ``lanes`` (Q,), each padded with its last point (G: the longest of them)."""
        n = self.n[lanes]
        g = int(n.max())
        return self.xy[lanes, :g], self.s[lanes, :g], self.hd[lanes, :g], n

    def project(self, lanes: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length (m) and nearest-segment heading (rad) of points (Q, 2), each projected
        onto the path of its lane ``lanes`` (Q,). Same rule as ``Polyline.project`` (every
        segment, parameter clamped, first nearest wins), batched over the Q pairs
        (``agents_kernel.project``)."""
        s_out, hd_out = np.empty(len(lanes)), np.empty(len(lanes))
        kernel.project(self.xy, self.s, self.hd, self.n, np.asarray(lanes, dtype=np.int64),
                       np.ascontiguousarray(points, dtype=float), s_out, hd_out)
        return s_out, hd_out

    def interpolate(self, lanes: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses x, y, heading (Q,) at arc lengths ``s`` (Q,) on the paths of ``lanes`` (Q,);
        same rule as ``Polyline.interpolate`` (clamped; the segment at or before s)."""
        xy, ps, hd, n = self._padded(lanes)
        rows = np.arange(len(lanes))
        s = np.clip(s, 0.0, ps[rows, n - 1])
        i = np.clip(np.sum(ps <= s[:, None], axis=1) - 1, 0, n - 2)
        seg = ps[rows, i + 1] - ps[rows, i]
        f = np.where(seg > 0, (s - ps[rows, i]) / np.where(seg > 0, seg, 1.0), 0.0)
        p = xy[rows, i] + f[:, None] * (xy[rows, i + 1] - xy[rows, i])
        return p[:, 0], p[:, 1], hd[rows, i]


#: Lane tables by map and spacing: a memo of a pure function of the (immutable) map, held weakly
#: by the map, so it lives exactly as long as the map and carries no state of a job or a run;
#: it stays process-wide (not in the worker's resources) for that reason.
_CACHES: "weakref.WeakKeyDictionary[MapIndex, dict[float, _LaneCache]]" = weakref.WeakKeyDictionary()


def _lane_cache(map_index: MapIndex, spacing: float) -> _LaneCache:
    per_map = _CACHES.setdefault(map_index, {})
    if spacing not in per_map:
        per_map[spacing] = _LaneCache(map_index, spacing)
    return per_map[spacing]


def _resampled(xy: np.ndarray, spacing: float) -> Polyline:
    """The polyline resampled at arc lengths 0, spacing, 2 spacing ..., its length (ends kept)."""
    line = Polyline.from_xy(xy)
    length = line.length
    n = int(math.ceil(length / spacing)) + 1
    s = np.minimum(np.arange(n) * spacing, length)
    if n > 2 and length - s[-2] < 1e-6:
        s = s[:-1]
    return Polyline.from_xy(line.interpolate(s)[:, :2])


def _start_curvature(path: Polyline) -> float:
    """Curvature (1/m) at arc length 0: heading change over the first two segments."""
    if len(path.s) < 3:
        return 0.0
    ds = 0.5 * (path.s[2] - path.s[0])
    return float(wrap_angle(path.heading[1] - path.heading[0]) / max(ds, 1e-6))


# ----------------------------------------------------------------------------------- reactive
class ReactiveAgents:
    """nuPlan's IDM agents (spec C.5) on padded path arrays, ready when built (agents spawned
    and recorded at step 0).

    The per-agent state is six values over the K live agents (deleted agents are dropped from
    every array, so no step spends work on them): ``bodies`` (columns and box sizes), ``idm``
    (progress, speed, headway extension, desired speed), ``paths`` (padded (K, G) path rows),
    ``routes`` (route deque, stop lines, blocked epochs), ``flat`` (the kernels' flat views of
    paths and routes) and ``now`` (the step's pose and leaders), all defined with their shapes
    and units in ``sim.agents_state``. A step is one pass of the compiled kernels
    (``agents_kernel``), which take the fields of these values as flat arrays.
    """

    __slots__ = ("cfg", "map_index", "lanes", "_log", "_num_samples", "_rec", "_valid", "_views",
                 "_ego", "_obstacles", "_lights", "_win_offsets",
                 "bodies", "idm", "paths", "routes", "flat", "now")

    cfg: IDMAgentsConfig
    map_index: MapIndex
    #: The map's lane tables at ``cfg.path_resolution`` (shared by every model on this map).
    lanes: _LaneCache
    #: The scenario's agents (N columns) and the number of recorded samples S.
    _log: Tracks
    _num_samples: int
    #: Recorded tracks (S, 5, N) = x, y, heading, vx, vy and their validity (S, N): open-loop
    #: classes straight from the log, the rest written by the agents; one fancy assignment
    #: records a whole step.
    _rec: np.ndarray
    _valid: np.ndarray
    #: Static parts of the views, by set of visible columns (``_agents_view``).
    _views: dict[bytes, tuple]
    _ego: EgoBox
    _obstacles: OpenLoopObstacles
    _lights: LaneLights
    #: Flat-index offsets (H,) int64 of the corridor window's points ahead of an agent.
    _win_offsets: np.ndarray
    #: Per agent (K live agents): log columns and box sizes; progress, speed, headway extension
    #: and desired speed; padded path rows (K, G); route deque; the kernels' flat views of
    #: paths and routes; the step's pose and leaders.
    bodies: AgentBodies
    idm: IDMState
    paths: AgentPaths
    routes: AgentRoutes
    flat: KernelViews
    now: StepState

    def __init__(self, scenario: Scenario, map_index: MapIndex, num_samples: int,
                 cfg: IDMAgentsConfig | None = None):
        self.cfg = cfg = cfg or IDMAgentsConfig()
        self.map_index = map_index
        self.lanes = _lane_cache(map_index, cfg.path_resolution)
        log = scenario.agents
        self._log = log
        s = num_samples
        self._num_samples = s
        params = scenario.ego.params
        self._ego = EgoBox(0.5 * params.length, 0.5 * params.width, params.rear_axle_to_center)

        open_loop = np.isin(log.kind, np.array([int(k) for k in OPEN_LOOP_KINDS]))
        self._valid = log.valid[:s] & open_loop[None, :]
        rec = np.stack([log.x[:s], log.y[:s], log.heading[:s], log.vx[:s], log.vy[:s]], 1)
        self._rec = np.where(self._valid[:, None, :], rec, 0.0)
        self._views = {}

        self._obstacles = open_loop_obstacles(log, open_loop)
        self._lights = lane_lights(scenario.traffic_lights, map_index)

        h = max(1, int(math.ceil(cfg.corridor_horizon / (cfg.path_resolution * cfg.corridor_stride))))
        self._win_offsets = cfg.corridor_stride * np.arange(1, h + 1, dtype=np.int64)
        self._spawn(scenario.ego, open_loop)
        if num_samples > 0:
            self._write(0)

    # ------------------------------------------------------------------------------ spawning
    def _spawn(self, ego: EgoTrack, open_loop: np.ndarray) -> None:
        """Place every VEHICLE valid at step 0 on its lane (spec C.5 "Spawning").

        The starting segment is a lane containing the centre, else a lane connector containing
        it; among several, the one whose nearest baseline heading is closest to the agent's
        (wrapped difference: nuPlan takes the plain absolute difference, which picks the
        opposite lane for headings near +-pi). Our maps do not always have intersection
        polygons, so a connector is used whenever no lane contains the centre. The snapped box
        must not intersect the ego's initial box, an open-loop object (``open_loop`` (N,) bool)
        at step 0, or an already spawned agent. All projections and intersection tests are
        batched; only the first-come-first-served choice runs in Python, on precomputed overlaps.
        """
        cfg, log, mi, lanes = self.cfg, self._log, self.map_index, self.lanes
        p = ego.params
        cols = np.flatnonzero((log.kind == int(AgentKind.VEHICLE)) & log.valid[0])
        centres = np.stack([log.x[0, cols], log.y[0, cols]], -1)
        containing = mi.lanes_containing(centres) if cols.size else []
        pair_agent: list[int] = []
        pair_lane: list[int] = []
        for r, cand in enumerate(containing):
            use = [l for l in cand if not mi.is_connector[l]] or [l for l in cand if mi.is_connector[l]]
            pair_agent.extend([r] * len(use))
            pair_lane.extend(use)

        chosen: list[tuple[int, int, float, float]] = []  # (column, lane, progress, speed)
        if pair_lane:
            pa, pl = np.array(pair_agent), np.array(pair_lane)
            s_proj, hd = lanes.project(pl, centres[pa])
            diff = np.abs(wrap_angle(hd - log.heading[0, cols[pa]]))
            # The first candidate with the smallest difference wins (nuPlan's strict "<").
            best: dict[int, int] = {}
            for q, (r, d) in enumerate(zip(pair_agent, diff.tolist())):
                if r not in best or d < diff[best[r]]:
                    best[r] = q
            rows_c = np.array(sorted(best))
            qs = np.array([best[r] for r in rows_c])
            x, y, h = lanes.interpolate(pl[qs], s_proj[qs])
            c = cols[rows_c]
            boxes = box_polygons(x, y, h, log.length[c], log.width[c])
            ecx, ecy = ego.center_xy[0]
            fixed = [box_polygons(ecx, ecy, ego.heading[0], p.length, p.width)]
            ol0 = np.flatnonzero(open_loop & log.valid[0])
            if ol0.size:
                fixed.extend(box_polygons(log.x[0, ol0], log.y[0, ol0], log.heading[0, ol0],
                                          log.length[ol0], log.width[ol0]))
            hit_b, _ = shapely.STRtree(np.array(fixed, dtype=object)).query(boxes, predicate="intersects")
            blocked = np.zeros(len(boxes), dtype=bool)
            blocked[hit_b] = True
            qa, qb = shapely.STRtree(boxes).query(boxes, predicate="intersects")
            overlaps: list[list[int]] = [[] for _ in range(len(boxes))]
            for i, j in zip(qa.tolist(), qb.tolist()):
                if j < i:
                    overlaps[i].append(j)
            taken = np.zeros(len(boxes), dtype=bool)
            ego_speed = float(np.hypot(ego.vx[0], ego.vy[0]))
            for i, (col, q) in enumerate(zip(c.tolist(), qs.tolist())):
                if blocked[i] or any(taken[j] for j in overlaps[i]):
                    continue
                taken[i] = True
                speed = float(np.hypot(log.vx[0, col], log.vy[0, col]))
                chosen.append((col, int(pl[q]), float(s_proj[q]), ego_speed if math.isnan(speed) else speed))

        k = len(chosen)
        agent_cols = np.array([c[0] for c in chosen], dtype=int)
        length = log.length[agent_cols].astype(float)
        width = log.width[agent_cols].astype(float)
        self.bodies = AgentBodies(agent_cols, length, width, 0.5 * length, 0.5 * width)
        limits = mi.speed_limits[[c[1] for c in chosen]] if k else np.zeros(0)
        self.idm = IDMState(progress=np.array([c[2] for c in chosen], dtype=float),
                            v=np.array([c[3] for c in chosen], dtype=float), extension=np.zeros(k),
                            v_target=np.where(np.isfinite(limits) & (limits > 0), limits, cfg.target_velocity))
        # Every path is its starting lane's: one gather from the map's padded paths.
        first = np.array([c[1] for c in chosen], dtype=np.int64)
        route = np.full((k, cfg.max_route_segments), -1, dtype=int)
        route[:, 0] = first
        self.routes = AgentRoutes(route, np.full((k, cfg.max_route_segments), np.nan), np.full(k, -1))
        g = int(lanes.n[first].max()) if k else 2
        n = lanes.n[first]
        ps = np.ascontiguousarray(lanes.s[first, :g])
        ph = np.ascontiguousarray(lanes.hd[first, :g])
        self.paths = AgentPaths(np.ascontiguousarray(lanes.z[first, :g]), np.exp(1j * ph), ps, ph, n,
                                ps[np.arange(k), n - 1] if k else np.zeros(0))
        self._route_changed()

    # ------------------------------------------------------------------------------ paths
    def _set_path(self, row: int, path: Polyline) -> None:
        """Store a resampled path in row ``row``; pad with its last point; grow G when needed."""
        g = self.paths.z.shape[1]
        if len(path.s) > g:
            self.paths = self.paths.widened(len(path.s) - g + 32)
        self.paths.store(row, path)

    def _route_changed(self) -> None:
        """Refresh everything derived from the paths and routes (after spawning, extension or
        deletion): the desired speeds, the kernels' views, the step buffers, and the pose."""
        cfg, idm, routes = self.cfg, self.idm, self.routes
        k = routes.lanes.shape[0]
        last = routes.lanes[np.arange(k), np.sum(routes.lanes >= 0, axis=1) - 1]
        lim = self.map_index.speed_limits[last] if k else np.zeros(0)
        np.copyto(idm.v_target, lim, where=np.isfinite(lim) & (lim > 0))
        # Never extend a route ending in a dead end: no outgoing lane can ever be appended,
        # whatever the lights.
        need = np.where(self.lanes.dead_end[last], -np.inf, cfg.minimum_path_length + idm.v_target * cfg.headway_time)
        self.flat = kernel_views(self.paths, routes, need, self._lights)
        self.now = StepState.zeros(k)
        self._pose()

    def _pose(self) -> None:
        """Centre pose of every agent at its progress clamped to its path, into ``now``
        (``agents_kernel.pose``)."""
        f, now = self.flat, self.now
        kernel.pose(self.idm.progress, self.paths.length, float(self.cfg.path_resolution), f.off, f.imax,
                    f.z, f.s, f.heading, f.u, f.seg_len, f.seg_dz,
                    now.cz, now.u, now.heading, now.j, now.p, now.togo)

    def _extend_routes(self, next_step: int) -> None:
        """Append outgoing segments while less than min_path_length + v_target T is left.

        Candidates: connectors with a light only if GREEN at the next step, edges without a
        light always (they cannot be RED); the straightest (smallest |curvature at 0|) wins. The
        path is rebuilt from the current progress, which becomes 0 (nuPlan idm_agent.py).
        """
        cfg, routes, idm = self.cfg, self.routes, self.idm
        togo, need = self.now.togo, self.flat.need
        if not kernel.needs_route(togo, need):  # the common case
            return
        epoch = int(self._lights.epoch[min(next_step, self._lights.epoch.size - 1)])
        rows = np.flatnonzero((togo < need) & (routes.blocked != epoch))
        if rows.size == 0:
            return
        status = self._lane_status(next_step)
        appended = False
        for row in rows.tolist():
            first = True
            while True:
                last = routes.lanes[row, routes.lanes[row] >= 0][-1]
                cand = self.lanes.outgoing[last]
                if cand.size:
                    lit = self._lights.has_light[cand]
                    ok = np.where(lit, status[cand] == LightStatus.GREEN, status[cand] != LightStatus.RED)
                    cand = cand[ok]
                if cand.size == 0:
                    if first:  # nothing changed: the same lights give the same answer
                        routes.blocked[row] = epoch
                    break
                first = False
                nxt = int(cand[np.argmin(np.abs(self.lanes.start_curvature[cand]))])
                self._append_segment(row, nxt)
                appended = True
                if self.paths.length[row] - idm.progress[row] >= (
                        cfg.minimum_path_length + idm.v_target[row] * cfg.headway_time):
                    break
        # v_target of the new last segments applies from this step's IDM on, as in nuPlan. An
        # agent at a dead end asks again at every step; it changes nothing, so nothing is rebuilt.
        if appended:
            self._route_changed()

    def _append_segment(self, row: int, lane: int) -> None:
        """Path := path-to-go from the current progress + the lane's baseline; progress := 0."""
        paths, routes, idm = self.paths, self.routes, self.idm
        n = paths.n[row]
        p = float(np.clip(idm.progress[row], 0.0, paths.s[row, n - 1]))
        zs, ss = paths.z[row, :n], paths.s[row, :n]
        ahead = ss > p
        start = np.array([[np.interp(p, ss, zs.real), np.interp(p, ss, zs.imag)]])
        old = np.vstack([start, np.stack([zs.real[ahead], zs.imag[ahead]], -1)])
        seg = self.lanes.paths[lane]
        togo = float(ss[n - 1] - p)
        path = _resampled(np.vstack([old, seg.xy]), self.cfg.path_resolution)
        # Route deque: drop the oldest segment when full; arc lengths shift by -p.
        route, stop_s = routes.lanes[row], routes.stop_s[row] - p
        used = int(np.sum(route >= 0))
        if used == len(route):
            route[:-1], stop_s[:-1] = route[1:].copy(), stop_s[1:].copy()
            used -= 1
        route[used] = lane
        stop_s[used] = self._stop_line_s(lane, togo, path) if self.map_index.is_connector[lane] else np.nan
        routes.stop_s[row] = stop_s
        routes.blocked[row] = -1
        self._set_path(row, path)
        idm.progress[row] = 0.0

    def _stop_line_s(self, lane: int, entry_s: float, path: Polyline) -> float:
        """Arc length of a connector's stop line on the path: its nearest vertex, else the entry."""
        pts = self.lanes.stop_lines.get(lane)
        if pts is None:
            return entry_s
        s, d, _ = path.project(pts)
        near = np.abs(d) < 0.5 * self.cfg.minimum_path_length
        return float(min(np.min(s[near]), entry_s)) if near.any() else entry_s

    def _lane_status(self, step: int) -> np.ndarray:
        """LightStatus per lane at ``step``; lanes without a light get -1."""
        return self._lights.status[min(step, self._lights.status.shape[0] - 1)][self._lights.slot]

    def _drop(self, keep: np.ndarray) -> None:
        """Delete agents for good (nuPlan removes them from the agent manager)."""
        self.bodies, self.idm = rows_kept(self.bodies, keep), rows_kept(self.idm, keep)
        self.paths, self.routes = rows_kept(self.paths, keep), rows_kept(self.routes, keep)
        self._route_changed()

    # ------------------------------------------------------------------------------ stepping
    def advance(self, step: int, ego: EgoState, dt: float) -> None:
        """Move the agents from iteration ``step`` to ``step + 1``, reacting to ego at ``step``.

        Python handles the rare events (deletion, route extension); the per-step work is one
        pass of the compiled kernels (``_step``)."""
        nxt = step + 1
        if self.bodies.cols.size:
            d = self._ego.rear_to_center
            c, s = math.cos(ego.heading), math.sin(ego.heading)
            ecz = complex(ego.x + d * c, ego.y + d * s)
            if kernel.farthest(self.now.cz, ecz) > self.cfg.radius:
                self._drop(np.abs(self.now.cz - ecz) <= self.cfg.radius)
        if self.bodies.cols.size:
            self._extend_routes(nxt)
            self._step(nxt, ecz, complex(c, s), math.hypot(ego.vx, ego.vy), dt)
        if nxt < self._num_samples:
            self._write(nxt)

    def _step(self, nxt: int, ecz: complex, eu: complex, e_speed: float, dt: float) -> None:
        """Leaders (spec C.5 step 3), IDM update and new pose of every agent.

        Obstacles: the ego box at this step (centre ``ecz``, heading unit ``eu``), the other
        agents' headway-extended boxes from the previous step, open-loop objects at the next
        step, and RED stop lines on the route. An obstacle is a leader when its box meets the
        path-to-go corridor (+-width/2); the nearest one by gap wins. Without one, the free
        road: (remaining path, 0, l_rear = length/2). ``now.gap`` (K,) (gap - l_rear, m) and
        ``now.v_lead`` (K,) (m/s) keep the leaders of the step.
        """
        cfg, ob, lights = self.cfg, self._obstacles, self._lights
        b, idm, f, now = self.bodies, self.idm, self.flat, self.now
        t_ol = min(nxt, ob.z.shape[0] - 1)
        kernel.leaders(ecz, eu, e_speed, self._ego.half_length, self._ego.half_width,
                       now.cz, now.u, idm.v, idm.extension, b.half_length, b.half_width,
                       now.togo, now.p, now.j, f.ilast, f.z, f.s,
                       self._win_offsets, t_ol, ob.z, ob.u, ob.valid,
                       ob.half_length, ob.half_width, self.routes.stop_s,
                       lights.status[min(nxt, lights.status.shape[0] - 1)], f.route_slot,
                       f.route_lit, cfg.leader_prefilter, cfg.prefilter_slack, now.gap, now.v_lead)
        kernel.idm(now.gap, now.v_lead, idm.v, idm.v_target, idm.progress, idm.extension, dt,
                   cfg.min_gap_to_lead_agent, cfg.headway_time, cfg.accel_max, cfg.decel_max, cfg.exponent)
        self._pose()

    def _write(self, step: int) -> None:
        """Record the agents' boxes at ``step``: path pose, velocity v (cos, sin) heading."""
        if self.bodies.cols.size:
            now = self.now
            kernel.record(self._rec, self._valid, step, self.bodies.cols, now.cz, now.heading, now.u, self.idm.v)

    # ------------------------------------------------------------------------------ output
    def view(self, step: int) -> AgentsView:
        idx = np.flatnonzero(self._valid[step])
        r = self._rec[step][:, idx]
        return _agents_view(self._views, self._log, idx, r[0], r[1], r[2], r[3], r[4])

    def tracks(self) -> Tracks:
        log = self._log
        x, y, h, vx, vy = (np.ascontiguousarray(self._rec[:, f]) for f in range(5))
        return Tracks(ids=log.ids, kind=log.kind, x=x, y=y, heading=h, vx=vx, vy=vy,
                      length=log.length, width=log.width, valid=self._valid)
