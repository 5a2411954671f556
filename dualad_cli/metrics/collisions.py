"""no_ego_at_fault_collisions (B.1): first contacts, their classification, the at-fault rule.

All valid (step, agent) pairs are tested at once: a bounding-circle pre-check over every pair,
then shapely's vectorised ``intersects`` on the few candidate box pairs.
Each agent collides at most once per scenario, at its first contact (nuPlan).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np
import shapely

from dualad_cli.geometry import box_corners
from dualad_cli.metrics.boxes import circles_may_touch
from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.base import EgoGeometry, MetricResult
from dualad_cli.scenario.model import AGENT_KINDS, STATIC_KINDS, VEHICLE_KINDS, VRU_KINDS
from dualad_cli.sim.state import Rollout

if TYPE_CHECKING:  # the context is built from this module: a type-only import
    from dualad_cli.metrics.context import MetricContext

NAME = "no_ego_at_fault_collisions"


class CollisionType(IntEnum):
    """nuPlan's CollisionType, in its order of evaluation."""

    STOPPED_EGO = 0
    STOPPED_TRACK = 1
    ACTIVE_FRONT = 2
    ACTIVE_REAR = 3
    ACTIVE_LATERAL = 4


@dataclass(frozen=True, slots=True)
class CollisionEvents:
    """First contacts, one row per collided agent, sorted by step. Shapes (C,).

    ``agent``: column in ``rollout.agents``; ``step``: sample index; ``kind``: AgentKind;
    ``ctype``: CollisionType; ``at_fault``: bool; ``energy_mps``: nuPlan's ego delta-v.
    """

    agent: np.ndarray
    step: np.ndarray
    kind: np.ndarray
    ctype: np.ndarray
    at_fault: np.ndarray
    energy_mps: np.ndarray

    def __len__(self) -> int:
        return int(self.agent.shape[0])


def relative_angle(rear_xy: np.ndarray, heading: np.ndarray, agent_xy: np.ndarray) -> np.ndarray:
    """nuPlan's angle between the ego heading and the direction ego rear axle -> agent centre.

    Shapes broadcast: rear_xy (..., 2), heading (...), agent_xy (..., 2). Radians in [0, pi].
    """
    d = agent_xy - rear_xy
    n = np.hypot(d[..., 0], d[..., 1])
    cosang = (np.cos(heading) * d[..., 0] + np.sin(heading) * d[..., 1]) / np.where(n > 0, n, 1.0)
    return np.arccos(np.clip(cosang, -1.0, 1.0))


def agent_speed(rollout: Rollout) -> np.ndarray:
    """|v| of every agent at every step (T, N); 0 for static objects (nuPlan: not an Agent)."""
    a = rollout.agents
    is_agent = np.isin(a.kind, [int(k) for k in AGENT_KINDS])
    return np.where(is_agent[None, :], np.hypot(a.vx, a.vy), 0.0)


def find_collisions(rollout: Rollout, ego: EgoGeometry, in_lane: np.ndarray,
                    cfg: ScoreConfig) -> CollisionEvents:
    """Detect and classify first contacts between the ego and every agent (see module doc)."""
    a = rollout.agents
    s_count = ego.t.shape[0]
    steps = min(s_count, a.num_steps)
    ts, ns = np.nonzero(a.valid[:steps])
    if ts.size == 0:
        z = np.zeros(0, int)
        return CollisionEvents(z, z, z, z, np.zeros(0, bool), np.zeros(0))
    # Bounding circles first (nuPlan's in_collision does the same), exact polygons after.
    agent_xy = np.stack([a.x[ts, ns], a.y[ts, ns]], -1)
    r_e = 0.5 * np.hypot(ego.length, ego.width)
    r_a = 0.5 * np.hypot(a.length[ns], a.width[ns])
    near = np.flatnonzero(circles_may_touch(ego.center_xy[ts], np.full(ts.size, r_e), agent_xy, r_a))
    cand_corners = box_corners(a.x[ts[near], ns[near]], a.y[ts[near], ns[near]],
                               a.heading[ts[near], ns[near]], a.length[ns[near]], a.width[ns[near]])
    touching = shapely.intersects(shapely.polygons(ego.corners[ts[near]]),
                                  shapely.polygons(cand_corners))
    hit = near[touching]
    if hit.size == 0:
        z = np.zeros(0, int)
        return CollisionEvents(z, z, z, z, np.zeros(0, bool), np.zeros(0))
    # First contact per agent: sort by (agent, step) and keep the first row of each agent.
    order = np.lexsort((ts[hit], ns[hit]))
    hit = hit[order]
    first = np.concatenate([[True], ns[hit][1:] != ns[hit][:-1]])
    k = hit[first]
    k = k[np.argsort(ts[k], kind="stable")]
    t_i, n_i = ts[k], ns[k]

    speed_all = agent_speed(rollout)
    v_a = speed_all[t_i, n_i]
    kinds = a.kind[n_i].astype(int)
    v_e = ego.speed[t_i]
    ego_stopped = v_e <= cfg.stopped_speed_mps
    track_stopped = ~np.isin(kinds, [int(x) for x in AGENT_KINDS]) | (v_a <= cfg.stopped_speed_mps)
    agent_xy = np.stack([a.x[t_i, n_i], a.y[t_i, n_i]], -1)
    behind = relative_angle(ego.rear_xy[t_i], ego.heading[t_i], agent_xy) > cfg.behind_angle_rad
    # Front edge FL-FR (exterior vertices 0 and 3) against the track polygon.
    fronts = shapely.linestrings(ego.corners[t_i][:, [0, 3], :])
    k_corners = box_corners(a.x[t_i, n_i], a.y[t_i, n_i], a.heading[t_i, n_i], a.length[n_i], a.width[n_i])
    front = shapely.intersects(fronts, shapely.polygons(k_corners))
    ctype = np.select(
        [ego_stopped, track_stopped, behind, front],
        [CollisionType.STOPPED_EGO, CollisionType.STOPPED_TRACK, CollisionType.ACTIVE_REAR,
         CollisionType.ACTIVE_FRONT],
        CollisionType.ACTIVE_LATERAL,
    ).astype(int)
    at_fault = (np.isin(ctype, [CollisionType.ACTIVE_FRONT, CollisionType.STOPPED_TRACK])
                | ((ctype == CollisionType.ACTIVE_LATERAL) & ~in_lane[t_i]))
    m = cfg.collision_mass_kg
    dpsi = ego.heading[t_i] - a.heading[t_i, n_i]
    rel = np.sqrt(np.maximum(v_e**2 + v_a**2 - 2.0 * v_e * v_a * np.cos(dpsi), 0.0))
    energy = m / (m + m) * rel
    return CollisionEvents(n_i, t_i, kinds, ctype, at_fault, energy)


def _group_mask(kinds: np.ndarray, group: frozenset) -> np.ndarray:
    return np.isin(kinds, [int(k) for k in group])


def no_ego_at_fault_collisions(ctx: MetricContext) -> MetricResult:
    """1 without at-fault collisions, else the product of max(0, 1 - n/(threshold + 1)) over
    the VRU, vehicle and object groups (any VRU or vehicle: 0; one object: 0.5)."""
    ev, cfg = ctx.collisions, ctx.cfg
    fk = ev.kind[ev.at_fault]
    n_vru = int(_group_mask(fk, VRU_KINDS).sum())
    n_veh = int(_group_mask(fk, VEHICLE_KINDS).sum())
    n_obj = int(_group_mask(fk, STATIC_KINDS).sum())
    n_all = int(ev.at_fault.sum())
    if n_all == 0:
        score = 1.0
    else:
        score = (max(0.0, 1.0 - n_vru / (cfg.max_violations_vru + 1))
                 * max(0.0, 1.0 - n_veh / (cfg.max_violations_vehicle + 1))
                 * max(0.0, 1.0 - n_obj / (cfg.max_violations_object + 1)))
    t = ctx.ego.t
    stats = {
        "n_collisions": float(len(ev)),
        "n_at_fault_collisions": float(n_all),
        "n_at_fault_collisions_vru": float(n_vru),
        "n_at_fault_collisions_vehicle": float(n_veh),
        "n_at_fault_collisions_object": float(n_obj),
        "first_at_fault_collision_s": float(t[ev.step[ev.at_fault][0]] - t[0]) if n_all else np.nan,
        "max_at_fault_collision_energy_mps": float(ev.energy_mps[ev.at_fault].max()) if n_all else 0.0,
    }
    return MetricResult(NAME, float(score), stats)
