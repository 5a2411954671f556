"""Derivations shared by every importer: kinematics, box defaults, lane graph, roadblocks, route.

Real logs rarely carry everything a closed-loop nuPlan-style job needs. What a source lacks is
derived here the same way for every source, and every invented value is recorded in
``Source.defaults`` so a user can tell recorded from assumed data:

* the ego's rear-axle pose, longitudinal speed and acceleration from its logged path
  (Savitzky-Golay derivatives, as nuPlan's state extractors use);
* agent velocities by finite differences where the source has none;
* box sizes by kind where the source has none (``BOX_DEFAULTS``);
* lane successors (a lane whose centreline starts where another ends, heading compatible),
  lateral neighbours and roadblocks (groups of same-direction lateral neighbours);
* the mission route: the roadblocks the logged ego path runs through, in order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Protocol

import numpy as np
import shapely
from scipy.signal import savgol_filter

from dualad_cli.geometry import Polyline, unwrap_angle, wrap_angle
from dualad_cli.scenario.format import PRECISION
from dualad_cli.scenario.future import split_future
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import (
    AgentKind,
    EgoTrack,
    Lane,
    MapData,
    Scenario,
    Tracks,
    VehicleParams,
)


@dataclass(frozen=True, slots=True)
class ImportConfig:
    """Constants of the importers, with their source."""

    #: nuPlan's simulation step, s (scenarios are 10 Hz).
    dt: float = 0.1
    #: Savitzky-Golay window (samples, 2.1 s) and order for ego speed and acceleration
    #: (nuPlan's state extractors also use Savitzky-Golay derivatives with polyorder 2).
    savgol_window: int = 21
    savgol_order: int = 2
    #: The logged ego path is smoothed before it is differentiated (Savitzky-Golay, 2.1 s,
    #: cubic): localisation jitter of a few cm per step (nuScenes, NGSIM) would otherwise read
    #: as metres per second squared of acceleration and fail nuPlan's comfort bounds. 2.1 s
    #: was the shortest window for which log replay of the shared real logs stops failing the
    #: comfort metric on jitter alone (1.1 s: 8 of 15 scenes fail, 2.1 s: 3, all NGSIM/AV2
    #: cases with genuine hard manoeuvres); a cubic over 2 s keeps lane changes and stops.
    ego_smooth_window: int = 21
    ego_smooth_order: int = 3
    #: A lane's successor starts within this distance of its end (m) ...
    successor_gap: float = 1.5
    #: ... with a heading within this angle of the lane's end heading (rad, 45 deg).
    successor_heading_tol: float = math.pi / 4
    #: Lateral neighbours and route lanes must point the same way within this angle (rad, 30 deg).
    parallel_heading_tol: float = math.pi / 6
    #: Stated default speed limit where a source has none: 50 km/h, the common urban limit
    #: (nuScenes Boston/Singapore, AV2 cities are urban), m/s.
    default_speed_limit: float = 50.0 / 3.6
    #: Half width of lanes given only by a centreline (m); 3.5 m is a typical urban lane.
    default_lane_width: float = 3.5
    #: Polyline spacing used when resampling lane boundaries (m).
    lane_point_spacing: float = 1.0
    #: nuPlan scenarios last 15 s; ``--max-seconds`` cuts longer logs (None keeps all).
    max_seconds: float | None = None
    #: What ``--max-seconds`` cuts is kept as the logged future, up to this many seconds: the
    #: 8 s a trajectory must cover (nuPlan's challenge rule), all a planner at the last step can
    #: read (log replay; the route already follows the whole log). None keeps all of it.
    future_seconds: float | None = 8.0


#: Per-kind box (length, width) in m for sources without sizes: medians of the Argoverse 2
#: sensor-dataset cuboids (REGULAR_VEHICLE 4.22 x 1.89, PEDESTRIAN 0.67 x 0.71, BICYCLE
#: 1.62 x 0.55, CONSTRUCTION_CONE 0.23 x 0.35, BOLLARD 0.37 x 0.30), rounded up.
BOX_DEFAULTS: dict[AgentKind, tuple[float, float]] = {
    AgentKind.VEHICLE: (4.5, 2.0),
    AgentKind.PEDESTRIAN: (0.7, 0.7),
    AgentKind.BICYCLE: (1.8, 0.6),
    AgentKind.TRAFFIC_CONE: (0.4, 0.4),
    AgentKind.BARRIER: (0.5, 0.5),
    AgentKind.CZONE_SIGN: (0.5, 0.5),
    AgentKind.GENERIC_OBJECT: (1.0, 1.0),
}

#: What every importer does to the logged ego path, recorded in ``Source.defaults``.
EGO_DEFAULTS: tuple[tuple[str, str], ...] = (
    ("ego.x,ego.y,ego.heading", "logged path smoothed (Savitzky-Golay, 2.1 s, cubic); "
     "vx, vy, ax, ay derived from it"),
)


def ego_params(length: float | None = None, width: float | None = None
               ) -> tuple[VehicleParams, tuple[str, str]]:
    """The ego's geometry and the ``Source.defaults`` entry saying where it came from.

    With the source's box size, the box is that size and the axle positions (rear overhang,
    wheelbase) are nuPlan's Pacifica proportions scaled to its length, and the rear axle ->
    centre offset follows from them (``consistent_params``). The box matters for collisions,
    TTC and drivable-area checks, so a 5.2 x 2.3 m Pacifica in
    place of a 4.1 x 1.7 m nuScenes Zoe would touch things the real car passed. Without a
    size, nuPlan's Pacifica is used.
    """
    ref = VehicleParams()
    if length is None or width is None or not (length > 0 and width > 0):
        return ref, ("ego.params", "nuPlan Chrysler Pacifica box (the source gives no ego size)")
    k = float(length) / ref.length
    params = consistent_params(width=float(width), length=float(length),
                               rear_length=ref.rear_length * k, wheelbase=ref.wheelbase * k,
                               height=ref.height)
    return params, ("ego.params", f"source box {length:.2f} x {width:.2f} m; axle positions "
                                  "scaled from nuPlan's Pacifica")

def consistent_params(*, width: float, length: float, rear_length: float, wheelbase: float,
                      height: float) -> VehicleParams:
    """Ego geometry whose rear-axle offset follows from its box: the one place importers build it.

    The box centre lies half a length ahead of the rear bumper, so rear_axle_to_center =
    (front_length - rear_length) / 2, derived here rather than scaled beside the lengths.
    Rounding the three one by one to the file's 1 mm broke that by up to 0.5 mm on scaled
    boxes; here the lengths are kept to the millimetre and the offset is their exact half
    difference (a multiple of 0.5 mm, which the file keeps: ``Precision.params``).
    """
    mm = PRECISION.size
    rear = round(float(rear_length), mm)
    front = round(round(float(length), mm) - rear, mm)
    return VehicleParams(width=round(float(width), mm), front_length=front, rear_length=rear,
                         rear_axle_to_center=round((front - rear) / 2.0, PRECISION.params),
                         wheelbase=round(float(wheelbase), mm), height=round(float(height), mm))


# ------------------------------------------------------------------------------ kinematics
def savgol_derivative(values: np.ndarray, t: np.ndarray, cfg: ImportConfig, order: int = 1
                      ) -> np.ndarray:
    """Smoothed ``order``-th time derivative of ``values`` (T, ...) along axis 0.

    Savitzky-Golay as nuPlan's ``deriv`` helper, with the window clipped to the series (odd,
    > polyorder). Short series (< 3 samples) fall back to ``np.gradient``.
    """
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    if n < 2:
        return np.zeros_like(values)
    dt = float(np.mean(np.diff(t)))
    window = min(cfg.savgol_window, n if n % 2 else n - 1)
    if window <= cfg.savgol_order:
        out = values
        for _ in range(order):
            out = np.gradient(out, t, axis=0)
        return out
    return savgol_filter(values, window, cfg.savgol_order, deriv=order, delta=dt, axis=0,
                         mode="interp")


def smooth_series(values: np.ndarray, cfg: ImportConfig) -> np.ndarray:
    """Savitzky-Golay smoothing of a series (T, ...) along axis 0 (``ego_smooth_*``); series
    shorter than the window are returned unchanged."""
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    window = min(cfg.ego_smooth_window, n if n % 2 else n - 1)
    if window <= cfg.ego_smooth_order:
        return values
    return savgol_filter(values, window, cfg.ego_smooth_order, axis=0, mode="interp")


def ego_track_from_rear_axle(x: np.ndarray, y: np.ndarray, heading: np.ndarray, t: np.ndarray,
                             cfg: ImportConfig, params: VehicleParams = VehicleParams()
                             ) -> EgoTrack:
    """An ``EgoTrack`` from rear-axle poses (T,) in m / rad at times ``t`` (T,) s.

    The path is smoothed first (``smooth_series``). Velocity is the smoothed derivative of the rear-axle path rotated into the vehicle frame
    (vx longitudinal, vy lateral); ax is the smoothed derivative of vx and ay = vx * yaw rate
    (the centripetal part), which is what nuPlan's logged ego states carry.
    """
    heading = smooth_series(unwrap_angle(heading), cfg)
    xy = smooth_series(np.stack([x, y], -1), cfg)
    x, y = xy[:, 0], xy[:, 1]
    v_map = savgol_derivative(xy, t, cfg)
    c, s = np.cos(heading), np.sin(heading)
    vx = c * v_map[:, 0] + s * v_map[:, 1]
    vy = -s * v_map[:, 0] + c * v_map[:, 1]
    yaw_rate = savgol_derivative(heading, t, cfg)
    ax = savgol_derivative(vx, t, cfg)
    ay = vx * yaw_rate
    return EgoTrack(np.asarray(x, float), np.asarray(y, float), wrap_angle(heading), vx, vy, ax,
                    ay, params)


def ego_track_from_center(x: np.ndarray, y: np.ndarray, heading: np.ndarray, t: np.ndarray,
                          cfg: ImportConfig, params: VehicleParams = VehicleParams()) -> EgoTrack:
    """As ``ego_track_from_rear_axle`` for box-centre poses: the rear axle lies
    ``params.rear_axle_to_center`` behind the centre along the heading."""
    d = params.rear_axle_to_center
    return ego_track_from_rear_axle(np.asarray(x) - d * np.cos(heading),
                                    np.asarray(y) - d * np.sin(heading), heading, t, cfg, params)


def finite_difference_velocity(x: np.ndarray, y: np.ndarray, valid: np.ndarray, t: np.ndarray
                               ) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame velocity (T, N) of tracks (T, N) by finite differences over valid neighbours.

    Central differences where both neighbours are valid, one-sided where only one is, 0 for a
    track seen at a single step. Vectorised over agents and time.
    """
    t = np.asarray(t, float)[:, None]
    T = x.shape[0]
    if T < 2:
        return np.zeros_like(x), np.zeros_like(y)
    prev_ok = np.zeros_like(valid)
    next_ok = np.zeros_like(valid)
    prev_ok[1:] = valid[1:] & valid[:-1]
    next_ok[:-1] = valid[:-1] & valid[1:]
    ip = np.arange(T)[:, None] - prev_ok.astype(int)  # previous index or self
    inx = np.arange(T)[:, None] + next_ok.astype(int)  # next index or self
    cols = np.arange(x.shape[1])[None, :]
    dt = np.take_along_axis(np.broadcast_to(t, x.shape), inx, 0) - np.take_along_axis(
        np.broadcast_to(t, x.shape), ip, 0)
    safe = np.where(dt > 0, dt, 1.0)
    vx = np.where(dt > 0, (x[inx, cols] - x[ip, cols]) / safe, 0.0)
    vy = np.where(dt > 0, (y[inx, cols] - y[ip, cols]) / safe, 0.0)
    return np.where(valid, vx, 0.0), np.where(valid, vy, 0.0)


def resample_times(t_src: np.ndarray, dt: float) -> np.ndarray:
    """Time stamps (s from 0) at ``dt`` covering ``t_src``; identical to it when it is regular."""
    t_src = np.asarray(t_src, float) - float(t_src[0])
    n = int(np.floor(t_src[-1] / dt + 1e-6)) + 1
    return np.arange(n) * dt


def interp_angle(t_new: np.ndarray, t_src: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Linear interpolation of an angle series through its unwrapped form."""
    return wrap_angle(np.interp(t_new, t_src, unwrap_angle(heading)))


def make_tracks(ids: list[str], kind: np.ndarray, x: np.ndarray, y: np.ndarray,
                heading: np.ndarray, vx: np.ndarray, vy: np.ndarray, length: np.ndarray,
                width: np.ndarray, valid: np.ndarray) -> Tracks:
    """``Tracks`` with invalid entries zeroed (the model's rule) and headings wrapped."""
    valid = np.asarray(valid, bool)
    z = lambda a: np.where(valid, np.nan_to_num(np.asarray(a, float)), 0.0)  # noqa: E731
    return Tracks(tuple(ids), np.asarray(kind, np.int8), z(x), z(y), z(wrap_angle(heading)),
                  z(vx), z(vy), np.asarray(length, float), np.asarray(width, float), valid)


def fill_box_defaults(kind: np.ndarray, length: np.ndarray, width: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Replace missing (NaN or <= 0) box sizes by ``BOX_DEFAULTS``; returns the mask filled."""
    length, width = np.array(length, float), np.array(width, float)
    missing = ~(np.isfinite(length) & np.isfinite(width) & (length > 0) & (width > 0))
    for i in np.flatnonzero(missing):
        length[i], width[i] = BOX_DEFAULTS[AgentKind(int(kind[i]))]
    return length, width, missing


def truncate(scenario: Scenario, max_seconds: float | None,
             future_seconds: float | None = 8.0) -> Scenario:
    """The first ``max_seconds`` of a scenario (all of it when None or shorter).

    The steps cut off become the scenario's logged future, up to ``future_seconds`` after the
    last kept step (``future.split_future``): never simulated or scored.
    """
    if max_seconds is None:
        return scenario
    t = scenario.timestamps
    n = int(np.searchsorted(t, t[0] + max_seconds + 1e-6, side="right"))
    return split_future(scenario, n, future_seconds)


# ------------------------------------------------------------------------------ lanes
def lane_from_boundaries(lane_id: str, left: np.ndarray, right: np.ndarray, cfg: ImportConfig,
                         **kw) -> Lane:
    """A lane from its left/right boundaries (driving direction); the centreline is the mean
    of both boundaries resampled to the same number of points."""
    left, right = np.asarray(left, float)[:, :2], np.asarray(right, float)[:, :2]
    n = max(2, int(np.ceil(max(Polyline.from_xy(left).length, Polyline.from_xy(right).length)
                           / cfg.lane_point_spacing)) + 1)
    lp, rp = Polyline.from_xy(left), Polyline.from_xy(right)
    lr = lp.interpolate(np.linspace(0, lp.length, n))[:, :2]
    rr = rp.interpolate(np.linspace(0, rp.length, n))[:, :2]
    return Lane(id=lane_id, centerline=(lr + rr) / 2.0, left_boundary=lr, right_boundary=rr,
                roadblock_id=kw.pop("roadblock_id", ""), **kw)


def lane_from_centerline(lane_id: str, centerline: np.ndarray, half_width: np.ndarray | float,
                         cfg: ImportConfig, **kw) -> Lane:
    """A lane from its centreline (P, 2) and half widths (P,) or a scalar (m): boundaries are
    the centreline offset along its left normal."""
    c = np.asarray(centerline, float)[:, :2]
    line = Polyline.from_xy(c)
    c = line.xy
    hw = np.broadcast_to(np.asarray(half_width, float), (len(c),)) if np.ndim(half_width) == 0 \
        else np.asarray(half_width, float)[: len(c)]
    # Normal at each point: mean direction of the adjacent segments.
    d = np.gradient(c, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], -1) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
    return Lane(id=lane_id, centerline=c, left_boundary=c + hw[:, None] * n,
                right_boundary=c - hw[:, None] * n, roadblock_id=kw.pop("roadblock_id", ""),
                **kw)


def half_widths_in_polygon(centerline: np.ndarray, polygon: np.ndarray, cfg: ImportConfig
                           ) -> np.ndarray:
    """Half width (P,) of a lane polygon at each centreline point (P, 2): half the length of
    the polygon's cut along the centreline's normal there (a probe of +- one default lane
    width). The distance to the ring would be wrong at the ends, where the end edge is near.
    Clipped to [0.5, 0.75 x default lane width] m so a degenerate polygon cannot make a
    needle-thin or a road-wide lane."""
    c = np.asarray(centerline, float)[:, :2]
    d = np.gradient(c, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], -1) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
    reach = cfg.default_lane_width
    probes = shapely.linestrings(np.stack([c - reach * n, c + reach * n], axis=1))
    poly = shapely.make_valid(shapely.Polygon(np.asarray(polygon, float)[:, :2]))
    cut = shapely.length(shapely.intersection(poly, probes))
    hw = np.where(cut > 0, 0.5 * cut, cfg.default_lane_width / 2.0)
    return np.clip(hw, 0.5, 0.75 * cfg.default_lane_width)


def _end_pose(line: np.ndarray, at_start: bool) -> tuple[np.ndarray, float]:
    pl = Polyline.from_xy(line)
    if at_start:
        return pl.xy[0], float(pl.heading[0])
    return pl.xy[-1], float(pl.heading[-2] if len(pl.heading) > 1 else pl.heading[-1])


def derive_successors(lanes: list[Lane], cfg: ImportConfig) -> list[Lane]:
    """Geometric successors: lane B follows lane A when B's centreline starts within
    ``successor_gap`` of A's end with a heading within ``successor_heading_tol``.

    Vectorised over lane pairs (L x L distances; maps here hold a few hundred lanes).
    """
    if not lanes:
        return lanes
    ends = [_end_pose(l.centerline, False) for l in lanes]
    starts = [_end_pose(l.centerline, True) for l in lanes]
    e_xy = np.array([e[0] for e in ends])
    s_xy = np.array([s[0] for s in starts])
    e_h = np.array([e[1] for e in ends])
    s_h = np.array([s[1] for s in starts])
    dist = np.linalg.norm(e_xy[:, None] - s_xy[None], axis=-1)
    dh = np.abs(wrap_angle(e_h[:, None] - s_h[None]))
    ok = (dist <= cfg.successor_gap) & (dh <= cfg.successor_heading_tol)
    np.fill_diagonal(ok, False)
    out = []
    for i, l in enumerate(lanes):
        succ = tuple(lanes[j].id for j in np.flatnonzero(ok[i]))
        pred = tuple(lanes[j].id for j in np.flatnonzero(ok[:, i]))
        out.append(replace(l, successors=succ, predecessors=pred))
    return out


def fill_predecessors(lanes: list[Lane]) -> list[Lane]:
    """Make successor and predecessor lists mutually consistent (their union)."""
    ids = {l.id for l in lanes}
    succ = {l.id: [s for s in l.successors if s in ids] for l in lanes}
    pred = {l.id: [p for p in l.predecessors if p in ids] for l in lanes}
    for a, ss in list(succ.items()):
        for b in ss:
            if a not in pred[b]:
                pred[b].append(a)
    for b, ps in list(pred.items()):
        for a in ps:
            if b not in succ[a]:
                succ[a].append(b)
    return [replace(l, successors=tuple(succ[l.id]), predecessors=tuple(pred[l.id]))
            for l in lanes]


def derive_neighbours(lanes: list[Lane], cfg: ImportConfig) -> list[Lane]:
    """Geometric lateral neighbours for lanes without them: the lane whose polygon contains
    the point one lane width to the left (right) of this lane's middle, pointing the same way
    within ``parallel_heading_tol``."""
    index = MapIndex(MapData(lanes=tuple(lanes)))
    mids, normals, widths, heads = [], [], [], []
    for l, bl in zip(lanes, index.baselines):
        p = bl.interpolate(bl.length / 2.0)
        mids.append(p[:2])
        heads.append(p[2])
        normals.append([-math.sin(p[2]), math.cos(p[2])])
        k = len(l.left_boundary) // 2
        widths.append(float(np.hypot(*(l.left_boundary[k] - l.right_boundary[min(k, len(l.right_boundary) - 1)]))))
    mids, normals = np.array(mids), np.array(normals)
    widths = np.clip(np.array(widths), 2.0, 2.0 * cfg.default_lane_width)
    heads = np.array(heads)
    out = []
    for side, sign in (("left_neighbor", 1.0), ("right_neighbor", -1.0)):
        probes = mids + sign * widths[:, None] * normals
        hits = index.lanes_containing(probes)
        found = []
        for i, cand in enumerate(hits):
            best = None
            for j in cand:
                if j == i:
                    continue
                s, _, _ = index.baselines[j].project(probes[i][None])
                hj = index.baselines[j].interpolate(s)[0, 2]
                if abs(wrap_angle(hj - heads[i])) <= cfg.parallel_heading_tol:
                    best = j
                    break
            found.append(None if best is None else lanes[best].id)
        out.append(found)
    return [replace(l,
                    left_neighbor=l.left_neighbor if l.left_neighbor is not None else out[0][i],
                    right_neighbor=l.right_neighbor if l.right_neighbor is not None else out[1][i])
            for i, l in enumerate(lanes)]


def derive_roadblocks(lanes: list[Lane], cfg: ImportConfig) -> list[Lane]:
    """Roadblocks for lanes without one.

    Lanes: groups of same-direction lateral neighbours (union-find over neighbour links; links
    between a lane and its own successor or predecessor are ignored so a roadblock never runs
    along the road). Connectors (lanes in intersections): grouped by the roadblocks they join,
    like nuPlan's roadblock connectors.
    """
    by_id = {l.id: l for l in lanes}
    parent = {l.id: l.id for l in lanes}

    def find(a: str) -> str:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def heading_at_mid(l: Lane) -> float:
        pl = Polyline.from_xy(l.centerline)
        return float(pl.interpolate(pl.length / 2)[2])

    for l in lanes:
        if l.is_connector or l.roadblock_id:
            continue
        for nb in (l.left_neighbor, l.right_neighbor):
            m = by_id.get(nb) if nb else None
            if m is None or m.is_connector or m.roadblock_id:
                continue
            if m.id in l.successors or m.id in l.predecessors:
                continue
            if abs(wrap_angle(heading_at_mid(l) - heading_at_mid(m))) > cfg.parallel_heading_tol:
                continue
            parent[find(l.id)] = find(m.id)
    rb: dict[str, str] = {}
    for l in lanes:
        if l.roadblock_id:
            rb[l.id] = l.roadblock_id
        elif not l.is_connector:
            rb[l.id] = f"rb-{find(l.id)}"
    for l in lanes:
        if l.is_connector and not l.roadblock_id:
            ins = sorted({rb.get(p, p) for p in l.predecessors})
            outs = sorted({rb.get(s, s) for s in l.successors})
            rb[l.id] = f"rbc-{'+'.join(ins) or l.id}>{'+'.join(outs) or l.id}"
    return [replace(l, roadblock_id=rb[l.id]) for l in lanes]


def route_from_ego_path(index: MapIndex, center_xy: np.ndarray, heading: np.ndarray,
                        cfg: ImportConfig) -> tuple[str, ...]:
    """Roadblock ids the logged ego centre (T, 2) passes through, in order, deduplicated.

    At each pose the lane is the one containing the centre whose direction matches the ego's
    heading; the previous lane is kept while it still contains the centre (as nuPlan's
    ``get_route`` does), so overlapping connectors do not flicker.
    """
    # Every log step is looked up: a short connector is crossed in well under 0.5 s at speed.
    hits = index.lanes_containing(center_xy)
    hd = heading
    route: list[str] = []
    prev: int | None = None
    for k, cand in enumerate(hits):
        if prev is not None and prev in cand:
            lane = prev
        else:
            lane = None
            best = math.inf
            for j in cand:
                bl = index.baselines[j]
                s, _, _ = bl.project(center_xy[k][None])
                dh = abs(float(wrap_angle(bl.interpolate(s)[0, 2] - hd[k])))
                if dh <= math.pi / 2 and dh < best:
                    lane, best = j, dh
        if lane is None:
            continue
        prev = lane
        rb = index.lanes[lane].roadblock_id
        if not route or route[-1] != rb:
            route.append(rb)
    # A roadblock revisited after a brief excursion (a corner grazing a neighbour group) would
    # make the route loop; keep the first visit only.
    seen: set[str] = set()
    return tuple(r for r in route if not (r in seen or seen.add(r)))


def complete_map(lanes: list[Lane], cfg: ImportConfig, *, have_successors: bool,
                 have_neighbours: bool, defaults: list[tuple[str, str]]) -> list[Lane]:
    """Fill the lane graph a source lacks, recording each derivation in ``defaults``."""
    if not have_successors:
        lanes = derive_successors(lanes, cfg)
        defaults.append(("map.lanes.successors",
                         f"geometric: next centreline starts within {cfg.successor_gap} m, "
                         f"heading within {math.degrees(cfg.successor_heading_tol):.0f} deg"))
    lanes = fill_predecessors(lanes)
    if not have_neighbours:
        lanes = derive_neighbours(lanes, cfg)
        defaults.append(("map.lanes.neighbours", "geometric: lane one lane width to the side, "
                         "same direction"))
    if any(not l.roadblock_id for l in lanes):
        lanes = derive_roadblocks(lanes, cfg)
        defaults.append(("map.lanes.roadblock_id", "geometric: same-direction lateral "
                         "neighbours; connectors grouped by the roadblocks they join"))
    return lanes


def fit_connectors(lanes: list[Lane], ids: set[str], cfg: ImportConfig) -> list[Lane]:
    """Shape the lanes ``ids`` that a source gives only as centrelines (nuScenes connectors)
    to the lanes they join: the centreline is extended to the predecessor's end and the
    successor's start when these lie within ``successor_gap`` (so no gap is left between a
    connector and its lanes), and the half width runs linearly from the predecessor's end width
    to the successor's start width, at least the default half width."""
    by_id = {l.id: l for l in lanes}

    def half_width(l: Lane, at_end: bool) -> float:
        k = -1 if at_end else 0
        return 0.5 * float(np.hypot(*(l.left_boundary[k] - l.right_boundary[k])))

    out = []
    for l in lanes:
        if l.id not in ids:
            out.append(l)
            continue
        c = l.centerline
        preds = [by_id[p] for p in l.predecessors if p in by_id and p not in ids]
        succs = [by_id[q] for q in l.successors if q in by_id and q not in ids]
        default = cfg.default_lane_width / 2.0
        hw0 = float(np.mean([half_width(p, True) for p in preds])) if preds else default
        hw1 = float(np.mean([half_width(q, False) for q in succs])) if succs else default
        if preds:
            start = preds[0].centerline[-1]
            if 1e-3 < np.hypot(*(start - c[0])) <= cfg.successor_gap:
                c = np.vstack([start, c])
        if succs:
            end = succs[0].centerline[0]
            if 1e-3 < np.hypot(*(end - c[-1])) <= cfg.successor_gap:
                c = np.vstack([c, end])
        line = Polyline.from_xy(c)
        # Never narrower than the default: a connector's real area (a turn across an
        # intersection) is wider than its end lanes, not narrower.
        hw = np.maximum(hw0 + (hw1 - hw0) * line.s / max(line.length, 1e-9), default)
        fitted = lane_from_centerline(l.id, line.xy, hw, cfg)
        out.append(replace(l, centerline=fitted.centerline, left_boundary=fitted.left_boundary,
                           right_boundary=fitted.right_boundary))
    return out


def fill_speed_limits(lanes: list[Lane], cfg: ImportConfig, defaults: list[tuple[str, str]]
                      ) -> list[Lane]:
    """Give lanes without a speed limit the stated default, and say so."""
    if all(l.speed_limit is not None for l in lanes):
        return lanes
    defaults.append(("map.lanes.speed_limit",
                     f"{cfg.default_speed_limit:.2f} m/s (50 km/h urban default) where missing"))
    return [l if l.speed_limit is not None else replace(l, speed_limit=cfg.default_speed_limit)
            for l in lanes]


def resample_ring(ring: np.ndarray) -> np.ndarray:
    """A polygon ring (K, 2) as floats without a repeated closing point."""
    ring = np.asarray(ring, float)[:, :2]
    if len(ring) > 1 and np.allclose(ring[0], ring[-1]):
        ring = ring[:-1]
    return ring


__all__ = [
    "BOX_DEFAULTS", "EGO_DEFAULTS", "ImportConfig", "complete_map", "derive_neighbours",
    "consistent_params", "derive_roadblocks", "derive_successors", "ego_params", "ego_track_from_center",
    "ego_track_from_rear_axle", "fill_box_defaults", "fill_predecessors", "fill_speed_limits",
    "finite_difference_velocity", "fit_connectors", "half_widths_in_polygon", "interp_angle",
    "lane_from_boundaries", "lane_from_centerline", "make_tracks", "resample_ring",
    "resample_times", "route_from_ego_path", "savgol_derivative", "smooth_series", "truncate",
]


# --------------------------------------------------------------------------- the importer protocol


class Importer(Protocol):
    name: str
    description: str

    def discover(self, src: Path) -> list[Path]:
        """The inputs (files or folders) of this format found at ``src``, sorted."""
        ...

    def convert(self, item: Path, cfg: ImportConfig, ego_id: str | None) -> Scenario:
        """One input as a Scenario; raises DualadError (or ScenarioFormatError) when it cannot."""
        ...


@dataclass(frozen=True, slots=True)
class FunctionImporter:
    """An ``Importer`` made of a module's two functions."""

    name: str
    description: str
    discover: Callable[[Path], list[Path]]
    convert: Callable[[Path, ImportConfig, str | None], Scenario]
