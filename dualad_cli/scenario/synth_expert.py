"""The privileged expert that drives the ego's log in the built-in suite.

It knows every agent's future and plans a speed profile along a fixed route path (the path is
chosen by the scenario: a lane, a turn through a connector, or a lane change):

1. **Occupancy along the path.** Every agent box at every step is projected onto the path; where
   it overlaps the ego's swept corridor (ego half-width + margin) it forbids an interval
   ``[lo, hi]`` of the ego's rear-axle arc length at that step (box extents and the ego's
   front/rear overhang included). Red lights on the route forbid crossing the stop line.
2. **Candidate profiles.** A batch of IDM-like longitudinal controllers with foresight: each
   obstacle acts as a virtual leader at the lowest point it will ever forbid from now on (so a
   pedestrian who will step onto the path in 4 s is a stop point now), moving at the lowest speed
   it will have within the anticipation horizon (so a lead that will brake hard is followed as if
   it already had). Candidates differ in which "decision" obstacles (those that appear later:
   crossers, cut-ins, red lights) they let go first or pass before, in cruise speed and headway.
   Acceleration is clipped to comfort bounds and rate-limited (jerk).
3. **Selection.** Candidates that enter a forbidden interval or cross a red stop line are
   dropped; the feasible one with the most progress wins (ties: the more comfortable), and it is
   checked once more with exact box polygons against every agent.

The simulation runs over candidates in one batch (arrays (C,) per step), and the occupancy is
computed for all agents and steps at once.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.signal import savgol_filter
from scipy.spatial import cKDTree

from dualad_cli.geometry import box_polygons, resample_polyline, unwrap_angle, wrap_angle
from dualad_cli.scenario.model import EgoTrack, LightStatus, Tracks, VRU_KINDS, VehicleParams


@dataclass(frozen=True, slots=True)
class ExpertConfig:
    """Expert driving style. Comfort bounds sit inside nuPlan's (ego_is_comfortable) so the
    Savitzky-Golay-filtered log passes them with margin."""

    a_max: float = 1.5  # m/s^2, below nuPlan's 2.40 lon-accel bound
    b_comfort: float = 2.0  # m/s^2, IDM comfortable deceleration
    brake_max: float = 3.6  # m/s^2, below nuPlan's 4.05
    jerk_max: float = 2.6  # m/s^3, below nuPlan's 4.13 lon-jerk bound
    delta: float = 4.0  # IDM exponent (nuPlan's IDM)
    s0: float = 1.0  # m, standstill gap beyond the safety margins below
    headways: tuple[float, ...] = (2.0, 1.2)  # s, conservative first
    cruise_fractions: tuple[float, ...] = (1.0, 0.8)
    #: Speed-limit margin: cruise at this fraction of the posted limit (m/s / m/s).
    limit_fraction: float = 0.96
    lat_accel_max: float = 2.2  # m/s^2, well inside nuPlan's 4.89
    yaw_rate_max: float = 0.45  # rad/s, inside nuPlan's 0.95
    curve_brake: float = 1.0  # m/s^2, deceleration used to anticipate curves and limits
    speed_preview: float = 1.5  # s, how far ahead the desired speed is read
    lon_margin: float = 1.5  # m, gap kept to any box along the path
    lat_margin: float = 0.4  # m, lateral clearance to vehicles
    lat_margin_vru: float = 0.9  # m, lateral clearance to pedestrians and cyclists
    stop_line_margin: float = 0.5  # m, front bumper before a red stop line
    anticipation: float = 3.0  # s, horizon over which a leader's future slowing is anticipated
    max_decisions: int = 4  # obstacles whose pass-or-yield choice is enumerated
    projection_spacing: float = 2.0  # m, path resolution used for occupancy


EXPERT_CFG = ExpertConfig()

@dataclass(frozen=True, slots=True)
class ComfortBounds:
    """nuPlan's ego_is_comfortable bounds (nuplan-closed-loop.md, B.7) and filter windows."""

    lon_accel: tuple[float, float] = (-4.05, 2.40)  # m/s^2
    lat_accel: float = 4.89  # m/s^2
    lon_jerk: float = 4.13  # m/s^3
    jerk: float = 8.37  # m/s^3
    yaw_rate: float = 0.95  # rad/s
    yaw_accel: float = 1.93  # rad/s^2
    accel_window: int = 8
    jerk_window: int = 15
    yaw_window: int = 5
    #: The expert keeps this fraction of every bound, so the log passes with room to spare.
    margin: float = 0.9


COMFORT = ComfortBounds()

#: Half-width (m) of the heading moving average of a RefPath.
HEADING_SMOOTHING = 2.5


@dataclass(frozen=True, slots=True)
class RefPath:
    """A smooth rear-axle path: arc length s (P,), points (P, 2), heading (P,), curvature (P,)."""

    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    kappa: np.ndarray
    speed_limit: np.ndarray  # (P,) m/s, the posted limit along the path

    @staticmethod
    def from_xy(xy: np.ndarray, speed_limit: np.ndarray | float, spacing: float = 0.5) -> "RefPath":
        """Resample evenly and derive a smooth heading and curvature (a moving average over
        +-2.5 m), so a polyline's corners and a connector's curvature jump at its ends do not
        show up as yaw-acceleration spikes."""
        raw = np.asarray(xy, float)
        lim_raw = np.broadcast_to(np.asarray(speed_limit, float), (len(raw),))
        pts = resample_polyline(raw, spacing)
        seg = np.hypot(*np.diff(pts, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        d = np.gradient(pts, s, axis=0)
        heading = unwrap_angle(np.arctan2(d[:, 1], d[:, 0]))
        k = max(1, int(round(HEADING_SMOOTHING / spacing)))
        kernel = np.ones(2 * k + 1) / (2 * k + 1)
        hs = np.convolve(np.pad(heading, k, mode="edge"), kernel, mode="valid")
        kappa = np.gradient(hs, s)
        # Speed limit of the nearest raw vertex (raw polylines carry one limit per lane).
        raw_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(raw, axis=0).T))])
        idx = np.clip(np.searchsorted(raw_s, s * raw_s[-1] / max(s[-1], 1e-9)), 0, len(raw) - 1)
        return RefPath(s, pts, hs, kappa, lim_raw[idx].copy())

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def pose(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, y, heading, curvature at arc lengths s (any shape), clipped to the path."""
        s = np.clip(s, 0.0, self.length)
        return (np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1]),
                np.interp(s, self.s, self.heading), np.interp(s, self.s, self.kappa))

    def project(self, pts: np.ndarray, spacing: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset (left +) of points (M, 2).

        The nearest path vertex comes from a k-d tree (O(M log P)); the point is then projected
        onto the two segments around it. ``spacing`` is accepted for call-site symmetry with
        coarser projections and ignored.
        """
        pts = np.asarray(pts, float).reshape(-1, 2)
        _, i = cKDTree(self.xy).query(pts)
        n = len(self.s)
        best_s = np.zeros(len(pts))
        best_d = np.full(len(pts), np.inf)
        for a_idx in (np.clip(i - 1, 0, n - 2), np.clip(i, 0, n - 2)):
            a, b = self.xy[a_idx], self.xy[a_idx + 1]
            ab = b - a
            l2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
            ap = pts - a
            t = np.clip(np.einsum("ij,ij->i", ap, ab) / l2, 0.0, 1.0)
            rel = ap - t[:, None] * ab
            dist = np.hypot(rel[:, 0], rel[:, 1])
            cross = (ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0]) / np.sqrt(l2)
            better = dist < np.abs(best_d)
            best_s = np.where(better, self.s[a_idx] + t * np.sqrt(l2), best_s)
            best_d = np.where(better, np.where(cross < 0, -dist, dist), best_d)
        return best_s, best_d

    def allowed_speed(self, cfg: ExpertConfig = EXPERT_CFG) -> np.ndarray:
        """Speed (P,) the expert may drive at each point: the posted limit (with margin), the
        lateral-acceleration and yaw-rate limits of the curvature, and anticipation of any lower
        value ahead at ``curve_brake`` deceleration; 0 at the path's end."""
        k = np.maximum(np.abs(self.kappa), 1e-6)
        v = np.minimum.reduce([self.speed_limit * cfg.limit_fraction,
                               np.sqrt(cfg.lat_accel_max / k), cfg.yaw_rate_max / k])
        v[-1] = 0.0
        # v_allow(s) = min_{s' >= s} sqrt(v(s')^2 + 2 b (s' - s)): a reverse running minimum.
        q = v ** 2 + 2.0 * cfg.curve_brake * self.s
        q = np.minimum.accumulate(q[::-1])[::-1]
        return np.sqrt(np.maximum(q - 2.0 * cfg.curve_brake * self.s, 0.0))


@dataclass(frozen=True, slots=True)
class Obstacles:
    """Forbidden rear-axle intervals along the path, per step and obstacle. Shapes (T, J).

    ``lo``/``hi`` are NaN where obstacle j forbids nothing. Line obstacles (red stop lines)
    forbid *crossing* ``lo`` while ``hard`` is set; ``lo`` is also set during yellow so that a
    yielding candidate starts braking on yellow. ``decision`` marks the obstacles a candidate may
    choose to pass before (they appear after the start).
    """

    lo: np.ndarray
    hi: np.ndarray
    hard: np.ndarray
    is_line: np.ndarray  # (J,)
    decision: np.ndarray  # (J,)

    @staticmethod
    def concat(parts: list["Obstacles"], num_steps: int) -> "Obstacles":
        parts = [p for p in parts if p.lo.shape[1]]
        if not parts:
            e = np.zeros((num_steps, 0))
            return Obstacles(e, e, e.astype(bool), np.zeros(0, bool), np.zeros(0, bool))
        return Obstacles(*(np.concatenate([getattr(p, f) for p in parts], axis=-1)
                           for f in ("lo", "hi", "hard", "is_line", "decision")))


def agent_obstacles(path: RefPath, agents: Tracks, params: VehicleParams,
                    cfg: ExpertConfig = EXPERT_CFG) -> Obstacles:
    """Occupancy of every agent along the path, all steps at once (see module doc)."""
    t_n, n = agents.valid.shape
    if n == 0:
        return Obstacles.concat([], t_n)
    pts = np.stack([agents.x, agents.y], -1).reshape(-1, 2)
    s_c, d_c = path.project(pts, cfg.projection_spacing)
    s_c, d_c = s_c.reshape(t_n, n), d_c.reshape(t_n, n)
    _, _, path_h, _ = path.pose(s_c)
    rel = agents.heading - path_h
    c, s = np.abs(np.cos(rel)), np.abs(np.sin(rel))
    hl, hw = agents.length[None] / 2, agents.width[None] / 2
    lon_half = hl * c + hw * s
    lat_half = hl * s + hw * c
    vru = np.isin(agents.kind, [int(k) for k in VRU_KINDS])[None]
    lat_m = np.where(vru, cfg.lat_margin_vru, cfg.lat_margin)
    inside = np.abs(d_c) < lat_half + params.width / 2 + lat_m
    # Projections clamped to the path's ends are not on the path.
    on = agents.valid & inside & (s_c > 0.5) & (s_c < path.length - 0.5)
    lo = np.where(on, s_c - lon_half - params.front_length - cfg.lon_margin, np.nan)
    hi = np.where(on, s_c + lon_half + params.rear_length + cfg.lon_margin, np.nan)
    keep = on.any(0)
    lo, hi, on = lo[:, keep], hi[:, keep], on[:, keep]
    decision = ~on[0]
    return Obstacles(lo, hi, on, np.zeros(lo.shape[1], bool), decision)


def stop_line_obstacle(s_line: float, status: np.ndarray, params: VehicleParams,
                       cfg: ExpertConfig = EXPERT_CFG) -> Obstacles:
    """A stop line at arc length ``s_line`` of the path, with its light status (T,)."""
    stop = status != LightStatus.GREEN
    lo = np.where(stop, s_line - params.front_length - cfg.stop_line_margin, np.nan)[:, None]
    return Obstacles(lo, lo.copy(), (status == LightStatus.RED)[:, None], np.ones(1, bool),
                     np.ones(1, bool))


@dataclass(frozen=True, slots=True)
class SpeedPlan:
    """The chosen profile: arc length, speed, acceleration per step (T,)."""

    s: np.ndarray
    v: np.ndarray
    a: np.ndarray


def _future_envelope(obs: Obstacles, dt: float, cfg: ExpertConfig) -> tuple[np.ndarray, np.ndarray]:
    """Virtual leaders (T, J): position = lowest future ``lo`` from each step on, speed = the
    lowest rate of that envelope within the anticipation horizon."""
    lo = np.where(np.isnan(obs.lo), np.inf, obs.lo)
    env = np.minimum.accumulate(lo[::-1], axis=0)[::-1]
    with np.errstate(invalid="ignore"):  # inf - inf where an obstacle is gone: no leader
        rate = np.diff(env, axis=0, append=env[-1:]) / dt
    rate = np.where(np.isfinite(rate), np.maximum(rate, 0.0), 0.0)
    h = max(1, int(round(cfg.anticipation / dt)))
    pad = np.concatenate([rate, np.repeat(rate[-1:], h, 0)], 0)
    win = np.lib.stride_tricks.sliding_window_view(pad, h, axis=0)[: len(rate)]
    return env, win.min(-1)


def simulate_candidates(path: RefPath, s_start: float, v_start: float, a_start: float,
                        obs: Obstacles, num_steps: int, dt: float,
                        cfg: ExpertConfig = EXPERT_CFG) -> tuple[np.ndarray, ...]:
    """Roll out every candidate controller. Returns s, v, a (C, T) and the candidate table
    (headway (C,), ignore mask (C, J))."""
    env, env_v = _future_envelope(obs, dt, cfg)
    j = obs.lo.shape[1]
    first = np.where(np.isfinite(np.where(np.isnan(obs.lo), np.inf, obs.lo)).any(0),
                     np.argmax(~np.isnan(obs.lo), 0), num_steps)
    dec = np.flatnonzero(obs.decision)
    dec = dec[np.argsort(first[dec], kind="stable")][: cfg.max_decisions]
    combos = list(itertools.product((False, True), repeat=len(dec)))
    rows = []
    for frac, hw in itertools.product(cfg.cruise_fractions, cfg.headways):
        for combo in combos:
            ign = np.zeros(j, bool)
            ign[dec[list(combo)]] = True
            rows.append((frac, hw, ign))
    frac = np.array([r[0] for r in rows])
    hw = np.array([r[1] for r in rows])
    ignore = np.array([r[2] for r in rows]).reshape(len(rows), j)
    c = len(rows)
    allow = path.allowed_speed(cfg)
    s = np.empty((c, num_steps))
    v = np.empty((c, num_steps))
    a = np.empty((c, num_steps))
    s[:, 0], v[:, 0], a[:, 0] = s_start, v_start, a_start
    sqrt_ab = 2.0 * np.sqrt(cfg.a_max * cfg.b_comfort)
    for k in range(num_steps - 1):
        sk, vk = s[:, k], v[:, k]
        # The desired speed is previewed ``speed_preview`` ahead: IDM answers v > v0 only
        # gently, so it must see a lower limit (a curve, a slower lane) a little early.
        ahead = np.minimum(np.interp(sk, path.s, allow),
                           np.interp(sk + vk * cfg.speed_preview, path.s, allow))
        v0 = np.maximum(frac * ahead, 0.1)
        free = 1.0 - (vk / v0) ** cfg.delta
        gap = env[k][None] - sk[:, None]  # (C, J)
        active = (~ignore) & np.isfinite(gap) & (gap > 0.0)
        s_star = cfg.s0 + vk[:, None] * hw[:, None] + vk[:, None] * (vk[:, None] - env_v[k][None]) / sqrt_ab
        inter = np.where(active, (np.maximum(s_star, 0.0) / np.maximum(gap, 0.05)) ** 2, 0.0)
        acc = cfg.a_max * (free - (inter.max(1) if j else 0.0))
        acc = np.clip(acc, -cfg.brake_max, cfg.a_max)
        acc = np.clip(acc, a[:, k] - cfg.jerk_max * dt, a[:, k] + cfg.jerk_max * dt)
        # Jerk-limited stopping: the deceleration fades out exactly as the speed reaches 0
        # (a^2 <= 2 j v), instead of dropping to 0 in one step.
        acc = np.maximum(acc, -np.sqrt(2.0 * cfg.jerk_max * np.maximum(vk, 0.0)))
        acc = np.maximum(acc, -vk / dt)
        a[:, k] = acc
        v[:, k + 1] = vk + acc * dt
        s[:, k + 1] = sk + vk * dt + 0.5 * acc * dt * dt
        a[:, k + 1] = acc
    return s, v, a, hw, ignore


def feasible(s: np.ndarray, obs: Obstacles) -> np.ndarray:
    """Which candidates (C,) never enter a forbidden interval nor cross a red stop line."""
    if obs.lo.shape[1] == 0:
        return np.ones(len(s), bool)
    box = ~obs.is_line
    lo, hi = obs.lo[None, :, box], obs.hi[None, :, box]
    sk = s[:, :, None]
    inside = obs.hard[None, :, box] & (sk > lo) & (sk < hi)
    bad = inside.any((1, 2))
    if obs.is_line.any():
        ll = obs.lo[None, 1:, obs.is_line]
        red = obs.hard[None, 1:, obs.is_line]
        cross = red & (s[:, :-1, None] <= ll + 1e-6) & (s[:, 1:, None] > ll + 1e-6)
        bad |= cross.any((1, 2))
    return ~bad


def ego_track(path: RefPath, plan: SpeedPlan, params: VehicleParams) -> EgoTrack:
    """Rear-axle log along the path: pose, vx = ds/dt, vy 0, ax, ay = v^2 kappa."""
    x, y, h, kappa = path.pose(plan.s)
    return EgoTrack(x=x, y=y, heading=wrap_angle(h), vx=plan.v.copy(), vy=np.zeros_like(x),
                    ax=plan.a.copy(), ay=plan.v ** 2 * kappa, params=params)


def collides(ego: EgoTrack, agents: Tracks) -> bool:
    """Whether the ego box overlaps any valid agent box at any step (exact polygons)."""
    if agents.num_agents == 0:
        return False
    cx, cy = ego.center_xy.T
    p = ego.params
    # Only boxes whose centres come within reach of the ego centre can overlap it.
    reach = (p.length + np.hypot(agents.length, agents.width)[None]) / 2 + 0.1
    near = agents.valid & (np.hypot(agents.x - cx[:, None], agents.y - cy[:, None]) < reach)
    t_idx, j_idx = np.nonzero(near)
    if len(t_idx) == 0:
        return False
    ag = box_polygons(agents.x[t_idx, j_idx], agents.y[t_idx, j_idx], agents.heading[t_idx, j_idx],
                      agents.length[j_idx], agents.width[j_idx])
    ego_poly = box_polygons(cx[t_idx], cy[t_idx], ego.heading[t_idx], p.length, p.width)
    return bool(shapely.intersects(ego_poly, ag).any())


def _savgol(y: np.ndarray, window: int, poly: int, deriv: int, dt: float) -> np.ndarray:
    return savgol_filter(y, min(window, len(y)), poly, deriv=deriv, delta=dt, mode="interp")


def comfortable(ego: EgoTrack, dt: float, cb: ComfortBounds = COMFORT) -> bool:
    """nuPlan's six comfort tests on the log (Savitzky-Golay filtered; centre acceleration =
    rear + d (omega^2 + alpha)), each bound scaled by ``cb.margin``."""
    h = unwrap_angle(ego.heading)
    w = _savgol(h, cb.yaw_window, 2, 1, dt)
    al = _savgol(h, cb.yaw_window, 3, 2, dt)
    d = ego.params.rear_axle_to_center
    lon = _savgol(ego.ax + d * w ** 2 + d * al, cb.accel_window, 2, 0, dt)
    mag = _savgol(np.hypot(ego.ax, ego.ay), cb.accel_window, 2, 0, dt)
    lat = _savgol(ego.ay, cb.accel_window, 2, 0, dt)
    m = cb.margin
    return bool(
        np.all(lon > cb.lon_accel[0] * m) and np.all(lon < cb.lon_accel[1] * m)
        and np.abs(lat).max() < cb.lat_accel * m
        and np.abs(_savgol(lon, cb.jerk_window, 2, 1, dt)).max() < cb.lon_jerk * m
        and np.abs(_savgol(mag, cb.jerk_window, 2, 1, dt)).max() < cb.jerk * m
        and np.abs(w).max() < cb.yaw_rate * m and np.abs(al).max() < cb.yaw_accel * m
    )


def plan_expert(paths: list[RefPath], s_start: float, v_start: float, agents: Tracks,
                line_obstacles: list[list[Obstacles]] | None, dt: float,
                params: VehicleParams = VehicleParams(),
                cfg: ExpertConfig = EXPERT_CFG) -> tuple[int, EgoTrack] | None:
    """The best collision-free, law-abiding plan over the candidate paths (in preference order).

    Returns (index of the chosen path, the ego log) or None when no candidate is feasible.
    A later path is chosen only if it makes clearly more progress (5 m), so lane changes happen
    for a reason.
    """
    t_n = agents.num_steps
    best: tuple[float, int, EgoTrack] | None = None
    for i, path in enumerate(paths):
        obs = Obstacles.concat([agent_obstacles(path, agents, params, cfg),
                                *((line_obstacles or [[]] * len(paths))[i])], t_n)
        s, v, a, hw, _ = simulate_candidates(path, s_start, v_start, 0.0, obs, t_n, dt, cfg)
        ok = feasible(s, obs)
        progress = s[:, -1] - s[:, 0]
        score = np.where(ok, progress + 1.0 * hw - 0.5 * np.abs(a).max(1), -np.inf)
        for c in np.argsort(-score, kind="stable"):
            if not np.isfinite(score[c]):
                break
            ego = ego_track(path, SpeedPlan(s[c], v[c], a[c]), params)
            if not comfortable(ego, dt) or collides(ego, agents):
                continue
            bonus = 0.0 if i == 0 else 5.0
            if best is None or progress[c] > best[0] + bonus:
                best = (float(progress[c]), i, ego)
            break
    return None if best is None else (best[1], best[2])
