"""The compiled per-step evaluation of the Frenetix-style sampler (``frenetix_eval_kernel``) gives
bitwise the same path frame, collision, terminal-safety and risk values and costs as the numpy
code it replaced.

The numpy versions below are the replaced code, verbatim. Every planning call of closed-loop
rollouts (a busy road, turns, a standing queue in the low-velocity mode, a lead that brakes)
runs both on the same sample profiles and agents and compares with ``==``; a second pass shifts
the profiles past both ends of the path (the straight continuation) and jitters the offsets.
"""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.planners.frenetix import FrenetixPlanner
from dualad_cli.planners.parts import frenetix_eval_kernel as eval_kernel
from dualad_cli.planners.parts.frenet_sampling import quartic_velocity_keeping, third_difference
from dualad_cli.planners.parts.frenetix_cost import (
    _sigma_d,
    _sigma_s,
    axis_gaps,
    predicted_boxes,
    prediction,
    sample_cost,
    short_of_stopping,
)
from dualad_cli.planners.parts.frenetix_feasibility import longitudinal_feasible
from dualad_cli.planners.frenetix import FrenetixConfig
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode
from tests.planners.reference.frenet_sampling_v1 import (
    quartic_velocity_keeping as reference_quartic,
)


def numpy_path_frame(pl: FrenetixPlanner, s):
    ps, xy = pl._path.s, pl._path.xy
    x = np.interp(s, ps, xy[:, 0])
    y = np.interp(s, ps, xy[:, 1])
    hd = np.interp(s, ps, pl._unwrapped)
    over = np.maximum(s - ps[-1], 0.0) + np.minimum(s, 0.0)
    x = x + over * np.where(s > 0.0, pl._end_dir[1, 0], pl._end_dir[0, 0])
    y = y + over * np.where(s > 0.0, pl._end_dir[1, 1], pl._end_dir[0, 1])
    return x, y, np.sin(hd), np.cos(hd)


def numpy_frenet_gaps(s, d, ext, t, cfg, params):
    p = params
    s_lo, s_hi, d_lo, d_hi = ext
    over_s, risk_s = axis_gaps(s, s_lo, s_hi, p.front_length, p.rear_length, _sigma_s(t, cfg))
    over_d, risk_d = axis_gaps(d, d_lo, d_hi, p.width / 2.0, p.width / 2.0, _sigma_d(t, cfg))
    return over_s, over_d, risk_s, risk_d


def numpy_separable_prediction(s, ds, d, t, ext, c, p):
    nd, nv, nt = c.num_d, c.num_v, c.num_t
    s_u = s.reshape(nv, nt, -1)  # (V, T, K)
    ds_u = ds.reshape(nv, nt, -1)
    d_u = d.reshape(nd, nt, -1)  # (D, T, K)
    over_s, over_d, rs, rd = numpy_frenet_gaps(s_u, d_u, ext, t, c, p)
    k_m = over_s.shape[-2] * over_s.shape[-1]
    hits = np.matmul(over_d.reshape(nd, nt, k_m).transpose(1, 0, 2).astype(float),
                     over_s.reshape(nv, nt, k_m).transpose(1, 2, 0).astype(float))
    risk = np.matmul(rd.reshape(nd, nt, k_m).transpose(1, 0, 2),
                     rs.reshape(nv, nt, k_m).transpose(1, 2, 0))
    short = short_of_stopping(s_u, ds_u, ext, c, p)  # (V, T, M)
    unsafe = np.matmul(over_d[..., -1, :].transpose(1, 0, 2).astype(float),
                       short.transpose(1, 2, 0).astype(float))  # (T, D, V)
    collide = hits.transpose(1, 2, 0).ravel() > 0.5
    unsafe = unsafe.transpose(1, 2, 0).ravel() > 0.5
    return collide, unsafe, risk.transpose(1, 2, 0).ravel() * c.dt


def numpy_longitudinal_feasible(ds, dds, cfg):
    c = cfg
    a_up = np.minimum(c.a_max, c.physical_a_max * np.minimum(1.0, c.v_switch / np.maximum(ds, 1e-3)))
    return (np.all((dds <= a_up + 1e-9) & (dds >= c.a_min - 1e-9), 1)
            & np.all(ds >= -1e-6, 1))


def numpy_sample_cost(s, ds, d, lon, lat, risk, v_des, cfg):
    c, dt = cfg, cfg.dt
    jerk_d = c.w_lateral_jerk * np.sum(third_difference(d, dt) ** 2, 1) * dt
    jerk_s = c.w_longitudinal_jerk * np.sum(third_difference(s, dt) ** 2, 1) * dt
    v_off = c.w_velocity_offset * np.sum((ds - v_des) ** 2, 1) * dt
    dist = c.w_distance_to_reference * np.sum(np.abs(d), 1) * dt
    return jerk_d[lat] + jerk_s[lon] + v_off[lon] + dist[lat] + c.w_prediction * risk


class Checked:
    """Wraps ``FrenetixPlanner._evaluate``: the compiled evaluation against the numpy one."""

    def __init__(self, planner: FrenetixPlanner, rng: np.random.Generator):
        self.planner, self.rng = planner, rng
        self.calls = self.separable = self.collisions = self.unsafe = self.beyond = 0
        self.lon_ok = self.lon_bad = 0
        self._evaluate = planner._evaluate
        planner._evaluate = self.evaluate

    def evaluate(self, s, ds, dds, d, lat, t, obs, v_des):
        pl, c, p = self.planner, self.planner.cfg, self.planner._params
        shift = pl._path.length * (1.0 + self.rng.random()) * np.sign(self.rng.random() - 0.5)
        jitter = self.rng.normal(0.0, 0.3, d.shape) * np.linspace(0.0, 1.0, d.shape[1])
        for v, a in ((ds, dds), (ds + self.rng.normal(0.0, 1.0, ds.shape),
                                 dds + self.rng.normal(0.0, 0.5, dds.shape))):
            got = longitudinal_feasible(v, a, c)
            assert np.array_equal(got, numpy_longitudinal_feasible(v, a, c))
            self.lon_ok += int(got.sum())
            self.lon_bad += int((~got).sum())
        for ss, dd in ((s, d), (s + shift, d + jitter)):
            for got, want in zip(pl._path_frame(ss), numpy_path_frame(pl, ss)):
                assert got.shape == want.shape and np.array_equal(got, want)
            self.beyond += int(((ss < 0) | (ss > pl._path.length)).sum())
            got = sample_cost(ss, ds, dd, pl._lon, lat, np.ones(pl._lon.size), v_des, c)
            want = numpy_sample_cost(ss, ds, dd, pl._lon, lat, np.ones(pl._lon.size), v_des, c)
            assert np.array_equal(got, want)
        ext = predicted_boxes(obs.agents, obs.ego.center(p), s, d, t, pl._project_boxes,
                              pl._red_extents(s[:, 0].min()), c, p)
        if ext is not None and d.shape[0] != pl._lon.size:
            for dd in (d, d + jitter):
                feasible = np.ones(pl._lon.size, bool)
                got = prediction(s, ds, dd, pl._lon, t, ext, feasible, c, p)
                want = numpy_separable_prediction(s, ds, dd, t, ext, c, p)
                for g, w in zip(got, want):
                    assert g.shape == w.shape and np.array_equal(g, w)
                self.collisions += int(got[0].sum())
                self.unsafe += int(got[1].sum())
            self.separable += 1
        self.calls += 1
        return self._evaluate(s, ds, dds, d, lat, t, obs, v_des)


@pytest.mark.parametrize("scenario_type", ["near_multiple_vehicles", "starting_left_turn",
                                           "stationary_in_traffic", "lead_vehicle_hard_braking",
                                           "high_lateral_acceleration", "red_light_runner"])
def test_compiled_evaluation_equals_the_numpy_one(scenario_type):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    checked = Checked(FrenetixPlanner(sc, mi), np.random.default_rng(1))
    rollout(sc, checked.planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert checked.calls == sc.num_steps - 1
    assert checked.beyond > 0 and checked.lon_ok > 0 and checked.lon_bad > 0
    if scenario_type != "stationary_in_traffic":
        assert checked.separable > 0 and checked.collisions > 0 and checked.unsafe > 0


def test_interp_equals_numpy():
    """``interp`` against np.interp: points on the vertices, between, outside and NaN, with
    fewer points than vertices and more (numpy precomputes the slopes)."""
    rng = np.random.default_rng(2)
    xp = np.cumsum(rng.uniform(0.2, 1.5, 200))
    fp = rng.normal(0.0, 30.0, (3, xp.size))
    for n in (17, 5000):
        x = rng.uniform(xp[0] - 5.0, xp[-1] + 5.0, n)
        x[:5] = xp[[0, -1, 7, 8, 100]]
        x[5] = np.nan
        out = np.empty((3, n))
        eval_kernel.interp(x, xp, fp, out)
        for f in range(3):
            assert np.array_equal(out[f], np.interp(x, xp, fp[f]), equal_nan=True)


def test_quartic_profiles_equal_the_numpy_ones():
    """The compiled quartics against the replaced numpy code on random start states (braking,
    standing, fast) and the planner's end velocities and horizons."""
    c = FrenetixConfig()
    t = c.dt * np.arange(c.num_steps + 1)
    horizons = np.tile(np.linspace(c.t_min, c.horizon, c.num_t), c.num_v)
    rng = np.random.default_rng(5)
    for i in range(100):
        v_des = 0.0 if i % 9 == 0 else float(rng.uniform(0.0, 25.0))
        v_end = np.repeat(np.linspace(0.0, v_des, c.num_v), c.num_t)
        state = (float(rng.uniform(-5.0, 400.0)), 0.0 if i % 5 == 0 else float(rng.uniform(0.0, 25.0)),
                 float(rng.uniform(-6.0, 3.0)))
        for got, want in zip(quartic_velocity_keeping(*state, v_end, horizons, t),
                             reference_quartic(*state, v_end, horizons, t)):
            assert got.shape == want.shape and np.array_equal(got, want)
