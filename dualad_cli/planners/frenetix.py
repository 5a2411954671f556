"""A Frenet sampling planner in the style of Frenetix (TUM-AVS Frenetix-Motion-Planner).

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

The parts live in their own modules: ``frenet_sampling`` (the polynomials and the sample layout),
``frenetix_feasibility`` (the road built once per job; kinematic and road checks) and
``frenetix_cost`` (predicted agents, collision, terminal safety, risk and the cost terms); this
module holds the configuration and the planner that chains them.

Implemented in numpy rather than with the ``frenetix`` package (LGPL-3.0, a compiled C++ core
with bundled OpenMP and Fortran runtimes): the package is only the trajectory handler (sampling,
feasibility and cost functions); the planner around it (reference path, predictions, collision
and road checks) is the CommonRoad-based Frenetix-Motion-Planner, which we would have to
re-create on our scenes either way. numpy, with the per-sample Cartesian and road checks and the
gap terms in numba kernels (``frenetix_kernel``, bitwise equal to the numpy code they replaced),
meets the ~8 ms anchor for 800 trajectories.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualad_cli.geometry import Polyline, box_polygons, resample_polyline
from dualad_cli.planners.base import PlannerContext, register
from dualad_cli.planners.parts.frenet_sampling import SampleLayout
from dualad_cli.planners.parts.frenetix_cost import predicted_boxes, prediction, sample_cost
from dualad_cli.planners.parts.frenetix_feasibility import (
    RoadCheck,
    cartesian_feasible,
    longitudinal_feasible,
)
from dualad_cli.planners.idm import connector_intervals
from dualad_cli.planners.parts import frenetix_eval_kernel as eval_kernel
from dualad_cli.planners.parts import frenetix_kernel
from dualad_cli.planners.parts.exact_project_kernel import project_plain
from dualad_cli.planners.parts.route import PathProjector, extend_ends, plan_route
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Scenario
from dualad_cli.sim.engine import initial_ego_state
from dualad_cli.sim.state import EgoState, Observation, Trajectory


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



class FrenetixPlanner:
    """Sampling planner in the Frenet frame of the route path. Built per job and ready when
    built: route, path, projector, extents and drivable raster are made in the constructor from
    the log's ego at step 0 (the state of the first observation of every rollout)."""

    name = "frenetix"

    def __init__(self, scenario: Scenario, map_index: MapIndex, cfg: FrenetixConfig | None = None):
        self.cfg = cfg or FrenetixConfig()
        self._scenario = scenario
        self._map = map_index
        self._params = scenario.ego.params
        self.last_info: dict[str, float] = {}
        c = self.cfg
        self._t = c.dt * np.arange(c.num_steps + 1)
        self._samples = SampleLayout(np.linspace(c.d_min, c.d_max, c.num_d), c.num_v,
                                     np.linspace(c.t_min, c.horizon, c.num_t))
        self._lon = self._samples.lon
        self._initialise(initial_ego_state(scenario))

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
        self._road = RoadCheck(self._path, self._unwrapped, mi, p, c)
        self._curve_speed = self._road.curve_speed
        hd_ends = self._unwrapped[[0, -1]]
        self._end_dir = np.stack([np.cos(hd_ends), np.sin(hd_ends)], -1)
        self._red = connector_intervals(route, mi, self._scenario.route_roadblock_ids, self._path,
                                        p.width / 2.0)
        self._passed_red: set[str] = set()
        self._poses = np.column_stack([self._path.xy, self._path.heading])
        self._frame_xy = np.ascontiguousarray(self._path.xy.T, float)
        self._unwrapped = np.ascontiguousarray(self._unwrapped, float)
        self._unwrapped_rows = self._unwrapped[None]
        self._zero1 = np.zeros(1)
        self._tau = c.dt * np.arange(int(round(c.output_horizon / c.dt)) + 1)

    def _project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, d, _ = self._projector.project(pts)
        far = ~np.isfinite(s)
        if far.any():
            s2, d2, _ = self._path.project(pts[far])
            s[far], d[far] = s2, d2
        return s, d

    def _project_point(self, x: float, y: float) -> tuple[float, float]:
        """``_project`` of one point, bitwise: a box of zero size standing at (x, y) at t = 0
        (``_project_boxes``, one kernel call instead of the projector's numpy steps)."""
        z = self._zero1
        s, d = self._project_boxes(np.array([x], float), np.array([y], float), z, z, z, z, z, z)
        return float(s[0, 0, 0]), float(d[0, 0, 0])

    def _project_boxes(self, x, y, vx, vy, heading, length, width, t):
        """Arc length and offset (K, M, 4) of the corners FL, RL, RR, FR of M boxes (centres
        ``x``, ``y``, ``heading``, ``length``, ``width`` (M,)) moving at ``vx``, ``vy`` (M,)
        over the times ``t`` (K,): ``_project`` of ``box_corners`` of the translated centres,
        bitwise (the corners and the projector's raster look-up in one kernel,
        ``frenetix_kernel.agent_corners_frenet``; the ends' extension and far corners as
        ``_project`` does them)."""
        shape = (t.size, x.size, 4)
        cx, cy, s, d = (np.empty(shape) for _ in range(4))
        far = np.empty(shape, bool)
        args = self._projector.kernel_args()
        at_end = frenetix_kernel.agent_corners_frenet(
            x, y, vx, vy, np.cos(heading), np.sin(heading), length / 2.0, width / 2.0, t,
            *args[:13], args[14], cx, cy, s, d, far)
        s_f, d_f = s.reshape(-1), d.reshape(-1)
        if at_end:
            extend_ends(self._path, cx.reshape(-1) + 1j * cy.reshape(-1), s_f, d_f)
        if far.any():
            # Corners outside the raster's band: ``Polyline.project`` over every segment,
            # compiled (``exact_project_kernel.project_plain``, bit for bit).
            f = far.reshape(-1)
            z = np.empty(int(f.sum()), complex)
            z.real, z.imag = cx.reshape(-1)[f], cy.reshape(-1)[f]  # exact, unlike x + 1j * y
            sf, df = np.empty(z.size), np.empty(z.size)
            project_plain(self._path.xy, self._path.s, z, sf, df, np.empty(z.size, np.int64))
            s_f[f], d_f[f] = sf, df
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
        cap = max(float(speed_cap), 0.0)
        v_des = min(self._speed_limit(ego), cap)
        self._obs_red = obs.red_connectors
        # Frenet start state of the rear axle (the trajectory's reference point).
        s0, d0 = self._project_point(ego.x, ego.y)
        # Stop comfortably at the end of the mapped road: v^2 = 2 b (distance left).
        left = self._path.length - s0 - p.front_length
        v_des = min(v_des, math.sqrt(2.0 * c.end_of_road_decel * max(left, 0.0)))
        # Slow ahead of curves (the profile already brakes towards the tighter ones ahead).
        v_des = min(v_des, float(np.interp(s0, self._path.s, self._curve_speed)))
        path_hd = float(np.interp(s0, self._path.s, self._unwrapped))
        theta = math.remainder(ego.heading - path_hd, 2.0 * math.pi)
        v0 = max(ego.vx, 0.0)
        # The samples start from the current acceleration clamped into their limits: after an
        # emergency stop the measured deceleration exceeds them, and unclamped every sample would
        # be infeasible at t = 0 and the emergency mode would lock itself in.
        a0 = min(max(ego.ax, c.a_min), c.a_max)
        # The samples (see SampleLayout): Frenetix's low-velocity mode below c.low_velocity.
        t = self._t
        s, ds, dds, d, lat = self._samples.profiles(s0, v0, a0, d0, theta, v_des, t,
                                                    v0 < c.low_velocity)
        valid, safe, cost, info, fallback = self._evaluate(s, ds, dds, d, lat, t, obs, v_des)
        # Prefer samples that end able to stop behind what is ahead (and slow enough for the
        # curves ahead); else any valid one; else, when the ego is already partly off the road
        # or in an oncoming lane, the feasible collision-free samples that leave it soonest
        # (braking to a halt there would not bring it back); else the emergency mode "stopping".
        pick = valid & safe if (valid & safe).any() else valid
        if not pick.any() and np.isfinite(fallback).any():
            pick = fallback == fallback.min()
        if pick.any():
            k = int(np.flatnonzero(pick)[np.argmin(cost[pick])])
            s_k, d_k, v_k, mode = s[self._lon[k]], d[lat[k]], ds[self._lon[k]], 0.0
        else:
            s_k, d_k, v_k = self._stopping(s0, v0, d0, t)
            mode = 1.0
        self.last_info = {"frenetix_valid": float(valid.sum()), "frenetix_safe": float((valid & safe).sum()),
                          "frenetix_emergency": mode,
                          "frenetix_cost": float(cost[pick].min()) if pick.any() else math.inf,
                          **info}
        return self._to_trajectory(obs.t, s_k, d_k, v_k, cap)

    def _evaluate(self, s, ds, dds, d, lat, t, obs: Observation, v_des: float):
        """Validity (N,), terminal safety (N,) and cost (N,) of every sample.

        ``s``, ``ds``, ``dds`` (V*T, K): the longitudinal profiles, sample n using row
        ``self._lon[n]``; ``d`` (D*T, K) or (N, K): the lateral profiles, sample n using row
        ``lat[n]``. Every quantity that depends on one profile only is computed once per profile,
        and the Cartesian checks only for samples whose longitudinal profile is feasible (the
        others are infeasible whatever their lateral profile): the same values, element by
        element, as evaluating all N samples in full. The cost only matters for feasible samples
        (no other is chosen or a fallback); it is computed for all, from per-profile terms.
        """
        c, p = self.cfg, self._params
        lon = self._lon
        n = lon.size
        lon_ok = longitudinal_feasible(ds, dds, c)
        cand_l = np.flatnonzero(lon_ok[lon])
        rows, drows = lon[cand_l], lat[cand_l]
        # The path frame depends only on s: once per longitudinal profile.
        px, py, speed, heading, ok_l = cartesian_feasible(self._path_frame(s), rows, d, drows, c,
                                                          p.wheelbase)
        feasible = np.zeros(n, bool)
        feasible[cand_l[ok_l]] = True
        # Drivable area: the ego's box corners in the drivable raster every few steps (from the
        # first step on: the current box is not the sample's choice). Lateral extents along the
        # path are not enough: in a turn the box's heading and the road's shape both matter.
        # Only feasible samples are checked: an infeasible one is neither chosen nor a fallback,
        # so its road check cannot change the result (and most samples are infeasible).
        ks = np.arange(c.road_check_stride, s.shape[1], c.road_check_stride)
        cand = cand_l[ok_l]
        if cand.size:
            off_road, wrong_way = self._road.bad_steps(np.flatnonzero(ok_l), px, py, speed, heading,
                                                       s, rows, d, drows, ks)
        else:
            off_road = wrong_way = np.zeros((0, len(ks)), bool)
        ext = predicted_boxes(obs.agents, obs.ego.center(p), s, d, t, self._project_boxes,
                              self._red_extents(s[:, 0].min()), c, p)
        collide, unsafe, risk = prediction(s, ds, d, lon, t, ext, feasible, c, p)
        cost = sample_cost(s, ds, d, lon, lat, risk, v_des, c)
        # A sample's checked steps are bad where it is off the road or in an oncoming lane (all
        # of them for the unchecked ones); the recovery order (used only when no sample is
        # valid) is the first bad step, later is better, then fewer bad steps; the counts of
        # checked samples ever off the road / in an oncoming lane are diagnostics
        # (rollout.planner_info). Compiled: ``frenetix_eval_kernel.road_outcome``.
        on_road, fallback = np.empty(n, bool), np.empty(n)
        n_off, n_wrong = eval_kernel.road_outcome(cand, off_road, wrong_way, feasible, collide,
                                                  on_road, fallback)
        valid = feasible & on_road & ~collide
        # Terminal curve speed: the end state can still slow to the curves ahead.
        v_curve = np.interp(s[:, -1], self._path.s, self._curve_speed,
                            right=float(self._curve_speed[-1]))
        safe = ~unsafe & (ds[:, -1] <= v_curve + 1e-6)[lon]
        info = {"frenetix_feasible": float(feasible.sum()), "frenetix_on_road": float(on_road.sum()),
                "frenetix_collision_free": float((~collide).sum()),
                "frenetix_off_road": n_off, "frenetix_wrong_way": n_wrong}
        return valid, safe, cost, info, fallback

    def _red_extents(self, s_ego: float) -> np.ndarray:
        """RED route connectors as standing walls across the road: their arc-length intervals
        [s_lo, s_hi] (W, 2) on the path (``predicted_boxes`` stands them across the road for
        every step), the end of the mapped road last; a connector the ego's front has entered
        no longer stops it."""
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
        return np.array(red, float)

    def _stopping(self, s0: float, v0: float, d0: float, t: np.ndarray):
        """Emergency mode "stopping": the physical braking limit to a halt at the current offset."""
        c = self.cfg
        t_stop = v0 / c.physical_a_max
        tt = np.minimum(t, t_stop)
        s = s0 + v0 * tt - 0.5 * c.physical_a_max * tt**2
        v = np.maximum(v0 - c.physical_a_max * t, 0.0)
        return s, np.full_like(t, d0), v

    def _path_frame(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Path point x, y and the sine and cosine of the path heading at progress ``s`` (...,).

        Linear interpolation of the vertices' x, y and heading, as np.interp gives it."""
        s = np.ascontiguousarray(s, float)
        x, y, sin, cos = (np.empty(s.shape) for _ in range(4))
        # Beyond either end the path continues straight along its end heading: a log's map ends
        # somewhere, the road does not, and a clamped path would read as a wall. Compiled
        # (``frenetix_eval_kernel.path_frame``: np.interp, the straight continuation, sin, cos).
        ps, xy, e = self._path.s, self._frame_xy, self._end_dir
        eval_kernel.path_frame(s.reshape(-1), ps, xy[0], xy[1], self._unwrapped, e[0, 0], e[0, 1],
                               e[1, 0], e[1, 1], x.reshape(-1), y.reshape(-1), sin.reshape(-1),
                               cos.reshape(-1))
        return x, y, sin, cos

    @staticmethod
    def _offset_xy(frame, d: np.ndarray) -> np.ndarray:
        """Cartesian points (..., 2) at offset ``d`` along the normal of a ``_path_frame``."""
        x, y, sin, cos = frame
        return np.stack([x - d * sin, y + d * cos], -1)

    def _frenet_to_xy(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Cartesian points (..., 2) of Frenet coordinates on the path (offset along the normal)."""
        return self._offset_xy(self._path_frame(s), d)

    def _to_trajectory(self, t0: float, s: np.ndarray, d: np.ndarray, v: np.ndarray,
                       cap: float) -> Trajectory:
        """The chosen samples extended to 8 s along the path at the end speed and offset.

        Each point takes the heading of the step leaving it (the path's where standing, the
        last point the last moving step's), unwrapped. Compiled
        (``frenetix_eval_kernel.trajectory_points`` and ``trajectory_headings``, around
        numpy's arctan2)."""
        tau = self._tau
        v_end = min(max(float(v[-1]), 0.0), cap)
        n_out = tau.size
        xy, step = np.empty((n_out, 2)), np.empty((n_out - 1, 2))
        moving, hd_path, v_all = np.empty(n_out - 1, bool), np.empty(n_out), np.empty(n_out)
        e = self._end_dir
        eval_kernel.trajectory_points(np.ascontiguousarray(s, float), np.ascontiguousarray(d, float),
                                      np.ascontiguousarray(v, float), tau, v_end, float(cap),
                                      self._path.s, self._frame_xy[0], self._frame_xy[1],
                                      self._unwrapped, e[0, 0], e[0, 1], e[1, 0], e[1, 1],
                                      float(self._path.length), self._unwrapped_rows, xy, step,
                                      moving, hd_path, v_all)
        hd = np.empty(n_out)
        eval_kernel.trajectory_headings(np.arctan2(step[:, 1], step[:, 0]), moving, hd_path, hd)
        return Trajectory(t=t0 + tau, x=xy[:, 0], y=xy[:, 1], heading=hd, v=v_all)

    def reference_path(self) -> np.ndarray | None:
        """The route path (P, 3) x, y, heading."""
        return self._poses


@register("frenetix")
def build_frenetix(ctx: PlannerContext) -> FrenetixPlanner:
    return FrenetixPlanner(ctx.scenario, ctx.map_index)
