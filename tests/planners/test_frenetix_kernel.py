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

from dualad_cli.planners.frenetix import FrenetixPlanner
from dualad_cli.planners.parts.frenetix_cost import axis_gaps
from dualad_cli.planners.parts.frenetix_feasibility import RoadCheck, cartesian_feasible
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode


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
