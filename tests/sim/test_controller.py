"""The two-stage controller (nuPlan spec C.2-C.4) and perfect tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.errors import DualadError
from dualad_cli.scenario.model import VehicleParams
from dualad_cli.sim import controller
from dualad_cli.sim.controller import (
    ControllerConfig,
    LQRController,
    PerfectTrackingController,
    build_controller,
    propagate_bicycle,
    resample_reference,
    velocity_curvature_profiles,
)
from dualad_cli.sim.state import EgoState, Trajectory

CFG = ControllerConfig()
WHEELBASE = VehicleParams().wheelbase


def straight_trajectory(t0: float, speed: float, y: float = 0.0, x0: float = 0.0,
                        horizon: float = 8.0, step: float = 0.5) -> Trajectory:
    t = t0 + np.arange(0.0, horizon + 1e-9, step)
    x = x0 + speed * (t - t0)
    return Trajectory(t, x, np.full(t.size, y), np.zeros(t.size), np.full(t.size, speed))


def arc_trajectory(t0: float, phi0: float, radius: float, speed: float) -> Trajectory:
    """Counter-clockwise circle around the origin from angle phi0, 8 s at 0.1 s."""
    t = t0 + np.arange(81) * 0.1
    phi = phi0 + speed * (t - t0) / radius
    return Trajectory(t, radius * np.cos(phi), radius * np.sin(phi), phi + math.pi / 2,
                      np.full(t.size, speed))


def test_constants_are_nuplans():
    assert CFG.discretization_time == 0.1 and CFG.tracking_horizon == 10
    assert (CFG.q_longitudinal, CFG.r_longitudinal) == (10.0, 1.0)
    assert (CFG.q_lateral, CFG.r_lateral) == ((1.0, 10.0, 0.0), 1.0)
    assert (CFG.jerk_penalty, CFG.curvature_rate_penalty, CFG.initial_curvature_penalty) == (1e-4, 1e-2, 1e-10)
    assert (CFG.stopping_proportional_gain, CFG.stopping_velocity) == (0.5, 0.2)
    assert (CFG.accel_time_constant, CFG.steering_angle_time_constant) == (0.2, 0.05)
    assert CFG.max_steering_angle == pytest.approx(math.pi / 3)
    assert WHEELBASE == 3.089


def test_bicycle_step_applies_lags_then_euler_from_the_current_state():
    ego = EgoState(t=0.0, x=0.0, y=0.0, heading=0.0, vx=10.0, ax=0.5, steering=0.1, yaw_rate=0.3)
    nxt = propagate_bicycle(ego, accel_cmd=1.5, steering_rate_cmd=0.2, dt=0.1, t_next=0.1,
                            wheelbase=WHEELBASE, cfg=CFG)
    accel = 0.5 + 0.1 / (0.1 + 0.2) * (1.5 - 0.5)
    delta_lagged = 0.1 + 0.1 / (0.1 + 0.05) * (0.1 + 0.1 * 0.2 - 0.1)
    steering_rate = (delta_lagged - 0.1) / 0.1
    v = 10.0 + accel * 0.1
    delta = 0.1 + steering_rate * 0.1
    omega = v * math.tan(delta) / WHEELBASE
    assert nxt.x == pytest.approx(1.0) and nxt.y == pytest.approx(0.0)
    assert nxt.heading == pytest.approx(10.0 * math.tan(0.1) / WHEELBASE * 0.1)  # current delta
    assert nxt.vx == pytest.approx(v) and nxt.vy == 0.0
    assert (nxt.ax, nxt.ay) == (pytest.approx(accel), 0.0)
    assert nxt.steering == pytest.approx(delta)
    assert nxt.steering_rate == pytest.approx(steering_rate)
    assert nxt.yaw_rate == pytest.approx(omega)
    assert nxt.yaw_accel == pytest.approx((omega - 0.3) / 0.1)
    assert nxt.t == 0.1


def test_bicycle_clips_steering_at_pi_over_3_and_may_reverse():
    ego = EgoState(t=0.0, x=0.0, y=0.0, heading=0.0, vx=0.1, ax=-2.0, steering=1.04)
    nxt = propagate_bicycle(ego, accel_cmd=-5.0, steering_rate_cmd=5.0, dt=0.1, t_next=0.1,
                            wheelbase=WHEELBASE, cfg=CFG)
    assert nxt.steering == pytest.approx(math.pi / 3)
    assert nxt.vx < 0.0  # no clamp on v, as nuPlan


def test_reference_is_resampled_every_0_1_s_with_the_last_sample_when_it_fits():
    traj = straight_trajectory(3.0, 10.0, horizon=8.0)
    times, poses = resample_reference(traj, 0.1)
    assert times.size == 81 and times[0] == pytest.approx(3.0) and times[-1] == pytest.approx(11.0)
    np.testing.assert_allclose(poses[:, 0], 10.0 * (times - 3.0), atol=1e-9)
    times, _ = resample_reference(straight_trajectory(0.0, 10.0, horizon=7.95, step=0.05), 0.1)
    assert times[-1] == pytest.approx(7.9)


def _nuplan_dense_fits(poses: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The spec's formulation (C.4.2-3), built densely and solved with a pseudo-inverse."""
    dxy = np.diff(poses[:, :2], axis=0)
    m = len(dxy)
    h = poses[:-1, 2]
    a = np.zeros((2 * m, m))
    for k in range(m):
        u = np.array([math.cos(h[k]), math.sin(h[k])])
        a[2 * k:2 * k + 2, 0] = u * dt
        a[2 * k:2 * k + 2, 1:k + 1] = u[:, None] * dt * dt
    diff = np.zeros((m - 2, m - 1))
    diff[np.arange(m - 2), np.arange(m - 2)] = -1.0
    diff[np.arange(m - 2), np.arange(1, m - 1)] = 1.0
    reg = np.zeros((m, m))
    reg[1:, 1:] = diff.T @ diff
    z = np.linalg.pinv(a.T @ a + 1e-4 * reg) @ a.T @ dxy.reshape(-1)
    v = np.cumsum(np.concatenate([[z[0]], z[1:] * dt]))
    dpsi = (np.diff(poses[:, 2]) + math.pi) % (2 * math.pi) - math.pi
    b = np.tril(np.ones((m, m)))
    b[:, 0] = v * dt
    for k in range(1, m):
        b[k, 1:] *= v[k] * dt * dt
    q = 1e-2 * np.eye(m)
    q[0, 0] = 1e-10
    w = np.linalg.pinv(b.T @ b + q) @ b.T @ dpsi
    return v, np.cumsum(np.concatenate([[w[0]], w[1:] * dt]))


def test_velocity_and_curvature_fits_match_the_dense_least_squares_of_the_spec():
    t = np.arange(41) * 0.1
    s = 5.0 * t + 0.4 * t ** 2  # accelerating
    kappa = 0.02 * np.sin(0.5 * t)  # varying curvature
    heading = np.concatenate([[0.3], 0.3 + np.cumsum(kappa[:-1] * np.diff(s))])
    xy = np.cumsum(np.stack([np.cos(heading), np.sin(heading)], -1) * np.gradient(s)[:, None], 0)
    poses = np.column_stack([xy, heading])
    v, k = velocity_curvature_profiles(poses, CFG)
    v_ref, k_ref = _nuplan_dense_fits(poses, 0.1)
    np.testing.assert_allclose(v, v_ref, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(k, k_ref, rtol=1e-5, atol=1e-7)


def test_longitudinal_lqr_is_ten_elevenths_of_the_speed_error():
    ctrl = LQRController()
    ego = EgoState(t=2.0, x=0.0, y=0.0, heading=0.0, vx=10.0)
    accel, steering_rate = ctrl.commands(ego, straight_trajectory(2.0, 12.0))
    assert accel == pytest.approx(10.0 / 11.0 * (12.0 - 10.0), rel=1e-6)
    assert steering_rate == pytest.approx(0.0, abs=1e-9)


def test_stopping_mode_below_0_2_m_s_is_proportional_and_does_not_steer():
    ctrl = LQRController()
    ego = EgoState(t=0.0, x=0.0, y=0.3, heading=0.1, vx=0.15, steering=0.05)
    accel, steering_rate = ctrl.commands(ego, straight_trajectory(0.0, 0.0))
    assert accel == pytest.approx(-0.5 * 0.15)
    assert steering_rate == 0.0


def test_lqr_converges_onto_a_straight_reference_from_half_a_metre_off():
    ctrl = build_controller("lqr")
    ego = EgoState(t=0.0, x=0.0, y=0.5, heading=0.0, vx=10.0)
    errors = []
    for i in range(100):
        traj = straight_trajectory(ego.t, 10.0, x0=ego.x)
        ego = ctrl.step(ego, traj, round(ego.t + 0.1, 9))
        errors.append(ego.y)
    errors = np.array(errors)
    assert abs(errors[20]) < 0.25  # halved within 2 s
    assert np.abs(errors[50:]).max() < 0.07  # settled after 5 s
    assert -errors.min() < 0.15  # the overshoot to the other side stays small
    assert abs(ego.vx - 10.0) < 0.05


def _track_arc(steering0: float, steps: int) -> tuple[np.ndarray, EgoState]:
    radius, speed = 50.0, 10.0
    ctrl = build_controller("lqr")
    ego = EgoState(t=0.0, x=radius, y=0.0, heading=math.pi / 2, vx=speed, steering=steering0)
    errors = []
    for _ in range(steps):
        phi = math.atan2(ego.y, ego.x)
        ego = ctrl.step(ego, arc_trajectory(ego.t, phi, radius, speed), round(ego.t + 0.1, 9))
        errors.append(abs(math.hypot(ego.x, ego.y) - radius))
    return np.array(errors), ego


def test_lqr_follows_a_50_m_radius_arc_within_0_2_m():
    # Started on the arc with its steering angle. The rear axle settles ~0.13 m outside the
    # arc: Euler integration moves along the heading at the step start, which must lead the
    # tangent by half a step's rotation, and the LQR reads that lead as a heading error.
    errors, ego = _track_arc(math.atan(WHEELBASE / 50.0), 120)
    assert errors.max() < 0.2
    assert abs(ego.vx - 10.0) < 0.1
    assert ego.yaw_rate == pytest.approx(10.0 / 50.0, rel=0.02)


def test_lqr_entering_an_arc_with_straight_wheels_settles_within_0_2_m():
    errors, _ = _track_arc(0.0, 150)
    assert errors.max() < 1.0
    assert errors[80:].max() < 0.2


def test_lqr_stops_on_a_standing_reference():
    ctrl = build_controller("lqr")
    ego = EgoState(t=0.0, x=0.0, y=0.0, heading=0.0, vx=3.0)
    for _ in range(100):
        stop_x = 6.0
        t = ego.t + np.arange(17) * 0.5
        remaining = max(stop_x - ego.x, 0.0)
        x = ego.x + np.minimum(remaining, np.arange(17) * 0.5 * 1.5)
        traj = Trajectory(t, x, np.zeros(17), np.zeros(17), np.zeros(17))
        ego = ctrl.step(ego, traj, round(ego.t + 0.1, 9))
    assert abs(ego.vx) < 0.2
    assert 4.0 < ego.x < 7.5


def test_too_short_trajectory_is_a_domain_error():
    traj = Trajectory(np.array([0.0, 0.1]), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(DualadError, match="too short"):
        LQRController().commands(EgoState(t=0.0, x=0.0, y=0.0, heading=0.0), traj)


def test_perfect_tracking_lands_on_the_plan():
    ego = EgoState(t=1.0, x=0.0, y=0.0, heading=0.0, vx=5.0)
    t = 1.0 + np.arange(17) * 0.5
    traj = Trajectory(t, 5.0 * (t - 1.0) + 0.5 * (t - 1.0) ** 2, np.zeros(17), 0.1 * (t - 1.0),
                      5.0 + (t - 1.0))
    nxt = PerfectTrackingController().step(ego, traj, 1.5)
    assert (nxt.t, nxt.x, nxt.heading, nxt.vx) == (1.5, pytest.approx(2.625), pytest.approx(0.05), pytest.approx(5.5))
    assert nxt.ax == pytest.approx(1.0) and nxt.yaw_rate == pytest.approx(0.1)


def test_unknown_controller_names_the_choices():
    with pytest.raises(DualadError, match="lqr, perfect"):
        build_controller("mpc")


# ------------------------------------------------------------------ the tracker on fixed references
def _pinned_references() -> dict[str, tuple[EgoState, Trajectory]]:
    """Five fixed (ego, trajectory) pairs covering the tracker's branches.

    IDM-like plans (17 states over 8 s), a log-replay-like plan (151 states at 0.1 s), a heading
    that crosses +-pi, a start time off the microsecond grid, a plan that starts before the ego's
    time and ends inside the look-ahead, and a creeping speed just above the stopping threshold.
    """
    refs = {}
    t = 2.3 + np.arange(17) * 0.5
    s = 8.0 * (t - 2.3) + 0.3 * (t - 2.3) ** 2
    h = 0.4 + 0.01 * s
    refs["idm_curve"] = (
        EgoState(t=2.3, x=0.2, y=-0.3, heading=0.42, vx=7.5, ax=0.2, steering=0.01, yaw_rate=0.05),
        Trajectory(t, 10.0 + 100 * (np.sin(h) - np.sin(0.4)), -5.0 - 100 * (np.cos(h) - np.cos(0.4)), h,
                   8.0 + 0.6 * (t - 2.3)))
    t = 10.0000003 + np.arange(17) * 0.5
    s = 12.0 * (t - t[0]) - 0.5 * (t - t[0]) ** 2
    hu = math.pi - 0.2 + 0.015 * s
    hw = (hu + math.pi) % (2 * math.pi) - math.pi
    refs["wrap_decel"] = (
        EgoState(t=10.0000003, x=-0.1, y=0.15, heading=-math.pi + 0.05 - 0.2 + 1e-3, vx=12.3, steering=-0.02),
        Trajectory(t, 66.7 * np.sin(hu) - 66.7 * np.sin(hu[0]), -66.7 * np.cos(hu) + 66.7 * np.cos(hu[0]), hw,
                   12.0 - (t - t[0])))
    t = 4.0 + np.arange(151) * 0.1
    tau = t - 4.0
    x = 9.0 * tau + 0.2 * tau ** 2
    y = 3.0 * np.sin(0.3 * tau)
    h = np.arctan2(np.gradient(y, t), np.gradient(x, t))
    refs["log_scurve"] = (
        EgoState(t=4.0, x=0.05, y=0.1, heading=0.8, vx=9.4, ax=-0.3, steering=0.03),
        Trajectory(t, x, y, h, np.hypot(np.gradient(x, t), np.gradient(y, t))))
    t = 0.95 + np.arange(25) * 0.1
    x = 5.0 * (t - 0.95)
    refs["short_late"] = (
        EgoState(t=1.0, x=0.3, y=0.4, heading=-0.05, vx=4.0, steering=0.0),
        Trajectory(t, x, 0.02 * x ** 1.5, np.arctan(0.03 * x ** 0.5), np.full(25, 5.0)))
    t = 7.0 + np.arange(17) * 0.5
    refs["creep"] = (
        EgoState(t=7.0, x=0.0, y=0.05, heading=0.01, vx=0.3, steering=0.0),
        Trajectory(t, 0.25 * (t - 7.0), np.zeros(17), np.zeros(17), np.full(17, 0.25)))
    return refs


def _commands_and_closed_loop(ego: EgoState, traj: Trajectory, steps: int = 30):
    """The first commands (acceleration m/s^2, steering rate rad/s) and (x, y, heading, vx,
    steering) after ``steps`` closed-loop LQR + bicycle steps along the same trajectory."""
    ctrl = LQRController()
    commands = np.array(ctrl.commands(ego, traj))
    for _ in range(steps):
        ego = ctrl.step(ego, traj, round(ego.t + 0.1, 9))
    return commands, np.array((ego.x, ego.y, ego.heading, ego.vx, ego.steering))


@pytest.mark.parametrize("name", sorted(_pinned_references()))
def test_tracker_reproduces_the_dense_pseudo_inverse_formulation(name, monkeypatch):
    """The expected values come from the spec's dense formulation of the fits
    (``_nuplan_dense_fits``) driving the same targets, errors and LQR laws; the tracker's
    banded fits must give the same commands and the same closed loop."""
    ego, traj = _pinned_references()[name]
    got = _commands_and_closed_loop(ego, traj)
    dense_calls = []

    def dense(xs, ys, hs, count, cfg):
        dense_calls.append(count)
        poses = np.column_stack([xs[:count], ys[:count], hs[:count]])
        return _nuplan_dense_fits(poses, cfg.discretization_time)

    # The tracker's fits (velocity and curvature profiles of the first ``count`` poses). The
    # usual step runs them inside one compiled call (``controller_kernel.lqr_step``); without
    # compiled solves the tracker takes its parts one by one, and ``_profiles`` is the dense one.
    monkeypatch.setattr(controller, "_solve_flags", None)
    monkeypatch.setattr(controller, "_profiles", dense)
    want = _commands_and_closed_loop(ego, traj)
    assert dense_calls  # the reference really ran the dense formulation
    np.testing.assert_allclose(got[0], want[0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-9, atol=1e-9)


def test_tracker_matches_the_dense_fits_on_a_heading_that_crosses_pi():
    # The resampled heading must be continuous across the +-pi seam (nuPlan unwraps it), or the
    # curvature fit would see a 2 pi jump.
    ego, traj = _pinned_references()["wrap_decel"]
    times, poses = resample_reference(traj, CFG.discretization_time)
    assert np.abs(np.diff(poses[:, 2])).max() < 0.1
    assert poses[-1, 2] > math.pi  # unwrapped, not folded back
    v, k = velocity_curvature_profiles(poses, CFG)
    v_ref, k_ref = _nuplan_dense_fits(poses, CFG.discretization_time)
    np.testing.assert_allclose(v, v_ref, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(k, k_ref, rtol=1e-5, atol=1e-7)


def test_fits_of_different_lengths_do_not_disturb_each_other():
    # The data-independent parts of the fits are shared per length M; a fit of one length
    # must give the same profile before and after fits of other lengths.
    _, traj = _pinned_references()["log_scurve"]
    _, poses = resample_reference(traj, CFG.discretization_time)
    first = velocity_curvature_profiles(poses[:41], CFG)
    for r in (81, 151, 3, 41):
        velocity_curvature_profiles(poses[:r], CFG)
    again = velocity_curvature_profiles(poses[:41], CFG)
    dense = _nuplan_dense_fits(poses[:41], CFG.discretization_time)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    np.testing.assert_allclose(first[0], dense[0], rtol=1e-7, atol=1e-7)
