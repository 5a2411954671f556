"""The compiled per-step glue of the Frenetix-style sampler (``frenetix_eval_kernel``:
``box_extents``, ``road_outcome``, ``trajectory_points`` and ``trajectory_headings``; the ego's
projection by ``_project_point``) gives bitwise the same predicted boxes, on-road flags, recovery
order, output trajectories and Frenet start state as the numpy code it replaced; so do the
low-velocity branch of ``prediction`` (``lowvel_gaps``, ``risk_sums``): collisions, terminal
safety and risk.

The numpy versions below are the replaced code, verbatim. Every planning call of closed-loop
rollouts (a busy road, turns, a standing queue in the low-velocity mode, a braking lead, a red
light) runs both on the same inputs and compares bit patterns (signed zeros included); the
trajectory is also built from perturbed samples: shifted past both ends of the path, standing,
with speeds below 0 and above the cap.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.planners import frenetix as frenetix_module
from dualad_cli.planners.frenetix import FrenetixPlanner
from dualad_cli.planners.parts import frenetix_eval_kernel as eval_kernel
from dualad_cli.planners.parts.frenetix_cost import (
    _IS_AGENT,
    _sigma_d,
    _sigma_s,
    axis_gaps,
    predicted_boxes,
    prediction,
    short_of_stopping,
)
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode, Trajectory


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype == np.float64:
        return np.array_equal(a.view(np.int64), b.view(np.int64))
    return np.array_equal(a, b)


def numpy_red_walls(intervals, num_t, cfg):
    """The replaced ``FrenetixPlanner._red_extents``' walls, from its intervals."""
    iv = np.array(intervals)
    wall = np.full((num_t, len(intervals)), cfg.extent_reach)
    return (np.broadcast_to(iv[:, 0], wall.shape).copy(), np.broadcast_to(iv[:, 1], wall.shape).copy(),
            -wall, wall)


def numpy_predicted_boxes(agents, center, s, d, t, project_boxes, walls, cfg, params):
    c, p, a = cfg, params, agents
    cx, cy = center
    near = np.flatnonzero(np.hypot(a.x - cx, a.y - cy) < c.agent_radius) if len(a) else np.zeros(0, int)
    if near.size == 0:
        return walls
    kind = a.kind[near].astype(int)
    vx = np.where(_IS_AGENT[kind], a.vx[near], 0.0)
    vy = np.where(_IS_AGENT[kind], a.vy[near], 0.0)
    cs, cd = project_boxes(a.x[near], a.y[near], vx, vy, a.heading[near], a.length[near],
                           a.width[near], t)  # (K, M, 4)
    far = ~np.isfinite(cd).all(-1)
    s_lo, s_hi = cs.min(-1), cs.max(-1)
    d_lo, d_hi = cd.min(-1), cd.max(-1)
    s_lo[far], s_hi[far] = np.inf, np.inf
    reach_s = 3.0 * (c.risk_sigma_s + c.risk_sigma_s_rate * t[-1])
    reach_d = 3.0 * (c.risk_sigma_d + c.risk_sigma_d_rate * t[-1])
    env_s = (s.min() - p.rear_length - reach_s, s.max() + p.front_length + reach_s)
    env_d = (d.min() - p.width / 2.0 - reach_d, d.max() + p.width / 2.0 + reach_d)
    keep = np.any((s_hi >= env_s[0]) & (s_lo <= env_s[1]) & (d_hi >= env_d[0])
                  & (d_lo <= env_d[1]), 0)
    ext = (s_lo[:, keep], s_hi[:, keep], d_lo[:, keep], d_hi[:, keep])
    if walls is not None:
        ext = tuple(np.concatenate([e, r], 1) for e, r in zip(ext, walls))
    return ext if ext[0].shape[1] else None


def numpy_lowvel_prediction(s, ds, d, lon, t, ext, feasible, cfg, params):
    """The replaced low-velocity branch of ``prediction``, verbatim."""
    c, p = cfg, params
    n = lon.size
    over_s, rs = axis_gaps(s, ext[0], ext[1], p.front_length, p.rear_length, _sigma_s(t, c))
    f = np.flatnonzero(feasible)
    half = p.width / 2.0
    k_i, m_i = np.nonzero(over_s.any(0))  # (P,) pairs
    d_k = d[:, k_i]  # (N, P)
    over_d = (ext[2][k_i, m_i] <= d_k + half) & (d_k - half <= ext[3][k_i, m_i])
    collide = np.any(over_s[:, k_i, m_i][lon] & over_d, 1)
    d_end = d[:, -1:]
    over_end = (ext[2][-1] <= d_end + half) & (d_end - half <= ext[3][-1])  # (N, M)
    unsafe = np.any(over_end & short_of_stopping(s, ds, ext, c, p)[lon], 1)
    risk = np.zeros(n)
    if f.size:
        _, rd = axis_gaps(d[f], ext[2], ext[3], p.width / 2.0, p.width / 2.0, _sigma_d(t, c))
        risk[f] = (rs[lon[f]] * rd).sum((1, 2)) * c.dt
    return collide, unsafe, risk


def numpy_road_outcome(n, num_k, cand, off_road, wrong_way, feasible, collide):
    bad = np.ones((n, num_k), bool)
    n_off = n_wrong = 0.0
    if cand.size:
        bad[cand] = off_road | wrong_way
        n_off, n_wrong = float(off_road.any(1).sum()), float(wrong_way.any(1).sum())
    on_road = ~bad.any(1)
    first_bad = np.where(bad.any(1), np.argmax(bad, 1), bad.shape[1]).astype(float)
    fallback = np.where(feasible & ~collide, -first_bad - bad.sum(1) / (bad.shape[1] + 1.0), np.inf)
    return on_road, fallback, n_off, n_wrong


def numpy_to_trajectory(pl, t0, s, d, v, cap):
    c = pl.cfg
    n_out = int(round(c.output_horizon / c.dt))
    tau = c.dt * np.arange(n_out + 1)
    extra = tau[len(s):] - tau[len(s) - 1]
    v_end = min(max(float(v[-1]), 0.0), cap)
    s_all = np.concatenate([s, s[-1] + v_end * extra])
    d_all = np.concatenate([d, np.full(extra.shape, d[-1])])
    v_all = np.clip(np.concatenate([v, np.full(extra.shape, v_end)]), 0.0, cap)
    xy = pl._frenet_to_xy(s_all, d_all)
    step = np.diff(xy, axis=0)
    moving = np.hypot(step[:, 0], step[:, 1]) > 1e-6
    hd_path = np.interp(np.clip(s_all, 0.0, pl._path.length), pl._path.s, pl._unwrapped)
    hd = np.concatenate([np.where(moving, np.arctan2(step[:, 1], step[:, 0]), hd_path[:-1]),
                         hd_path[-1:]])
    if moving.any():
        hd[-1] = hd[np.flatnonzero(moving)[-1]] if not moving[-1] else hd[-2]
    return Trajectory(t=t0 + tau, x=xy[:, 0], y=xy[:, 1], heading=np.unwrap(hd), v=v_all)


def same_trajectory(a: Trajectory, b: Trajectory) -> bool:
    return all(same_bits(getattr(a, f), getattr(b, f)) for f in ("t", "x", "y", "heading", "v"))


class Checked:
    """Wraps the planner's ``_evaluate`` and ``_to_trajectory`` and the kernel
    ``road_outcome``: the compiled glue against the numpy one on the same inputs."""

    def __init__(self, planner: FrenetixPlanner, rng: np.random.Generator, monkeypatch):
        self.planner, self.rng = planner, rng
        self.calls = self.boxes = self.walls = self.dropped = 0
        self.outcomes = self.fallbacks = self.trajectories = self.standing = 0
        self.far = self.beyond = self.low = self.low_collisions = self.low_unsafe = 0
        self._evaluate, self._to_trajectory = planner._evaluate, planner._to_trajectory
        planner._evaluate, planner._to_trajectory = self.evaluate, self.to_trajectory
        self._road_outcome = eval_kernel.road_outcome
        monkeypatch.setattr(frenetix_module.eval_kernel, "road_outcome", self.road_outcome)

    def evaluate(self, s, ds, dds, d, lat, t, obs, v_des):
        pl, c, p = self.planner, self.planner.cfg, self.planner._params
        intervals = pl._red_extents(s[:, 0].min())
        got = predicted_boxes(obs.agents, obs.ego.center(p), s, d, t, pl._project_boxes,
                              intervals, c, p)
        want = numpy_predicted_boxes(obs.agents, obs.ego.center(p), s, d, t, pl._project_boxes,
                                     numpy_red_walls(intervals, t.shape[0], c), c, p)
        assert (got is None) == (want is None)
        if got is not None:
            assert all(same_bits(g, w) for g, w in zip(got, want))
            self.boxes += 1
            self.walls += int(len(intervals) > 1)
            if d.shape[0] == pl._lon.size:
                jitter = self.rng.normal(0.0, 0.3, d.shape) * np.linspace(0.0, 1.0, d.shape[1])
                for dd, feasible in ((d, self.rng.random(d.shape[0]) < 0.5),
                                     (d + jitter, np.ones(d.shape[0], bool)),
                                     (d, np.zeros(d.shape[0], bool))):
                    g = prediction(s, ds, dd, pl._lon, t, got, feasible, c, p)
                    w = numpy_lowvel_prediction(s, ds, dd, pl._lon, t, got, feasible, c, p)
                    assert all(same_bits(a, b) for a, b in zip(g, w))
                    self.low_collisions += int(g[0].sum())
                    self.low_unsafe += int(g[1].sum())
                self.low += 1
        # The ego's projection, at the ego, near it, far from the path and past its ends.
        ends = pl._path.xy[[0, -1]] + np.array([[-1.0], [1.0]]) * 3.0 * pl._end_dir
        pts = np.vstack([[obs.ego.x, obs.ego.y], [obs.ego.x, obs.ego.y] + self.rng.normal(0.0, 3.0, (3, 2)),
                         [obs.ego.x, obs.ego.y] + self.rng.normal(0.0, 80.0, (2, 2)), ends])
        for x, y in pts:
            want = pl._project(np.array([[x, y]]))
            assert same_bits(np.array(pl._project_point(x, y)), np.array([want[0][0], want[1][0]]))
            self.far += int(not np.isfinite(pl._projector.project(np.array([[x, y]]))[0][0]))
            self.beyond += int(not 0.0 <= want[0][0] <= pl._path.length)
        near = np.hypot(obs.agents.x - obs.ego.x, obs.agents.y - obs.ego.y) < c.agent_radius
        self.dropped += int(got is not None and got[0].shape[1] < near.sum() + len(intervals))
        self.calls += 1
        return self._evaluate(s, ds, dds, d, lat, t, obs, v_des)

    def road_outcome(self, cand, off_road, wrong_way, feasible, collide, on_road, fallback):
        counts = self._road_outcome(cand, off_road, wrong_way, feasible, collide, on_road, fallback)
        num_k = off_road.shape[1]
        for f, c in ((feasible, collide), (self.rng.random(feasible.size) < 0.8, self.rng.random(feasible.size) < 0.3)):
            o, fb = np.empty_like(on_road), np.empty_like(fallback)
            got = self._road_outcome(cand, off_road, wrong_way, f, c, o, fb)
            want = numpy_road_outcome(f.size, num_k, cand, off_road, wrong_way, f, c)
            assert same_bits(o, want[0]) and same_bits(fb, want[1]) and got == want[2:]
        # Random flags on random candidates, some without any bad step.
        cand_r = np.flatnonzero(self.rng.random(feasible.size) < 0.4)
        flags = [self.rng.random((cand_r.size, num_k)) < q for q in (0.05, 0.1)]
        o, fb = np.empty_like(on_road), np.empty_like(fallback)
        got = self._road_outcome(cand_r, *flags, feasible, collide, o, fb)
        want = numpy_road_outcome(feasible.size, num_k, cand_r, *flags, feasible, collide)
        assert same_bits(o, want[0]) and same_bits(fb, want[1]) and got == want[2:]
        self.outcomes += 1
        self.fallbacks += int(np.isfinite(fallback).sum() > 0)
        return counts

    def to_trajectory(self, t0, s, d, v, cap):
        pl = self.planner
        out = self._to_trajectory(t0, s, d, v, cap)
        assert same_trajectory(out, numpy_to_trajectory(pl, t0, s, d, v, cap))
        L = pl._path.length
        for ss, vv, cc in ((s + L * (1.0 + self.rng.random()), v, cap),
                           (s - L * (1.0 + self.rng.random()), v, cap),
                           (np.full_like(s, s[0]), np.zeros_like(v), cap),
                           (s, v + self.rng.normal(0.0, 5.0, v.shape), 3.0),
                           (s, -np.abs(v), math.inf)):
            dd = d + self.rng.normal(0.0, 0.5, d.shape)
            assert same_trajectory(self._to_trajectory(t0, ss, dd, vv, cc),
                                   numpy_to_trajectory(pl, t0, ss, dd, vv, cc))
        self.standing += int((np.abs(np.diff(s)) < 1e-6).any())
        self.trajectories += 1
        return out


@pytest.mark.parametrize("scenario_type", ["near_multiple_vehicles", "starting_left_turn",
                                           "stationary_in_traffic", "lead_vehicle_hard_braking",
                                           "starting_straight_traffic_light_intersection_traversal"])
def test_compiled_glue_equals_the_numpy_one(scenario_type, monkeypatch):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    checked = Checked(FrenetixPlanner(sc, mi), np.random.default_rng(3), monkeypatch)
    rollout(sc, checked.planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert checked.calls == checked.outcomes == checked.trajectories == sc.num_steps - 1
    assert checked.boxes > 0 and checked.far > 0 and checked.beyond > 0
    if scenario_type == "stationary_in_traffic":
        assert checked.low > 0 and checked.low_collisions > 0 and checked.low_unsafe > 0
    if scenario_type == "near_multiple_vehicles":
        assert checked.dropped > 0
    if scenario_type.startswith("starting_straight_traffic_light"):
        assert checked.walls > 0
