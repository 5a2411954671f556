"""nuPlan's IDM planner with DualAD's settings: follow the route's lane centrelines at an IDM speed.

Behaviour (nuPlan ``abstract_idm_planner.py`` / ``idm_planner.py``, spec section E):

* At the first call the route path is planned (``route.plan_route``) and the target velocity is
  fixed to max(speed limit of the first route lane, or 10 m/s; current ego speed).
* Every call: the objects whose centre lies within ``occupancy_radius`` of the ego centre, plus
  every RED route connector, are obstacles; the ego's progress is the projection of its centre
  onto the path; 16 forward-Euler IDM steps of 0.5 s give 17 states along the path. The lead of
  each step is the nearest obstacle intersecting the corridor (the path from the progress to
  progress + v_target x 8 s, +-width/2, unioned with the ego footprint); without one the path's
  end is a standing lead ``length/2`` behind the front (nuPlan's free road).
* The DualAD upper layer's speed cap clamps v after each Euler step: v = max(0, min(v, cap)),
  as DualAD's ``_propagate`` does, together with its 30 m/s ``DESIRED_SPEED`` default.

The occupancy radius is DualAD's 50 m (``idm_planner.yaml``; nuPlan's own default is 40 m).

Geometry without shapely (a 150-step rollout must stay well under 50 ms): every candidate box is
expressed in Frenet coordinates of the path (its corners' arc length s and offset d). A box meets
the corridor when its Frenet quadrilateral meets the strip |d| <= width/2 over the corridor's
s-range, and the gap is the arc-length distance from the ego's front to the box's part inside the
strip. On a straight road this is nuPlan's polygon test exactly; on curves the corners are exact
and the edges between them are taken straight in (s, d), an error of (length/2)^2 / (2 R), about
0.15 m for a car on a 20 m radius. One deliberate difference: nuPlan's gap is the polygon
distance to the whole box, which for a box straddling the corridor edge can be shorter than the
distance to its part inside the corridor; we use the latter, the distance the ego actually drives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import shapely

from dualad_cli.geometry import Polyline, box_polygons, resample_polyline
from dualad_cli.planners.base import PlannerContext, register
from dualad_cli.planners.parts.exact_project_kernel import near_boxes_exact
from dualad_cli.planners.parts.idm_kernel import (
    corner_frenet,
    corridor_boxes,
    idm_steps,
    obstacle_fields,
    strip_select,
    trajectory_samples,
)
from dualad_cli.planners.parts.route import (
    ExactProjector,
    PathProjector,
    RoutePath,
    chain_path,
    discrete_path_xy,
    extend_chain,
    extend_ends,
    nuplan_bfs_chain,
    nuplan_starting_lane,
    search_route,
    starting_lane,
)
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import STATIC_KINDS, AgentKind, Scenario, VehicleParams
from dualad_cli.sim.engine import initial_ego_state
from dualad_cli.sim.state import AgentsView, EgoState, Observation, Trajectory


@dataclass(frozen=True, slots=True)
class IDMPlannerConfig:
    """Constants of the IDM planner, each with its source. SI units."""

    #: nuPlan idm_planner.yaml target_velocity: used when the first route lane has no limit.
    target_velocity: float = 10.0
    #: nuPlan idm_planner.yaml min_gap_to_lead_agent (m).
    min_gap: float = 1.0
    #: nuPlan idm_planner.yaml headway_time (s).
    headway: float = 1.5
    #: nuPlan idm_planner.yaml accel_max (m/s^2).
    accel_max: float = 1.0
    #: nuPlan idm_planner.yaml decel_max (m/s^2).
    decel_max: float = 3.0
    #: nuPlan idm_policy.py: the IDM exponent delta.
    exponent: float = 4.0
    #: nuPlan idm_planner.yaml planned_trajectory_samples.
    num_samples: int = 16
    #: nuPlan idm_planner.yaml planned_trajectory_sample_interval (s): 16 x 0.5 s = 8 s.
    sample_interval: float = 0.5
    #: DualAD idm_planner.yaml occupancy_map_radius (m); nuPlan's default is 40.
    occupancy_radius: float = 50.0
    #: DualAD abstract_idm_planner.py DESIRED_SPEED / CURVE_SPEED_LIMIT default (m/s).
    max_speed: float = 30.0
    #: Ours: even spacing (m) of the resampled route path and the projector's raster.
    path_spacing: float = 1.0
    #: Ours: margin (m) of the projector's band beyond half the width plus the largest box.
    band_margin: float = 1.0

    @property
    def horizon(self) -> float:
        return self.num_samples * self.sample_interval


@dataclass(frozen=True, slots=True)
class IDMOptions:
    """Named options of ``idm`` (planner spec ``idm:key=value``). The defaults drive as nuPlan's
    IDMPlanner; each option switches one of our improvements on (docs/planners.md)."""

    extend_route: bool = field(default=False, metadata={
        "help": "extend the route path along the straightest successors to cover the scenario "
                "plus one horizon (nuPlan: the path ends with the route and the ego stops there)"})
    route_search: str = field(default="nuplan", metadata={
        "choices": ("nuplan", "lenient"),
        "help": "nuplan: nuPlan's breadth-first search (found only at depth = route length, else "
                "the last edge queued); lenient: any depth, first parent, deepest edge, start lane "
                "by heading match"})
    gap: str = field(default="polygon", metadata={
        "choices": ("polygon", "corridor"),
        "help": "polygon: the lead gap is the polygon distance between the boxes (nuPlan's "
                "occupancy map); corridor: the arc length to the lead's part inside the corridor"})
    lead_heading: str = field(default="ego", metadata={
        "choices": ("ego", "path"),
        "help": "project the lead's speed on the ego heading (nuPlan) or on the path heading"})
    keep_last_vertex: bool = field(default=False, metadata={
        "help": "keep the route's last baseline vertex (nuPlan's create_path_from_se2 drops it)"})
    resample_path: bool = field(default=False, metadata={
        "help": "plan poses on the path resampled every 1 m with segment headings (nuPlan: the "
                "baseline vertices, headings interpolated between them)"})


@dataclass(slots=True)
class CorridorObstacles:
    """Obstacles meeting the corridor strip, for the Euler loop.

    ``s_lo``/``s_hi``: arc-length extent (m) of each obstacle's part inside the strip;
    ``speed`` |v| (m/s) and ``heading`` (rad) for agents; static objects and red lights have
    ``speed`` 0, so their projected lead speed is 0. The agent boxes are recorded as arrays
    (K,) (no conversion per step); ``add`` turns the fields into lists first.
    """

    s_lo: list[float] | np.ndarray = field(default_factory=list)
    s_hi: list[float] | np.ndarray = field(default_factory=list)
    speed: list[float] | np.ndarray = field(default_factory=list)
    heading: list[float] | np.ndarray = field(default_factory=list)
    #: Per obstacle, the row in ``frenet`` of a box whose polygon distance to the ego can be
    #: shorter than the corridor gap (a corner outside the strip lies behind its strip part), and
    #: the row in ``world`` of an agent box (for the Euclidean gap on curves); None otherwise (red
    #: lights, aligned boxes). Rows are read lazily: most calls never need them. As arrays
    #: (int64), -1 stands for None.
    corners: list[int | None] | np.ndarray = field(default_factory=list)
    world: list[int | None] | np.ndarray = field(default_factory=list)
    #: Frenet corners (s (K, 4), d (K, 4)) and world corners (K, 4) complex of the agent boxes.
    frenet: tuple[np.ndarray, np.ndarray] | None = None
    world_corners: np.ndarray | None = None
    #: How far (m) any recorded box reaches behind its strip part (0 if none).
    reach: float = 0.0

    def add(self, s_lo: float, s_hi: float, speed: float = 0.0, heading: float = 0.0) -> None:
        if isinstance(self.s_lo, np.ndarray):
            self._as_lists()
        self.s_lo.append(s_lo)
        self.s_hi.append(s_hi)
        self.speed.append(speed)
        self.heading.append(heading)
        self.corners.append(None)
        self.world.append(None)

    def _as_lists(self) -> None:
        """The fields as Python lists (None for the rows -1), so ``add`` can append."""
        self.s_lo, self.s_hi = self.s_lo.tolist(), self.s_hi.tolist()
        self.speed, self.heading = self.speed.tolist(), self.heading.tolist()
        self.corners = [None if c < 0 else c for c in self.corners.tolist()]
        self.world = [None if w < 0 else w for w in self.world.tolist()]

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """``corners`` and ``world`` as int64 arrays (K,), -1 for None."""
        if isinstance(self.corners, np.ndarray):
            return self.corners, self.world
        none = -1
        return (np.array([none if c is None else c for c in self.corners], np.int64),
                np.array([none if w is None else w for w in self.world], np.int64))

    def store_boxes(self, s_lo: np.ndarray, s_hi: np.ndarray, speed: np.ndarray, heading: np.ndarray,
                    corners: np.ndarray, world: np.ndarray, fs: np.ndarray, fd: np.ndarray,
                    fw: np.ndarray, reach: float, keep_corners: bool) -> None:
        """``store`` the agent boxes the corridor kernels return (``obstacle_fields``), with
        their Frenet corners ``fs``, ``fd`` and world corners ``fw`` (K, 4) when
        ``keep_corners``, and how far the tilted ones reach behind their strip part (-inf:
        none)."""
        self.store(s_lo, s_hi, speed, heading, corners, world)
        if keep_corners:
            self.frenet, self.world_corners = (fs, fd), fw
            if reach > -math.inf:
                self.reach = reach

    def store(self, s_lo: np.ndarray, s_hi: np.ndarray, speed: np.ndarray, heading: np.ndarray,
              corners: np.ndarray, world: np.ndarray) -> None:
        """Record a batch of agent boxes (K,) each (rows -1 for None): as the arrays themselves
        when nothing was recorded before, else appended to the lists."""
        if len(self.s_lo) == 0:
            self.s_lo, self.s_hi, self.speed, self.heading = s_lo, s_hi, speed, heading
            self.corners, self.world = corners, world
            return
        if isinstance(self.s_lo, np.ndarray):
            self._as_lists()
        self.s_lo.extend(s_lo.tolist())
        self.s_hi.extend(s_hi.tolist())
        self.speed.extend(speed.tolist())
        self.heading.extend(heading.tolist())
        self.corners.extend(None if c < 0 else c for c in corners.tolist())
        self.world.extend(None if w < 0 else w for w in world.tolist())


_NEXT_CORNER = np.array([1, 2, 3, 0])  # ring successor of each box corner


def strip_extent(s: np.ndarray, d: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Arc-length extent of convex quadrilaterals' parts inside the strip |d| <= half_width.

    ``s``, ``d``: (K, 4) Frenet corners in ring order. The clipped polygon's vertices are the
    corners inside the strip and the edge crossings of d = +-half_width, so its s-range is the
    min/max over those. Returns (s_lo, s_hi), each (K,); +inf / -inf where a box misses the strip.
    A box with a non-finite corner (``PathProjector``'s d = inf outside its band) is a miss: the
    band is wider than half the strip plus any box diagonal, so such a box cannot reach it.
    """
    bad = ~np.isfinite(d).all(1)
    if bad.any():
        s, d = np.where(bad[:, None], 0.0, s), np.where(bad[:, None], 1e9, d)
    dd = d[:, _NEXT_CORNER] - d
    ds = s[:, _NEXT_CORNER] - s
    safe = np.where(dd == 0.0, np.nan, dd)  # an edge parallel to the strip crosses nothing
    t_hi = (half_width - d) / safe
    t_lo = (-half_width - d) / safe
    cand = np.hstack([s, s + t_hi * ds, s + t_lo * ds])  # (K, 12)
    ok = np.hstack([np.abs(d) <= half_width, (t_hi >= 0.0) & (t_hi <= 1.0),
                    (t_lo >= 0.0) & (t_lo <= 1.0)])
    return np.where(ok, cand, np.inf).min(1), np.where(ok, cand, -np.inf).max(1)


#: Lookup by AgentKind value: static objects, whose lead speed is 0 (nuPlan).
_IS_STATIC = np.zeros(max(int(k) for k in AgentKind) + 1, bool)
_IS_STATIC[[int(k) for k in STATIC_KINDS]] = True


def project_ego_and_agents(projector: PathProjector | ExactProjector, agents: AgentsView, center: tuple[float, float],
                           radius: float, half_width: float, out: CorridorObstacles,
                           keep_corners: bool = False) -> float:
    """Project the ego centre and add the agents that meet the corridor strip; returns the ego's
    progress (m), or nan when the ego is outside the projector's band.

    One projector pass serves the ego centre and the corners of every box whose centre lies
    within ``radius`` of it. A box with a corner outside the band cannot meet the strip (the band
    is wider than half the corridor plus any box diagonal), so it is dropped whole. A box whose
    corners all lie on one side of the strip misses it and skips the clipping. ``keep_corners``
    records the corners of the boxes whose polygon distance can differ from the corridor gap.

    The corners, their projection and the strip clipping run in ``idm_kernel`` (the same
    arithmetic as ``PathProjector.project_complex`` and ``strip_extent``, bit for bit).
    """
    if not isinstance(projector, PathProjector):
        return _project_ego_and_agents_numpy(projector, agents, center, radius, half_width, out,
                                             keep_corners)
    # The usual step in one compiled call (``corridor_boxes``: the three kernels below, chained
    # the same way); the calls one by one when numpy must decide a radius or a path end.
    (done, p0, m, s_lo, s_hi, speed, hdg, corners, world, fs, fd, fw, reach) = corridor_boxes(
        center[0], center[1], radius, agents.x, agents.y, agents.heading, agents.length,
        agents.width, *projector.kernel_args(), half_width, _IS_STATIC, agents.kind, agents.vx,
        agents.vy, keep_corners)
    if done:
        if m >= 0:
            out.store_boxes(s_lo, s_hi, speed, hdg, corners, world, fs, fd, fw, reach, keep_corners)
        return float(p0)
    n_agents = agents.x.size
    n = 4 * n_agents + 1
    pts = np.empty(n, complex)
    s, d, heading = np.empty(n), np.empty(n), np.empty(n)
    far = np.empty(n, np.bool_)
    near = np.empty(n_agents, np.int64)
    args = (agents.x, agents.y, agents.heading, agents.length, agents.width,
            *projector.kernel_args(), pts, s, d, heading, far)
    k, at_end = corner_frenet(center[0], center[1], radius, False, near, *args)
    if k < 0:  # a centre within NEAR_MARGIN of the radius: numpy's abs decides (as before)
        z = agents.x + 1j * agents.y
        near = np.flatnonzero(np.abs(z - complex(center[0], center[1])) < radius)
        k, at_end = corner_frenet(center[0], center[1], radius, True, near, *args)
    n = 4 * k + 1  # with no near box the ego centre alone (as project_complex would give it)
    pts, s, d, far = pts[:n], s[:n], d[:n], far[:n]
    if at_end:
        extend_ends(projector.path, pts, s, d)
    return _strip_obstacles(pts, s, d, far, near, k, agents, half_width, out, keep_corners)


def _project_ego_and_agents_numpy(projector: ExactProjector, agents: AgentsView,
                                  center: tuple[float, float], radius: float, half_width: float,
                                  out: CorridorObstacles, keep_corners: bool = False) -> float:
    """``project_ego_and_agents`` for a projector without a raster (``ExactProjector``:
    Lattice-IDM's paths, rebuilt every step), compiled (``exact_project_kernel``: the numpy
    code's arithmetic, bit for bit)."""
    pts, s, d, near, k = near_boxes_exact(projector.path.xy, projector.path.s, agents, center,
                                          radius)
    # No point is outside a band here (the exact projection has none).
    return _strip_obstacles(pts, s, d, np.zeros(s.size, np.bool_), near, k, agents, half_width,
                            out, keep_corners)


def _strip_obstacles(pts: np.ndarray, s: np.ndarray, d: np.ndarray, far: np.ndarray,
                     near: np.ndarray, k: int, agents: AgentsView, half_width: float,
                     out: CorridorObstacles, keep_corners: bool) -> float:
    """Clip the K near boxes ``near`` (K,) of ``agents`` to the strip |d| <= ``half_width`` and
    record those that meet it in ``out``; returns the ego's progress s[0] (m). ``pts``, ``s``,
    ``d``, ``far`` (1 + 4K,): the ego centre, then the corners FL, RL, RR, FR of each near box,
    as points, Frenet coordinates and outside-the-band flags."""
    s_lo, s_hi = np.empty(k), np.empty(k)
    sel = np.empty(k, np.int64)
    m, straddle = strip_select(s, d, far, half_width, s_lo, s_hi, sel)
    p0 = float(s[0])
    if not straddle:
        return p0
    speed, hdg = np.empty(m), np.empty(m)
    corners, world = np.empty(m, np.int64), np.empty(m, np.int64)
    shape = (m, 4) if keep_corners else (0, 4)
    fs, fd, fw = np.empty(shape), np.empty(shape), np.empty(shape, complex)
    reach = obstacle_fields(m, sel, near, s, d, pts, s_lo, _IS_STATIC, agents.kind, agents.vx,
                            agents.vy, agents.heading, keep_corners, speed, hdg, corners, world,
                            fs, fd, fw)
    out.store_boxes(s_lo[:m], s_hi[:m], speed, hdg, corners, world, fs, fd, fw, reach, keep_corners)
    return p0


#: Heading change (rad) of the path between the ego and its lead above which the gap is the
#: Euclidean box distance (nuPlan's) rather than the Frenet one, which equals it on straight paths.
CURVED_GAP_RAD = 1e-3


def corridor_strip(path: Polyline, half_width: float) -> shapely.Geometry:
    """The corridor strip as a polygon: the path buffered by +-half_width, flat caps."""
    return path.linestring().buffer(half_width, cap_style="flat")


def connector_overlap(strip: shapely.Geometry, connector: shapely.Geometry,
                      path: Polyline) -> tuple[float, float] | None:
    """Arc-length extent (m) on ``path`` of a connector polygon's overlap with the corridor
    strip, or None when they do not overlap."""
    inter = shapely.intersection(strip, connector)
    if inter.is_empty or inter.area <= 0.0:
        return None
    s, _, _ = path.project(shapely.get_coordinates(inter))
    return float(s.min()), float(s.max())


def connector_intervals(route: RoutePath, map_index: MapIndex, route_roadblock_ids: tuple[str, ...],
                        path: Polyline, half_width: float) -> dict[str, tuple[float, float]]:
    """Arc-length extent on ``path`` of each route connector's overlap with the corridor strip.

    Computed once (shapely at initialisation), so a RED light costs a dictionary lookup per call.
    Route connectors are all connectors of the route roadblocks, as nuPlan's red-light filter.
    """
    strip = corridor_strip(path, half_width)
    out: dict[str, tuple[float, float]] = {}
    for i in map_index.route_lanes(route_roadblock_ids) + [map_index.index_of[l] for l in route.lane_ids]:
        lane = map_index.lanes[i]
        if not lane.is_connector or lane.id in out:
            continue
        iv = connector_overlap(strip, map_index.lane_polygons[i], path)
        if iv is not None:
            out[lane.id] = iv
    return out


#: A float sequence: a list or a (P,) array.
Floats = list[float] | np.ndarray


@dataclass(slots=True)
class IDMProfile:
    """The result of the Euler integration: progress (m) and speed (m/s) at 17 states, (17,)
    arrays."""

    progress: np.ndarray
    speed: np.ndarray
    lead_gap: float
    lead_speed: float


def idm_profile(p0: float, v0: float, obstacles: CorridorObstacles, path_s: Floats,
                path_heading: Floats, path_length: float, v_target: float,
                speed_cap: float, half_length: float, cfg: IDMPlannerConfig, *,
                polygon_gap: bool = False, half_width: float = 0.0,
                ego_heading0: float | None = None, path_xy: tuple[Floats, Floats] | None = None,
                path_turn: Floats | None = None,
                ego_pose0: tuple[float, float, float] | None = None) -> IDMProfile:
    """Forward-Euler IDM along a path with a static occupancy (nuPlan's IDM planner loop).

    A compiled loop (``idm_kernel.idm_steps``): 16 steps over a handful of obstacles cost
    microseconds, while numpy's per-call overhead would dominate. The path arguments are float
    lists or arrays (arrays cost no conversion: pass them when calling every step).
    ``path_s``/``path_heading`` are the path vertices' arc lengths and
    headings, for the ego heading at each step (the lead speed is |v| cos(psi_obj - psi_ego));
    ``ego_heading0`` (rad) replaces it at the first step (nuPlan: the real ego's heading).

    The lead is the first obstacle in the corridor by arc length (ties at gap 0: the slowest).
    With ``polygon_gap`` it is the nearest by polygon distance to the ego box (nuPlan's
    occupancy map): boxes with recorded corners get ``idm_kernel.box_gap``, and the corridor reaches
    ``half_width`` past its end (nuPlan buffers the path with square caps). Where the path turns
    between the ego and the lead (``CURVED_GAP_RAD``; ``path_turn``: the vertices' unwrapped
    headings) and ``path_xy`` (the vertices' x and y) is given, the gap is the Euclidean
    distance between the lead's box and the ego box on the path (at the first step the real
    ego's, centre pose ``ego_pose0``), as nuPlan measures it.
    """
    # Sorted by the start of their part in the corridor (in the kernel, stable): the first
    # obstacle not yet behind the ego's rear is the nearest lead, and the progress only grows,
    # so passed ones drop for good. The Euler loop runs in ``idm_kernel.idm_steps`` (plain
    # floats before: the same arithmetic).
    corners, world = obstacles.rows()
    if obstacles.frenet is not None:
        frenet_s, frenet_d = obstacles.frenet
        # (K, 4) complex as (K, 8) x0, y0, .., x3, y3: a view of the interleaved storage.
        world_xy = np.ascontiguousarray(obstacles.world_corners).view(np.float64).reshape(-1, 8)
    else:
        frenet_s = frenet_d = _NO_CORNERS
        world_xy = _NO_WORLD
    use_world = polygon_gap and path_xy is not None
    if path_xy is not None:
        xs, ys = (np.asarray(c, dtype=float) for c in path_xy)
    else:
        xs = ys = _NO_PATH
    n = cfg.num_samples + 1
    progress, speed = np.empty(n), np.empty(n)
    pose0 = ego_pose0 if ego_pose0 is not None else (0.0, 0.0, 0.0)
    gap, lead = idm_steps(
        p0, v0, np.asarray(obstacles.s_lo, dtype=float), np.asarray(obstacles.s_hi, dtype=float),
        np.asarray(obstacles.speed, dtype=float), np.asarray(obstacles.heading, dtype=float),
        corners, world, frenet_s, frenet_d, world_xy, obstacles.reach,
        np.asarray(path_s, dtype=float), np.asarray(path_heading, dtype=float), xs, ys,
        np.asarray(path_turn, dtype=float) if path_turn is not None else _NO_PATH,
        path_length, v_target, speed_cap, half_length, half_width, cfg.sample_interval,
        cfg.min_gap, cfg.headway, cfg.accel_max, cfg.decel_max, cfg.exponent, cfg.num_samples,
        cfg.horizon, cfg.max_speed, 2.0, CURVED_GAP_RAD, polygon_gap, use_world,
        ego_heading0 if ego_heading0 is not None else 0.0, ego_heading0 is not None,
        *pose0, ego_pose0 is not None, progress, speed)
    return IDMProfile(progress, speed, gap, lead)


#: Empty stand-ins for the kernel's corner and path arrays when a call has none.
_NO_CORNERS = np.empty((0, 4))
_NO_WORLD = np.empty((0, 8))
_NO_PATH = np.empty(0)


def trajectory_on_path(path: Polyline, t0: float, dt: float, progress: Floats,
                       speed: list[float], speed_cap: float, params: VehicleParams,
                       interpolate_heading: bool = False) -> Trajectory:
    """Rear-axle trajectory from centre progress along ``path``.

    The path poses are centre poses (the IDM state is the box centre); the rear axle lies
    ``rear_axle_to_center`` behind. The first speed is reported capped too: the integration
    keeps the current speed over the first 0.5 s (DualAD), the contract keeps v <= cap. A log
    ego rolling back by millimetres per second starts the integration slightly below 0; the
    reported speed is floored at 0 like every later IDM state (v = max(0, min(v, cap))).
    ``interpolate_heading``: the heading runs linearly between the vertices' headings (nuPlan's
    InterpolatedPath), else it is the segment's.
    """
    n = len(progress)
    t, x, y, hd, v = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    trajectory_samples(path.s, path.xy[:, 0], path.xy[:, 1], path.heading,
                       np.asarray(progress, dtype=float), interpolate_heading,
                       params.rear_axle_to_center, float(t0), float(dt),
                       np.asarray(speed, dtype=float), max(speed_cap, 0.0), t, x, y, hd, v)
    return Trajectory(t=t, x=x, y=y, heading=hd, v=v)


class IDMPlanner:
    """nuPlan's IDM planner (DualAD settings). Built per job and ready when built: the route, its
    path and projector are made in the constructor from the log's ego at step 0 (the state of
    the first observation of every rollout)."""

    name = "idm"

    def __init__(self, scenario: Scenario, map_index: MapIndex, cfg: IDMPlannerConfig | None = None,
                 options: IDMOptions | None = None):
        self.cfg = cfg or IDMPlannerConfig()
        self.options = options or IDMOptions()
        self._scenario = scenario
        self._map = map_index
        self._params = scenario.ego.params
        self.last_info: dict[str, float] = {}
        self._initialise(initial_ego_state(scenario))

    # ------------------------------------------------------------------------ initialisation
    def _route(self, ego: EgoState, center: np.ndarray, footprint: shapely.Geometry) -> RoutePath:
        """The lane chain and its path (see ``route``), as the options ask."""
        opts, p, mi = self.options, self._params, self._map
        rb_ids = self._scenario.route_roadblock_ids
        if opts.route_search == "nuplan":
            start = nuplan_starting_lane(mi, rb_ids, center, footprint)
            chain, _found = nuplan_bfs_chain(mi, start, rb_ids)
        else:
            start = starting_lane(mi, rb_ids, center, ego.heading, footprint)
            chain = search_route(mi, start, rb_ids)
        if opts.extend_route:
            duration = float(self._scenario.timestamps[-1] - self._scenario.timestamps[0])
            # Cover the scenario plus one horizon at the larger of the likely target speeds.
            speed_guess = max(self.cfg.target_velocity, ego.speed, self._max_route_limit())
            chain = extend_chain(mi, chain, center, speed_guess * (duration + self.cfg.horizon) + p.length)
        route = chain_path(mi, chain)
        xy = discrete_path_xy(mi, chain, opts.keep_last_vertex)
        return replace(route, path=Polyline.from_xy(xy))

    def _initialise(self, ego: EgoState) -> None:
        p = self._params
        cx, cy = ego.center(p)
        center = np.array([cx, cy])
        footprint = box_polygons(cx, cy, ego.heading, p.length, p.width)
        route = self._route(ego, center, footprint)
        first_limit = route.speed_limit
        limit = first_limit if first_limit is not None and first_limit > 0 else self.cfg.target_velocity
        # nuPlan: the target is never below the current speed (no braking to the limit); the
        # speed is the rear axle's |v| (idm_planner.py _initialize_ego_path).
        self.v_target = max(limit, math.hypot(ego.vx, ego.vy))
        self.route = route
        self._path = Polyline.from_xy(resample_polyline(route.path.xy, self.cfg.path_spacing))
        agents = self._scenario.agents
        max_diag = float(np.hypot(agents.length, agents.width).max()) if agents.num_agents else 0.0
        self._projector = PathProjector(self._path, self.cfg.path_spacing,
                                        p.width / 2.0 + max_diag + self.cfg.band_margin)
        # Arrays, as the compiled Euler loop takes them (lists would be converted every step).
        self._path_s = np.ascontiguousarray(self._path.s)
        self._path_heading = np.ascontiguousarray(self._path.heading)
        self._path_xy = (np.ascontiguousarray(self._path.xy[:, 0]),
                         np.ascontiguousarray(self._path.xy[:, 1]))
        self._path_turn = np.unwrap(self._path.heading)
        self._red_intervals = connector_intervals(route, self._map, self._scenario.route_roadblock_ids,
                                                  self._path, p.width / 2.0)
        self._poses = np.column_stack([self._path.xy, self._path.heading])

    def _max_route_limit(self) -> float:
        lanes = self._map.route_lanes(self._scenario.route_roadblock_ids)
        lim = self._map.speed_limits[lanes] if lanes else np.array([])
        lim = lim[np.isfinite(lim)]
        return float(lim.max()) if lim.size else 0.0

    # ------------------------------------------------------------------------ planning
    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        ego, p = obs.ego, self._params
        cx, cy = ego.center(p)
        half_w, half_l = p.width / 2.0, p.length / 2.0
        polygon = self.options.gap == "polygon"
        obstacles = CorridorObstacles()
        p0 = project_ego_and_agents(self._projector, obs.agents, (cx, cy),
                                    self.cfg.occupancy_radius, half_w, obstacles, polygon)
        if math.isnan(p0):  # the ego left the projector's band: exact projection (slow, rare)
            p0 = float(self._path.project(np.array([[cx, cy]]))[0][0])
        for cid in obs.red_connectors:
            iv = self._red_intervals.get(cid)
            if iv is not None:
                obstacles.add(iv[0], iv[1])
        prof = idm_profile(p0, ego.center_velocity(p)[0], obstacles, self._path_s,
                           self._path_heading, self._path.length, self.v_target, speed_cap,
                           half_l, self.cfg, polygon_gap=polygon, half_width=half_w,
                           ego_heading0=ego.heading if self.options.lead_heading == "ego" else None,
                           path_xy=self._path_xy if polygon else None, path_turn=self._path_turn,
                           ego_pose0=(cx, cy, ego.heading))
        self.last_info = {
            "idm_progress": p0,
            "idm_lead_gap": prof.lead_gap,
            "idm_lead_speed": prof.lead_speed,
            "idm_target_velocity": self.v_target,
        }
        if self.options.resample_path:
            return trajectory_on_path(self._path, obs.t, self.cfg.sample_interval, prof.progress,
                                      prof.speed, speed_cap, p)
        # nuPlan's poses: the route's own baseline vertices, headings interpolated between them.
        return trajectory_on_path(self.route.path, obs.t, self.cfg.sample_interval, prof.progress,
                                  prof.speed, speed_cap, p, interpolate_heading=True)

    def reference_path(self) -> np.ndarray | None:
        """The route path (P, 3) x, y, heading of the lane centrelines."""
        return self._poses


@register("idm", options=IDMOptions)
def build_idm(ctx: PlannerContext, options: IDMOptions) -> IDMPlanner:
    return IDMPlanner(ctx.scenario, ctx.map_index, options=options)
