"""Lattice-IDM: DualAD's bottom layer. A state-lattice path over the route's lanes, replanned at
every step, driven at an IDM speed (DualAD ``lattice_idm_planner.py`` with GameFormer's
``state_lattice_path_planner.py``; reference section 6).

Each step:

1. **Lane paths.** The starting roadblock is the route roadblock nearest the ego; its lanes
   within 4 m of the ego (else the nearest) start a depth-first search along outgoing edges of
   the route to 120 m. Each lane chain becomes a polyline (cached per chain), cut at the ego;
   chains shorter than min(24 m, the longest) are dropped.
2. **Lattice.** For every chain, target points 20/40/60/80 samples ahead (at the reference's
   0.25 m per sample: 5, 10, 15, 20 m) are joined from the ego pose by a cubic Bezier, then the
   lane is followed.
3. **Cost** (lowest wins): 10 x [hits a static obstacle] + 2 x [leaves the drivable area]
   + lateral offset of the lane from the ego (x5 when "stay in lane" applies) + 0.1 x max
   curvature over the first 25 m - 5 x [target-lane bonus: the chain reaches within 5 m of the
   longest one and no moving vehicle is within 5 m of it]. Obstacles (within 30 m) are stopped
   vehicles (< 0.01 m/s) and static objects; pedestrians and cyclists do not steer the path.
   "Stay in lane" applies when the scene has traffic-light data, or when the roadblock has at
   least 4 lanes and the ego drives at most 3 m/s.
4. **Smoothing.** Every 10th point, a cubic spline sampled every 0.1 m, at most 1200 points.
5. **Speed.** nuPlan's IDM (``idm.idm_profile``) along the new path, with the DualAD speed cap.

Target velocity: the reference sets 100 m/s at every step, so lane speed limits are ignored and
the speed is bounded by DualAD's 30 m/s constant, the language model's cap, and (in practice
first) the end of the 120 m path, which IDM's free road treats as a standing lead: on an open
road the speed settles where s0 + v T + v^2 / (2 sqrt(a b)) = 120 m - length/2, about 17.6 m/s.
That behaviour is ``faithful_target_velocity=True``. The default is the speed limit of the lane the ego is on
(nuPlan's 10 m/s when the map has none): without an LLM cap the faithful mode drives ~17.6 m/s
on any open road, 50 km/h zones included, which no benchmark of rule compliance should take as
its baseline.

Deviations, all for a sane path on our maps: the Bezier starts at the ego's *centre* pose (the
IDM treats path poses as centre poses; the reference starts at the rear axle and so shifts the
plan back by 1.46 m); "leaves the road" is tested against the drivable area rather than lane
boundaries without neighbours; chains that end with the route are extended along their
straightest successors to 120 m, so a route cut short by the log does not stop the ego, while a
chain that turns off a route going on through a neighbour lane ends there (as the reference's
route-only search does), so it never outlasts the route and wins the target-lane bonus; route
roadblocks that cannot reach the route's last one (side branches a logged route may list, such
as every connector of a junction) are dropped before the start roadblock is chosen; and a red
light on a connector the ego's front has entered no longer stops it (as PDM-Closed here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely

from dualad_cli.geometry import Polyline, resample_polyline
from dualad_cli.planners.base import PlannerContext, register
from dualad_cli.planners.parts.bezier import cubic_beziers_ragged, discrete_curvature
from dualad_cli.planners.parts.cubic_spline import spline_with_derivative
from dualad_cli.planners.parts.drivable_cells import DrivableCells
from dualad_cli.planners.parts.lattice_kernel import (
    agents_in_range,
    head_curvature,
    head_steps,
    min_gap,
    obstacle_hits,
    polyline_steps,
    project_point,
    spline_knots,
)
from dualad_cli.planners.idm import (
    CorridorObstacles,
    IDMPlannerConfig,
    connector_overlap,
    corridor_strip,
    idm_profile,
    project_ego_and_agents,
    trajectory_on_path,
)
from dualad_cli.planners.parts.route import ExactProjector, routable_roadblocks, straightest_successor
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import STATIC_KINDS, AgentKind, Scenario
from dualad_cli.sim.engine import initial_ego_state
from dualad_cli.sim.state import AgentsView, Observation, Trajectory


@dataclass(frozen=True, slots=True)
class LatticeIDMConfig:
    """Constants of Lattice-IDM with their sources (GameFormer = MCZhi/GameFormer-Planner's
    ``state_lattice_path_planner.py`` / ``common_utils.py`` as used by DualAD)."""

    #: IDM constants (DualAD lattice_idm_planner.yaml: identical to idm_planner.yaml).
    idm: IDMPlannerConfig = field(default_factory=IDMPlannerConfig)
    #: GameFormer common_utils MAX_LEN (m): depth of the lane search and path length.
    max_path_length: float = 120.0
    #: GameFormer: an edge's length is estimated as its points x 0.25 m; our lane polylines are
    #: resampled at this spacing (m) so that sample counts mean the same distance on any map.
    sample_spacing: float = 0.25
    #: GameFormer: lattice target points at these path indices.
    target_samples: tuple[int, ...] = (20, 40, 60, 80)
    #: GameFormer: start lanes within this distance (m) of the ego.
    start_lane_radius: float = 4.0
    #: GameFormer: chains shorter than min(this, the longest) are dropped (m).
    min_path_length: float = 24.0
    #: GameFormer: obstacles within this distance (m) of the ego steer the path.
    obstacle_range: float = 30.0
    #: GameFormer: a vehicle slower than this (m/s) is a static obstacle.
    stopped_speed: float = 0.01
    #: GameFormer cost weights.
    w_obstacle: float = 10.0
    w_off_road: float = 2.0
    w_lane_offset: float = 1.0
    stay_in_lane_factor: float = 5.0
    w_curvature: float = 0.1
    w_target_lane: float = 5.0
    #: GameFormer: max curvature over the first 100 points (x 0.25 m = 25 m).
    curvature_points: int = 100
    #: GameFormer: the target-lane bonus needs a chain within 5 m of the longest and no moving
    #: vehicle within 5 m.
    target_lane_length_tolerance: float = 5.0
    target_lane_clearance: float = 5.0
    #: GameFormer: "stay in lane" for roadblocks with at least 4 lanes at <= 3 m/s.
    stay_in_lane_min_lanes: int = 4
    stay_in_lane_max_speed: float = 3.0
    #: GameFormer post-processing: every 10th point, cubic spline every 0.1 m, 1200 points.
    spline_every: int = 10
    spline_spacing: float = 0.1
    max_points: int = 1200
    #: Ours: spacing (m) of the points where the costs are checked.
    check_spacing: float = 1.0
    #: Ours: spacing (m) of the IDM's copy of the path (projection cost grows with its points).
    idm_path_spacing: float = 1.0
    #: DualAD lattice_idm_planner.py: target_velocity = 100 m/s at every step.
    faithful_target_velocity: bool = False
    faithful_velocity: float = 100.0


#: Agent kinds that are static objects, as a lookup table by kind.
_IS_STATIC = np.zeros(max(int(k) for k in AgentKind) + 1, bool)
_IS_STATIC[[int(k) for k in STATIC_KINDS]] = True


def _allclose(a: np.ndarray, b: np.ndarray) -> bool:
    """``np.allclose(a, b)`` for finite points (|a - b| <= 1e-8 + 1e-5 |b|), without its
    per-call overhead."""
    return bool(np.all(np.abs(a - b) <= 1e-8 + 1e-5 * np.abs(b)))


def _close_2d(a: np.ndarray, b: np.ndarray) -> bool:
    """``_allclose`` of two points (2,) in Python floats (the same IEEE operations)."""
    ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
    return abs(ax - bx) <= 1e-8 + 1e-5 * abs(bx) and abs(ay - by) <= 1e-8 + 1e-5 * abs(by)


def _polyline(xy: np.ndarray) -> Polyline:
    """``Polyline.from_xy(xy)`` for points (P, 2), bitwise: the steps and arc lengths compiled
    (``lattice_kernel.polyline_steps``), the headings numpy's ``arctan2``."""
    kept, dx, dy, s = polyline_steps(xy)
    if len(kept) < 2:
        return Polyline.from_xy(xy)
    hd = np.arctan2(dy, dx)
    return Polyline(kept, s, np.concatenate((hd, hd[-1:])))


@dataclass(frozen=True, slots=True)
class LaneChain:
    """A lane chain from a start lane, as a polyline resampled at ``sample_spacing``, and
    whether each of its points lies strictly inside the drivable area (``line.xy``'s (P,),
    read-only: the lattice's check points on the lane are the chain's own points) and its poses
    (P, 3) x, y, heading (the lattice targets)."""

    lanes: tuple[int, ...]
    line: Polyline
    drivable: np.ndarray
    poses: np.ndarray


class LatticeIDMPlanner:
    """DualAD's Lattice-IDM planner. Built per job; the lane chains are cached per start lane,
    those under the ego at step 0 built in the constructor."""

    name = "lattice-idm"

    def __init__(self, scenario: Scenario, map_index: MapIndex, cfg: LatticeIDMConfig | None = None):
        self.cfg = cfg or LatticeIDMConfig()
        self._map = map_index
        self._params = scenario.ego.params
        # Side branches of the logged route are dropped: the start roadblock is the first route
        # roadblock under the ego, and overlapping connectors would otherwise start a branch.
        self._route_rbs = list(routable_roadblocks(map_index, scenario.route_roadblock_ids))
        if not self._route_rbs:  # no usable route: every roadblock is a candidate
            self._route_rbs = list(map_index.roadblock_lanes)
        self._route_lanes = set(map_index.route_lanes(tuple(self._route_rbs)))
        self._route_connectors = {map_index.lanes[i].id: i for i in self._route_lanes
                                  if map_index.lanes[i].is_connector}
        # Roadblocks from which the route goes on (some lane has a successor on the route): a
        # lane there without a route successor leaves the route, and its chain ends with it.
        self._route_continues = {
            map_index.lanes[i].roadblock_id for i in self._route_lanes
            if any(map_index.index_of[s] in self._route_lanes
                   for s in map_index.outgoing[map_index.lanes[i].id])}
        self._rb_polys = np.array([map_index.roadblock_polygons[rb] for rb in self._route_rbs],
                                  dtype=object)
        self._chains: dict[int, list[LaneChain]] = {}
        #: ``map_index.in_drivable_area`` for the chains' points and the connectors' check points
        #: (bitwise, with a raster of cells classified as met).
        self._cells = DrivableCells(map_index.drivable_area)
        #: Bounding boxes (minx, miny, maxx, maxy) of the lane polygons, by lane index.
        self._lane_bounds = shapely.bounds(map_index.lane_polygons).tolist()
        self._path_poses: np.ndarray | None = None
        #: The last ``_smooth`` call: its candidate polyline and the poses (see there).
        self._smoothed: tuple[np.ndarray, np.ndarray] | None = None
        #: Route connectors whose entry the ego's front has passed: a red light there is ignored.
        self._entered_red: set[int] = set()
        self.last_info: dict[str, float] = {}
        # Ready when built: the lane chains of the start lanes under the log's ego at step 0
        # (the first observation of every rollout); later start lanes are added as reached.
        ego0 = initial_ego_state(scenario)
        for start in self._start_lanes(np.array([ego0.x, ego0.y]))[0]:
            self._chains_from(start)

    # ------------------------------------------------------------------------ lane chains
    def _search(self, lane: int, depth: float, visited: tuple[int, ...]) -> list[tuple[int, ...]]:
        """Depth-first search along route successors until ``max_path_length``.

        A chain that runs out of route lanes where the route itself ends (or breaks off: no lane
        of the roadblock has a route successor) continues along its straightest successors; one
        that turns off a route that goes on through a neighbour lane ends there, as in the
        reference, so it is short and never wins the target-lane bonus over the route.
        """
        length = depth + self._map.baselines[lane].length
        chain = visited + (lane,)
        if length >= self.cfg.max_path_length:
            return [chain]
        nxt = [self._map.index_of[s] for s in self._map.outgoing[self._map.lanes[lane].id]]
        on_route = [n for n in nxt if n in self._route_lanes and n not in chain]
        if not on_route:
            if self._map.lanes[lane].roadblock_id in self._route_continues:
                return [chain]
            ext = straightest_successor(self._map, lane, set(chain))
            return [chain] if ext is None else self._search(ext, length, chain)
        out: list[tuple[int, ...]] = []
        for n in on_route:
            out.extend(self._search(n, length, chain))
        return out

    def _chains_from(self, start: int) -> list[LaneChain]:
        if start not in self._chains:
            out = []
            for lanes in self._search(start, -self._map.baselines[start].length, ()):
                # The start lane's own length is not counted (depth starts below 0 by it), so a
                # chain reaches 120 m beyond the start lane wherever the ego is on it.
                xy = np.vstack([self._map.lanes[l].centerline for l in lanes])
                line = Polyline.from_xy(resample_polyline(xy, self.cfg.sample_spacing))
                drivable = self._cells.contains(line.xy)
                poses = np.column_stack([line.xy, line.heading])
                drivable.flags.writeable = poses.flags.writeable = False
                out.append(LaneChain(lanes, line, drivable, poses))
            self._chains[start] = out
        return self._chains[start]

    def _start_lanes(self, rear: np.ndarray) -> tuple[list[int], int]:
        """The start lanes and the number of lanes of the starting roadblock.

        The nearest route roadblock (the first of equals); with one, no distance is needed. Its
        lanes within ``start_lane_radius``, else the nearest: a lane whose bounding box is
        farther than the radius (by 1 um, far above rounding) cannot be within it, so only the
        others are measured unless none of them is near."""
        pt = shapely.points(rear)
        if len(self._rb_polys) == 1:
            rb = self._route_rbs[0]
        else:
            rb = self._route_rbs[int(np.argmin(shapely.distance(self._rb_polys, pt)))]
        lanes = list(self._map.roadblock_lanes[rb])
        radius = self.cfg.start_lane_radius
        px, py = float(rear[0]), float(rear[1])
        maybe = []
        for l in lanes:
            x0, y0, x1, y1 = self._lane_bounds[l]
            if not math.hypot(max(x0 - px, px - x1, 0.0), max(y0 - py, py - y1, 0.0)) > radius + 1e-6:
                maybe.append(l)
        if maybe:
            dist = shapely.distance(self._map.lane_polygons[maybe], pt)
            near = [l for l, d in zip(maybe, dist.tolist()) if d <= radius]
            if near:
                return near, len(lanes)
        dist = shapely.distance(self._map.lane_polygons[lanes], pt)
        return [lanes[int(np.argmin(dist))]], len(lanes)

    # ------------------------------------------------------------------------ lattice
    def _candidates(self, ego_pose: np.ndarray, chains: list[LaneChain]):
        """Cut chains at the ego, drop short ones, and build the lattice candidates.

        Returns the kept chains' (remaining length, lateral offset, speed limit) and, per
        candidate, its chain index, polyline (Q, 2) at ``sample_spacing`` and source: (chain,
        offset, head) when the polyline is ``head`` own points followed by ``chain.line.xy[offset:]``,
        else None.
        """
        cfg = self.cfg
        cuts = []
        x, y = float(ego_pose[0]), float(ego_pose[1])
        for ch in chains:
            s, d, _ = project_point(ch.line.xy, ch.line.s, x, y)  # ch.line.project, compiled
            cuts.append((float(s), abs(float(d))))
        remaining = np.array([ch.line.length - s for ch, (s, _) in zip(chains, cuts)])
        keep_len = min(cfg.min_path_length, float(remaining.max()))
        order = sorted((i for i in range(len(chains)) if remaining[i] >= keep_len - 1e-9),
                       key=lambda i: cuts[i][1])
        kept, cand_chain, cand_xy, cand_src = [], [], [], []
        i_cuts = [int(np.searchsorted(chains[i].line.s, cuts[i][0])) for i in order]
        # The connectors to the j-th target of every kept chain, all in one batched call (the
        # same arithmetic per connector as one call each).
        pairs = [(c, j) for j in cfg.target_samples for c, i in enumerate(order)
                 if i_cuts[c] + j < len(chains[i].line.s) - 1]
        beziers = {}
        if pairs:
            targets = np.array([chains[order[c]].poses[i_cuts[c] + j] for c, j in pairs])
            beziers = dict(zip(pairs, cubic_beziers_ragged(ego_pose, targets, [j + 1 for _, j in pairs])))
        for i, i_cut in zip(order, i_cuts):
            ch, (s_cut, offset) = chains[i], cuts[i]
            c = len(kept)
            kept.append((float(remaining[i]), offset, self._chain_limit(ch, s_cut)))
            for j in cfg.target_samples:
                it = i_cut + j
                if it >= len(ch.line.s) - 1:
                    break
                cand_chain.append(c)
                cand_xy.append(np.concatenate((beziers[c, j], ch.line.xy[it + 1:])))
                cand_src.append((ch, it + 1, j + 1))
            if not cand_xy or cand_chain[-1] != c:  # too short for any target: follow the lane
                ahead, src = ch.line.xy[i_cut:], (ch, i_cut, 1)
                if len(ahead) == 0 or s_cut >= ch.line.length - 1e-6:
                    # At a dead end: a 1 m stub along the ego heading, so IDM stops at once
                    # (its free-road lead is the path end) with sane headings.
                    ahead, src = ego_pose[None, :2] + [[math.cos(ego_pose[2]), math.sin(ego_pose[2])]], None
                cand_chain.append(c)
                cand_xy.append(np.concatenate((ego_pose[None, :2], ahead)))
                cand_src.append(src)
        return kept, cand_chain, cand_xy, cand_src

    def _chain_limit(self, ch: LaneChain, s_cut: float) -> float | None:
        """Speed limit (m/s) of the chain's lane at the cut, or None."""
        acc = 0.0
        for l in ch.lanes:
            acc += self._map.baselines[l].length
            if acc >= s_cut:
                return self._map.lanes[l].speed_limit
        return self._map.lanes[ch.lanes[-1]].speed_limit

    def _costs(self, kept, cand_chain, cand_xy, agents: AgentsView, center: np.ndarray,
               stay_in_lane: bool, sources=None) -> np.ndarray:
        """The GameFormer cost (module docstring, step 3) of every candidate, shape (C,).
        ``sources``: ``_candidates``' per candidate (chain, offset, head) or None; the drivable
        flags of check points on a chain are then the chain's own (the predicate is pointwise)."""
        cfg, p = self.cfg, self._params
        half_w = p.width / 2.0
        step = max(1, int(round(cfg.check_spacing / cfg.sample_spacing)))
        n_check = int(math.ceil((cfg.obstacle_range + p.length) / cfg.check_spacing)) + 1
        checks = [xy[::step][:n_check] for xy in cand_xy]
        sizes = [len(c) for c in checks]
        pts = np.concatenate(checks)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        n = len(checks)

        # Obstacles in range: stopped vehicles and static objects (not pedestrians, cyclists).
        # And the moving vehicles in range, for the target-lane bonus.
        obst, moving = agents_in_range(agents.x, agents.y, agents.vx, agents.vy, agents.kind, _IS_STATIC,
                                       int(AgentKind.VEHICLE), float(center[0]), float(center[1]),
                                       cfg.obstacle_range, cfg.stopped_speed)
        if obst.size:
            hit = obstacle_hits(pts, starts, agents.x[obst], agents.y[obst], np.cos(agents.heading[obst]),
                                np.sin(agents.heading[obst]), agents.length[obst] / 2 + half_w,
                                agents.width[obst] / 2 + half_w)
        else:
            hit = np.zeros(n, bool)

        # Each candidate's points are one contiguous run of ``pts`` (every run is non-empty).
        off_road = np.logical_or.reduceat(~self._drivable(pts, starts, sizes, step, sources), starts)

        # Max curvature over each candidate's first points (a prefix of its check points).
        n_head = max(3, cfg.curvature_points // step)
        if n_head <= n_check:
            dx, dy, offsets = head_steps(pts, starts, n_head)
            curvature = head_curvature(dx, dy, np.arctan2(dy, dx), offsets)
        else:  # heads longer than the checks: candidates of equal head length in one call
            heads = [xy[::step][:n_head] for xy in cand_xy]
            curvature = np.zeros(n)
            for size in {len(h) for h in heads}:
                same = [i for i, h in enumerate(heads) if len(h) == size]
                curvature[same] = discrete_curvature(np.stack([heads[i] for i in same])).max(-1, initial=0.0)

        # Target-lane bonus per kept chain: long enough, and no moving vehicle within 5 m.
        longest = max(k[0] for k in kept)
        if moving.size:
            mx, my, m_half = agents.x[moving], agents.y[moving], agents.width[moving] / 2
        bonus = np.zeros(len(kept))
        for c, (remaining, _, _) in enumerate(kept):
            if abs(remaining - longest) > cfg.target_lane_length_tolerance:
                continue
            if moving.size:
                # The chain's own line: the candidate that follows it from the furthest target.
                lane_pts = checks[max(i for i, cc in enumerate(cand_chain) if cc == c)]
                if min_gap(lane_pts, mx, my, m_half, half_w) < cfg.target_lane_clearance:
                    continue
            bonus[c] = 1.0

        offset = np.array([kept[c][1] for c in cand_chain])
        offset_w = cfg.w_lane_offset * (cfg.stay_in_lane_factor if stay_in_lane else 1.0)
        return (cfg.w_obstacle * hit + cfg.w_off_road * off_road + offset_w * offset
                + cfg.w_curvature * curvature - cfg.w_target_lane * bonus[np.array(cand_chain)])

    def _drivable(self, pts, starts, sizes, step, sources) -> np.ndarray:
        """``in_drivable_area(pts)`` (P,) for the check points ``pts`` (candidate i's run of
        ``sizes[i]`` points from ``starts[i]``, every ``step``-th point of its polyline). A check
        point past a candidate's ``head`` points is its chain's point ``offset + k step - head``
        and takes the chain's cached flag; the rest are tested here."""
        if sources is None:
            return self._cells.contains(pts)
        ok = np.empty(len(pts), bool)
        heads = []
        for a, n_i, src in zip(starts.tolist(), sizes, sources):
            if src is None:
                heads.append((a, a + n_i))
                continue
            ch, offset, head = src
            k0 = min(n_i, -(-head // step))  # the first check point on the chain
            if k0:
                heads.append((a, a + k0))
            if k0 < n_i:
                first = offset + k0 * step - head
                ok[a + k0:a + n_i] = ch.drivable[first:first + (n_i - k0) * step:step]
        if heads:
            runs = [pts[a:b] for a, b in heads]
            flags = self._cells.contains(np.concatenate(runs) if len(runs) > 1 else runs[0])
            i = 0
            for a, b in heads:
                ok[a:b] = flags[i:i + b - a]
                i += b - a
        return ok

    def _smooth(self, xy: np.ndarray) -> np.ndarray:
        """Every 10th point, cubic spline in arc length sampled every 0.1 m, <= 1200 poses.

        A standing ego plans the same candidate from the same pose step after step: the poses
        of the last call are reused (read-only) when ``xy`` is bitwise the same."""
        last = self._smoothed
        if last is not None and last[0].shape == xy.shape and np.array_equal(last[0], xy):
            return last[1]
        poses = self._spline_poses(xy)
        poses.flags.writeable = False
        self._smoothed = (xy.copy(), poses)
        return poses

    def _spline_poses(self, xy: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        # Every 10th point (and the last), repeated points dropped: compiled, as numpy did it.
        pts, s = spline_knots(xy, cfg.spline_every)
        if len(pts) < 3:
            line = Polyline.from_xy(pts)
            q = np.arange(0.0, line.length, cfg.spline_spacing)[: cfg.max_points]
            return line.interpolate(q)
        q = np.arange(0.0, s[-1], cfg.spline_spacing)[: cfg.max_points]
        p, dp = spline_with_derivative(s, pts, q)  # scipy's CubicSpline(s, pts, axis=0), bitwise
        poses = np.empty((len(q), 3))
        poses[:, :2] = p
        poses[:, 2] = np.arctan2(dp[:, 1], dp[:, 0])
        return poses

    # ------------------------------------------------------------------------ planning
    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        cfg, p, ego = self.cfg, self._params, obs.ego
        cx, cy = ego.center(p)
        center = np.array([cx, cy])
        ego_pose = np.array([cx, cy, ego.heading])
        starts, num_lanes = self._start_lanes(np.array([ego.x, ego.y]))
        chains = [ch for st in starts for ch in self._chains_from(st)]
        kept, cand_chain, cand_xy, cand_src = self._candidates(ego_pose, chains)
        stay = bool(obs.traffic_lights) or (num_lanes >= cfg.stay_in_lane_min_lanes
                                            and ego.speed <= cfg.stay_in_lane_max_speed)
        costs = self._costs(kept, cand_chain, cand_xy, obs.agents, center, stay, cand_src)
        best = int(np.argmin(costs))
        poses = self._smooth(cand_xy[best])
        self._path_poses = poses

        # IDM along the chosen path (a 1 m copy keeps the projections cheap).
        step = max(1, int(round(cfg.idm_path_spacing / cfg.spline_spacing)))
        idm_xy = poses[::step, :2]
        if not _close_2d(idm_xy[-1], poses[-1, :2]):
            idm_xy = np.vstack([idm_xy, poses[-1:, :2]])
        path = _polyline(idm_xy)
        projector = ExactProjector(path)
        half_w, half_l = p.width / 2.0, p.length / 2.0
        obstacles = CorridorObstacles()
        p0 = project_ego_and_agents(projector, obs.agents, (cx, cy), cfg.idm.occupancy_radius,
                                    half_w, obstacles)
        red = [self._route_connectors[c] for c in obs.red_connectors if c in self._route_connectors]
        if red:
            strip = corridor_strip(path, half_w)
            for i in red:
                if i in self._entered_red:
                    continue
                iv = connector_overlap(strip, self._map.lane_polygons[i], path)
                if iv is None:
                    continue
                # A connector the ego's front has entered no longer stops it (as PDM-Closed
                # here): the ego that is in the junction when the light turns clears it.
                if iv[0] < p0 + half_l:
                    self._entered_red.add(i)
                    continue
                obstacles.add(iv[0], iv[1])
        limit = kept[cand_chain[best]][2]
        if cfg.faithful_target_velocity:
            v_target = cfg.faithful_velocity
        else:
            v_target = limit if limit is not None and limit > 0 else cfg.idm.target_velocity
        prof = idm_profile(p0, ego.center_velocity(p)[0], obstacles, path.s.tolist(),
                           path.heading.tolist(), path.length, v_target, speed_cap, half_l, cfg.idm)
        self.last_info = {
            "lattice_cost": float(costs[best]),
            "lattice_candidates": float(len(costs)),
            "lattice_lane_offset": float(kept[cand_chain[best]][1]),
            "idm_progress": p0,
            "idm_lead_gap": prof.lead_gap,
            "idm_lead_speed": prof.lead_speed,
            "idm_target_velocity": float(v_target),
        }
        return trajectory_on_path(path, obs.t, cfg.idm.sample_interval, prof.progress,
                                  prof.speed, speed_cap, p)

    def reference_path(self) -> np.ndarray | None:
        """The lattice path chosen at the last step (P, 3) x, y, heading; None before."""
        return self._path_poses


@register("lattice-idm")
def build_lattice_idm(ctx: PlannerContext) -> LatticeIDMPlanner:
    return LatticeIDMPlanner(ctx.scenario, ctx.map_index)
