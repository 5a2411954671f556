"""The compiled Cartesian and road checks of the Frenetix-style sampler (``frenetix_kernel``) give
bitwise the same points, speeds, headings, flags and risk factors as the numpy code they replaced.

The numpy versions below are the replaced code, verbatim. Every planning call of closed-loop
rollouts (a straight busy road, a turn, a high lateral acceleration, a lane change) runs both on
the same sample profiles and compares with ``==``; a second pass jitters the lateral profiles so
that many samples fail the yaw-rate, curvature and road checks (the rollouts alone mostly see
feasible ones).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.geometry import box_corners
from dualad_cli.planners.frenetix import FrenetixConfig, FrenetixPlanner
from dualad_cli.planners.parts.frenet_sampling import SampleLayout
from dualad_cli.planners.parts.frenetix_cost import axis_gaps
from dualad_cli.planners.parts.frenetix_feasibility import RoadCheck, cartesian_feasible
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode
from tests.planners.reference.frenet_sampling_v1 import quartic_velocity_keeping
from tests.planners.reference.frenet_sampling_v1 import quintic as reference_quintic


def numpy_cartesian_feasible(xy, cfg, wheelbase):
    c, dt = cfg, cfg.dt
    step = np.diff(xy, axis=1)  # (L, K-1, 2)
    speed = np.hypot(step[..., 0], step[..., 1]) / dt
    heading = np.arctan2(step[..., 1], step[..., 0])
    yaw_rate = np.remainder(np.diff(heading, axis=1) + math.pi, 2.0 * math.pi) - math.pi
    yaw_rate /= dt
    moving = (speed[:, 1:] > 0.5) & (speed[:, :-1] > 0.5)
    kappa = np.where(moving, yaw_rate / np.maximum(speed[:, 1:], 1e-3), 0.0)
    kappa_max = math.tan(c.max_steering) / wheelbase
    ok = (np.all(np.abs(kappa) <= kappa_max, 1)
          & np.all(~moving | (np.abs(yaw_rate) <= c.max_yaw_rate), 1))
    return speed, heading, ok


def numpy_bad_steps(road: RoadCheck, pts, speed, heading, s, d, ks):
    p, ps = road._params, road._path.s
    ang = np.where(speed[:, ks - 1] > 0.5, heading[:, ks - 1], np.interp(s[:, ks], ps, road._unwrapped))
    cos, sin = np.cos(ang)[..., None], np.sin(ang)[..., None]
    lon_c = np.array([p.front_length, -p.rear_length, -p.rear_length, p.front_length])
    lat_c = np.array([p.width, p.width, -p.width, -p.width]) / 2.0
    cx = pts[..., 0:1] + lon_c * cos - lat_c * sin
    cy = pts[..., 1:2] + lon_c * sin + lat_c * cos
    off_road = (~road.road.contains(cx, cy)).any(-1)
    sc = s[:, ks] + p.rear_axle_to_center
    lo = np.interp(sc, ps, road.direction[:, 0])
    hi = np.interp(sc, ps, road.direction[:, 1])
    wrong_way = (d[:, ks] < lo - 1e-6) | (d[:, ks] > hi + 1e-6)
    return off_road, wrong_way


class Checked:
    """Wraps ``FrenetixPlanner._evaluate``: the compiled checks against the numpy ones."""

    def __init__(self, planner: FrenetixPlanner, rng: np.random.Generator):
        self.planner, self.rng, self.calls, self.failing = planner, rng, 0, 0
        self._evaluate = planner._evaluate
        planner._evaluate = self.evaluate

    def evaluate(self, s, ds, dds, d, lat, t, obs, v_des):
        pl, c = self.planner, self.planner.cfg
        for dd in (d, d + self.rng.normal(0.0, 0.3, d.shape) * np.linspace(0.0, 1.0, d.shape[1])):
            self.compare(pl, c, s, dd, lat)
        self.calls += 1
        return self._evaluate(s, ds, dds, d, lat, t, obs, v_des)

    def compare(self, pl, c, s, d, lat):
        lon = pl._lon
        cand_l = np.arange(lon.size)
        rows, drows = lon[cand_l], lat[cand_l]
        frame = pl._path_frame(s)
        px, py, speed, heading, ok = cartesian_feasible(frame, rows, d, drows, c, pl._params.wheelbase)
        xy = pl._offset_xy(tuple(f[rows] for f in frame), d[drows])
        want_speed, want_heading, want_ok = numpy_cartesian_feasible(xy, c, pl._params.wheelbase)
        assert np.array_equal(px, xy[..., 0]) and np.array_equal(py, xy[..., 1])
        assert np.array_equal(speed, want_speed) and np.array_equal(heading, want_heading)
        assert np.array_equal(ok, want_ok)
        self.failing += int((~ok).sum())
        ks = np.arange(c.road_check_stride, s.shape[1], c.road_check_stride)
        idx = np.flatnonzero(ok)
        off, wrong = pl._road.bad_steps(idx, px, py, speed, heading, s, rows, d, drows, ks)
        want_off, want_wrong = numpy_bad_steps(pl._road, xy[idx][:, ks], speed[idx], heading[idx],
                                               s[rows][idx], d[drows][idx], ks)
        assert np.array_equal(off, want_off) and np.array_equal(wrong, want_wrong)


@pytest.mark.parametrize("scenario_type", ["near_multiple_vehicles", "starting_left_turn",
                                           "high_lateral_acceleration", "changing_lane"])
def test_compiled_checks_equal_the_numpy_ones(scenario_type):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    checked = Checked(FrenetixPlanner(sc, mi), np.random.default_rng(0))
    rollout(sc, checked.planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert checked.calls == sc.num_steps - 1
    assert checked.failing > 0  # the jittered pass exercises the rejections



def numpy_axis_gaps(x, lo, hi, ahead, behind, sigma):
    gap = np.maximum(np.maximum(lo - (x + ahead)[..., None], (x - behind)[..., None] - hi), 0.0)
    return gap <= 0.0, None if sigma is None else np.exp(-np.minimum((gap / sigma) ** 2, 50.0))


@pytest.mark.parametrize("lead", [(), (7,), (5, 3)])
def test_axis_gaps_equal_the_numpy_ones(lead):
    rng = np.random.default_rng(len(lead))
    k, m = 31, 9
    x = rng.uniform(-20.0, 60.0, (*lead, k))
    lo = rng.uniform(-25.0, 65.0, (k, m))
    hi = lo + rng.uniform(0.0, 6.0, (k, m))
    lo[:, 0], hi[:, 0] = np.inf, np.inf  # boxes outside the projector's band
    lo[3, 1], hi[3, 1] = x.reshape(-1, k)[0, 3] + 4.049, x.reshape(-1, k)[0, 3] + 6.0  # touching
    sigma = (1.0 + 0.5 * 0.1 * np.arange(k))[:, None]
    over, risk = axis_gaps(x, lo, hi, 4.049, 1.127, sigma)
    want_over, want_risk = numpy_axis_gaps(x, lo, hi, 4.049, 1.127, sigma)
    assert np.array_equal(over, want_over) and np.array_equal(risk, want_risk)
    assert over.any() and not over.all()
    over, risk = axis_gaps(x, lo, hi, 1.0, 1.0, None)
    assert risk is None and np.array_equal(over, numpy_axis_gaps(x, lo, hi, 1.0, 1.0, None)[0])


def numpy_project_boxes(planner: FrenetixPlanner, x, y, vx, vy, heading, length, width, t):
    """The replaced corner projection of ``predicted_boxes``, verbatim (box_corners, _project)."""
    px = x[None] + vx[None] * t[:, None]  # (K, M)
    py = y[None] + vy[None] * t[:, None]
    corners = box_corners(px, py, heading[None], length[None], width[None])
    cs, cd = planner._project(corners.reshape(-1, 2))
    return cs.reshape(corners.shape[:3]), cd.reshape(corners.shape[:3])


class CheckedBoxes:
    """Wraps ``FrenetixPlanner._project_boxes``: the kernel against the numpy projection."""

    def __init__(self, planner: FrenetixPlanner):
        self.planner, self.calls, self.boxes = planner, 0, 0
        self._project_boxes = planner._project_boxes
        planner._project_boxes = self.project_boxes

    def project_boxes(self, *args):
        s, d = self._project_boxes(*args)
        want_s, want_d = numpy_project_boxes(self.planner, *args)
        assert np.array_equal(s, want_s) and np.array_equal(d, want_d)
        self.calls += 1
        self.boxes += args[0].size
        return s, d


@pytest.mark.parametrize("scenario_type", ["near_multiple_vehicles", "starting_left_turn",
                                           "pedestrian_behind_parked_vehicle", "jaywalker",
                                           "unprotected_left_turn_oncoming_stream",
                                           "stopping_with_lead"])
def test_compiled_corner_projection_equals_the_numpy_one(scenario_type):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    checked = CheckedBoxes(FrenetixPlanner(sc, mi))
    rollout(sc, checked.planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert checked.calls > 0 and checked.boxes > 0


def test_compiled_corner_projection_beyond_the_band_and_the_ends():
    """Boxes far off the path (the exact fallback), behind its start and past its end (the
    ends' extension), moving and standing."""
    sc = generate_scenario("changing_lane", seed=0, index=0)
    mi = MapIndex(sc.map)
    planner = FrenetixPlanner(sc, mi)
    path = planner._path
    rng = np.random.default_rng(3)
    ends = np.array([path.xy[0] - 3.0 * (path.xy[1] - path.xy[0]),
                     path.xy[-1] + 3.0 * (path.xy[-1] - path.xy[-2])])
    x = np.concatenate([rng.uniform(path.xy[:, 0].min() - 60, path.xy[:, 0].max() + 60, 40),
                        ends[:, 0], path.xy[[0, -1], 0]])
    y = np.concatenate([rng.uniform(path.xy[:, 1].min() - 60, path.xy[:, 1].max() + 60, 40),
                        ends[:, 1], path.xy[[0, -1], 1]])
    m = x.size
    vx, vy = rng.normal(0.0, 5.0, m) * (rng.random(m) > 0.3), rng.normal(0.0, 5.0, m)
    heading = rng.uniform(-math.pi, math.pi, m)
    length, width = rng.uniform(0.5, 12.0, m), rng.uniform(0.5, 3.0, m)
    t = planner._t
    s, d = planner._project_boxes(x, y, vx, vy, heading, length, width, t)
    want_s, want_d = numpy_project_boxes(planner, x, y, vx, vy, heading, length, width, t)
    assert np.array_equal(s, want_s) and np.array_equal(d, want_d)
    far = ~np.isfinite(planner._projector.project(np.column_stack([x, y]))[0])
    assert far.any() and not far.all()
    assert (s < 0).any() and (s > path.length).any()


def numpy_profiles(layout: SampleLayout, s0, v0, a0, d0, theta, v_des, t, low_velocity):
    """``SampleLayout.profiles`` as it was: the low-velocity quintic over all N samples."""
    nv, nt = layout.num_v, layout.horizons.size
    v_end = np.repeat(np.linspace(0.0, max(v_des, 0.0), nv), nt)
    s, ds, dds = quartic_velocity_keeping(s0, v0, a0, v_end, np.tile(layout.horizons, nv), t)
    if low_velocity:
        sigma = (s - s0)[layout.lon]
        d = reference_quintic(d0, math.tan(theta), 0.0, layout.d_end, sigma[:, -1].copy(), sigma)
        d = np.where(sigma[:, -1:] > 1e-3, d, d0)
        lat = np.arange(layout.lon.size)
    else:
        d = reference_quintic(d0, v0 * math.sin(theta), a0 * math.sin(theta),
                              np.repeat(layout.d_samples, nt),
                              np.tile(layout.horizons, layout.d_samples.size), t)
        lat = layout.lat
    return s, ds, dds, d, lat


@pytest.mark.parametrize("low_velocity", [True, False])
def test_sample_profiles_equal_the_numpy_ones(low_velocity):
    """Random Frenet start states, standing and creeping ones among them (zero distance
    travelled on some profiles: the held offset)."""
    c = FrenetixConfig()
    layout = SampleLayout(np.linspace(c.d_min, c.d_max, c.num_d), c.num_v,
                          np.linspace(c.t_min, c.horizon, c.num_t))
    t = c.dt * np.arange(c.num_steps + 1)
    rng = np.random.default_rng(4)
    for i in range(60):
        v0 = 0.0 if i % 5 == 0 else float(rng.uniform(0.0, 2.0 if low_velocity else 20.0))
        state = (float(rng.uniform(0.0, 300.0)), v0, float(rng.uniform(-4.0, 2.0)),
                 float(rng.uniform(-3.0, 3.0)), float(rng.uniform(-0.5, 0.5)),
                 0.0 if i % 7 == 0 else float(rng.uniform(0.0, 20.0)))
        got = layout.profiles(*state, t, low_velocity)
        want = numpy_profiles(layout, *state, t, low_velocity)
        for g, w in zip(got, want):
            assert g.shape == w.shape and np.array_equal(g, w)
