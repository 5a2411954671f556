"""The PDM scorer: nuPlan's closed-loop metrics re-implemented on short simulated proposals.

tuplan_garage's ``pdm_scorer.py`` (spec D.4) scores every simulated proposal (P proposals x T
states, T = 41 for 4 s at 0.1 s) against constant-velocity forecasts of the other objects:

* multipliers: no at-fault collision (0 for an agent, 0.5 for a static object), drivable area
  (0 if a corner leaves the drivable area), driving direction (1 / 0.5 / 0 by the longest
  oncoming stretch: < 2 m, < 6 m, more);
* weighted: progress along the centreline 5, time to collision 5, comfort 2 (denominator 12);
* score = product of multipliers x weighted mean; the best proposal is the first argmax.

Geometry is batched: every ego box of every proposal and state is tested against every forecast
box of the same step with a separating-axis test in numpy, after a circle pre-filter, so the
cost is a handful of array operations whatever P, T and the number of objects are.

The area flags use tuplan's drivable-area map, rebuilt at every planning call
(``local_area``): the lane polygons of every roadblock whose polygon meets the 50 m box around
the ego centre, plus the car parks meeting it; a corner outside all of them is off the drivable
area, so a fast proposal reaching past the box is zeroed. ``PDMScorerConfig.whole_map_area``
(``pdm-closed:drivable_area=map``) tests against the map's whole drivable-area union instead.
Comfort is tuplan's ``pdm_comfort_metrics`` as it runs (``comfort_tuplan``); ``smooth_comfort``
is our whole-horizon variant. A TTC or collision hit with a token is classified at its first
contact only (tuplan's ignore lists have the same effect); TTC does not inherit the collision
check's list (tuplan starts both from the objects collided with before the call) and classifies
a hit from the proposal's own rear axle, not the projected one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely
from shapely import STRtree

from dualad_cli.geometry import ring_polygon, unwrap_angle
from dualad_cli.metrics.comfort import _coefficients, _edge_design, _edge_poly, _gelsd
from dualad_cli.planners.parts.pdm_area_kernel import AreaTable, contains_any, corner_flags
from dualad_cli.planners.parts.pdm_kernels import boxes_meet_pairs, first_hits
from dualad_cli.planners.parts.pdm_savgol_kernel import comfort_rows, correlate_plan, correlate_rows, edge_values
from dualad_cli.planners.parts.pdm_score_kernel import ego_boxes, oncoming_runs, ttc_centres
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import VehicleParams


@dataclass(frozen=True, slots=True)
class PDMScorerConfig:
    """Constants of the PDM scorer with their sources (tuplan_garage pdm_scorer.py unless noted)."""

    weight_progress: float = 5.0  # tuplan: ego_progress weight 5
    weight_ttc: float = 5.0  # tuplan: time_to_collision weight 5
    weight_comfort: float = 2.0  # tuplan: comfortable weight 2
    #: Static-object at-fault collision multiplier (tuplan: 0.5; agents give 0).
    object_collision_score: float = 0.5
    #: Progress below this for every proposal makes progress 1 for all valid ones (tuplan: 0.1 m).
    progress_distance_threshold: float = 0.1
    #: Driving direction thresholds (nuPlan yaml: compliance 2 m, violation 6 m).
    direction_compliance_m: float = 2.0
    direction_violation_m: float = 6.0
    #: TTC look-ahead offsets (tuplan: 0, 0.3, 0.6, 0.9 s) and the ego-stopped speed (5e-3 m/s).
    ttc_offsets_s: tuple[float, ...] = (0.0, 0.3, 0.6, 0.9)
    ttc_stopped_speed: float = 0.005
    #: Stopped threshold for ego and tracks at a collision (nuPlan: 0.05 m/s).
    stopped_speed: float = 0.05
    #: Relative angle limits (nuPlan idm/utils.py): ahead < 30 deg, behind > 150 deg.
    ahead_angle: float = np.deg2rad(30.0)
    behind_angle: float = np.deg2rad(150.0)
    #: Comfort bounds (nuPlan ego_*_statistics.yaml; tuplan pdm_comfort_metrics.py). The lateral
    #: bound (4.89 m/s^2) is left out: the bicycle model's lateral acceleration is always 0.
    min_lon_accel: float = -4.05
    max_lon_accel: float = 2.40
    max_abs_yaw_accel: float = 1.93
    max_abs_yaw_rate: float = 0.95
    max_abs_lon_jerk: float = 4.13
    max_abs_jerk: float = 8.37
    #: tuplan pdm_comfort_metrics.py max_abs_lat_accel (m/s^2): only the first state, the ego's
    #: own, can carry a lateral acceleration.
    max_abs_lat_accel: float = 4.89
    #: tuplan get_drivable_area_map: map_radius (m), half the side of the box around the ego.
    drivable_radius: float = 50.0
    #: Ours: the map's whole drivable-area union instead of tuplan's lanes near the ego.
    whole_map_area: bool = False
    #: Ours: every comfort signal over the whole horizon (tuplan: yaw terms over 5 samples, the
    #: acceleration under the jerks smoothed over 8).
    smooth_comfort: bool = False


@dataclass(frozen=True, slots=True)
class ProposalStates:
    """Simulated proposals, shapes (P, T): rear-axle pose, speed, acceleration (m/s^2), yaw rate."""

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    v: np.ndarray
    ax: np.ndarray
    dt: float
    #: Lateral rear-axle acceleration (m/s^2) of the first state (the ego's); later states have 0.
    ay0: float = 0.0


@dataclass(frozen=True, slots=True)
class Forecast:
    """Constant-velocity forecasts of the scored objects over F >= T + 9 steps of ``dt``.

    ``corners`` (F, M, 4, 2) FL, RL, RR, FR; ``center`` (F, M, 2); ``heading``, ``speed`` (M,)
    box heading (rad) and |v| (m/s); ``is_agent`` (M,) vehicle/pedestrian/bicycle (static objects
    are always stopped and cost 0.5 when hit).
    """

    corners: np.ndarray
    center: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    is_agent: np.ndarray

    @property
    def num_objects(self) -> int:
        return int(self.heading.shape[0])


@dataclass(frozen=True, slots=True)
class ScoreResult:
    """Per-proposal results, shapes (P,). ``collision_step`` is the first at-fault step (inf if none)."""

    score: np.ndarray
    collision: np.ndarray
    drivable: np.ndarray
    direction: np.ndarray
    progress: np.ndarray
    ttc: np.ndarray
    comfort: np.ndarray
    collision_step: np.ndarray

    @property
    def best(self) -> int:
        """Index of the best proposal; ties go to the first (np.argmax)."""
        return int(np.argmax(self.score))


# ---------------------------------------------------------------------------- geometry helpers
def _axes(corners: np.ndarray) -> np.ndarray:
    """Two edge normals of boxes (..., 4, 2) (boxes have two edge directions). Shape (..., 2, 2)."""
    e = np.stack([corners[..., 1, :] - corners[..., 0, :], corners[..., 2, :] - corners[..., 1, :]], -2)
    return np.stack([-e[..., 1], e[..., 0]], -1)


def _separated(a: np.ndarray, b: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Whether point sets a (..., Ka, 2) and b (..., Kb, 2) are strictly separated on any axis."""
    pa = np.einsum("...kd,...jd->...jk", a, axes)
    pb = np.einsum("...kd,...jd->...jk", b, axes)
    return np.any((pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1)), -1)


def boxes_intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test of oriented boxes a, b (K, 4, 2), pairwise. Touching counts (shapely's
    ``intersects``). Shape (K,) bool. (The compiled ``pdm_kernels.boxes_meet``: the same
    float operations as the array version on the two edge normals of each box.)"""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    out = np.empty(a.shape[0], bool)
    boxes_meet_pairs(np.ascontiguousarray(a), np.ascontiguousarray(b), out)
    return out


def segment_intersects_box(p: np.ndarray, q: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Whether segments p-q (K, 2) meet boxes (K, 4, 2): SAT with the box normals and the
    segment normal. Shape (K,) bool."""
    seg = np.stack([p, q], -2)
    d = q - p
    axes = np.concatenate([_axes(box), np.stack([-d[:, 1], d[:, 0]], -1)[:, None]], -2)
    return ~_separated(seg, box, axes)


def _relative_angle(x, y, heading, px, py) -> np.ndarray:
    """nuPlan's theta_rel: angle (rad, [0, pi]) between the ego heading and the direction from the
    ego rear axle to the object centre."""
    dx, dy = px - x, py - y
    norm = np.maximum(np.hypot(dx, dy), 1e-9)
    return np.arccos(np.clip((np.cos(heading) * dx + np.sin(heading) * dy) / norm, -1.0, 1.0))


# ---------------------------------------------------------------------------- the scorer
class PDMScorer:
    """Scores batches of simulated proposals on one map (built once per planner)."""

    def __init__(self, map_index: MapIndex, route_lane_ids: set[int], params: VehicleParams,
                 cfg: PDMScorerConfig | None = None):
        self.cfg = cfg or PDMScorerConfig()
        self.map = map_index
        self.params = params
        self.route_lanes = np.zeros(len(map_index.lanes) + 1, bool)
        self.route_lanes[list(route_lane_ids)] = True
        self._intersection = map_index.intersection_area
        self._drivable = map_index.drivable_area if self.cfg.whole_map_area else None
        rb_ids = list(map_index.roadblock_polygons)
        self._rb_lanes = [np.array(map_index.roadblock_lanes[rb]) for rb in rb_ids]
        self._rb_tree = STRtree(np.array([map_index.roadblock_polygons[rb] for rb in rb_ids], dtype=object))
        self._carparks = np.array([ring_polygon(r) for r in map_index.map.carpark_areas], dtype=object)
        self._carpark_tree = STRtree(self._carparks) if len(self._carparks) else None
        self._local_lanes = np.ones(len(map_index.lanes) + 1, bool)
        # The whole-map variant tests lanes for the lane flags and the union for the area.
        self._local_carparks = self._carparks if self._drivable is None else self._carparks[:0]
        # The compiled point-in-polygon tests (pdm_area_kernel) of the local variant: lanes, car
        # parks and the intersection area in one table, built on the first call.
        self._table: AreaTable | None = None
        self._local_carpark_ids = np.arange(len(self._carparks))

    # -------------------------------------------------------------------- drivable-area map
    def local_area(self, center: tuple[float, float]) -> None:
        """tuplan's per-call drivable-area map: the lanes of the roadblocks (and connector
        roadblocks) whose polygon meets the box of +-``drivable_radius`` around the ego centre,
        and the car parks meeting it (nuPlan's get_proximal_map_objects)."""
        if self._drivable is not None:
            return
        r = self.cfg.drivable_radius
        box = shapely.box(center[0] - r, center[1] - r, center[0] + r, center[1] + r)
        local = np.zeros(len(self.map.lanes) + 1, bool)
        for k in self._rb_tree.query(box, predicate="intersects"):
            local[self._rb_lanes[k]] = True
        self._local_lanes = local
        if self._carpark_tree is not None:
            self._local_carpark_ids = self._carpark_tree.query(box, predicate="intersects")
            self._local_carparks = self._carparks[self._local_carpark_ids]

    # -------------------------------------------------------------------- area flags
    def area_flags(self, corners: np.ndarray, center: np.ndarray, rear: np.ndarray):
        """Per-state flags (P, T): multiple_lanes, non_drivable, oncoming, in_intersection.

        ``corners`` (P, T, 4, 2), ``center`` and ``rear`` (P, T, 2) rear axle. The polygons are
        the drivable-area map's (``local_area``): lanes and car parks. Compiled
        (``pdm_area_kernel``: GEOS's interior test, the same flags as ``area_flags_shapely``)
        except for the whole-map variant."""
        if self._table is None and self._drivable is None:
            self._table = AreaTable(np.concatenate([self.map.lane_polygons, self._carparks,
                                                    np.array([self._intersection], dtype=object)]))
        t = self._table
        if t is None or not t.polygonal:
            return self.area_flags_shapely(corners, center, rear)
        shape = center.shape[:2]
        n = int(np.prod(shape))
        num_lanes = len(self.map.lanes)
        args = t.args()
        pts = np.ascontiguousarray(corners, dtype=float).reshape(n, 4, 2)
        local = np.flatnonzero(self._local_lanes[:num_lanes])
        cand = t.candidates(np.concatenate([local, num_lanes + self._local_carpark_ids]), pts.reshape(-1, 2))
        multiple_lanes = np.empty(n, bool)
        non_drivable = np.empty(n, bool)
        corner_flags(pts, cand, *args, multiple_lanes, non_drivable)
        cc = np.ascontiguousarray(center, dtype=float).reshape(n, 2)
        on_route = np.zeros(n, bool)
        contains_any(cc, t.candidates(local[self.route_lanes[local]], cc), *args, on_route)
        rr = np.ascontiguousarray(rear, dtype=float).reshape(n, 2)
        inter = np.concatenate([[num_lanes + len(self._carparks)], np.flatnonzero(self.map.is_connector)])
        in_inter = np.zeros(n, bool)
        contains_any(rr, t.candidates(inter, rr), *args, in_inter)
        return (multiple_lanes.reshape(shape), non_drivable.reshape(shape),
                ~on_route.reshape(shape), in_inter.reshape(shape))

    def area_flags_shapely(self, corners: np.ndarray, center: np.ndarray, rear: np.ndarray):
        """``area_flags`` with shapely's point queries (the whole-map variant's, and the
        reference of the compiled tests)."""
        shape = center.shape[:2]
        n = int(np.prod(shape))
        pts = corners.reshape(n * 4, 2)
        # Lane containment of corners: (corner point, lane) pairs; count per (state, polygon).
        # points_within_lanes is the tree's "within" query on prepared lane polygons (the same
        # pairs, without GEOS walking every vertex of a lane for every point).
        hit_pt, hit_lane = self.map.points_within_lanes(pts)
        if self._drivable is None:
            keep = self._local_lanes[hit_lane]
            hit_pt, hit_lane = hit_pt[keep], hit_lane[keep]
        num_lanes = len(self.map.lanes)
        num_poly = num_lanes + len(self._local_carparks)
        if len(self._local_carparks):
            inside = shapely.contains_xy(self._local_carparks[:, None], pts[None, :, 0], pts[None, :, 1])
            c_poly, c_pt = np.nonzero(inside)
            hit_pt = np.concatenate([hit_pt, c_pt])
            hit_lane = np.concatenate([hit_lane, num_lanes + c_poly])
        state = hit_pt // 4
        key = state * num_poly + hit_lane
        uniq, counts = np.unique(key, return_counts=True)
        u_state = uniq // num_poly
        lanes_touched = np.bincount(u_state, minlength=n)
        all_four = np.bincount(u_state[counts == 4], minlength=n) > 0
        multiple_lanes = (lanes_touched > 1) & ~all_four
        if self._drivable is None:
            covered = np.zeros(n * 4, bool)
            covered[hit_pt] = True
            non_drivable = ~covered.reshape(n, 4).all(1)
        else:
            non_drivable = ~shapely.contains_xy(self._drivable, pts[:, 0], pts[:, 1]).reshape(n, 4).all(1)
        c_pt, c_lane = self.map.points_within_lanes(center.reshape(n, 2))
        on_route = np.zeros(n, bool)
        route = self.route_lanes[c_lane] & (self._local_lanes[c_lane] if self._drivable is None else True)
        on_route[c_pt[route]] = True
        rr = rear.reshape(n, 2)
        in_inter = shapely.contains_xy(self._intersection, rr[:, 0], rr[:, 1])
        if self.map.is_connector.any():
            r_pt, r_lane = self.map.points_within_lanes(rr)
            in_inter[r_pt[self.map.is_connector[r_lane]]] = True
        return (multiple_lanes.reshape(shape), non_drivable.reshape(shape),
                ~on_route.reshape(shape), in_inter.reshape(shape))

    # -------------------------------------------------------------------- metrics
    def score(self, states: ProposalStates, forecast: Forecast, centerline_progress) -> ScoreResult:
        """Score P proposals. ``centerline_progress(points (K, 2)) -> s (K,)`` projects centres on
        the centreline (progress is always measured there)."""
        cfg = self.cfg
        num_p, num_t = states.x.shape
        center, corners, rear = self.ego_boxes(states)
        multi, non_drv, oncoming, in_inter = self.area_flags(corners, center, rear)

        collision, coll_step = self._collisions(states, corners, center, forecast, multi | non_drv)
        drivable = np.where(non_drv.any(1), 0.0, 1.0)
        direction = self._direction(center, oncoming)
        multiplier = collision * drivable * direction

        s = centerline_progress(np.stack([center[:, 0], center[:, -1]], 1).reshape(-1, 2)).reshape(num_p, 2)
        raw = np.maximum(0.0, s[:, 1] - s[:, 0]) * multiplier
        if raw.max() > cfg.progress_distance_threshold:
            progress = raw / raw.max()
        else:
            progress = np.where(multiplier > 0.0, 1.0, 0.0)
        ttc = self._ttc(states, forecast, multi | non_drv | in_inter)
        comfort = self._comfort(states)
        weighted = (cfg.weight_progress * progress + cfg.weight_ttc * ttc + cfg.weight_comfort * comfort) / (
            cfg.weight_progress + cfg.weight_ttc + cfg.weight_comfort)
        return ScoreResult(multiplier * weighted, collision, drivable, direction, progress, ttc,
                           comfort, coll_step)

    def ego_boxes(self, states: ProposalStates) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Box centres (P, T, 2), corners (P, T, 4, 2) and rear axles (P, T, 2) of the proposals'
        states (``pdm_score_kernel.ego_boxes``: ``box_corners``' operations)."""
        p = self.params
        shape = states.x.shape
        c = np.ascontiguousarray
        center, corners, rear = np.empty(shape + (2,)), np.empty(shape + (4, 2)), np.empty(shape + (2,))
        ego_boxes(c(states.x, dtype=float), c(states.y, dtype=float), np.cos(states.heading),
                  np.sin(states.heading), float(p.rear_axle_to_center), float(p.length), float(p.width),
                  center, corners, rear)
        return center, corners, rear

    def _collisions(self, states: ProposalStates, corners, center, fc: Forecast, loose: np.ndarray):
        """At-fault collision multiplier (P,), first at-fault step (P,). A harmless first contact with a token ignores it afterwards (first contacts only).

        ``loose`` (P, T): ego across lanes or off the drivable area (a lateral hit is then at fault).
        """
        cfg, p = self.cfg, self.params
        num_p, num_t = states.x.shape
        m = fc.num_objects
        score = np.ones(num_p)
        step = np.full(num_p, np.inf)
        if m == 0:
            return score, step
        ego_r = 0.5 * float(np.hypot(p.length, p.width))
        obj_r = 0.5 * np.hypot(*(fc.corners[0, :, 0] - fc.corners[0, :, 2]).T)
        # First contact per (proposal, object): the circle prefilter, the separating-axis test
        # and the least step, compiled (pdm_kernels.first_hits).
        c = np.ascontiguousarray
        pi, ti, mi = first_hits(c(center[..., 0], dtype=float), c(center[..., 1], dtype=float),
                                c(states.heading, dtype=float), p.length, p.width, ego_r,
                                c(fc.center, dtype=float), np.asarray(obj_r, dtype=float),
                                c(fc.corners, dtype=float), np.arange(num_t),
                                np.ones((num_p, num_t), bool))
        if pi.size == 0:
            return score, step

        ego_stopped = states.v[pi, ti] <= cfg.stopped_speed
        track_stopped = ~fc.is_agent[mi] | (fc.speed[mi] <= cfg.stopped_speed)
        obj_c = fc.center[ti, mi]
        rel = _relative_angle(states.x[pi, ti], states.y[pi, ti], states.heading[pi, ti],
                              obj_c[:, 0], obj_c[:, 1])
        behind = rel > cfg.behind_angle
        # The front-edge test decides only contacts of a moving ego with a moving track ahead
        # while in its lane: without such a contact it is not asked.
        if (~ego_stopped & ~track_stopped & ~behind & ~loose[pi, ti]).any():
            front = segment_intersects_box(corners[pi, ti, 0], corners[pi, ti, 3], fc.corners[ti, mi])
        else:
            front = np.zeros(pi.size, bool)
        at_fault = ~ego_stopped & (track_stopped | (~behind & (front | loose[pi, ti])))
        value = np.where(fc.is_agent[mi], 0.0, cfg.object_collision_score)
        np.minimum.at(score, pi[at_fault], value[at_fault])
        np.minimum.at(step, pi[at_fault], ti[at_fault].astype(float))
        return score, step

    def _direction(self, center: np.ndarray, oncoming: np.ndarray) -> np.ndarray:
        """Driving-direction multiplier (P,) from the longest run of oncoming progress (m)."""
        cfg = self.cfg
        # The running total of oncoming step lengths; runs restart where the flag is off: the
        # total reached at the last off is subtracted (pdm_score_kernel.oncoming_runs).
        longest = np.empty(len(center))
        oncoming_runs(np.ascontiguousarray(center, dtype=float), np.ascontiguousarray(oncoming, dtype=bool), longest)
        return np.where(longest < cfg.direction_compliance_m, 1.0,
                        np.where(longest < cfg.direction_violation_m, 0.5, 0.0))

    def _ttc(self, states: ProposalStates, fc: Forecast, loose: np.ndarray) -> np.ndarray:
        """Time-to-collision score (P,): 0 if a projected ego box meets an object ahead (or not
        behind while ``loose``: across lanes, off-road or in an intersection) within 0.9 s."""
        cfg, p = self.cfg, self.params
        num_p, num_t = states.x.shape
        out = np.ones(num_p)
        if fc.num_objects == 0:
            return out
        offsets = np.rint(np.asarray(cfg.ttc_offsets_s) / states.dt).astype(int)  # steps
        tau = offsets * states.dt
        # Projected rear axles (P, T, K) and their boxes (centres and headings as (P, T K) rows,
        # pdm_score_kernel.ttc_centres); objects at step t + offset.
        cx, cy, hd = np.empty((3, num_p, num_t * len(offsets)))
        c = np.ascontiguousarray
        heading = c(states.heading, dtype=float)
        ttc_centres(c(states.x, dtype=float), c(states.y, dtype=float), c(states.v, dtype=float),
                    np.cos(heading), np.sin(heading), c(tau, dtype=float), float(p.rear_axle_to_center),
                    heading, cx, cy, hd)
        t_obj = np.minimum(np.arange(num_t)[:, None] + offsets[None], fc.center.shape[0] - 1)  # (T, K)
        ego_r = 0.5 * float(np.hypot(p.length, p.width))
        obj_r = 0.5 * np.hypot(*(fc.corners[0, :, 0] - fc.corners[0, :, 2]).T)
        # tuplan's TTC ignores only the objects collided with before this call (dropped from the
        # forecast already), not those of a harmless contact in the collision check.
        moving = np.repeat(states.v >= cfg.ttc_stopped_speed, len(offsets), 1)  # (P, T*K)
        # Only the first hit of each (proposal, object) counts; a harmless one ignores the token
        # (the circle prefilter, the separating-axis test, the least step: pdm_kernels.first_hits).
        pi, tk, mi = first_hits(cx, cy, hd,
                                p.length, p.width, ego_r, c(fc.center, dtype=float),
                                np.asarray(obj_r, dtype=float), c(fc.corners, dtype=float),
                                t_obj.ravel(), moving)
        if pi.size == 0:
            return out
        ti = tk // len(offsets)
        obj_c = fc.center[t_obj.ravel()[tk], mi]
        # tuplan classifies from the proposal's own rear axle at step t, not the projected one.
        rel = _relative_angle(states.x[pi, ti], states.y[pi, ti], states.heading[pi, ti],
                              obj_c[:, 0], obj_c[:, 1])
        critical = (rel < cfg.ahead_angle) | ((rel <= cfg.behind_angle) & loose[pi, ti])
        out[pi[critical]] = 0.0
        return out

    def _comfort(self, states: ProposalStates) -> np.ndarray:
        """Comfort (P,): 1 if the nuPlan bounds hold at every state."""
        return smooth_comfort(states, self.cfg) if self.cfg.smooth_comfort else comfort_tuplan(states, self.cfg)


def _savgol(y: np.ndarray, window: int, order: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """scipy's ``savgol_filter(y, min(window, T), order, deriv, delta, axis=-1, mode="interp")``
    of rows (P, T), bit for bit: ``metrics.comfort.savgol_rows`` (cached coefficients and edge
    designs, one least-squares solve per edge for all rows, one for both when the window is the
    whole series) with the interior convolution and the edge evaluation compiled
    (``pdm_savgol_kernel``: scipy's loops, the same operations)."""
    x = np.ascontiguousarray(y, dtype=float)
    n = x.shape[-1]
    window = min(window, n)
    fw, origin, symmetric = _correlate_plan(window, order, deriv, float(delta))
    out = np.empty_like(x)
    half = window // 2
    correlate_rows(x, fw, origin, symmetric, half, n - half, out)
    scale = delta ** deriv
    c = np.ascontiguousarray(_edge_poly(x, 0, window, order, deriv))
    edge_values(c, 0, 0, half, scale, out)
    if n != window:
        c = np.ascontiguousarray(_edge_poly(x, n - window, n, order, deriv))
    edge_values(c, n - window, n - half, n, scale, out)
    return out


@lru_cache(maxsize=32)
def _correlate_plan(window: int, order: int, deriv: int, delta: float) -> tuple:
    return correlate_plan(_coefficients(window, order, deriv, delta))


def _unwrap_rows(a: np.ndarray) -> np.ndarray:
    """``geometry.unwrap_angle`` of every row of ``a`` (P, T) at once: the same elementwise
    operations, and cumsum along a row is the same running sum as along a 1-D series."""
    if a.shape[-1] < 2:
        return a.copy()
    corr = -2.0 * np.pi * np.cumsum(np.round(np.diff(a, axis=-1) / (2.0 * np.pi)), axis=-1)
    return np.concatenate([a[..., :1], a[..., 1:] + corr], -1)


@lru_cache(maxsize=8)
def _comfort_plan(num_t: int, num_p: int, dt: float) -> tuple:
    """``pdm_savgol_kernel.comfort_rows``' plans for T states, P proposals and step ``dt``: the
    Savitzky-Golay filters of ``comfort_tuplan`` (whole-horizon acceleration, 8-sample
    acceleration, jerk, yaw rate, yaw acceleration) as ``_savgol`` builds them: window, order,
    derivative, the convolution plan, the edge scale delta ** deriv, the edge fits' design and
    column scales (``metrics.comfort._edge_design``) and the gelsd workspace sizes
    (``metrics.comfort._gelsd``) and rcond of ``_edge_poly``."""
    specs = ((num_t, 2, 0, 1.0), (min(8, num_t), 2, 0, 1.0), (num_t, 2, 1, dt), (min(5, num_t), 2, 1, dt),
             (min(5, num_t), 3, 2, dt))
    fws, origins, syms, designs, colscales, lworks, liworks, rconds = [], [], [], [], [], [], [], []
    for window, order, deriv, delta in specs:
        fw, origin, symmetric = _correlate_plan(window, order, deriv, float(delta))
        fws.append(fw)
        origins.append(origin)
        syms.append(symmetric)
        lhs, scale = _edge_design(window, order)
        designs.append(lhs.ravel())
        colscales.append(np.pad(scale, (0, 4 - len(scale))))
        cond = window * np.finfo(float).eps
        _, lwork, liwork = _gelsd(window, order + 1, num_p, cond)
        lworks.append(lwork)
        liworks.append(liwork)
        rconds.append(cond)
    i64 = lambda v: np.array(v, np.int64)  # noqa: E731
    off = lambda parts: i64(np.concatenate([[0], np.cumsum([len(q) for q in parts])]))  # noqa: E731
    return (i64([s[0] for s in specs]), i64([s[1] for s in specs]), i64([s[2] for s in specs]),
            i64(origins), i64(syms), np.array([float(s[3]) ** s[2] for s in specs]),
            np.concatenate(fws), off(fws), np.concatenate(designs), off(designs), np.array(colscales),
            i64(lworks), i64(liworks), np.array(rconds, dtype=float))


def comfort_tuplan(states: ProposalStates, cfg: PDMScorerConfig) -> np.ndarray:
    """tuplan's ``ego_is_comfortable`` as its code runs it (pdm_comfort_metrics.py), (P,):
    ``comfort_compiled``, else (fewer than 5 states, non-finite or rank-deficient fits)
    ``comfort_tuplan_numpy``."""
    got = comfort_compiled(states, cfg)
    return comfort_tuplan_numpy(states, cfg) if got is None else got[0]


def comfort_compiled(states: ProposalStates, cfg: PDMScorerConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """``comfort_tuplan_numpy`` in one kernel (``pdm_savgol_kernel.comfort_rows``, LAPACK's own
    fits): the comfort (P,) and the six rounded signals (6, P, T) in ``comfort_signals``' order;
    None where the kernel does not take the plain path."""
    num_p, num_t = states.x.shape
    if num_t < 5 or num_p == 0:
        return None
    ax = np.ascontiguousarray(states.ax, dtype=float)
    ay = np.zeros_like(ax)
    ay[:, 0] = states.ay0
    bounds = np.array([cfg.min_lon_accel, cfg.max_lon_accel, cfg.max_abs_lat_accel, cfg.max_abs_jerk,
                       cfg.max_abs_lon_jerk, cfg.max_abs_yaw_accel, cfg.max_abs_yaw_rate], dtype=float)
    out, sig = np.empty(num_p), np.empty((6, num_p, num_t))
    if comfort_rows(ax, float(states.ay0), np.hypot(ax, ay), np.ascontiguousarray(states.heading, dtype=float),
                    bounds, *_comfort_plan(num_t, num_p, float(states.dt)), sig, out):
        return None
    return out, sig


def comfort_signals(states: ProposalStates) -> tuple[np.ndarray, ...]:
    """The six signals of tuplan's comfort (P, T) each, numpy: Savitzky-Golay over the T
    states, rounded to 8 decimals: lon accel, lat accel, jerk, lon jerk, yaw rate, yaw accel."""
    num_t = states.x.shape[1]
    dt = states.dt
    ay = np.zeros_like(states.ax)
    ay[:, 0] = states.ay0
    r = lambda a: np.round(a, 8)  # noqa: E731
    lon = r(_savgol(states.ax, num_t, 2))
    lat = r(_savgol(ay, num_t, 2))
    jerk_mag = r(_savgol(r(_savgol(np.hypot(states.ax, ay), 8, 2)), num_t, 2, 1, dt))
    jerk_lon = r(_savgol(r(_savgol(states.ax, 8, 2)), num_t, 2, 1, dt))
    hd = _unwrap_rows(states.heading)
    yaw_rate = r(_savgol(hd, 5, 2, 1, dt))
    yaw_acc = r(_savgol(hd, 5, 3, 2, dt))
    return lon, lat, jerk_mag, jerk_lon, yaw_rate, yaw_acc


def comfort_tuplan_numpy(states: ProposalStates, cfg: PDMScorerConfig) -> np.ndarray:
    """tuplan's ``ego_is_comfortable`` as its code runs it (pdm_comfort_metrics.py), (P,).

    Savitzky-Golay over the T states, values rounded to 8 decimals, strict bounds at every state:
    longitudinal and lateral acceleration over the whole horizon (order 2); the jerks are the
    whole-horizon derivative (order 2) of the acceleration smoothed over 8 samples, because
    ``_extract_ego_jerk`` calls ``_extract_ego_acceleration`` without its window; yaw rate
    (order 2) and yaw acceleration (order 3) over 5 samples, because ``_extract_ego_yaw_rate``
    does not forward its window to ``_approximate_derivatives`` (nuPlan's own quirk, spec F.3).
    The short yaw windows see the LQR's steering transients that a 41-sample fit smooths away,
    so fast proposals onto the offset paths are uncomfortable in tuplan.
    """
    lon, lat, jerk_mag, jerk_lon, yaw_rate, yaw_acc = comfort_signals(states)
    ok = ((lon > cfg.min_lon_accel) & (lon < cfg.max_lon_accel)
          & (np.abs(lat) < cfg.max_abs_lat_accel)
          & (np.abs(jerk_mag) < cfg.max_abs_jerk) & (np.abs(jerk_lon) < cfg.max_abs_lon_jerk)
          & (np.abs(yaw_acc) < cfg.max_abs_yaw_accel) & (np.abs(yaw_rate) < cfg.max_abs_yaw_rate))
    return ok.all(1).astype(float)


def smooth_comfort(states: ProposalStates, cfg: PDMScorerConfig) -> np.ndarray:
    """Our comfort check (P,): every signal fitted over the whole horizon (one window)."""
    from scipy.signal import savgol_filter  # here: scipy.signal costs a worker ~1 s to import

    num_t = states.x.shape[1]
    dt = states.dt
    win = num_t if num_t % 2 == 1 else num_t - 1
    if win < 5:
        return np.ones(states.x.shape[0])
    acc = savgol_filter(states.ax, win, 2, axis=1, mode="interp")
    jerk = savgol_filter(acc, win, 2, deriv=1, delta=dt, axis=1, mode="interp")
    # Jerk magnitude: the derivative of |a|; simulated lateral acceleration is 0 (bicycle).
    jerk_mag = savgol_filter(np.abs(acc), win, 2, deriv=1, delta=dt, axis=1, mode="interp")
    hd = np.apply_along_axis(unwrap_angle, 1, states.heading)
    yaw_rate = savgol_filter(hd, win, 2, deriv=1, delta=dt, axis=1, mode="interp")
    yaw_acc = savgol_filter(hd, win, 3, deriv=2, delta=dt, axis=1, mode="interp")
    ok = ((acc > cfg.min_lon_accel) & (acc < cfg.max_lon_accel)
          & (np.abs(yaw_acc) < cfg.max_abs_yaw_accel) & (np.abs(yaw_rate) < cfg.max_abs_yaw_rate)
          & (np.abs(jerk) < cfg.max_abs_lon_jerk) & (np.abs(jerk_mag) < cfg.max_abs_jerk))
    return ok.all(1).astype(float)
