"""PDM-Closed (tuplan_garage): 15 IDM proposals on three lateral paths, simulated and scored.

Per call (spec D.1-D.6):

1. at the first call the centreline is found by Dijkstra over the route's lanes (edge cost: the
   next lane's baseline length) and offset by -1 m and +1 m; it is never re-planned;
2. objects within 50 m are forecast at constant velocity along their box heading (D.3);
3. 3 paths x 5 IDM policies (target speeds 0.2 .. 1.0 x the current lane's limit; a 1.5, b 3.0,
   exponent 10) are unrolled together, 80 steps of 0.1 s, the leading object refreshed every
   second step (D.2);
4. the first 40 steps of every proposal are simulated with nuPlan's LQR tracker and kinematic
   bicycle, batched over the proposals (D.1 step 7) and scored by ``pdm_scorer`` (D.4);
5. if the best proposal collides within 2 s at <= 5 m/s the emergency brake fires (D.5), else the
   best proposal's 81 IDM path poses (rear axle on the path, 8 s) are the output.

The DualAD speed cap clamps the IDM target speeds and every unrolled speed to v <= cap.

The lead search is tuplan's (``_unroll_tuplan``): objects whose box meets the driving corridor
polygon and whose centre projects ahead, the nearest by polygon distance from the ego box, the
lead state carried between the proposals of a path as pdm_generator does. The paths are the
baseline vertices as they are, offset along the vertices' headings (tuplan). The unrolled IDM
speed may dip below 0 near a stop, as tuplan's; the output speed is clipped. Our variants
(``lead=frenet``: the Frenet arc-length gap; ``path=resampled``; ``idm_speed=nonnegative``) are
options. A red connector stops holding the ego once its box lies fully inside the connector
(tuplan); ``red_light_release=front`` releases it once the
ego's front has entered (ours). Options: ``PDMOptions``.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field, replace

import numpy as np
import shapely

from dualad_cli.fp_kernels import svml_exact
from dualad_cli.geometry import Polyline, box_corners, box_polygons, resample_polyline, wrap_angle
from dualad_cli.planners.base import PlannerContext, register
from dualad_cli.planners.idm import connector_intervals, strip_extent
from dualad_cli.planners.parts.pdm_scorer import (
    Forecast,
    PDMScorer,
    PDMScorerConfig,
    ProposalStates,
)
from dualad_cli.planners.parts.pdm_kernels import (
    BAND_MARGIN,
    box_bounds,
    boxes_touch_box,
    corridor_band,
    forecast_boxes,
    corridor_near,
    locate_on_path,
    locate_tables,
    poses_along,
    quad_distance_table,
    unroll_finish,
    unroll_run,
    unroll_step,
)
from dualad_cli.planners.parts.pdm_area_kernel import polygon_meets_boxes, ring_segments
from dualad_cli.planners.parts.pdm_lqr_kernel import lqr_run, lqr_step
from dualad_cli.planners.parts.pdm_route import corrected_route
from dualad_cli.planners.parts.pdm_tracker_fit import tuplan_profiles
from dualad_cli.planners.parts.route import PathProjector, chain_path, extend_chain, starting_lane
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AGENT_KINDS, AgentKind, Scenario, VehicleParams
from dualad_cli.sim.controller import ControllerConfig, velocity_curvature_profiles
from dualad_cli.sim.engine import initial_ego_state
from dualad_cli.sim.state import AgentsView, EgoState, Observation, Trajectory


@dataclass(frozen=True, slots=True)
class PDMConfig:
    """Constants of PDM-Closed, with their sources (tuplan_garage ``pdm_closed_planner.yaml``,
    ``proposal/batch_idm_policy.py``, ``utils/pdm_emergency_brake.py``; spec D.6). SI units."""

    #: Lateral offsets of the extra paths (tuplan: [-1, 1] m); the centreline is path 0.
    lateral_offsets: tuple[float, ...] = (-1.0, 1.0)
    #: Target speeds as fractions of the lane's limit (tuplan: [0.2, 0.4, 0.6, 0.8, 1.0]).
    speed_limit_fractions: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)
    #: Limit used when the lane has none (tuplan: 15 m/s).
    fallback_speed_limit: float = 15.0
    #: Batch IDM (tuplan: a 1.5, b 3.0 m/s^2, s0 1.0 m, T 1.5 s, exponent 10).
    accel_max: float = 1.5
    decel_max: float = 3.0
    min_gap: float = 1.0
    headway: float = 1.5
    exponent: float = 10.0
    #: Step (s), simulated proposal steps (4 s) and output steps (8 s) (tuplan: 0.1, 40, 80).
    dt: float = 0.1
    proposal_steps: int = 40
    output_steps: int = 80
    #: The leading object is refreshed at every 2nd step (tuplan: leading_agent_update_rate 2).
    leading_agent_update_rate: int = 2
    #: Forecast maps every 2nd step (tuplan: observation sample_resolution 2).
    forecast_resolution: int = 2
    #: Objects farther than this from the ego centre are dropped (tuplan: map_radius 50 m).
    map_radius: float = 50.0
    #: Nearest objects kept per class (tuplan pdm_object_manager: 50 / 25 / 10, static 50).
    max_vehicles: int = 50
    max_pedestrians: int = 25
    max_bicycles: int = 10
    max_static: int = 50
    #: Route roadblocks searched ahead by Dijkstra (tuplan: 30).
    dijkstra_window: int = 30
    #: Emergency brake (tuplan pdm_emergency_brake.py): time to collision 2.0 s, ego <= 5 m/s,
    #: accel limits [-4.05, 2.40], gains 10 (moving) and 4 (stopped), speed 0.2 m/s, factor 1.1.
    brake_time_threshold: float = 2.0
    brake_max_ego_speed: float = 5.0
    brake_min_accel: float = -4.05
    brake_max_accel: float = 2.40
    brake_gain_moving: float = 10.0
    brake_gain_stopped: float = 4.0
    brake_stopped_speed: float = 0.2
    brake_speed_factor: float = 1.1
    #: Wheelbase (m) of the proposal tracker's lateral model: tuplan's BatchLQRTracker is built
    #: with nuPlan's default vehicle (get_pacifica_parameters, wheel_base 3.089 m) and PDMSimulator
    #: hands the ego's vehicle to its bicycle only (option ``tracker_vehicle``).
    tracker_wheelbase: float = 3.089
    #: Ours: path resampling spacing (m) and the projector band margin (m).
    path_spacing: float = 1.0
    band_margin: float = 1.0

    @property
    def num_proposals(self) -> int:
        return (1 + len(self.lateral_offsets)) * len(self.speed_limit_fractions)


@dataclass(frozen=True, slots=True)
class PDMOptions:
    """Named options of ``pdm-closed`` (planner spec ``pdm-closed:key=value``). The defaults
    drive as tuplan_garage's PDMClosedPlanner; each option switches one of ours on."""

    route_correction: bool = field(default=True, metadata={
        "help": "bridge unlinked consecutive route roadblocks by tuplan's breadth-first search "
                "before planning (its iteration-0 route correction); false: the route as logged"})
    extend_route: bool = field(default=False, metadata={
        "help": "extend the centreline along the straightest successors to cover the scenario "
                "plus one horizon (tuplan: it ends with the route and the ego stops there)"})
    drivable_area: str = field(default="local", metadata={
        "choices": ("local", "map"),
        "help": "local: tuplan's per-step lanes of the roadblocks within a 50 m box; map: the "
                "whole map's drivable-area union (road, intersections, car parks, lanes)"})
    red_light_release: str = field(default="inside", metadata={
        "choices": ("inside", "front"),
        "help": "inside: a red connector stops holding the ego once its box lies fully inside "
                "the connector (tuplan); front: once the ego's front has entered it"})
    lead: str = field(default="tuplan", metadata={
        "choices": ("tuplan", "frenet"),
        "help": "tuplan: objects meeting the driving corridor polygon, gap = polygon distance "
                "from the ego box to the object, lead speed on the ego pose heading, lead state "
                "carried between proposals of a path as pdm_generator does; frenet: arc-length "
                "gap to the box part inside the corridor strip, path heading, fresh lead state"})
    path: str = field(default="tuplan", metadata={
        "choices": ("tuplan", "resampled"),
        "help": "tuplan: the route lanes' baseline vertices as they are, the offset paths those "
                "vertices moved along their heading and keeping it (PDMPath, "
                "parallel_discrete_path); resampled: the centreline resampled every 1 m, offset "
                "paths with their own headings"})
    idm_speed: str = field(default="tuplan", metadata={
        "choices": ("tuplan", "nonnegative"),
        "help": "tuplan: the unrolled IDM speed may dip below 0 near a stop and the progress "
                "step back (BatchIDMPolicy); nonnegative: the speed is clipped at 0"})
    comfort: str = field(default="tuplan", metadata={
        "choices": ("tuplan", "smooth"),
        "help": "tuplan: pdm_comfort_metrics as it runs (yaw terms over 5 samples); smooth: "
                "every signal over the whole 4 s horizon"})
    proposal_fit: str = field(default="tuplan", metadata={
        "choices": ("tuplan", "nuplan"),
        "help": "the proposal simulation's velocity fit. tuplan: its BatchLQRTracker's, whose "
                "regulariser penalises the accelerations (batch_lqr_utils); nuplan: the jerk, "
                "as nuPlan's tracker (the simulation's controller)"})
    tracker_vehicle: str = field(default="pacifica", metadata={
        "choices": ("pacifica", "ego"),
        "help": "the wheelbase of the proposal simulation's LQR model. pacifica: nuPlan's default "
                "vehicle (3.089 m), as tuplan's BatchLQRTracker, whose vehicle PDMSimulator never "
                "sets (its bicycle takes the ego's); ego: the ego's, as the bicycle's"})


# ------------------------------------------------------------------------------ centreline
def dijkstra_chain(map_index: MapIndex, start: int, route_roadblock_ids: tuple[str, ...],
                   window: int) -> list[int]:
    """Lane chain from ``start`` to a lane of the last roadblock in a window of ``window`` route
    roadblocks (tuplan dijkstra.py). Edge cost: the next lane's baseline length. Without a
    reachable goal: the cheapest lane expanded at the maximum depth."""
    lanes = map_index.lanes
    allowed = set(map_index.route_lanes(route_roadblock_ids)) | {start}
    rb = list(dict.fromkeys(route_roadblock_ids))
    first = rb.index(lanes[start].roadblock_id) if lanes[start].roadblock_id in rb else 0
    goal_rb = rb[min(first + window, len(rb)) - 1] if rb else None
    best: dict[int, float] = {start: 0.0}
    parent: dict[int, int] = {start: -1}
    depth: dict[int, int] = {start: 0}
    heap = [(0.0, start)]
    goal = None
    while heap:
        cost, cur = heapq.heappop(heap)
        if cost > best[cur]:
            continue
        if lanes[cur].roadblock_id == goal_rb:
            goal = cur
            break
        for nxt_id in map_index.outgoing[lanes[cur].id]:
            nxt = map_index.index_of[nxt_id]
            new = cost + map_index.baselines[nxt].length
            if nxt in allowed and new < best.get(nxt, math.inf):
                best[nxt], parent[nxt], depth[nxt] = new, cur, depth[cur] + 1
                heapq.heappush(heap, (new, nxt))
    if goal is None:
        deepest = max(depth.values())
        goal = min((l for l in depth if depth[l] == deepest), key=best.__getitem__)
    chain = [goal]
    while parent[chain[-1]] >= 0:
        chain.append(parent[chain[-1]])
    return chain[::-1]


def baseline_path(map_index: MapIndex, chain: list[int]) -> Polyline:
    """The chain's baseline vertices concatenated, each with its lane's heading there (the
    segment leaving it; a lane's last vertex repeats its last segment's), as tuplan's
    ``_get_discrete_centerline``. A junction's two coinciding vertices are both kept, as there:
    the arc length does not advance between them, but up to the junction the heading is
    interpolated towards the ending lane's last heading (not the next lane's), and the offset
    paths (``parallel_path``) move the two along different headings, a short step apart."""
    xy = np.vstack([map_index.baselines[l].xy for l in chain])
    heading = np.concatenate([map_index.baselines[l].heading for l in chain])
    if len(xy) == 1:
        return Polyline.from_xy(xy)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return Polyline(xy, s, heading)


def parallel_path(path: Polyline, offset: float) -> Polyline:
    """tuplan's ``parallel_discrete_path``: every vertex moved by ``offset`` m (positive left)
    along its heading + pi/2, keeping that heading; arc length from the moved vertices."""
    xy = path.xy + offset * np.stack([-np.sin(path.heading), np.cos(path.heading)], -1)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return Polyline(xy, s, path.heading.copy())


def offset_path(path: Polyline, offset: float) -> Polyline:
    """The path shifted laterally by ``offset`` m (positive left) along heading + pi/2 (tuplan)."""
    n = np.stack([-np.sin(path.heading), np.cos(path.heading)], -1)
    return Polyline.from_xy(path.xy + offset * n)


# ------------------------------------------------------------------------------ batch LQR
def simulate_proposals(ego: EgoState, poses: np.ndarray, dt: float, params: VehicleParams,
                       cfg: ControllerConfig, fit: str = "tuplan",
                       tracker_wheelbase: float | None = None) -> ProposalStates:
    """nuPlan's LQR tracker + kinematic bicycle, batched over P proposals (tuplan batch_lqr.py).

    ``poses`` (P, T+1, 3) rear-axle references at t0 + k dt. Velocity and curvature profiles are
    fitted once per proposal; at step i the reference speed is profile[min(i + 10, last)] and the
    curvatures are profile[i .. i + 9] (clamped). Returns T+1 states per proposal. ``fit``:
    ``tuplan`` fits the speeds as tuplan's BatchLQRTracker does (``pdm_tracker_fit``: its
    regulariser penalises the accelerations), ``nuplan`` as nuPlan's tracker (the jerk).
    ``tracker_wheelbase`` (m): the wheelbase of the LQR's lateral model (None: the vehicle's, as
    the bicycle's; tuplan's BatchLQRTracker keeps nuPlan's Pacifica default).
    """
    num_p, num_k, _ = poses.shape
    m = num_k - 1
    n = cfg.tracking_horizon
    wb = params.wheelbase
    if fit == "tuplan":
        # tuplan's BatchLQRTracker fits: its velocity fit's regulariser penalises the
        # accelerations, not the jerk (pdm_tracker_fit); the curvature fit is nuPlan's.
        velocity, curvature = tuplan_profiles(poses, dt, cfg.jerk_penalty, cfg.curvature_rate_penalty,
                                              cfg.initial_curvature_penalty)  # (P, m) m/s, 1/m
    else:
        fits = [velocity_curvature_profiles(poses[i], cfg) for i in range(num_p)]
        velocity = np.stack([f[0] for f in fits])  # (P, m) m/s
        curvature = np.stack([f[1] for f in fits])  # (P, m) 1/m
    x = np.full(num_p, ego.x)
    y = np.full(num_p, ego.y)
    h = np.full(num_p, ego.heading)
    v = np.full(num_p, ego.vx)
    a = np.full(num_p, ego.ax)
    delta = np.full(num_p, ego.steering)
    out = np.empty((5, num_p, num_k))
    out[:, :, 0] = x, y, h, v, a
    # The compiled step (pdm_lqr_kernel: the LQR's horizon sums and the bicycle, the same float
    # operations as the array code); tan comes from numpy, whose rounding the kernel cannot match.
    sin_h, cos_h = np.sin(poses[..., 2]), np.cos(poses[..., 2])
    q0, q1, q2 = cfg.q_lateral
    twb = wb if tracker_wheelbase is None else tracker_wheelbase
    if svml_exact():  # the loop in one compiled call, numpy's own tan inside
        pad = -(-num_p // 8) * 8
        lqr_run(m, n, dt, wb, cfg.q_longitudinal, cfg.r_longitudinal, q0, q1, q2, cfg.r_lateral,
                cfg.stopping_velocity, cfg.stopping_proportional_gain, cfg.accel_time_constant,
                cfg.steering_angle_time_constant, cfg.max_steering_angle, poses, sin_h, cos_h,
                velocity, curvature, np.zeros(pad), np.empty(pad), x, y, h, v, a, delta, out, twb)
        return ProposalStates(x=out[0], y=out[1], heading=out[2], v=out[3], ax=out[4], dt=dt)
    for i in range(m):
        lqr_step(i, n, dt, wb, cfg.q_longitudinal, cfg.r_longitudinal, q0, q1, q2, cfg.r_lateral,
                 cfg.stopping_velocity, cfg.stopping_proportional_gain, cfg.accel_time_constant,
                 cfg.steering_angle_time_constant, cfg.max_steering_angle, poses, sin_h, cos_h,
                 velocity, curvature, np.tan(delta), x, y, h, v, a, delta, out, twb)
    return ProposalStates(x=out[0], y=out[1], heading=out[2], v=out[3], ax=out[4], dt=dt)


# ------------------------------------------------------------------------------ observation
_IS_AGENT = np.zeros(max(int(k) for k in AgentKind) + 1, bool)
_IS_AGENT[[int(k) for k in AGENT_KINDS]] = True


def select_objects(agents: AgentsView, center: tuple[float, float], collided: set[str],
                   cfg: PDMConfig) -> np.ndarray:
    """Rows of ``agents`` PDM observes: within the map radius, not collided before, the nearest
    50 vehicles, 25 pedestrians, 10 bicycles and 50 static objects (tuplan pdm_object_manager)."""
    if len(agents) == 0:
        return np.zeros(0, int)
    dist = np.hypot(agents.x - center[0], agents.y - center[1])
    ok = dist <= cfg.map_radius
    if collided:
        ok &= ~np.isin(np.array(agents.ids, dtype=object), list(collided))
    kind = agents.kind.astype(int)
    limits = ((kind == AgentKind.VEHICLE, cfg.max_vehicles),
              (kind == AgentKind.PEDESTRIAN, cfg.max_pedestrians),
              (kind == AgentKind.BICYCLE, cfg.max_bicycles),
              (~_IS_AGENT[kind], cfg.max_static))
    keep = []
    for group, cap in limits:
        rows = np.flatnonzero(ok & group)
        keep.append(rows[np.argsort(dist[rows], kind="stable")[:cap]])
    return np.sort(np.concatenate(keep))


def constant_velocity_forecast(agents: AgentsView, rows: np.ndarray, times: np.ndarray) -> Forecast:
    """Boxes translated (not rotated) at |v| along the box heading, or against it when the
    velocity points backwards (tuplan D.3), at ``times`` (F,) s from now."""
    kind = agents.kind[rows].astype(int)
    is_agent = _IS_AGENT[kind]
    speed = np.where(is_agent, np.hypot(agents.vx[rows], agents.vy[rows]), 0.0)
    hd = agents.heading[rows]
    vel_dir = np.arctan2(agents.vy[rows], agents.vx[rows])
    direction = np.where(np.abs(wrap_angle(vel_dir - hd)) >= np.pi / 2, hd + np.pi, hd)
    step = speed * times[:, None]  # (F, M)
    # The centres x + step cos(direction) and their box_corners, compiled (pdm_kernels; numpy's
    # cos and sin of the (M,) angles).
    corners = np.empty(step.shape + (4, 2))
    center = np.empty(step.shape + (2,))
    forecast_boxes(agents.x[rows].astype(float), agents.y[rows].astype(float), step, np.cos(direction),
                   np.sin(direction), np.cos(hd), np.sin(hd), agents.length[rows].astype(float),
                   agents.width[rows].astype(float), corners, center)
    return Forecast(corners=corners, center=center, heading=hd, speed=speed, is_agent=is_agent)


# ------------------------------------------------------------------------------ lead geometry
def quad_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Polygon distance (m, shapely's ``distance``) between every convex quadrilateral of ``a``
    (P, 4, 2) and every one of ``b`` (M, 4, 2): 0 where they meet, else the nearest vertex-edge
    pair either way. Shape (P, M). (The compiled ``pdm_kernels.quad_distance``.)"""
    out = np.zeros((a.shape[0], b.shape[0]))
    quad_distance_table(np.asarray(a, dtype=float), np.asarray(b, dtype=float), out)
    return out


def corridor_polygon(path: Polyline, start: float, end: float, half_width: float) -> shapely.Geometry:
    """tuplan's driving corridor (pdm_generator ``_get_driving_corridor``): the path's vertices
    with arc length in [start, end] (``PDMPath.substring``'s fast branch; shapely's substring when
    fewer than two), buffered by ``half_width`` with square caps."""
    start, end = float(np.clip(start, 0.0, path.length)), float(np.clip(end, 0.0, path.length))
    keep = (path.s >= start) & (path.s <= end)
    if keep.sum() > 1:
        line = shapely.LineString(path.xy[keep])
    else:
        from shapely.ops import substring
        line = substring(path.linestring(), start, end)
    return line.buffer(half_width, cap_style="square")


# ------------------------------------------------------------------------------ the planner
@dataclass(slots=True)
class _Paths:
    """The three proposal paths (centreline first) and their per-path lookups."""

    paths: list[Polyline]
    projectors: list[PathProjector]
    unwrapped: list[np.ndarray]
    red: list[dict[str, tuple[float, float]]] = field(default_factory=list)
    #: Per path, when its projector runs on an evenly resampled copy: (copy's vertex arc lengths,
    #: the path's arc lengths at them) to map the copy's s onto the path's; else None.
    s_map: list[tuple[np.ndarray, np.ndarray] | None] = field(default_factory=list)


class PDMClosedPlanner:
    """PDM-Closed (spec D). Built per job; plans its centreline at the first call."""

    name = "pdm-closed"

    def __init__(self, scenario: Scenario, map_index: MapIndex, cfg: PDMConfig | None = None,
                 scorer_cfg: PDMScorerConfig | None = None,
                 controller_cfg: ControllerConfig | None = None, options: PDMOptions | None = None):
        self.cfg = cfg or PDMConfig()
        self.options = options or PDMOptions()
        self._scorer_cfg = replace(scorer_cfg or PDMScorerConfig(),
                                   whole_map_area=self.options.drivable_area == "map",
                                   smooth_comfort=self.options.comfort == "smooth")
        self._ctrl_cfg = controller_cfg or ControllerConfig()
        self._scenario = scenario
        self._map = map_index
        self._params = scenario.ego.params
        self._collided: set[str] = set()
        self._collided_red: set[str] = set()
        self._corridors: dict[int, tuple] = {}
        self.last_info: dict[str, float] = {}
        c = self.cfg
        n_frac = len(c.speed_limit_fractions)
        self._path_of = np.repeat(np.arange(1 + len(c.lateral_offsets)), n_frac)  # lateral-major
        self._fraction = np.tile(np.asarray(c.speed_limit_fractions), 1 + len(c.lateral_offsets))
        # Ready when built: the lane chain, the proposal paths, their projectors and the scorer's
        # route lanes come from the log's ego at step 0 (the first observation of every rollout).
        self._initialise(initial_ego_state(scenario))

    # ------------------------------------------------------------------ initialisation
    def _initialise(self, ego: EgoState) -> None:
        c, p, mi = self.cfg, self._params, self._map
        cx, cy = ego.center(p)
        footprint = box_polygons(cx, cy, ego.heading, p.length, p.width)
        rb_ids = self._scenario.route_roadblock_ids
        if self.options.route_correction:
            # tuplan's iteration-0 correction: unlinked consecutive roadblocks bridged.
            rb_ids = corrected_route(mi, rb_ids)
        start = starting_lane(mi, rb_ids, np.array([ego.x, ego.y]), ego.heading, footprint)
        chain = dijkstra_chain(mi, start, rb_ids, c.dijkstra_window)
        if self.options.extend_route:
            # Ours: extend along the straightest successors so that the scenario plus one output
            # horizon stays on the path (logs are cut short; tuplan's path ends with the route).
            duration = float(self._scenario.timestamps[-1] - self._scenario.timestamps[0])
            lanes_lim = mi.speed_limits[mi.route_lanes(rb_ids)] if rb_ids else np.array([])
            lanes_lim = lanes_lim[np.isfinite(lanes_lim)]
            v_guess = max(c.fallback_speed_limit, ego.speed,
                          float(lanes_lim.max()) if lanes_lim.size else 0.0)
            need = v_guess * (duration + c.output_steps * c.dt) + p.length
            chain = extend_chain(mi, chain, np.array([ego.x, ego.y]), need)
        route = chain_path(mi, chain)
        if self.options.path == "tuplan":
            center = baseline_path(mi, chain)
            paths = [center] + [parallel_path(center, off) for off in c.lateral_offsets]
        else:
            center = Polyline.from_xy(resample_polyline(route.path.xy, c.path_spacing))
            paths = [center] + [offset_path(center, off) for off in c.lateral_offsets]
        agents = self._scenario.agents
        max_diag = float(np.hypot(agents.length, agents.width).max()) if agents.num_agents else 0.0
        band = p.width / 2.0 + max(abs(o) for o in (0.0, *c.lateral_offsets)) + max_diag + c.band_margin
        band = max(band, p.length + c.band_margin)  # ego centres off the rear-axle path
        # The raster projector needs evenly spaced vertices: on the baseline paths it runs on a
        # resampled copy whose s is mapped back (the copy's vertices lie on the path).
        projectors, s_map = [], []
        for pa in paths:
            if self.options.path == "tuplan":
                even = Polyline.from_xy(resample_polyline(pa.xy, c.path_spacing))
                s_map.append((even.s, np.linspace(0.0, Polyline.from_xy(pa.xy).length, len(even.s))))
                projectors.append(PathProjector(even, c.path_spacing, band))
            else:
                s_map.append(None)
                projectors.append(PathProjector(pa, c.path_spacing, band))
        self._paths = _Paths(paths, projectors, [np.unwrap(pa.heading) for pa in paths], s_map=s_map)
        # The paths packed flat for the compiled kernels: vertex offsets (J+1,), arc lengths,
        # vertices, unwrapped headings, lengths (pdm_kernels' layout).
        off = np.cumsum([0] + [len(pa.s) for pa in paths])
        self._packed = (off, np.concatenate([pa.s for pa in paths]), np.vstack([pa.xy for pa in paths]),
                        np.concatenate(self._paths.unwrapped), np.array([pa.length for pa in paths]))
        # The exact projection's per-path tables (pdm_kernels.locate_setup).
        self._locate = [locate_tables(pa.xy) for pa in paths]
        for pa in paths:
            self._paths.red.append(connector_intervals(route, mi, rb_ids, pa, p.width / 2.0))
        route_lanes = set(mi.route_lanes(rb_ids)) | set(chain)
        self._route_lanes = route_lanes
        self._route_lane_order = np.array(list(dict.fromkeys(mi.route_lanes(rb_ids))) or sorted(chain), int)
        self._scorer = PDMScorer(mi, route_lanes, p, self._scorer_cfg)
        self._poses = np.column_stack([center.xy, center.heading])

    def _centerline_progress(self, pts: np.ndarray) -> np.ndarray:
        if self.options.path == "tuplan":
            return self._exact_s(0, pts)
        s, _, _ = self._paths.projectors[0].project(pts)
        far = ~np.isfinite(s)
        if far.any():
            s[far] = self._paths.paths[0].project(pts[far])[0]
        return s

    def _exact_s(self, j: int, pts: np.ndarray) -> np.ndarray:
        """Arc length (M,) of the nearest point of path ``j`` to each point (M, 2), clamped to
        the path: shapely's ``project`` on the whole path, as tuplan's, bit for bit (the
        compiled ``pdm_kernels.locate_on_path``)."""
        pts = np.ascontiguousarray(pts, dtype=float).reshape(-1, 2)
        out = np.empty(len(pts))
        locate_on_path(self._paths.paths[j].xy, *self._locate[j], pts, out)
        return out

    def _path_s(self, j: int, s: np.ndarray) -> np.ndarray:
        """Projector arc lengths mapped onto path ``j`` (identity without a resampled copy);
        NaN stays NaN, values beyond the ends continue at slope 1."""
        m = self._paths.s_map[j]
        if m is None:
            return s
        even_s, path_s = m
        out = np.interp(s, even_s, path_s)
        out = np.where(s < 0.0, s, out)
        return np.where(s > even_s[-1], path_s[-1] + (s - even_s[-1]), out)

    def _speed_limit(self, ego: EgoState) -> float:
        """The current lane's limit, the fallback when it has none. The current lane is tuplan's
        starting lane (``_get_starting_lane``, at every call): of the route lanes containing the
        rear axle, the one whose nearest baseline vertex heads closest to the ego; else the first
        route lane containing the ego centre, else the route lane nearest to the footprint."""
        mi = self._map
        rear = np.array([[ego.x, ego.y]])
        inside = [l for l in mi.lanes_containing(rear)[0] if l in self._route_lanes]
        if inside:
            errs = []
            for l in inside:
                line = mi.baselines[l]
                k = int(np.argmin(np.hypot(*(line.xy - rear).T)))
                errs.append(abs(float(wrap_angle(line.heading[k] - ego.heading))))
            lane = inside[int(np.argmin(errs))]
        else:
            p = self._params
            cx, cy = ego.center(p)
            footprint = box_polygons(cx, cy, ego.heading, p.length, p.width)
            polys = mi.lane_polygons[self._route_lane_order]
            # tuplan's loop breaks at the first lane containing the centre, else keeps the nearest.
            within = np.flatnonzero(shapely.contains(polys, shapely.Point(cx, cy)))
            j = int(within[0]) if within.size else int(np.argmin(shapely.distance(polys, footprint)))
            lane = int(self._route_lane_order[j])
        lim = mi.speed_limits[lane]
        return float(lim) if np.isfinite(lim) and lim > 0 else self.cfg.fallback_speed_limit

    # ------------------------------------------------------------------ planning
    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        c, p = self.cfg, self._params
        ego = obs.ego
        cap = max(float(speed_cap), 0.0)
        cx, cy = ego.center(p)
        self._update_collided(obs, (cx, cy))
        rows = select_objects(obs.agents, (cx, cy), self._collided, c)
        num_maps = c.output_steps // c.forecast_resolution + 1
        map_times = np.arange(num_maps) * c.forecast_resolution * c.dt
        fc = constant_velocity_forecast(obs.agents, rows, map_times)
        limit = self._speed_limit(ego)
        targets = np.minimum(self._fraction * limit, cap)

        progress, speed = self._unroll(ego, fc, obs.red_connectors, targets, cap)
        poses = self._poses_along(progress)  # (P, 81, 3) rear axle
        k = c.proposal_steps
        tracker_wb = c.tracker_wheelbase if self.options.tracker_vehicle == "pacifica" else None
        states = replace(simulate_proposals(ego, poses[:, :k + 1], c.dt, p, self._ctrl_cfg,
                                            self.options.proposal_fit, tracker_wb), ay0=ego.ay)
        self._scorer.local_area((cx, cy))
        # The scorer reads forecast maps per simulation step: map index = step // resolution.
        steps = np.arange(k + 10)
        fc_steps = Forecast(fc.corners[np.minimum(steps // c.forecast_resolution, num_maps - 1)],
                            fc.center[np.minimum(steps // c.forecast_resolution, num_maps - 1)],
                            fc.heading, fc.speed, fc.is_agent)
        result = self._scorer.score(states, fc_steps, self._centerline_progress)
        best = result.best
        t_collision = result.collision_step[best] * c.dt
        brake = t_collision <= c.brake_time_threshold and ego.speed <= c.brake_max_ego_speed
        self.last_info = {
            "pdm_best_proposal": float(best),
            "pdm_best_score": float(result.score[best]),
            "pdm_emergency_brake": float(brake),
            "pdm_speed_limit": float(limit),
        }
        if brake:
            return self._emergency_brake(obs)
        t = obs.t + c.dt * np.arange(c.output_steps + 1)
        v = np.clip(speed[best], 0.0, cap)
        return Trajectory(t=t, x=poses[best, :, 0], y=poses[best, :, 1], heading=poses[best, :, 2], v=v)

    def _update_collided(self, obs: Observation, center: tuple[float, float]) -> None:
        """Objects whose box touches the ego footprint now are ignored from now on, and so are
        red connectors whose polygon contains the whole ego box (tuplan)."""
        a, p = obs.agents, self._params
        if obs.red_connectors and self.options.red_light_release == "inside":
            ego_poly = box_polygons(center[0], center[1], obs.ego.heading, p.length, p.width)
            for cid in obs.red_connectors:
                k = self._map.index_of.get(cid)
                if k is not None and cid not in self._collided_red \
                        and shapely.contains(self._map.lane_polygons[k], ego_poly):
                    self._collided_red.add(cid)
        if len(a):
            near = np.flatnonzero(np.hypot(a.x - center[0], a.y - center[1])
                                  < p.length + np.hypot(a.length, a.width))
            if near.size:
                ego_box = box_corners(center[0], center[1], obs.ego.heading, p.length, p.width)
                # box_corners of the near boxes and boxes_intersect with the ego's, compiled.
                hit = np.empty(near.size, bool)
                boxes_touch_box(ego_box, a.x.astype(float), a.y.astype(float), np.cos(a.heading),
                                np.sin(a.heading), a.length.astype(float), a.width.astype(float),
                                near, hit)
                self._collided.update(a.ids[i] for i in near[hit])

    def _unroll(self, ego: EgoState, fc: Forecast, red: tuple[str, ...], targets: np.ndarray,
                cap: float) -> tuple[np.ndarray, np.ndarray]:
        """Batch IDM over the P proposals along their paths: progress and speed (P, K+1)."""
        c, p = self.cfg, self._params
        paths = self._paths
        num_p = targets.shape[0]
        pj = self._path_of
        hw = p.width / 2.0
        rear_xy = np.array([[ego.x, ego.y]])
        if self.options.path == "tuplan":
            p0 = np.array([float(self._exact_s(j, rear_xy)[0]) for j in range(len(paths.paths))])
        else:
            p0 = np.array([float(self._project(j, rear_xy)[0]) for j in range(len(paths.paths))])
        lengths = np.array([pa.length for pa in paths.paths])
        corridor_end = p0 + float(targets.max(initial=0.0)) * c.output_steps * c.dt

        # Frenet extents of every forecast box in every path's corridor: (J, F, M'), with the red
        # lights of route connectors appended as standing objects present in every map.
        f_num, m = fc.center.shape[0], fc.num_objects
        s_lo = np.full((len(paths.paths), f_num, m), np.inf)
        s_hi = np.full_like(s_lo, -np.inf)
        s_c = np.full_like(s_lo, -np.inf)
        # tuplan's lead search finds its own candidates (``_unroll_tuplan``).
        if m and self.options.lead != "tuplan":
            centers = fc.center.reshape(-1, 2)
            for j in range(len(paths.paths)):
                lo, hi = self._strip_extents(j, fc.corners.reshape(-1, 4, 2), hw)
                sc_ = self._path_s(j, paths.projectors[j].project(centers)[0])
                s_lo[j], s_hi[j], s_c[j] = lo.reshape(f_num, m), hi.reshape(f_num, m), sc_.reshape(f_num, m)
        speed = np.concatenate([fc.speed, np.zeros(len(red))])
        heading = np.concatenate([fc.heading, np.zeros(len(red))])
        if red:
            extra = np.full((len(paths.paths), f_num, len(red)), np.inf)
            lo_r, hi_r, c_r = extra.copy(), -extra.copy(), -extra.copy()
            for j in range(len(paths.paths)):
                for r, cid in enumerate(red):
                    iv = paths.red[j].get(cid)
                    # A connector the ego's front has entered no longer stops it.
                    entered = self.options.red_light_release == "front" and iv is not None \
                        and p0[j] + p.front_length > iv[0]
                    if iv is None or cid in self._collided_red or entered:
                        if entered:
                            self._collided_red.add(cid)
                        continue
                    lo_r[j, :, r], hi_r[j, :, r], c_r[j, :, r] = iv[0], iv[1], 0.5 * (iv[0] + iv[1])
            s_lo = np.concatenate([s_lo, lo_r], 2)
            s_hi = np.concatenate([s_hi, hi_r], 2)
            s_c = np.concatenate([s_c, c_r], 2)
        if self.options.lead == "tuplan":
            return self._unroll_tuplan(ego, fc, red, targets, cap, p0)
        in_corridor = ((s_hi >= (p0 - hw)[:, None, None]) & (s_lo <= (corridor_end + hw)[:, None, None]))
        s_lo = np.where(in_corridor, s_lo, np.inf)

        steps = c.output_steps
        prog = np.empty((num_p, steps + 1))
        vel = np.empty((num_p, steps + 1))
        pos = p0[pj].copy()
        v = np.full(num_p, ego.vx)
        prog[:, 0], vel[:, 0] = pos, v
        # tuplan's lead array starts as zeros: the first step sees a lead at progress 0 (D.2).
        lead_p, lead_v, lead_rear = np.zeros(num_p), np.zeros(num_p), np.zeros(num_p)
        v_des = np.maximum(targets, 1e-6)
        ab2 = 2.0 * math.sqrt(c.accel_max * c.decel_max)
        rows = np.arange(num_p)
        for k in range(1, steps + 1):
            if k % c.leading_agent_update_rate == 0 and s_lo.shape[2]:
                f = min(k // c.forecast_resolution, f_num - 1)
                lo, hi, sc = s_lo[pj, f], s_hi[pj, f], s_c[pj, f]  # (P, M')
                gap = np.maximum(np.maximum(lo - (pos + p.front_length)[:, None],
                                            (pos - p.rear_length)[:, None] - hi), 0.0)
                gap = np.where(np.isfinite(lo) & (sc > pos[:, None]), gap, np.inf)
                j = np.argmin(gap, 1)
                g = gap[rows, j]
                has = np.isfinite(g)
                ego_hd = np.array([np.interp(pos[i], paths.paths[pj[i]].s, paths.unwrapped[pj[i]])
                                   for i in range(num_p)]) if has.any() else np.zeros(num_p)
                lead_p = np.where(has, pos + np.where(has, g, 0.0), lengths[pj])
                lead_v = np.where(has, speed[j] * np.cos(heading[j] - ego_hd), 0.0)
                lead_rear = np.where(has, 0.0, p.length / 2.0)
            elif k % c.leading_agent_update_rate == 0:
                lead_p, lead_v, lead_rear = lengths[pj], np.zeros(num_p), np.full(num_p, p.length / 2.0)
            s_star = c.min_gap + v * c.headway + v * (v - lead_v) / ab2
            s_alpha = np.maximum(lead_p - pos - lead_rear, c.min_gap)
            ratio = np.minimum(v / v_des, 10.0)
            dv = c.accel_max * (1.0 - ratio ** c.exponent - (s_star / s_alpha) ** 2)
            dv = np.clip(dv, -c.decel_max, c.accel_max)
            pos = pos + c.dt * v
            v = np.clip(v + c.dt * dv, 0.0, cap)
            prog[:, k], vel[:, k] = pos, v
        return prog, vel

    def _unroll_tuplan(self, ego: EgoState, fc: Forecast, red: tuple[str, ...], targets: np.ndarray,
                       cap: float, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Batch IDM with tuplan's lead search (pdm_generator ``_update_leading_agents``).

        Every second step, per path: the objects of the current forecast map whose box meets
        the driving corridor and whose centre projects ahead of the proposal's progress are
        candidates; the lead is the one at the least polygon distance from the ego box at the
        proposal's previous pose, its progress = progress + that distance, its speed |v|
        cos(psi_obj - psi_pose) (0 for static objects; a red light leaves the speed as it
        was). Without a candidate the lead is the path end with rear length l/2. As in tuplan,
        within the 4 s proposal horizon the lead's speed and rear length carry over from the
        previous proposal of the same path where they are not set; beyond it (the chosen
        proposal alone) they start from zero."""
        c, p = self.cfg, self._params
        paths = self._paths
        num_j = len(paths.paths)
        num_p = targets.shape[0]
        pj = self._path_of
        hw = p.width / 2.0
        f_num, m = fc.center.shape[0], fc.num_objects
        lengths = np.array([pa.length for pa in paths.paths])
        end = p0 + float(targets.max(initial=0.0)) * c.output_steps * c.dt
        # The corridor polygons (GEOS buffers) are built only where asked: for boxes the distance
        # band cannot decide, for the red connectors, for a corridor of fewer than two vertices.
        spans = [self._corridor_span(j, p0[j], end[j]) for j in range(num_j)]
        # Objects meeting each path's corridor per map (J, F, M): a Frenet prefilter (a margin of
        # one box diagonal plus 1 m beyond the corridor's ends), then the distance band
        # (pdm_kernels.corridor_band) and shapely's exact test on the boxes it leaves.
        meet = np.zeros((num_j, f_num, m), bool)
        s_c = np.full((num_j, f_num, m), -np.inf)  # centre progress, where meeting
        if m:
            lo_xy, hi_xy = np.empty((f_num, m, 2)), np.empty((f_num, m, 2))  # bounding boxes
            box_bounds(fc.corners, lo_xy, hi_xy)
            diag = np.hypot(hi_xy[..., 0] - lo_xy[..., 0], hi_xy[..., 1] - lo_xy[..., 1])  # (F, M), as ptp
            flat_corners = fc.corners.reshape(-1, 4, 2)
            for j in range(num_j):
                # A box whose bounding box misses the corridor's cannot meet it: only the others
                # are projected for the prefilter (the same per-box test as on all of them). The
                # polygon lies within hw (1 + BAND_MARGIN) of the line and its caps within
                # hw sqrt 2 (1 + BAND_MARGIN) of the end vertices (corridor_band): those bounds
                # contain the polygon's.
                i0, i1 = spans[j]
                if i1 - i0 > 1:
                    xy = paths.paths[j].xy[i0:i1]
                    side, reach = hw * (1.0 + BAND_MARGIN), hw * math.sqrt(2.0) * (1.0 + BAND_MARGIN)
                    b_lo = np.minimum(xy.min(0) - side, np.minimum(xy[0], xy[-1]) - reach)
                    b_hi = np.maximum(xy.max(0) + side, np.maximum(xy[0], xy[-1]) + reach)
                    b = (b_lo[0], b_lo[1], b_hi[0], b_hi[1])
                else:
                    b = shapely.bounds(self._corridor(j, p0[j], end[j], hw))
                cand = ((hi_xy[..., 0] >= b[0]) & (lo_xy[..., 0] <= b[2])
                        & (hi_xy[..., 1] >= b[1]) & (lo_xy[..., 1] <= b[3]))
                near = np.zeros((f_num, m), bool)
                near[cand] = self._corridor_near(j, fc.corners[cand], diag[cand], p0[j], end[j], hw)
                rows_near = np.flatnonzero(near)
                if rows_near.size:
                    state = np.full(rows_near.size, 2, np.int8)
                    if i1 - i0 > 1:
                        corridor_band(paths.paths[j].xy, self._locate[j][0], i0, i1, hw, flat_corners,
                                      rows_near, state)
                    ask = state == 2
                    if ask.any():
                        # shapely.intersects(corridor, box), compiled (pdm_area_kernel: the exact
                        # predicate GEOS computes).
                        self._corridor(j, p0[j], end[j], hw)
                        hits = np.empty(int(ask.sum()), bool)
                        polygon_meets_boxes(self._corridors[j][2],
                                            np.ascontiguousarray(flat_corners[rows_near[ask]]), hits)
                        state[ask] = hits
                    meet[j].flat[rows_near] = state == 1
                if meet[j].any():
                    # The centre's progress decides "ahead": tuplan projects it on the path exactly.
                    s_c[j][meet[j]] = (self._exact_s(j, fc.center[meet[j]]) if self.options.path == "tuplan"
                                       else self._path_s(j, paths.projectors[j].project(fc.center[meet[j]])[0]))
        # Red route connectors (static polygons): meeting the corridor, centroid progress.
        # tuplan keeps the red connectors among the route roadblocks' lanes (``route_lane_dict``).
        red_ids = [cid for cid in red if cid not in self._collided_red and cid in self._map.index_of
                   and self._map.index_of[cid] in self._route_lanes]
        red_polys = np.array([self._map.lane_polygons[self._map.index_of[cid]] for cid in red_ids],
                             dtype=object)
        red_meet = np.zeros((num_j, len(red_ids)), bool)
        red_s = np.zeros((num_j, len(red_ids)))
        if red_ids:
            cen = shapely.get_coordinates(shapely.centroid(red_polys))
            for j in range(num_j):
                red_meet[j] = shapely.intersects(self._corridor(j, p0[j], end[j], hw), red_polys)
                red_s[j] = self._exact_s(j, cen) if self.options.path == "tuplan" else self._project(j, cen)

        steps, k_prop = c.output_steps, c.proposal_steps
        prog = np.empty((num_p, steps + 1))
        vel = np.empty((num_p, steps + 1))
        # state rows: progress, speed, lead progress, lead speed, lead rear length (P,) each;
        # tuplan's lead array starts as zeros.
        state = np.zeros((5, num_p))
        state[0], state[1] = p0[pj], ego.vx
        prog[:, 0], vel[:, 0] = state[0], state[1]
        v_des = np.maximum(targets, 1e-6)
        ab2 = 2.0 * math.sqrt(c.accel_max * c.decel_max)
        idm = np.array([c.min_gap, c.headway, ab2, c.accel_max, c.decel_max, c.dt, cap])
        geo = np.array([p.rear_axle_to_center, p.length, p.width, p.length / 2.0])
        n_frac = len(c.speed_limit_fractions)
        path_end = lengths[pj]
        nonneg = self.options.idm_speed == "nonnegative"
        # One compiled call per step (pdm_kernels.unroll_step): every second step the lead
        # search (poses, ego boxes, gaps to the objects ahead, tuplan's carried lead state),
        # then the IDM update. numpy computes the IDM's ``** exponent`` between the calls (its
        # pow rounds differently from numba's); the red connectors' polygons stay with shapely's
        # exact distance, asked only when one is ahead.
        pose = np.zeros((num_p, 3))
        ego_box = np.zeros((num_p, 4, 2))
        gap = np.empty((num_p, m + len(red_ids)))
        red_ahead = np.zeros((num_p, len(red_ids)), bool)
        speed_v = state[1]
        if svml_exact():
            # The whole loop in one compiled call (numpy's own pow inside), back here only on a
            # step where a red connector is ahead, for shapely's distances.
            pad = -(-num_p // 8) * 8
            ratio, expo, pw = np.ones(pad), np.full(pad, float(c.exponent)), np.empty(pad)
            k = 1
            while k <= steps:
                k = unroll_run(k, steps, k_prop, c.leading_agent_update_rate, c.forecast_resolution,
                               f_num, v_des, ratio, expo, pw, state, pj, meet, s_c, fc.corners,
                               red_meet, red_s, *self._packed, geo, fc.speed, fc.heading, path_end,
                               n_frac, pose, ego_box, gap, red_ahead, idm, nonneg, prog, vel)
                if k <= steps:
                    ego_polys = shapely.polygons(ego_box)
                    gap[:, m:] = np.where(red_ahead, shapely.distance(ego_polys[:, None],
                                                                      red_polys[None]), np.inf)
                    unroll_finish(k, k <= k_prop, pw, state, pose, gap, fc.speed, fc.heading,
                                  path_end, geo[3], n_frac, idm, nonneg, prog, vel)
                    k += 1
            return prog, vel
        for k in range(1, steps + 1):
            update = k % c.leading_agent_update_rate == 0
            f = min(k // c.forecast_resolution, f_num - 1)
            pw = np.minimum(speed_v / v_des, 10.0) ** c.exponent
            if unroll_step(k, update, f, k <= k_prop, pw, state, pj, meet, s_c, fc.corners, red_meet,
                           red_s, *self._packed, geo, fc.speed, fc.heading, path_end, n_frac, pose,
                           ego_box, gap, red_ahead, idm, nonneg, prog, vel):
                ego_polys = shapely.polygons(ego_box)
                gap[:, m:] = np.where(red_ahead, shapely.distance(ego_polys[:, None], red_polys[None]),
                                      np.inf)
                unroll_finish(k, k <= k_prop, pw, state, pose, gap, fc.speed, fc.heading, path_end,
                              geo[3], n_frac, idm, nonneg, prog, vel)
        return prog, vel

    def _project(self, j: int, pts: np.ndarray) -> np.ndarray:
        s, _, _ = self._paths.projectors[j].project(pts)
        s = self._path_s(j, s)
        far = ~np.isfinite(s)
        if far.any():
            s[far] = self._paths.paths[j].project(pts[far])[0]
        return s

    def _corridor_span(self, j: int, start: float, end: float) -> tuple[int, int]:
        """The vertices i0 .. i1 - 1 of path ``j`` with arc length in [start, end] clipped to
        the path (``corridor_polygon``'s line when i1 - i0 > 1)."""
        pa = self._paths.paths[j]
        lo, hi = float(np.clip(start, 0.0, pa.length)), float(np.clip(end, 0.0, pa.length))
        return int(np.searchsorted(pa.s, lo, side="left")), int(np.searchsorted(pa.s, hi, side="right"))

    def _corridor(self, j: int, start: float, end: float, hw: float) -> shapely.Geometry:
        """``corridor_polygon`` of path ``j``, the last one kept (with its ring segments, in
        ``self._corridors[j][2]``): a call whose clipped
        [start, end] keeps the same vertices (the ego standing or creeping) buffers the same
        line, so the polygon is reused."""
        pa = self._paths.paths[j]
        lo, hi = float(np.clip(start, 0.0, pa.length)), float(np.clip(end, 0.0, pa.length))
        i0, i1 = np.searchsorted(pa.s, lo, side="left"), np.searchsorted(pa.s, hi, side="right")
        # Two or more vertices: the line is those vertices; else shapely's substring of (lo, hi).
        key = (i0, i1, hw) if i1 - i0 > 1 else (lo, hi, hw)
        cached = self._corridors.get(j)
        if cached is None or cached[0] != key:
            polygon = corridor_polygon(pa, start, end, hw)
            cached = self._corridors[j] = (key, polygon, ring_segments(polygon))
        return cached[1]

    def _corridor_near(self, j: int, corners: np.ndarray, diag: np.ndarray, start: float, end: float,
                       hw: float) -> np.ndarray:
        """The corridor prefilter of path ``j`` for boxes (K, 4, 2) with bounding-box diagonals
        ``diag`` (K,): the box's part inside the strip |d| <= hw reaches [start - hw - diag - 1,
        end + hw + diag + 1] (``_strip_extents``). Shape (K,) bool. Compiled
        (``pdm_kernels.corridor_near``, the same float operations); the numpy code runs when a
        corner projects onto a path end, where ``extend_ends`` moves it."""
        near = np.empty(len(corners), bool)
        pts = corners.reshape(-1, 2)
        z = pts[:, 0] + 1j * pts[:, 1]  # as PathProjector.project
        s_map = self._paths.s_map[j]
        even_s, path_s = s_map if s_map is not None else (np.zeros(1), np.zeros(1))
        if corridor_near(z, *self._paths.projectors[j].kernel_args(), s_map is not None, even_s,
                         path_s, hw, diag, start - hw, end + hw, near):
            return near
        lo, hi = self._strip_extents(j, corners, hw)
        return np.isfinite(lo) & (hi >= start - hw - diag - 1.0) & (lo <= end + hw + diag + 1.0)

    def _strip_extents(self, j: int, corners: np.ndarray, hw: float) -> tuple[np.ndarray, np.ndarray]:
        """Arc-length extent (K,), (K,) on path ``j`` of the boxes' (K, 4, 2) parts inside the
        strip |d| <= hw (``strip_extent`` of the raster projections); +inf / -inf for a box
        off the projector's band or wholly on one side of the strip."""
        s, d, _ = self._paths.projectors[j].project(corners.reshape(-1, 2))
        s, d = self._path_s(j, s).reshape(-1, 4), d.reshape(-1, 4)
        lo, hi = strip_extent(np.nan_to_num(s, nan=0.0), np.nan_to_num(d, posinf=1e9), hw)
        # Boxes wholly on one side of the strip miss it (strip_extent alone would keep a box
        # whose edge runs parallel to the strip outside it).
        bad = ~np.isfinite(d).all(1) | (d.max(1) < -hw) | (d.min(1) > hw)
        lo[bad], hi[bad] = np.inf, -np.inf
        return lo, hi

    def _poses_along(self, progress: np.ndarray) -> np.ndarray:
        """Rear-axle poses (P, K+1, 3) at each proposal's progress on its path."""
        out = np.empty(progress.shape + (3,))
        poses_along(np.ascontiguousarray(progress, dtype=float), self._path_of, *self._packed, out)
        return out

    def _emergency_brake(self, obs: Observation) -> Trajectory:
        """tuplan's emergency brake (D.5): poses on a straight line along the heading at c t."""
        c, ego = self.cfg, obs.ego
        v, a = ego.vx, ego.ax
        if v > c.brake_stopped_speed:
            u = float(np.clip(-c.brake_gain_moving * v, c.brake_min_accel, c.brake_max_accel))
            cmd = c.brake_speed_factor * (v + u)
        else:
            cmd = float(np.clip(-c.brake_gain_stopped * v - a, c.brake_min_accel, c.brake_max_accel))
        tau = c.dt * np.arange(c.output_steps + 1)
        return Trajectory(t=obs.t + tau, x=ego.x + cmd * tau * math.cos(ego.heading),
                          y=ego.y + cmd * tau * math.sin(ego.heading),
                          heading=np.full(tau.shape, ego.heading), v=np.zeros(tau.shape))

    def reference_path(self) -> np.ndarray | None:
        """The centreline (P, 3) x, y, heading (built with the planner)."""
        return self._poses


@register("pdm-closed", options=PDMOptions)
def build_pdm_closed(ctx: PlannerContext, options: PDMOptions) -> PDMClosedPlanner:
    return PDMClosedPlanner(ctx.scenario, ctx.map_index, options=options)
