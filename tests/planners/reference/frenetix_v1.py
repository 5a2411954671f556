"""Reference copy of the planner as it chose before the speed-up (issue 16); tests compare
the shipped planner against it step by step. Not registered, never imported by the package.

Original module docstring follows.

A Frenet sampling planner in the style of Frenetix (TUM-AVS Frenetix-Motion-Planner).

Every call samples N = 9 end offsets x 15 end velocities x 6 horizons = 810 trajectories along
the route path (``frenet_sampling``: quartic s(t) for velocity keeping, quintic d(t)), over
3.0 s at 0.1 s, and keeps the cheapest one that is

* kinematically feasible: longitudinal acceleration within nuPlan's comfort bounds (and the
  CommonRoad vehicle's physical limit above its switching speed), path curvature within the
  bicycle's steering limit, yaw rate within nuPlan's comfort bound;
* inside the drivable area (the ego's box corners, every 0.2 s, on a raster of the drivable area
  around the path: lateral extents along the path are wrong inside intersections, where the box's
  heading and the road's shape both matter) and out of oncoming lanes (the ego centre within the
  lateral run around the path free of lanes more than 90 degrees and connectors more than 135
  degrees off the path: inside intersections the connectors of crossing directions overlap the
  ego's own, and walled in by them it would stop mid-turn);
* free of collisions with constant-velocity predictions of the other agents, with RED route
  connectors and the end of the mapped road as standing walls across the road;
* preferably also able to stop behind whatever is ahead from its end state (the output drives on
  past the 3 s horizon at the end speed; see ``_short_of_stopping``). If no sample is, the
  cheapest collision-free one is taken.

Cost (Frenetix cost.yaml weights): lateral jerk 1, longitudinal jerk 1, velocity offset 1,
distance to the reference path 3, prediction 200, each a time integral over the horizon
(jerks squared, velocity offset squared, |d|, and a collision risk: the sum over agents of a
Gaussian of the Frenet gap, its spread growing with the prediction time).

Below 2 m/s the lateral quintic is a function of the distance travelled instead of time (Frenetix's
low-velocity mode), so a car that barely moves cannot be asked to slide sideways. When no sample
is valid the emergency mode "stopping" brakes along the current offset at the physical limit.

The output must cover 8 s: the chosen trajectory is extended along the reference path at its
end speed and end offset. The DualAD speed cap bounds the sampled end velocities, the desired
velocity, the extension and every output speed (v <= cap). The desired velocity is the lane's
limit, lowered near the end of the mapped road so that the ego stops there comfortably, and ahead
of curves (v <= sqrt(a_lat / kappa), omega_max / kappa, approached at a comfortable deceleration);
a sample whose end speed exceeds that curve speed counts as not safe (see above). When no sample is
valid because the ego is already partly off the road or in an oncoming lane, the feasible
collision-free sample that stays valid longest is taken instead of the emergency stop.

Geometry is Frenet: agents' predicted corners are projected onto the path once per call and each
agent becomes an (s, d) bounding box per time step; the ego is the rectangle [s - rear, s + front]
x [d - width/2, d + width/2] around its rear axle. This is exact on straight roads and close on
gentle curves. In the time-parametrised mode s depends only on (end velocity, horizon) and d only
on (end offset, horizon), so the 810 x 31 x M overlap tests reduce to 90 + 54 profiles combined by
matrix products.

Implemented in numpy rather than with the ``frenetix`` package (LGPL-3.0, a compiled C++ core
with bundled OpenMP and Fortran runtimes): the package is only the trajectory handler (sampling,
feasibility and cost functions); the planner around it (reference path, predictions, collision
and road checks) is the CommonRoad-based Frenetix-Motion-Planner, which we would have to
re-create on our scenes either way. The vectorised numpy version meets the ~8 ms anchor for 800
trajectories without a compiled dependency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from dualad_cli.geometry import Polyline, box_corners, box_polygons, resample_polyline
from tests.planners.reference.frenet_sampling_v1 import quartic_velocity_keeping, quintic, third_difference
from dualad_cli.planners.idm import connector_intervals
from dualad_cli.planners.parts.route import PathProjector, plan_route
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AGENT_KINDS, AgentKind, Scenario
from dualad_cli.sim.state import AgentsView, EgoState, Observation, Trajectory


@dataclass(frozen=True, slots=True)
class FrenetixConfig:
    """Constants of the Frenet planner with their sources. SI units."""

    #: Frenetix planning.yaml: dt 0.1 s, planning horizon 3.0 s, shortest horizon t_min 1.1 s.
    dt: float = 0.1
    horizon: float = 3.0
    t_min: float = 1.1
    #: Frenetix planning.yaml: lateral end offsets d in [-3, 3] m.
    d_min: float = -3.0
    d_max: float = 3.0
    #: Ours: samples per dimension (Frenetix sampling density 2-3 gives a few hundred to ~1000).
    num_d: int = 9
    num_v: int = 15
    num_t: int = 6
    #: Frenetix planning.yaml: low-velocity mode below 2 m/s.
    low_velocity: float = 2.0
    #: Frenetix cost.yaml weights.
    w_lateral_jerk: float = 1.0
    w_longitudinal_jerk: float = 1.0
    w_velocity_offset: float = 1.0
    w_distance_to_reference: float = 3.0
    w_prediction: float = 200.0
    #: Ours: spread (m) of the collision risk, at t = 0 and its growth per second of prediction.
    risk_sigma_s: float = 1.0
    risk_sigma_s_rate: float = 0.5
    risk_sigma_d: float = 0.3
    risk_sigma_d_rate: float = 0.1
    #: Longitudinal acceleration limits of the samples: nuPlan's comfort bounds (ego_lon_acceleration
    #: statistics: -4.05 .. 2.40 m/s^2), tighter than the CommonRoad vehicle's physical 11.5 m/s^2,
    #: so that a chosen plan does not fail the comfort metric. Ours: the upper bound keeps a
    #: 0.4 m/s^2 margin, because the tracked centre acceleration adds d omega^2 in turns and the
    #: LQR overshoots a little (2.40 -> 2.0).
    a_min: float = -4.05
    a_max: float = 2.0
    #: CommonRoad vehicle model (Frenetix's default vehicle, BMW 320i): physical limit 11.5 m/s^2
    #: with full acceleration up to the switching speed 7.319 m/s, a_max v_switch / v above it;
    #: the emergency stop brakes at the physical limit.
    physical_a_max: float = 11.5
    v_switch: float = 7.319
    #: Ours: gap (m) an end state keeps to the stopping point behind an agent (IDM's s0: 1 m).
    min_gap: float = 1.0
    #: Ours: deceleration (m/s^2) that bounds the desired speed by the distance left to the end of
    #: the mapped road, where the planner must stop (the path's end is a standing wall).
    end_of_road_decel: float = 2.0
    #: nuPlan comfort bound on the yaw rate (ego_yaw_rate_statistics.yaml: 0.95 rad/s).
    max_yaw_rate: float = 0.95
    #: nuPlan kinematic_bicycle.py steering limit pi/3: curvature <= tan(pi/3) / wheelbase.
    max_steering: float = math.pi / 3.0
    #: Ours: desired speed when the lane has no limit (m/s), and the output horizon (s).
    fallback_speed: float = 15.0
    output_horizon: float = 8.0
    #: Ours: radius (m) around the ego in which agents are predicted.
    agent_radius: float = 60.0
    #: Ours: path resampling (m), the drivable extent's stations (m) and lateral probe step (m).
    path_spacing: float = 1.0
    extent_step: float = 0.25
    extent_reach: float = 8.0
    #: Ours: cell (m) of the drivable-area raster the samples' box corners are looked up in. A
    #: cell counts as drivable when its centre is, so a corner is misjudged by at most half a
    #: diagonal (0.18 m), inside nuPlan's drivable_area_compliance tolerance of 0.3 m.
    drivable_cell: float = 0.25
    #: Ours: the corners are checked every this many time steps (0.2 s: a box moves < 3 m).
    road_check_stride: int = 2
    #: Ours: curve speed. The desired speed at the path's curvature kappa is at most
    #: sqrt(a_lat / kappa) (nuPlan's comfort bound on the lateral acceleration is 4.89 m/s^2;
    #: 3.5 leaves a margin for the tracker and the samples' own offsets) and max_yaw_rate / kappa,
    #: approached from afar at curve_decel; kappa is smoothed over curvature_window metres,
    #: because the chained lane centrelines have kinks at their joints.
    curve_lat_accel: float = 3.5
    curve_decel: float = 2.0
    curvature_window: float = 5.0
    #: Ours: a lane whose direction differs from the path's by more than this (rad) is oncoming;
    #: the ego centre must stay out of it (nuPlan's driving_direction_compliance fails a car that
    #: makes 6 m of backward progress along its lane within 1 s).
    max_direction_deviation: float = math.pi / 2.0
    #: Ours: the same for lane connectors (3 pi / 4). Inside an intersection the connectors of
    #: crossing directions overlap the ego's own; one at 90 degrees gives no backward progress
    #: (the metric's measure), and walling the ego in by them would stop it mid-turn.
    max_connector_deviation: float = 3.0 * math.pi / 4.0
    #: Ours: lateral probe step (m) of the oncoming-lane extent and its reach beyond the largest
    #: sampled offset (m); coarser than the drivable extent's, as lanes are metres wide.
    direction_step: float = 0.5
    direction_margin: float = 1.0

    @property
    def num_steps(self) -> int:
        return int(round(self.horizon / self.dt))


_IS_AGENT = np.zeros(max(int(k) for k in AgentKind) + 1, bool)
_IS_AGENT[[int(k) for k in AGENT_KINDS]] = True


def lateral_extent(path: Polyline, drivable: shapely.Geometry, step: float, reach: float) -> np.ndarray:
    """Drivable lateral interval [d_right, d_left] (m) at every path vertex, shape (P, 2).

    Probes offsets -reach .. reach every ``step`` along each vertex's normal (one vectorised
    ``contains_xy``) and keeps the contiguous run around d = 0 (the path itself counts as drivable).
    """
    offs = np.arange(-reach, reach + 1e-9, step)
    normal = np.stack([-np.sin(path.heading), np.cos(path.heading)], -1)
    pts = path.xy[:, None, :] + offs[None, :, None] * normal[:, None, :]
    inside = shapely.contains_xy(drivable, pts[..., 0], pts[..., 1])
    zero = int(np.argmin(np.abs(offs)))
    inside[:, zero] = True
    # Walk outwards from d = 0: the first outside probe on each side ends the run.
    right = inside[:, :zero + 1][:, ::-1]
    left = inside[:, zero:]
    n_r = np.where(right.all(1), right.shape[1], np.argmin(right, 1))
    n_l = np.where(left.all(1), left.shape[1], np.argmin(left, 1))
    return np.stack([offs[zero - n_r + 1], offs[zero + n_l - 1]], -1)


def _contiguous_run(inside: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """[d_lo, d_hi] (P, 2) of the run of True probes (P, O) around offset 0 (forced True)."""
    zero = int(np.argmin(np.abs(offs)))
    inside = inside.copy()
    inside[:, zero] = True
    right = inside[:, :zero + 1][:, ::-1]
    left = inside[:, zero:]
    n_r = np.where(right.all(1), right.shape[1], np.argmin(right, 1))
    n_l = np.where(left.all(1), left.shape[1], np.argmin(left, 1))
    return np.stack([offs[zero - n_r + 1], offs[zero + n_l - 1]], -1)


def direction_extent(path: Polyline, map_index: MapIndex, step: float, reach: float,
                     max_deviation: float, max_connector_deviation: float | None = None) -> np.ndarray:
    """Lateral interval [d_right, d_left] (m) at every path vertex, shape (P, 2), in which no
    oncoming lane lies.

    A probe on a vertex's normal is oncoming when it lies in some lane and every lane containing
    it runs more than ``max_deviation`` off the path's heading there (on a wide road surface the
    drivable area alone would let a sample offset into the lanes of the other direction). Probes
    in no lane are fine here (the drivable-area check judges them). One spatial-index query and
    one vectorised baseline projection for all probes; built once per job.
    """
    if max_connector_deviation is None:
        max_connector_deviation = max_deviation
    offs = np.arange(-reach, reach + 1e-9, step)
    normal = np.stack([-np.sin(path.heading), np.cos(path.heading)], -1)
    pts = (path.xy[:, None, :] + offs[None, :, None] * normal[:, None, :]).reshape(-1, 2)
    hdg = np.repeat(path.heading, offs.size)
    points = shapely.points(pts)
    hit_pt, hit_lane = map_index.lane_tree.query(points, predicate="within")
    in_lane = np.zeros(len(pts), bool)
    agrees = np.zeros(len(pts), bool)
    if hit_pt.size:
        lines = np.array([b.linestring() for b in map_index.baselines], dtype=object)[hit_lane]
        at = shapely.line_locate_point(lines, points[hit_pt])
        # The lane's direction at the probe: the chord over half a metre ahead (behind at its end).
        length = shapely.length(lines)
        a = np.minimum(at, np.maximum(length - 0.5, 0.0))
        p0 = shapely.get_coordinates(shapely.line_interpolate_point(lines, a))
        p1 = shapely.get_coordinates(shapely.line_interpolate_point(lines, a + 0.5))
        lane_hd = np.arctan2(p1[:, 1] - p0[:, 1], p1[:, 0] - p0[:, 0])
        dev = np.abs(np.remainder(lane_hd - hdg[hit_pt] + math.pi, 2.0 * math.pi) - math.pi)
        # Connectors cross each other inside intersections: a connector makes a probe oncoming
        # only when it runs against the path (beyond max_connector_deviation), a lane proper
        # already beyond max_deviation; any agreeing lane or connector containing it clears it.
        conn = map_index.is_connector[hit_lane]
        against = np.where(conn, dev > max_connector_deviation, dev > max_deviation)
        in_lane[hit_pt[against]] = True
        agrees[hit_pt[dev <= max_deviation]] = True
    ok = (~in_lane | agrees).reshape(len(path.xy), offs.size)
    return _contiguous_run(ok, offs)


def curve_speed_profile(path: Polyline, cfg: "FrenetixConfig") -> np.ndarray:
    """Highest speed (m/s) at every path vertex, shape (P,), from which the ego can slow at
    ``curve_decel`` to the curve speed of every vertex ahead.

    The samples only look 3 s ahead and the yaw-rate feasibility then leaves only those that
    drift to the outside of a turn taken too fast; anticipating the curve keeps them on it.
    v_c(s) = min(sqrt(a_lat / kappa), omega_max / kappa); the profile is
    v(s)^2 = min over s' >= s of v_c(s')^2 + 2 b (s' - s), a reversed running minimum.
    """
    hd = np.unwrap(path.heading)
    kappa = np.abs(np.gradient(hd, path.s)) if len(hd) > 1 else np.zeros(len(hd))
    spacing = float(np.mean(np.diff(path.s))) if len(hd) > 1 else 1.0
    win = max(1, int(round(cfg.curvature_window / max(spacing, 1e-6))))
    kappa = np.convolve(kappa, np.ones(win) / win, mode="same")
    kappa = np.maximum(kappa, 1e-9)
    v_c = np.minimum(np.sqrt(cfg.curve_lat_accel / kappa), cfg.max_yaw_rate / kappa)
    reach = v_c**2 + 2.0 * cfg.curve_decel * path.s
    return np.sqrt(np.maximum(np.minimum.accumulate(reach[::-1])[::-1] - 2.0 * cfg.curve_decel * path.s, 0.0))


class DrivableRaster:
    """Occupancy raster of the drivable area in the band around a path, for O(1) look-ups of
    many points per call (one vectorised ``contains_xy`` at build; cells off the band are
    not drivable: no sample reaches them).

    Cells are labelled around every path vertex over the band's width (the union of the
    vertices' squares covers the band of a path resampled at about ``cell`` .. 1 m spacing)."""

    def __init__(self, path: Polyline, drivable: shapely.Geometry, band: float, cell: float):
        xy = path.xy
        lo = xy.min(0) - band - cell
        hi = xy.max(0) + band + cell
        shape = np.ceil((hi - lo) / cell).astype(np.int64) + 1
        # Coarsen on huge boxes so that the grid's memory stays bounded (16 M cells).
        while np.prod(shape) > 16_000_000:
            cell *= 2.0
            shape = np.ceil((hi - lo) / cell).astype(np.int64) + 1
        self._origin, self._cell, self._shape = lo, cell, shape
        spacing = float(np.max(np.diff(path.s))) if len(xy) > 1 else cell
        r = int(np.ceil(max(band, spacing) / cell))
        base = np.floor((xy - lo) / cell).astype(np.int64)
        off = np.arange(-r, r + 1)
        ix = (base[:, 0, None, None] + off[None, :, None]).clip(0, shape[0] - 1)
        iy = (base[:, 1, None, None] + off[None, None, :]).clip(0, shape[1] - 1)
        ix, iy = np.broadcast_arrays(ix, iy)
        flat = np.unique(ix.ravel() * shape[1] + iy.ravel())
        cx, cy = np.divmod(flat, shape[1])
        centres = lo + (np.column_stack([cx, cy]) + 0.5) * cell
        grid = np.zeros(tuple(shape), bool)
        grid[cx, cy] = shapely.contains_xy(drivable, centres[:, 0], centres[:, 1])
        self._grid = grid

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether points lie on drivable cells; shapes broadcast, out-of-box points are not."""
        ix = np.floor((x - self._origin[0]) / self._cell).astype(np.int64)
        iy = np.floor((y - self._origin[1]) / self._cell).astype(np.int64)
        inside = (ix >= 0) & (iy >= 0) & (ix < self._shape[0]) & (iy < self._shape[1])
        return inside & self._grid[np.clip(ix, 0, self._shape[0] - 1), np.clip(iy, 0, self._shape[1] - 1)]


class FrenetixPlanner:
    """Sampling planner in the Frenet frame of the route path. Built per job."""

    name = "frenetix"

    def __init__(self, scenario: Scenario, map_index: MapIndex, cfg: FrenetixConfig | None = None):
        self.cfg = cfg or FrenetixConfig()
        self._scenario = scenario
        self._map = map_index
        self._params = scenario.ego.params
        self._path: Polyline | None = None
        self.last_info: dict[str, float] = {}
        c = self.cfg
        self._t = c.dt * np.arange(c.num_steps + 1)
        self._d_samples = np.linspace(c.d_min, c.d_max, c.num_d)
        self._horizons = np.linspace(c.t_min, c.horizon, c.num_t)

    # ------------------------------------------------------------------ initialisation
    def _initialise(self, ego: EgoState) -> None:
        c, p, mi = self.cfg, self._params, self._map
        footprint = box_polygons(*ego.center(p), ego.heading, p.length, p.width)
        duration = float(self._scenario.timestamps[-1] - self._scenario.timestamps[0])
        lim = mi.speed_limits[np.isfinite(mi.speed_limits)]
        v_guess = max(c.fallback_speed, ego.speed, float(lim.max()) if lim.size else 0.0)
        route = plan_route(mi, self._scenario.route_roadblock_ids, np.array(ego.center(p)),
                           ego.heading, footprint, v_guess * (duration + c.output_horizon) + p.length)
        self.route = route
        self._path = Polyline.from_xy(resample_polyline(route.path.xy, c.path_spacing))
        agents = self._scenario.agents
        max_diag = float(np.hypot(agents.length, agents.width).max()) if agents.num_agents else 0.0
        band = max(abs(c.d_min), c.d_max) + p.length + max_diag
        self._projector = PathProjector(self._path, c.path_spacing, band)
        self._unwrapped = np.unwrap(self._path.heading)
        self._extent = lateral_extent(self._path, mi.drivable_area, c.extent_step, c.extent_reach)
        # The end vertices lie on the drivable area's boundary; they take their neighbours' extent.
        self._extent[0], self._extent[-1] = self._extent[1], self._extent[-2]
        self._direction = direction_extent(self._path, mi, c.direction_step,
                                           max(abs(c.d_min), c.d_max) + c.direction_margin,
                                           c.max_direction_deviation, c.max_connector_deviation)
        self._curve_speed = curve_speed_profile(self._path, c)
        # The band every sampled box corner can reach: the largest offset plus the box's
        # farthest corner from the rear axle.
        corner_reach = math.hypot(max(p.front_length, p.rear_length), p.width / 2.0)
        self._road = DrivableRaster(self._path, mi.drivable_area,
                                    max(abs(c.d_min), c.d_max) + corner_reach + 1.0, c.drivable_cell)
        hd_ends = self._unwrapped[[0, -1]]
        self._end_dir = np.stack([np.cos(hd_ends), np.sin(hd_ends)], -1)
        self._red = connector_intervals(route, mi, self._scenario.route_roadblock_ids, self._path,
                                        p.width / 2.0)
        self._passed_red: set[str] = set()
        self._poses = np.column_stack([self._path.xy, self._path.heading])

    def _project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, d, _ = self._projector.project(pts)
        far = ~np.isfinite(s)
        if far.any():
            s2, d2, _ = self._path.project(pts[far])
            s[far], d[far] = s2, d2
        return s, d

    def _speed_limit(self, ego: EgoState) -> float:
        lanes = self._map.lanes_containing(np.array([[ego.x, ego.y]]))[0]
        route = [self._map.index_of[l] for l in self.route.lane_ids]
        on = [l for l in lanes if l in route] or lanes
        lims = self._map.speed_limits[on] if on else np.array([])
        lims = lims[np.isfinite(lims) & (lims > 0)]
        if lims.size:
            return float(lims.min())
        return self.route.speed_limit if self.route.speed_limit else self.cfg.fallback_speed

    # ------------------------------------------------------------------ planning
    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        c, p = self.cfg, self._params
        ego = obs.ego
        if self._path is None:
            self._initialise(ego)
        cap = max(float(speed_cap), 0.0)
        v_des = min(self._speed_limit(ego), cap)
        self._obs_red = obs.red_connectors
        # Stop comfortably at the end of the mapped road: v^2 = 2 b (distance left).
        (s_now,), _ = self._project(np.array([[ego.x, ego.y]]))
        left = self._path.length - s_now - p.front_length
        v_des = min(v_des, math.sqrt(2.0 * c.end_of_road_decel * max(left, 0.0)))
        # Slow ahead of curves (the profile already brakes towards the tighter ones ahead).
        v_des = min(v_des, float(np.interp(s_now, self._path.s, self._curve_speed)))
        # Frenet start state of the rear axle (the trajectory's reference point).
        (s0,), (d0,) = self._project(np.array([[ego.x, ego.y]]))
        path_hd = float(np.interp(s0, self._path.s, self._unwrapped))
        theta = math.remainder(ego.heading - path_hd, 2.0 * math.pi)
        v0 = max(ego.vx, 0.0)
        # The samples start from the current acceleration clamped into their limits: after an
        # emergency stop the measured deceleration exceeds them, and unclamped every sample would
        # be infeasible at t = 0 and the emergency mode would lock itself in.
        a0 = min(max(ego.ax, c.a_min), c.a_max)
        v_end = np.linspace(0.0, max(v_des, 0.0), c.num_v)
        d_end, v_end, horizon = (a.ravel() for a in np.meshgrid(self._d_samples, v_end,
                                                                self._horizons, indexing="ij"))
        t = self._t
        s, ds, dds = quartic_velocity_keeping(s0, v0, a0, v_end, horizon, t)
        low = v0 < c.low_velocity
        if low:
            # d as a function of the distance travelled: d'(0) = tan(theta) per metre.
            sigma = s - s0
            d = quintic(d0, math.tan(theta), 0.0, d_end, sigma[:, -1].copy(), sigma)
            d = np.where(sigma[:, -1:] > 1e-3, d, d0)
        else:
            d = quintic(d0, v0 * math.sin(theta), a0 * math.sin(theta), d_end, horizon, t)
        valid, safe, cost, info, fallback = self._evaluate(s, ds, dds, d, t, obs, v_des,
                                                           separable=not low)
        # Prefer samples that end able to stop behind what is ahead (and slow enough for the
        # curves ahead); else any valid one; else, when the ego is already partly off the road
        # or in an oncoming lane, the feasible collision-free samples that leave it soonest
        # (braking to a halt there would not bring it back); else the emergency mode "stopping".
        pick = valid & safe if (valid & safe).any() else valid
        if not pick.any() and np.isfinite(fallback).any():
            pick = fallback == fallback.min()
        if pick.any():
            k = int(np.flatnonzero(pick)[np.argmin(cost[pick])])
            s_k, d_k, v_k, mode = s[k], d[k], ds[k], 0.0
        else:
            s_k, d_k, v_k = self._stopping(s0, v0, d0, t)
            mode = 1.0
        self.last_info = {"frenetix_valid": float(valid.sum()), "frenetix_safe": float((valid & safe).sum()),
                          "frenetix_emergency": mode,
                          "frenetix_cost": float(cost[pick].min()) if pick.any() else math.inf,
                          **info}
        return self._to_trajectory(obs.t, s_k, d_k, v_k, cap)

    def _evaluate(self, s, ds, dds, d, t, obs: Observation, v_des: float, separable: bool):
        """Validity (N,), terminal safety (N,) and cost (N,) of every sample."""
        c, p = self.cfg, self._params
        dt = c.dt
        # Cartesian speed, curvature and yaw rate from the Frenet motion, by finite differences
        # of the poses (exact enough at 0.1 s and robust to the path's own curvature).
        xy = self._frenet_to_xy(s, d)
        step = np.diff(xy, axis=1)  # (N, K-1, 2)
        speed = np.hypot(step[..., 0], step[..., 1]) / dt
        heading = np.arctan2(step[..., 1], step[..., 0])
        yaw_rate = np.remainder(np.diff(heading, axis=1) + math.pi, 2.0 * math.pi) - math.pi
        yaw_rate /= dt
        moving = (speed[:, 1:] > 0.5) & (speed[:, :-1] > 0.5)  # headings of standing steps are noise
        kappa = np.where(moving, yaw_rate / np.maximum(speed[:, 1:], 1e-3), 0.0)
        a_lon = dds
        a_up = np.minimum(c.a_max, c.physical_a_max * np.minimum(1.0, c.v_switch / np.maximum(ds, 1e-3)))
        kappa_max = math.tan(c.max_steering) / p.wheelbase
        feasible = (np.all((a_lon <= a_up + 1e-9) & (a_lon >= c.a_min - 1e-9), 1)
                    & np.all(np.abs(kappa) <= kappa_max, 1)
                    & np.all(~moving | (np.abs(yaw_rate) <= c.max_yaw_rate), 1)
                    & np.all(ds >= -1e-6, 1))
        # Drivable area: the ego's box corners in the drivable raster every few steps (from the
        # first step on: the current box is not the sample's choice). Lateral extents along the
        # path are not enough: in a turn the box's heading and the road's shape both matter.
        # Only feasible samples are checked: an infeasible one is neither chosen nor a fallback,
        # so its road check cannot change the result (and most samples are infeasible).
        ks = np.arange(c.road_check_stride, s.shape[1], c.road_check_stride)
        cand = np.flatnonzero(feasible)
        bad = np.ones((s.shape[0], len(ks)), bool)
        n_off = n_wrong = 0.0
        if cand.size:
            pts = xy[cand][:, ks]  # rear axles (F, k, 2)
            # Heading of each checked pose: that of the step leading to it, the path's where
            # standing.
            sp, hd, s_c, d_c = speed[cand], heading[cand], s[cand], d[cand]
            ang = np.where(sp[:, ks - 1] > 0.5, hd[:, ks - 1],
                           np.interp(s_c[:, ks], self._path.s, self._unwrapped))
            cos, sin = np.cos(ang)[..., None], np.sin(ang)[..., None]
            lon = np.array([p.front_length, -p.rear_length, -p.rear_length, p.front_length])
            lat = np.array([p.width, p.width, -p.width, -p.width]) / 2.0
            cx = pts[..., 0:1] + lon * cos - lat * sin
            cy = pts[..., 1:2] + lon * sin + lat * cos
            off_road = (~self._road.contains(cx, cy)).any(-1)  # (F, k)
            # Direction: the ego centre out of oncoming lanes at every checked step.
            sc = s_c[:, ks] + p.rear_axle_to_center
            lo = np.interp(sc, self._path.s, self._direction[:, 0])
            hi = np.interp(sc, self._path.s, self._direction[:, 1])
            wrong_way = (d_c[:, ks] < lo - 1e-6) | (d_c[:, ks] > hi + 1e-6)
            bad[cand] = off_road | wrong_way
            # Which check rejects the feasible samples (diagnostics in rollout.planner_info).
            n_off, n_wrong = float(off_road.any(1).sum()), float(wrong_way.any(1).sum())
        on_road = ~bad.any(1)

        collide, unsafe, risk = self._prediction(s, ds, d, t, obs, separable)
        jerk_d = third_difference(d, dt)
        jerk_s = third_difference(s, dt)
        cost = (c.w_lateral_jerk * np.sum(jerk_d**2, 1) * dt
                + c.w_longitudinal_jerk * np.sum(jerk_s**2, 1) * dt
                + c.w_velocity_offset * np.sum((ds - v_des) ** 2, 1) * dt
                + c.w_distance_to_reference * np.sum(np.abs(d), 1) * dt
                + c.w_prediction * risk)
        valid = feasible & on_road & ~collide
        # Terminal curve speed: the end state can still slow to the curves ahead.
        v_curve = np.interp(s[:, -1], self._path.s, self._curve_speed,
                            right=float(self._curve_speed[-1]))
        safe = ~unsafe & (ds[:, -1] <= v_curve + 1e-6)
        # Recovery order (used only when no sample is valid): the first bad step, later is better.
        first_bad = np.where(bad.any(1), np.argmax(bad, 1), bad.shape[1]).astype(float)
        fallback = np.where(feasible & ~collide, -first_bad - bad.sum(1) / (bad.shape[1] + 1.0), np.inf)
        info = {"frenetix_feasible": float(feasible.sum()), "frenetix_on_road": float(on_road.sum()),
                "frenetix_collision_free": float((~collide).sum()),
                "frenetix_off_road": n_off, "frenetix_wrong_way": n_wrong}
        return valid, safe, cost, info, fallback

    def _agent_extents(self, s, d, t, obs: Observation):
        """Predicted agents as Frenet boxes per time step: (s_lo, s_hi, d_lo, d_hi), each (K, M),
        keeping only agents that come within reach of some sample (or None if none does).

        Constant velocity: each box is translated by its velocity (static objects stand); its
        corners are projected onto the path and bounded in (s, d).
        """
        c, p = self.cfg, self._params
        a = obs.agents
        red = self._red_extents(s[:, 0].min(), t.shape[0])
        cx, cy = obs.ego.center(p)
        near = np.flatnonzero(np.hypot(a.x - cx, a.y - cy) < c.agent_radius) if len(a) else np.zeros(0, int)
        if near.size == 0:
            return red
        kind = a.kind[near].astype(int)
        vx = np.where(_IS_AGENT[kind], a.vx[near], 0.0)
        vy = np.where(_IS_AGENT[kind], a.vy[near], 0.0)
        px = a.x[near][None] + vx[None] * t[:, None]  # (K, M)
        py = a.y[near][None] + vy[None] * t[:, None]
        corners = box_corners(px, py, a.heading[near][None], a.length[near][None], a.width[near][None])
        cs, cd = self._project(corners.reshape(-1, 2))
        cs, cd = cs.reshape(corners.shape[:3]), cd.reshape(corners.shape[:3])  # (K, M, 4)
        # Boxes outside the projector's band are far from every sample: drop them.
        far = ~np.isfinite(cd).all(-1)
        s_lo, s_hi = cs.min(-1), cs.max(-1)
        d_lo, d_hi = cd.min(-1), cd.max(-1)
        s_lo[far], s_hi[far] = np.inf, np.inf
        # The samples' Frenet envelope widened by three spreads: agents that never enter it add
        # neither collisions nor risk.
        reach_s = 3.0 * (c.risk_sigma_s + c.risk_sigma_s_rate * t[-1])
        reach_d = 3.0 * (c.risk_sigma_d + c.risk_sigma_d_rate * t[-1])
        env_s = (s.min() - p.rear_length - reach_s, s.max() + p.front_length + reach_s)
        env_d = (d.min() - p.width / 2.0 - reach_d, d.max() + p.width / 2.0 + reach_d)
        keep = np.any((s_hi >= env_s[0]) & (s_lo <= env_s[1]) & (d_hi >= env_d[0])
                      & (d_lo <= env_d[1]), 0)
        ext = (s_lo[:, keep], s_hi[:, keep], d_lo[:, keep], d_hi[:, keep])
        if red is not None:
            ext = tuple(np.concatenate([e, r], 1) for e, r in zip(ext, red))
        return ext if ext[0].shape[1] else None

    def _red_extents(self, s_ego: float, num_t: int):
        """RED route connectors as standing walls across the road over their arc-length extent
        on the path, (K, R) each; a connector the ego's front has entered no longer stops it."""
        red = []
        for cid in self._obs_red:
            iv = self._red.get(cid)
            if iv is None or cid in self._passed_red:
                continue
            if s_ego + self._params.front_length > iv[0]:
                self._passed_red.add(cid)
                continue
            red.append(iv)
        # The end of the mapped road: a wall the samples may not cross.
        red.append((self._path.length, self._path.length + self.cfg.extent_reach))
        iv = np.array(red)
        wall = np.full((num_t, len(red)), self.cfg.extent_reach)
        return (np.broadcast_to(iv[:, 0], wall.shape).copy(), np.broadcast_to(iv[:, 1], wall.shape).copy(),
                -wall, wall)

    def _gaps(self, s, d, ext, t):
        """Longitudinal and lateral gap factors of samples to agents, shapes (..., K, M).

        ``s``, ``d`` (..., K): rear-axle progress and offset. Returns (overlap_s, overlap_d,
        risk_s, risk_d): whether the ego rectangle overlaps an agent's extent along s (along d)
        and exp(-(gap / sigma)^2) per direction (the risk factorises over s and d)."""
        c, p = self.cfg, self._params
        s_lo, s_hi, d_lo, d_hi = ext
        sig_s = (c.risk_sigma_s + c.risk_sigma_s_rate * t)[:, None]
        sig_d = (c.risk_sigma_d + c.risk_sigma_d_rate * t)[:, None]
        gap_s = np.maximum(np.maximum(s_lo - (s + p.front_length)[..., None],
                                      (s - p.rear_length)[..., None] - s_hi), 0.0)
        gap_d = np.maximum(np.maximum(d_lo - (d + p.width / 2.0)[..., None],
                                      (d - p.width / 2.0)[..., None] - d_hi), 0.0)
        # Clipped exponents: far agents give exactly 0 without slow denormal arithmetic.
        risk_s = np.exp(-np.minimum((gap_s / sig_s) ** 2, 50.0))
        risk_d = np.exp(-np.minimum((gap_d / sig_d) ** 2, 50.0))
        return gap_s <= 0.0, gap_d <= 0.0, risk_s, risk_d

    def _prediction(self, s, ds, d, t, obs: Observation, separable: bool) -> tuple[np.ndarray, np.ndarray]:
        """Collision flags (N,) and risk (N,) against constant-velocity predictions.

        The ego rectangle meets an agent's Frenet box when both gaps are zero. Risk: the time
        integral of sum over agents of exp(-(gap_s / sigma_s)^2 - (gap_d / sigma_d)^2), the
        spreads growing with the prediction time.

        ``separable``: s depends only on (end velocity, horizon) and d only on (end offset,
        horizon), as in the time-parametrised mode; then the gaps are computed once per distinct
        s and d profile (15 x 6 and 9 x 6 instead of 810) and combined by one matrix product per
        horizon, whose sum over time steps and agents is exactly what the risk and the
        collision count need.
        """
        c = self.cfg
        n = s.shape[0]
        ext = self._agent_extents(s, d, t, obs)
        if ext is None:
            return np.zeros(n, bool), np.zeros(n, bool), np.zeros(n)
        if not separable:
            over_s, over_d, rs, rd = self._gaps(s, d, ext, t)
            collide = np.any(over_s & over_d, (1, 2))
            unsafe = np.any(over_d[:, -1] & self._short_of_stopping(s, ds, ext), 1)
            return collide, unsafe, (rs * rd).sum((1, 2)) * c.dt
        nd, nv, nt = c.num_d, c.num_v, c.num_t
        grid = (nd, nv, nt, -1)
        s_u = s.reshape(grid)[0]  # (V, T, K): the same for every end offset
        ds_u = ds.reshape(grid)[0]
        d_u = d.reshape(grid)[:, 0]  # (D, T, K): the same for every end velocity
        over_s, over_d, rs, rd = self._gaps(s_u, d_u, ext, t)
        k_m = over_s.shape[-2] * over_s.shape[-1]
        # (T, D, K*M) @ (T, K*M, V) -> (T, D, V), then back to the sample order (D, V, T).
        hits = np.matmul(over_d.reshape(nd, nt, k_m).transpose(1, 0, 2).astype(float),
                         over_s.reshape(nv, nt, k_m).transpose(1, 2, 0).astype(float))
        risk = np.matmul(rd.reshape(nd, nt, k_m).transpose(1, 0, 2),
                         rs.reshape(nv, nt, k_m).transpose(1, 2, 0))
        short = self._short_of_stopping(s_u, ds_u, ext)  # (V, T, M)
        unsafe = np.matmul(over_d[..., -1, :].transpose(1, 0, 2).astype(float),
                           short.transpose(1, 2, 0).astype(float))  # (T, D, V)
        collide = hits.transpose(1, 2, 0).ravel() > 0.5
        unsafe = unsafe.transpose(1, 2, 0).ravel() > 0.5
        return collide, unsafe, risk.transpose(1, 2, 0).ravel() * c.dt

    def _short_of_stopping(self, s, ds, ext) -> np.ndarray:
        """Whether a sample ends too close behind an agent ahead to stop behind it, (..., M).

        The samples end after 3 s, but the output drives on at the end speed: an end state is safe
        only if braking from it at the comfort limit b stops the ego a minimum gap s0 behind the
        point where the agent would stop braking as hard from now on (a responsibility-sensitive
        rule that does not trust the constant-velocity forecast of a braking lead):
        s_end + front + v_end^2 / (2 b) + s0 <= s_agent + v_agent^2 / (2 b). The end of the mapped
        road and red lights are agents at v = 0. Only agents that overlap laterally count (the
        caller masks with the lateral overlap at the last step)."""
        c, p = self.cfg, self._params
        s_lo = ext[0]
        b = -c.a_min
        v_agent = np.maximum((s_lo[1] - s_lo[0]) / c.dt, 0.0) if s_lo.shape[0] > 1 else 0.0
        agent_stop = s_lo[0] + v_agent**2 / (2.0 * b)  # (M,)
        ahead = s_lo[0] > (s[..., 0] + p.front_length)[..., None]
        ego_stop = s[..., -1] + p.front_length + np.maximum(ds[..., -1], 0.0) ** 2 / (2.0 * b) + c.min_gap
        return ahead & (ego_stop[..., None] > agent_stop)

    def _stopping(self, s0: float, v0: float, d0: float, t: np.ndarray):
        """Emergency mode "stopping": the physical braking limit to a halt at the current offset."""
        c = self.cfg
        t_stop = v0 / c.physical_a_max
        tt = np.minimum(t, t_stop)
        s = s0 + v0 * tt - 0.5 * c.physical_a_max * tt**2
        v = np.maximum(v0 - c.physical_a_max * t, 0.0)
        return s, np.full_like(t, d0), v

    def _frenet_to_xy(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Cartesian points (..., 2) of Frenet coordinates on the path (offset along the normal).

        Linear interpolation of the vertices' x, y and heading (np.interp: the path is fixed, so
        three C-level look-ups beat a general polyline interpolation by an order of magnitude)."""
        ps, xy = self._path.s, self._path.xy
        x = np.interp(s, ps, xy[:, 0])
        y = np.interp(s, ps, xy[:, 1])
        hd = np.interp(s, ps, self._unwrapped)
        # Beyond either end the path continues straight along its end heading: a log's map ends
        # somewhere, the road does not, and a clamped path would read as a wall.
        over = np.maximum(s - ps[-1], 0.0) + np.minimum(s, 0.0)
        x = x + over * np.where(s > 0.0, self._end_dir[1, 0], self._end_dir[0, 0])
        y = y + over * np.where(s > 0.0, self._end_dir[1, 1], self._end_dir[0, 1])
        return np.stack([x - d * np.sin(hd), y + d * np.cos(hd)], -1)

    def _to_trajectory(self, t0: float, s: np.ndarray, d: np.ndarray, v: np.ndarray,
                       cap: float) -> Trajectory:
        """The chosen samples extended to 8 s along the path at the end speed and offset."""
        c = self.cfg
        n_out = int(round(c.output_horizon / c.dt))
        tau = c.dt * np.arange(n_out + 1)
        extra = tau[len(s):] - tau[len(s) - 1]
        v_end = min(max(float(v[-1]), 0.0), cap)
        s_all = np.concatenate([s, s[-1] + v_end * extra])
        d_all = np.concatenate([d, np.full(extra.shape, d[-1])])
        v_all = np.clip(np.concatenate([v, np.full(extra.shape, v_end)]), 0.0, cap)
        xy = self._frenet_to_xy(s_all, d_all)
        step = np.diff(xy, axis=0)
        moving = np.hypot(step[:, 0], step[:, 1]) > 1e-6
        hd_path = np.interp(np.clip(s_all, 0.0, self._path.length), self._path.s, self._unwrapped)
        hd = np.concatenate([np.where(moving, np.arctan2(step[:, 1], step[:, 0]), hd_path[:-1]),
                             hd_path[-1:]])
        # Headings of standing samples follow the path rather than a zero-length step.
        if moving.any():
            hd[-1] = hd[np.flatnonzero(moving)[-1]] if not moving[-1] else hd[-2]
        return Trajectory(t=t0 + tau, x=xy[:, 0], y=xy[:, 1], heading=np.unwrap(hd), v=v_all)

    def reference_path(self) -> np.ndarray | None:
        """The route path (P, 3) x, y, heading; None before the first plan."""
        return None if self._path is None else self._poses

