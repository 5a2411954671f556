"""Background agents of the closed loop: log replay (NR-CLS) and reactive IDM vehicles (R-CLS).

Both models share one small interface used by the engine:

* ``view(step) -> AgentsView``: the agents the planner sees at an iteration;
* ``advance(step, ego, dt)``: move the world from iteration ``step`` to ``step + 1``, reacting to
  the ego state *at* ``step`` (nuPlan updates the observation before appending ego_{i+1});
* ``tracks() -> Tracks``: everything recorded, with the scenario's agent columns.

The reactive model follows nuPlan's IDM agents (spec C.5) with state as arrays over agents: paths
are padded (K, G) arrays resampled at an even arc-length spacing, and one step is a fixed number of
array operations whatever the number of agents. Per-agent Python work happens only at spawning and
when a route is extended (once every few seconds per agent).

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

from dualad_cli.geometry import Polyline, box_polygons, wrap_angle
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, LightStatus, Scenario, Tracks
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


class AgentModel(Protocol):
    def view(self, step: int) -> AgentsView: ...

    def advance(self, step: int, ego: EgoState, dt: float) -> None: ...

    def tracks(self) -> Tracks: ...


class LogReplayAgents:
    """Non-reactive agents (spec C.6): every class replayed from the log; they ignore the ego."""

    def __init__(self, scenario: Scenario, num_samples: int):
        self._log = scenario.agents
        self._num_samples = num_samples

    def view(self, step: int) -> AgentsView:
        return AgentsView.from_tracks(self._log, step)

    def advance(self, step: int, ego: EgoState, dt: float) -> None:
        """Nothing to do: the log already holds every future state."""

    def tracks(self) -> Tracks:
        return self._log.sliced(slice(0, self._num_samples))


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
        self.stop_lines: dict[int, np.ndarray] = {}
        for sl in map_index.map.stop_lines:
            if sl.lane_connector_id in map_index.index_of:
                idx = map_index.index_of[sl.lane_connector_id]
                prev = self.stop_lines.get(idx)
                pts = np.asarray(sl.polygon, dtype=float).reshape(-1, 2)
                self.stop_lines[idx] = pts if prev is None else np.vstack([prev, pts])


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
    """nuPlan's IDM agents (spec C.5) on padded path arrays. K = spawned vehicles.

    State per agent k: path row (points ``px, py`` (K, G), arc length ``ps``, segment heading
    ``ph``), ``progress`` (m along the path), ``v`` (m/s), ``v_target``, ``extension`` (the
    headway extension v T of the footprint stored at the last step), ``active`` (not deleted),
    route deque ``route`` (K, R) lane indices with each segment's stop-line arc length
    ``stop_s`` (K, R) (NaN for lanes), in the current path's coordinates.
    """

    def __init__(self, scenario: Scenario, map_index: MapIndex, num_samples: int,
                 cfg: IDMAgentsConfig | None = None):
        self.cfg = cfg = cfg or IDMAgentsConfig()
        self.scenario = scenario
        self.map_index = map_index
        self.lanes = _lane_cache(map_index, cfg.path_resolution)
        log = scenario.agents
        self._log = log
        s = num_samples
        n = log.num_agents
        self._num_samples = s

        # Recorded tracks (S, N): open-loop classes straight from the log, the rest invalid.
        self._open_loop = np.isin(log.kind, np.array([int(k) for k in OPEN_LOOP_KINDS]))
        self._valid = log.valid[:s] & self._open_loop[None, :]
        self._x = np.where(self._valid, log.x[:s], 0.0)
        self._y = np.where(self._valid, log.y[:s], 0.0)
        self._h = np.where(self._valid, log.heading[:s], 0.0)
        self._vx = np.where(self._valid, log.vx[:s], 0.0)
        self._vy = np.where(self._valid, log.vy[:s], 0.0)
        self._ol_cols = np.flatnonzero(self._open_loop)

        # Traffic lights by lane index: column into TrafficLights.status, -1 without a light.
        tl = scenario.traffic_lights
        self._light_col = np.full(len(map_index.lanes), -1, dtype=int)
        for c, cid in enumerate(tl.lane_connector_ids):
            if cid in map_index.index_of:
                self._light_col[map_index.index_of[cid]] = c
        self._lights = tl.status
        self._has_light = self._light_col >= 0

        self._spawn()
        if num_samples > 0:
            self._write(0)

    # ------------------------------------------------------------------------------ spawning
    def _spawn(self) -> None:
        """Place every VEHICLE valid at step 0 on its lane (spec C.5 "Spawning").

        The starting segment is a lane containing the centre, else a lane connector containing
        it; among several, the one whose nearest baseline heading is closest to the agent's
        (wrapped difference: nuPlan takes the plain absolute difference, which picks the
        opposite lane for headings near +-pi). Our maps do not always have intersection
        polygons, so a connector is used whenever no lane contains the centre. The snapped box
        must not intersect the ego's initial box, an open-loop object at step 0, or an already
        spawned agent.
        """
        cfg, log, mi = self.cfg, self._log, self.map_index
        ego = self.scenario.ego
        p = ego.params
        cols = np.flatnonzero((log.kind == int(AgentKind.VEHICLE)) & log.valid[0])
        centres = np.stack([log.x[0, cols], log.y[0, cols]], -1)
        containing = mi.lanes_containing(centres) if cols.size else []
        ecx, ecy = ego.center_xy[0]
        occupied = [box_polygons(ecx, ecy, ego.heading[0], p.length, p.width)]
        ol0 = np.flatnonzero(self._open_loop & log.valid[0])
        if ol0.size:
            occupied.extend(box_polygons(log.x[0, ol0], log.y[0, ol0], log.heading[0, ol0],
                                         log.length[ol0], log.width[ol0]))
        ego_speed = float(np.hypot(ego.vx[0], ego.vy[0]))

        chosen: list[tuple[int, int, float, float]] = []  # (column, lane, progress, speed)
        for col, centre, cand in zip(cols, centres, containing):
            lanes = [l for l in cand if not mi.is_connector[l]] or [l for l in cand if mi.is_connector[l]]
            if not lanes:
                continue
            best, best_diff, best_s = -1, math.inf, 0.0
            for l in lanes:
                path = self.lanes.paths[l]
                sk, _, k = path.project(centre[None])
                diff = abs(float(wrap_angle(path.heading[k[0]] - log.heading[0, col])))
                if diff < best_diff:
                    best, best_diff, best_s = l, diff, float(sk[0])
            x, y, hd = self.lanes.paths[best].interpolate(best_s)
            poly = box_polygons(x, y, hd, log.length[col], log.width[col])
            if np.any(shapely.intersects(poly, np.array(occupied, dtype=object))):
                continue
            occupied.append(poly)
            speed = float(np.hypot(log.vx[0, col], log.vy[0, col]))
            chosen.append((int(col), best, best_s, ego_speed if math.isnan(speed) else speed))

        k = len(chosen)
        self.cols = np.array([c[0] for c in chosen], dtype=int)
        self.length = log.length[self.cols].astype(float)
        self.width = log.width[self.cols].astype(float)
        self.progress = np.array([c[2] for c in chosen], dtype=float)
        self.v = np.array([c[3] for c in chosen], dtype=float)
        limits = self.map_index.speed_limits[[c[1] for c in chosen]] if k else np.zeros(0)
        self.v_target = np.where(np.isfinite(limits) & (limits > 0), limits, cfg.target_velocity)
        self.extension = np.zeros(k)
        self.active = np.ones(k, dtype=bool)
        self.route = np.full((k, cfg.max_route_segments), -1, dtype=int)
        self.stop_s = np.full((k, cfg.max_route_segments), np.nan)
        g = max([len(self.lanes.paths[c[1]].s) for c in chosen], default=2)
        self.px = np.zeros((k, g))
        self.py = np.zeros((k, g))
        self.ps = np.zeros((k, g))
        self.ph = np.zeros((k, g))
        self.npts = np.zeros(k, dtype=int)
        self._plen = np.zeros(k)
        for row, c in enumerate(chosen):
            self.route[row, 0] = c[1]
            self._set_path(row, self.lanes.paths[c[1]])
        self._pose()

    # ------------------------------------------------------------------------------ paths
    def _set_path(self, row: int, path: Polyline) -> None:
        """Store a resampled path in row ``row``; pad with its last point; grow G when needed."""
        n = len(path.s)
        if n > self.px.shape[1]:
            extra = n - self.px.shape[1] + 32
            self.px, self.py, self.ps, self.ph = (
                np.pad(a, ((0, 0), (0, extra)), mode="edge") for a in (self.px, self.py, self.ps, self.ph))
        self.px[row, :n], self.px[row, n:] = path.xy[:, 0], path.xy[-1, 0]
        self.py[row, :n], self.py[row, n:] = path.xy[:, 1], path.xy[-1, 1]
        self.ps[row, :n], self.ps[row, n:] = path.s, path.s[-1]
        self.ph[row, :n], self.ph[row, n:] = path.heading, path.heading[-1]
        self.npts[row] = n
        self._plen[row] = path.s[-1]

    @property
    def path_length(self) -> np.ndarray:
        """Length (m) of every agent's current path, shape (K,)."""
        return self._plen

    def _segment_index(self, progress: np.ndarray) -> np.ndarray:
        """Index of the path point at or before each progress (paths are evenly resampled)."""
        i = np.floor(progress / self.cfg.path_resolution).astype(int)
        return np.clip(i, 0, np.maximum(self.npts - 2, 0))

    def _pose(self) -> None:
        """Centre pose (``cx, cy, heading``) of every agent at its progress clamped to the path."""
        rows = np.arange(len(self.npts))
        p = np.clip(self.progress, 0.0, self.path_length)
        i = self._segment_index(p)
        s0, s1 = self.ps[rows, i], self.ps[rows, i + 1]
        f = np.where(s1 > s0, (p - s0) / np.where(s1 > s0, s1 - s0, 1.0), 0.0)
        self.cx = self.px[rows, i] + f * (self.px[rows, i + 1] - self.px[rows, i])
        self.cy = self.py[rows, i] + f * (self.py[rows, i + 1] - self.py[rows, i])
        self.heading = self.ph[rows, i]
        self._seg = i

    def _extend_routes(self, next_step: int) -> None:
        """Append outgoing segments while less than min_path_length + v_target T is left.

        Candidates: connectors with a light only if GREEN at the next step, edges without a
        light always (they cannot be RED); the straightest (smallest |curvature at 0|) wins. The
        path is rebuilt from the current progress, which becomes 0 (nuPlan idm_agent.py).
        """
        cfg = self.cfg
        need = self.active & (self.path_length - self.progress
                              < cfg.minimum_path_length + self.v_target * cfg.headway_time)
        if not need.any():
            return
        status = self._lane_status(next_step)
        for row in np.flatnonzero(need):
            rebuilt = False
            while True:
                last = self.route[row, self.route[row] >= 0][-1]
                cand = self.lanes.outgoing[last]
                if cand.size:
                    lit = self._has_light[cand]
                    ok = np.where(lit, status[cand] == LightStatus.GREEN, status[cand] != LightStatus.RED)
                    cand = cand[ok]
                if cand.size == 0:
                    break
                nxt = int(cand[np.argmin(np.abs(self.lanes.start_curvature[cand]))])
                self._append_segment(row, nxt)
                rebuilt = True
                if self.path_length[row] - self.progress[row] >= (
                        cfg.minimum_path_length + self.v_target[row] * cfg.headway_time):
                    break
            if rebuilt:
                self._pose_row(row)

    def _append_segment(self, row: int, lane: int) -> None:
        """Path := path-to-go from the current progress + the lane's baseline; progress := 0."""
        n = self.npts[row]
        p = float(np.clip(self.progress[row], 0.0, self.ps[row, n - 1]))
        xs, ys, ss = self.px[row, :n], self.py[row, :n], self.ps[row, :n]
        ahead = ss > p
        start = np.array([[np.interp(p, ss, xs), np.interp(p, ss, ys)]])
        old = np.vstack([start, np.stack([xs[ahead], ys[ahead]], -1)])
        seg = self.lanes.paths[lane]
        togo = float(ss[n - 1] - p)
        path = _resampled(np.vstack([old, seg.xy]), self.cfg.path_resolution)
        # Route deque: drop the oldest segment when full; arc lengths shift by -p.
        route, stop_s = self.route[row], self.stop_s[row] - p
        used = int(np.sum(route >= 0))
        if used == len(route):
            route[:-1], stop_s[:-1] = route[1:].copy(), stop_s[1:].copy()
            used -= 1
        route[used] = lane
        stop_s[used] = self._stop_line_s(lane, togo, path) if self.map_index.is_connector[lane] else np.nan
        self.stop_s[row] = stop_s
        self._set_path(row, path)
        self.progress[row] = 0.0

    def _stop_line_s(self, lane: int, entry_s: float, path: Polyline) -> float:
        """Arc length of a connector's stop line on the path: its nearest vertex, else the entry."""
        pts = self.lanes.stop_lines.get(lane)
        if pts is None:
            return entry_s
        s, d, _ = path.project(pts)
        near = np.abs(d) < 0.5 * self.cfg.minimum_path_length
        return float(min(np.min(s[near]), entry_s)) if near.any() else entry_s

    def _pose_row(self, row: int) -> None:
        # Cheap enough to recompute all rows; extensions are rare.
        self._pose()

    def _lane_status(self, step: int) -> np.ndarray:
        """LightStatus per lane at ``step``; lanes without a light get -1."""
        col = self._light_col
        if self._lights.shape[1] == 0:
            return np.full(col.shape, -1, dtype=int)
        step = min(step, self._lights.shape[0] - 1)
        return np.where(col >= 0, self._lights[step, np.maximum(col, 0)], -1)

    # ------------------------------------------------------------------------------ stepping
    def advance(self, step: int, ego: EgoState, dt: float) -> None:
        """Move the agents from iteration ``step`` to ``step + 1``, reacting to ego at ``step``."""
        cfg = self.cfg
        params = self.scenario.ego.params
        ecx, ecy = ego.center(params)
        nxt = step + 1
        k = len(self.npts)
        if k:
            far = np.hypot(self.cx - ecx, self.cy - ecy) > cfg.radius
            self.active &= ~far
            self._extend_routes(nxt)
            gap, v_lead, l_rear = self._leaders(nxt, ego, ecx, ecy)
            # Target speed: the last route segment's speed limit when it has one.
            last = self.route[np.arange(k), np.sum(self.route >= 0, axis=1) - 1]
            lim = self.map_index.speed_limits[last]
            self.v_target = np.where(np.isfinite(lim) & (lim > 0), lim, self.v_target)
            self._idm(gap, v_lead, l_rear, dt)
            self._pose()
        if nxt < self._num_samples:
            self._write(nxt)

    def _leaders(self, nxt: int, ego: EgoState, ecx: float, ecy: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lead state (gap m, lead speed m/s, l_rear m) of every agent (spec C.5 step 3).

        Obstacles: the ego box at this step, the other agents' headway-extended boxes from the
        previous step, open-loop objects at the next step, and RED stop lines on the route. An
        obstacle is a leader when its box meets the path-to-go corridor (+-width/2); the nearest
        one by gap wins. Without one, the free road: (remaining path, 0, length/2).
        """
        cfg, log = self.cfg, self._log
        params = self.scenario.ego.params
        k = len(self.npts)
        rows = np.arange(k)
        # ------------------------------------------------------------ obstacle set (J,)
        ol = self._ol_cols[log.valid[min(nxt, log.num_steps - 1), self._ol_cols]]
        t_ol = min(nxt, log.num_steps - 1)
        ego_speed = math.hypot(ego.vx, ego.vy)
        ext = np.where(self.active, self.extension, 0.0)
        ox = np.concatenate([[ecx], self.cx + 0.5 * ext * np.cos(self.heading), log.x[t_ol, ol]])
        oy = np.concatenate([[ecy], self.cy + 0.5 * ext * np.sin(self.heading), log.y[t_ol, ol]])
        oh = np.concatenate([[ego.heading], self.heading, log.heading[t_ol, ol]])
        ohl = 0.5 * np.concatenate([[params.length], self.length + ext, log.length[ol]])
        ohw = 0.5 * np.concatenate([[params.width], self.width, log.width[ol]])
        ospeed = np.concatenate([[ego_speed], self.v, np.zeros(ol.size)])
        ovalid = np.concatenate([[True], self.active, np.ones(ol.size, bool)])
        radius = np.hypot(ohl, ohw)

        # ------------------------------------------------------------ corridor windows (K, H+1)
        h = max(1, int(math.ceil(cfg.corridor_horizon / (cfg.path_resolution * cfg.corridor_stride))))
        wi = self._seg[:, None] + cfg.corridor_stride * np.arange(1, h + 1)[None, :]
        wi = np.minimum(wi, (self.npts - 1)[:, None])
        p = np.clip(self.progress, 0.0, self.path_length)
        wx = np.concatenate([self.cx[:, None], self.px[rows[:, None], wi]], 1)
        wy = np.concatenate([self.cy[:, None], self.py[rows[:, None], wi]], 1)
        ws = np.concatenate([np.zeros((k, 1)), self.ps[rows[:, None], wi] - p[:, None]], 1)
        togo = self.path_length - p

        # Prefilter: obstacle centre inside the window's bounding box in the agent frame.
        c, s = np.cos(self.heading)[:, None], np.sin(self.heading)[:, None]
        wlon = (wx - self.cx[:, None]) * c + (wy - self.cy[:, None]) * s
        wlat = -(wx - self.cx[:, None]) * s + (wy - self.cy[:, None]) * c
        dx, dy = ox[None, :] - self.cx[:, None], oy[None, :] - self.cy[:, None]
        lon, lat = dx * c + dy * s, -dx * s + dy * c
        margin = radius[None, :] + 0.5 * self.width[:, None]
        cand = ((lon >= wlon.min(1, keepdims=True) - margin) & (lon <= wlon.max(1, keepdims=True) + margin)
                & (lat >= wlat.min(1, keepdims=True) - margin) & (lat <= wlat.max(1, keepdims=True) + margin)
                & ovalid[None, :] & self.active[:, None])
        cand[rows, rows + 1] = False  # an agent is not its own leader
        a, o = np.nonzero(cand)

        best_gap = np.full(k, np.inf)
        best_v = np.zeros(k)
        if a.size:
            # Frenet projection of obstacle centres onto their agent's corridor (P pairs): the
            # nearest window point, then the exact projection onto its two adjacent segments
            # (on a smooth, evenly sampled path the nearest segment is one of them).
            pwx, pwy = wx[a], wy[a]  # (P, H+1)
            qx, qy = ox[o], oy[o]
            near = np.argmin((pwx - qx[:, None]) ** 2 + (pwy - qy[:, None]) ** 2, axis=1)
            pr = np.arange(a.size)
            last = wx.shape[1] - 1
            i0 = np.clip(np.stack([near - 1, near], 1), 0, last - 1)  # (P, 2) segment starts
            x0, y0 = pwx[pr[:, None], i0], pwy[pr[:, None], i0]
            sx, sy = pwx[pr[:, None], i0 + 1] - x0, pwy[pr[:, None], i0 + 1] - y0
            l2 = sx * sx + sy * sy
            rx0, ry0 = qx[:, None] - x0, qy[:, None] - y0
            t = np.clip((rx0 * sx + ry0 * sy) / np.maximum(l2, 1e-12), 0.0, 1.0)
            rx, ry = rx0 - t * sx, ry0 - t * sy
            pick = np.argmin(rx * rx + ry * ry, axis=1)
            seg = i0[pr, pick]
            sxj, syj, tj = sx[pr, pick], sy[pr, pick], t[pr, pick]
            seg_len = np.sqrt(l2[pr, pick])
            s_c = ws[a, seg] + tj * seg_len
            d_c = np.hypot(rx[pr, pick], ry[pr, pick])
            path_h = np.where(seg_len > 1e-9, np.arctan2(syj, sxj), self.heading[a])
            rel = oh[o] - path_h
            cr, sr = np.abs(np.cos(rel)), np.abs(np.sin(rel))
            e_lon = ohl[o] * cr + ohw[o] * sr  # the box's half extent along the path
            e_lat = ohl[o] * sr + ohw[o] * cr  # and across it
            inside = ((d_c <= 0.5 * self.width[a] + e_lat) & (s_c + e_lon >= 0.0)
                      & (s_c - e_lon <= togo[a]))
            front = 0.5 * self.length[a] + self.extension[a]
            gap = np.where(inside, np.maximum(s_c - e_lon - front, 0.0), np.inf)
            dense = np.full((k, ox.size), np.inf)
            dense[a, o] = gap
            jbest = np.argmin(dense, axis=1)
            best_gap = dense[rows, jbest]
            best_v = ospeed[jbest] * np.cos(oh[jbest] - self.heading)

        # RED stop lines of route connectors at the next step, ahead of the agent's centre.
        status = self._lane_status(nxt)
        red = (self.route >= 0) & (status[np.maximum(self.route, 0)] == LightStatus.RED)
        stop = np.where(red & (self.stop_s >= p[:, None]), self.stop_s, np.inf).min(axis=1)
        stop_gap = np.maximum(stop - p - 0.5 * self.length - self.extension, 0.0)
        use_stop = stop_gap < best_gap
        best_gap = np.where(use_stop, stop_gap, best_gap)
        best_v = np.where(use_stop, 0.0, best_v)

        free = ~np.isfinite(best_gap)
        gap_out = np.where(free, togo, best_gap)
        v_out = np.where(free, 0.0, best_v)
        l_rear = np.where(free, 0.5 * self.length, 0.0)
        return gap_out, v_out, l_rear

    def _idm(self, gap: np.ndarray, v_lead: np.ndarray, l_rear: np.ndarray, dt: float) -> None:
        """nuPlan's IDM policy with forward Euler; progress moves with the old speed; v >= 0."""
        cfg = self.cfg
        v = self.v
        s_star = (cfg.min_gap_to_lead_agent + v * cfg.headway_time
                  + v * (v - v_lead) / (2.0 * math.sqrt(cfg.accel_max * cfg.decel_max)))
        s_gap = np.maximum(gap - l_rear, cfg.min_gap_to_lead_agent)
        dv = cfg.accel_max * (1.0 - (v / self.v_target) ** cfg.exponent - (s_star / s_gap) ** 2)
        dv = np.clip(dv, -cfg.decel_max, cfg.accel_max)
        moving = self.active
        self.progress = np.where(moving, self.progress + v * dt, self.progress)
        self.v = np.where(moving, np.maximum(0.0, v + dt * dv), v)
        self.extension = self.v * cfg.headway_time

    def _write(self, step: int) -> None:
        """Record the active agents' boxes at ``step``: path pose, velocity v (cos, sin) heading."""
        cols = self.cols[self.active]
        if cols.size == 0:
            return
        h = self.heading[self.active]
        v = self.v[self.active]
        self._valid[step, cols] = True
        self._x[step, cols] = self.cx[self.active]
        self._y[step, cols] = self.cy[self.active]
        self._h[step, cols] = h
        self._vx[step, cols] = v * np.cos(h)
        self._vy[step, cols] = v * np.sin(h)

    # ------------------------------------------------------------------------------ output
    def view(self, step: int) -> AgentsView:
        idx = np.flatnonzero(self._valid[step])
        log = self._log
        return AgentsView(
            index=idx, ids=tuple(log.ids[i] for i in idx), kind=log.kind[idx],
            x=self._x[step, idx], y=self._y[step, idx], heading=self._h[step, idx],
            vx=self._vx[step, idx], vy=self._vy[step, idx],
            length=log.length[idx], width=log.width[idx],
        )

    def tracks(self) -> Tracks:
        log = self._log
        return Tracks(ids=log.ids, kind=log.kind, x=self._x, y=self._y, heading=self._h,
                      vx=self._vx, vy=self._vy, length=log.length, width=log.width,
                      valid=self._valid)
