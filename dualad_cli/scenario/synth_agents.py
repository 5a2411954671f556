"""Agent motion for the built-in suite: vehicles on lane paths with IDM speed control,
pedestrians on walking lines, static objects.

Vehicles move along a reference path (a lane chain) with a lateral offset that is a function of
time (lane changes, merges, pull-outs). Each step is one vectorised IDM update over all vehicles:
the leader of a vehicle is the nearest vehicle ahead on the same reference path whose lateral
extent overlaps, or an active virtual stop point (a red stop line, the end of a queue), or the
ego for vehicles that follow it. Accelerations are bounded and the heading follows the motion,
so yaw rates stay physical.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dualad_cli.geometry import wrap_angle
from dualad_cli.scenario.model import AgentKind, EgoTrack, Tracks
from dualad_cli.scenario.synth_expert import RefPath


@dataclass(frozen=True, slots=True)
class AgentConfig:
    """Driving style of background vehicles (nuPlan IDM agents: a 1.0, b 2.0, s0 1.0, delta 4)."""

    a_max: float = 1.0
    b_comfort: float = 2.0
    brake_max: float = 4.5  # m/s^2, hard but physical braking when a leader surprises
    s0: float = 2.0
    delta: float = 4.0
    lat_overlap_margin: float = 0.3  # m, lateral slack when deciding who is in front
    yellow_stop_decel: float = 3.0  # m/s^2: a vehicle that would need more drives through yellow


AGENT_CFG = AgentConfig()


@dataclass(slots=True)
class VehiclePlan:
    """One vehicle (or cyclist) moving along ``path``.

    ``offset`` (T,) is the lateral offset from the path (m, left +). ``stop_s``/``stop_on``: a
    virtual stop point (arc length) and when it is active (T,). ``brake_at``/``brake_decel``: a
    scripted hard stop. ``constant_speed`` ignores leaders (a red-light runner, an oncoming car
    that does not yield). ``follows_ego``: this vehicle sees the ego as a leader.
    """

    id: str
    path: RefPath
    group: int
    s0: float
    v0: float
    v_des: float
    length: float
    width: float
    offset: np.ndarray
    kind: AgentKind = AgentKind.VEHICLE
    headway: float = 1.5
    stop_s: float = np.inf
    stop_on: np.ndarray | None = None
    brake_at: float = np.inf
    brake_decel: float = 0.0
    constant_speed: bool = False
    follows_ego: bool = False
    valid_from: int = 0


@dataclass(slots=True)
class WalkPlan:
    """A pedestrian walking a polyline at ``speed`` from ``t_start``; standing before and after."""

    id: str
    points: np.ndarray  # (K, 2)
    speed: float
    t_start: float
    length: float = 0.6
    width: float = 0.6
    kind: AgentKind = AgentKind.PEDESTRIAN


@dataclass(slots=True)
class StaticPlan:
    id: str
    x: float
    y: float
    heading: float
    length: float
    width: float
    kind: AgentKind = AgentKind.VEHICLE


@dataclass(slots=True)
class AgentSet:
    vehicles: list[VehiclePlan] = field(default_factory=list)
    walkers: list[WalkPlan] = field(default_factory=list)
    statics: list[StaticPlan] = field(default_factory=list)


def simulate_vehicles(plans: list[VehiclePlan], num_steps: int, dt: float,
                      ego: EgoTrack | None = None, cfg: AgentConfig = AGENT_CFG) -> tuple[np.ndarray, np.ndarray]:
    """Arc length and speed (T, N) of every vehicle; one vectorised IDM step per time step."""
    n = len(plans)
    s = np.zeros((num_steps, n))
    v = np.zeros((num_steps, n))
    if n == 0:
        return s, v
    s[0] = [p.s0 for p in plans]
    v[0] = [p.v0 for p in plans]
    group = np.array([p.group for p in plans])
    length = np.array([p.length for p in plans])
    width = np.array([p.width for p in plans])
    v_des = np.array([max(p.v_des, 0.1) for p in plans])
    hw = np.array([p.headway for p in plans])
    offset = np.stack([p.offset for p in plans], 1)  # (T, N)
    stop_s = np.array([p.stop_s for p in plans])
    stop_on = np.stack([p.stop_on if p.stop_on is not None else np.zeros(num_steps, bool)
                        for p in plans], 1)
    brake_at = np.array([p.brake_at for p in plans])
    brake_decel = np.array([p.brake_decel for p in plans])
    const = np.array([p.constant_speed for p in plans])
    follows = np.array([p.follows_ego for p in plans])
    same = group[:, None] == group[None, :]
    np.fill_diagonal(same, False)
    sqrt_ab = 2.0 * np.sqrt(cfg.a_max * cfg.b_comfort)
    ego_s = ego_d = None
    if ego is not None and follows.any():
        # The ego's position on each follower's path (only followers need it).
        ego_s = np.full((num_steps, n), np.inf)
        ego_d = np.zeros((num_steps, n))
        cxy = ego.center_xy
        for i in np.flatnonzero(follows):
            es, ed = plans[i].path.project(cxy, 2.0)
            ego_s[:, i], ego_d[:, i] = es, ed
    running_yellow = np.zeros(n, bool)
    t = np.arange(num_steps) * dt
    for k in range(num_steps - 1):
        sk, vk = s[k], v[k]
        gap = sk[None, :] - sk[:, None] - (length[None, :] + length[:, None]) / 2  # (i, j)
        lat_ok = np.abs(offset[k][None, :] - offset[k][:, None]) < (width[None] + width[:, None]) / 2 + cfg.lat_overlap_margin
        ahead = same & lat_ok & (gap > -0.5 * length[:, None])
        g = np.where(ahead, gap, np.inf)
        j = np.argmin(g, 1)
        lead_gap = g[np.arange(n), j]
        lead_v = np.where(np.isfinite(lead_gap), vk[j], 0.0)
        # Virtual stop points: a vehicle that could not stop comfortably when the stop point
        # switched on keeps going (it was already committed on yellow).
        stop_gap = stop_s - sk - length / 2
        switched = stop_on[k] & ~(stop_on[k - 1] if k else np.zeros(n, bool))
        running_yellow |= switched & (stop_gap < vk ** 2 / (2 * cfg.yellow_stop_decel))
        running_yellow &= stop_on[k]
        use_stop = stop_on[k] & ~running_yellow & (stop_gap > -0.5)
        stop_gap = np.where(use_stop, stop_gap, np.inf)
        take_stop = stop_gap < lead_gap
        lead_gap = np.where(take_stop, stop_gap, lead_gap)
        lead_v = np.where(take_stop, 0.0, lead_v)
        if ego_s is not None:
            egap = ego_s[k] - sk - (length + 5.2) / 2
            e_ok = follows & (np.abs(ego_d[k] - offset[k]) < (width + 2.3) / 2 + cfg.lat_overlap_margin) & (egap > -2.0)
            egap = np.where(e_ok, egap, np.inf)
            take = egap < lead_gap
            lead_gap = np.where(take, egap, lead_gap)
            lead_v = np.where(take, ego.vx[k], lead_v)
        s_star = cfg.s0 + vk * hw + vk * (vk - lead_v) / sqrt_ab
        inter = np.where(np.isfinite(lead_gap), (np.maximum(s_star, 0) / np.maximum(lead_gap, 0.1)) ** 2, 0.0)
        acc = cfg.a_max * (1 - (vk / v_des) ** cfg.delta - inter)
        acc = np.clip(acc, -cfg.brake_max, cfg.a_max)
        acc = np.where(const, 0.0, acc)
        acc = np.where(t[k] >= brake_at, -brake_decel, acc)
        acc = np.maximum(acc, -vk / dt)
        v[k + 1] = vk + acc * dt
        s[k + 1] = sk + vk * dt + 0.5 * acc * dt * dt
    return s, v


def _vehicle_states(plans: list[VehiclePlan], s: np.ndarray, v: np.ndarray, dt: float):
    """Box centre pose and map-frame velocity (T, N) from path progress and lateral offset."""
    t_n, n = s.shape
    x = np.zeros((t_n, n)); y = np.zeros((t_n, n)); h = np.zeros((t_n, n))
    vx = np.zeros((t_n, n)); vy = np.zeros((t_n, n))
    for i, p in enumerate(plans):  # one vectorised call per vehicle over all steps
        px, py, ph, _ = p.path.pose(s[:, i])
        d = p.offset
        x[:, i] = px - d * np.sin(ph)
        y[:, i] = py + d * np.cos(ph)
        dd = np.gradient(d, dt)
        slip = np.arctan2(dd, np.maximum(v[:, i], 0.5))
        h[:, i] = wrap_angle(ph + slip)
        speed = np.hypot(v[:, i], dd)
        vx[:, i] = speed * np.cos(h[:, i])
        vy[:, i] = speed * np.sin(h[:, i])
    return x, y, h, vx, vy


def _walker_states(walkers: list[WalkPlan], num_steps: int, dt: float):
    t = np.arange(num_steps) * dt
    n = len(walkers)
    out = [np.zeros((num_steps, n)) for _ in range(5)]
    for i, w in enumerate(walkers):
        seg = np.diff(w.points, axis=0)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*seg.T))])
        d = np.clip((t - w.t_start) * w.speed, 0.0, cum[-1])
        out[0][:, i] = np.interp(d, cum, w.points[:, 0])
        out[1][:, i] = np.interp(d, cum, w.points[:, 1])
        k = np.clip(np.searchsorted(cum, d, side="right") - 1, 0, len(seg) - 1)
        out[2][:, i] = np.arctan2(seg[k, 1], seg[k, 0])
        moving = (t >= w.t_start) & (d < cum[-1])
        out[3][:, i] = np.where(moving, w.speed * np.cos(out[2][:, i]), 0.0)
        out[4][:, i] = np.where(moving, w.speed * np.sin(out[2][:, i]), 0.0)
    return out


def build_tracks(agents: AgentSet, num_steps: int, dt: float, ego: EgoTrack | None = None) -> Tracks:
    """All agents as one Tracks (vehicles, then walkers, then static objects)."""
    s, v = simulate_vehicles(agents.vehicles, num_steps, dt, ego)
    vx_ = _vehicle_states(agents.vehicles, s, v, dt)
    wx_ = _walker_states(agents.walkers, num_steps, dt)
    st = agents.statics
    sx = [np.broadcast_to(np.array([getattr(o, f) for o in st], float), (num_steps, len(st)))
          for f in ("x", "y", "heading")]
    zero = np.zeros((num_steps, len(st)))
    cols = [np.concatenate([a, b, c], 1) for a, b, c in zip(vx_, wx_, [*sx, zero, zero])]
    ids = tuple([p.id for p in agents.vehicles] + [w.id for w in agents.walkers] + [o.id for o in st])
    kind = np.array([int(p.kind) for p in agents.vehicles] + [int(w.kind) for w in agents.walkers]
                    + [int(o.kind) for o in st], np.int8)
    length = np.array([p.length for p in agents.vehicles] + [w.length for w in agents.walkers]
                      + [o.length for o in st], float)
    width = np.array([p.width for p in agents.vehicles] + [w.width for w in agents.walkers]
                     + [o.width for o in st], float)
    valid = np.ones((num_steps, len(ids)), bool)
    for i, p in enumerate(agents.vehicles):
        valid[: p.valid_from, i] = False
    x, y, h, vx, vy = (np.where(valid, c, 0.0) for c in cols)
    return Tracks(ids, kind, x, y, h, vx, vy, length, width, valid)
