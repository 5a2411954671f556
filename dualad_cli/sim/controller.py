"""Ego controllers: nuPlan's two-stage controller (LQR tracker + kinematic bicycle) and perfect tracking.

A controller moves the ego from the current iteration to the next one along the planner's
trajectory: ``step(ego_i, trajectory, t_next) -> ego_{i+1}``. It is stateless between calls (all
state, including the steering angle and the lagged acceleration, lives in ``EgoState``), so one
controller object may serve any number of rollouts.

The two-stage controller follows nuPlan exactly (spec C.2-C.4):

* the LQR tracker (``lqr.py``, ``tracker_utils.py``) turns the trajectory's *poses* into an
  acceleration command and a steering-rate command;
* the kinematic bicycle (``kinematic_bicycle.py``) applies first-order actuator lags and integrates
  with forward Euler from the current pose, speed and steering angle.

Speed matters: this runs 150 times per rollout. Both least-squares fits are solved for the
profiles themselves (velocity, curvature), a change of variables under which their normal
equations become banded: O(M) LAPACK calls instead of dense (M, M) solves, and no multithreaded
BLAS on tiny matrices. The 3x3 lateral problem is solved in plain floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.linalg.lapack import dgtsv as _gtsv
from scipy.linalg.lapack import dpbsv as _pbsv

from dualad_cli.errors import DualadError
from dualad_cli.scenario.model import VehicleParams
from dualad_cli.sim.state import EgoState, Trajectory

_TWO_PI = 2.0 * math.pi


def _principal(a: float) -> float:
    """nuPlan's principal_value: an angle mapped into [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Constants of the two-stage controller, each with its nuPlan source.

    LQR values: ``nuplan/planning/script/config/simulation/ego_controller/tracker/lqr_tracker.yaml``
    and ``.../controller/tracker/tracker_utils.py``; bicycle values:
    ``.../controller/motion_model/kinematic_bicycle.py``.
    """

    #: Resampling interval of the reference and of the LQR model (nuPlan: 0.1 s).
    discretization_time: float = 0.1
    #: Look-ahead steps of the LQR (nuPlan: 10, i.e. 1.0 s).
    tracking_horizon: int = 10
    #: Longitudinal LQR weights (nuPlan: q_longitudinal [10], r_longitudinal [1]).
    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    #: Lateral LQR weights on [lateral error, heading error, steering] (nuPlan: [1, 10, 0], [1]).
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    #: Regulariser of the velocity fit on acceleration differences (nuPlan: 1e-4).
    jerk_penalty: float = 1e-4
    #: Regulariser of the curvature fit on curvature rates (nuPlan: 1e-2).
    curvature_rate_penalty: float = 1e-2
    #: Regulariser on the initial curvature (nuPlan tracker_utils: 1e-10).
    initial_curvature_penalty: float = 1e-10
    #: Stopping mode: a = -gain (v0 - v_ref) below the stopping speed (nuPlan: 0.5, 0.2 m/s).
    stopping_proportional_gain: float = 0.5
    stopping_velocity: float = 0.2
    #: First-order lag of the acceleration command (nuPlan: 0.2 s).
    accel_time_constant: float = 0.2
    #: First-order lag of the steering angle (nuPlan: 0.05 s).
    steering_angle_time_constant: float = 0.05
    #: Tire steering angle limit (nuPlan: pi/3 rad).
    max_steering_angle: float = math.pi / 3.0


class Controller(Protocol):
    """Moves the ego from ``ego.t`` to ``t_next`` along a planned trajectory."""

    name: str

    def step(self, ego: EgoState, trajectory: Trajectory, t_next: float) -> EgoState: ...


# ------------------------------------------------------------------------------- LQR helpers
def _velocity_fit(proj: np.ndarray, dt: float, jerk_penalty: float) -> np.ndarray:
    """nuPlan's velocity fit, solved for the velocity profile v (M,) directly.

    nuPlan minimises sum_k |dp_k - u_k dt v_k|^2 + jerk_penalty sum_j (a_{j+1} - a_j)^2 over the
    initial speed and the accelerations, where v_k = v0 + dt sum_{j<k} a_j and u_k is the unit
    heading vector. As |u_k| = 1 the data term is sum_k (dt v_k - u_k . dp_k)^2 + const, and with
    a_j = (v_{j+1} - v_j) / dt (a bijection) the regulariser is jerk_penalty / dt^2 times the
    squared second differences of v. The normal equations in v are pentadiagonal and positive
    definite, so one banded Cholesky solve gives nuPlan's (pseudo-inverse) minimiser exactly.
    ``proj`` (M,) holds u_k . dp_k.
    """
    m = proj.shape[0]
    lam = jerk_penalty / (dt * dt)
    diag = np.full(m, dt * dt)
    off1 = np.zeros(m)
    off2 = np.zeros(m)
    if m >= 3:
        diag[: m - 2] += lam
        diag[1 : m - 1] += 4.0 * lam
        diag[2:] += lam
        off1[1 : m - 1] -= 2.0 * lam
        off1[2:] -= 2.0 * lam
        off2[2:] += lam
    bands = np.stack([off2, off1, diag])  # LAPACK upper band storage, kd = 2
    return _pbsv(bands, dt * proj)[1]


def _curvature_fit(dpsi: np.ndarray, velocity: np.ndarray, dt: float, rate_penalty: float,
                   initial_penalty: float) -> np.ndarray:
    """nuPlan's curvature fit, solved for the curvature profile c (M,) directly.

    nuPlan minimises sum_k (dpsi_k - dt v_k c_k)^2 + rate_penalty sum_j kdot_j^2
    + initial_penalty kappa0^2 over kappa0 and the curvature rates kdot, where
    c_k = kappa0 + dt sum_{j<k} kdot_j. Substituting kdot_j = (c_{j+1} - c_j) / dt is a bijection,
    so the minimiser is the same, and in c the normal equations are tridiagonal: one O(M) LAPACK
    call instead of a dense (M, M) solve (which also stays off multithreaded BLAS).
    """
    m = dpsi.shape[0]
    w = velocity * dt
    mu = rate_penalty / (dt * dt)
    diag = w * w + 2.0 * mu
    diag[0] += initial_penalty - mu
    diag[-1] -= mu
    if m == 1:
        diag[0] = w[0] * w[0] + initial_penalty
    off = np.full(max(m - 1, 0), -mu)
    return _gtsv(off, diag, off.copy(), w * dpsi)[3]


def resample_reference(trajectory: Trajectory, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Rear-axle poses of the trajectory every ``dt`` from its start to its end time.

    Times are built in integer microseconds, as nuPlan's TimePoint arithmetic, so that the last
    sample is added exactly when it fits. Returns times (R,) s and poses (R, 3); heading unwrapped.
    """
    t = np.asarray(trajectory.t, dtype=float)
    start_us, end_us = int(round(t[0] * 1e6)), int(round(t[-1] * 1e6))
    step_us = int(round(dt * 1e6))
    times_us = np.arange(start_us, end_us, step_us)
    if times_us.size == 0 or times_us[-1] + step_us <= end_us:
        times_us = np.append(times_us, times_us[-1] + step_us if times_us.size else start_us)
    times = times_us * 1e-6
    heading = np.unwrap(np.asarray(trajectory.heading, dtype=float))
    poses = np.empty((times.size, 3))
    poses[:, 0] = np.interp(times, t, trajectory.x)
    poses[:, 1] = np.interp(times, t, trajectory.y)
    poses[:, 2] = np.interp(times, t, heading)
    return times, poses


def velocity_curvature_profiles(poses: np.ndarray, cfg: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
    """nuPlan's regularised least-squares fits on resampled poses (R, 3).

    Returns the velocity profile (M,) m/s and the curvature profile (M,) 1/m, M = R - 1.
    """
    dt = cfg.discretization_time
    dxy = np.diff(poses[:, :2], axis=0)
    m = dxy.shape[0]
    hd = poses[:-1, 2]
    proj = np.cos(hd) * dxy[:, 0] + np.sin(hd) * dxy[:, 1]
    velocity = _velocity_fit(proj, dt, cfg.jerk_penalty)

    dpsi = (np.diff(poses[:, 2]) + math.pi) % _TWO_PI - math.pi
    curvature = _curvature_fit(dpsi, velocity, dt, cfg.curvature_rate_penalty,
                               cfg.initial_curvature_penalty)
    return velocity, curvature


def propagate_bicycle(ego: EgoState, accel_cmd: float, steering_rate_cmd: float, dt: float,
                      t_next: float, wheelbase: float, cfg: ControllerConfig) -> EgoState:
    """nuPlan's kinematic bicycle model (rear-axle reference), one forward-Euler step of ``dt`` s.

    Commands pass first-order lags (acceleration 0.2 s, steering angle 0.05 s); the pose is then
    integrated from the *current* speed and steering angle; v may become negative (no clamp, as
    nuPlan). The new rear acceleration is (a', 0), the yaw acceleration d(omega)/dt.
    """
    a0, delta0 = ego.ax, ego.steering
    accel = a0 + dt / (dt + cfg.accel_time_constant) * (accel_cmd - a0)
    delta_ideal = delta0 + dt * steering_rate_cmd
    delta_lagged = delta0 + dt / (dt + cfg.steering_angle_time_constant) * (delta_ideal - delta0)
    steering_rate = (delta_lagged - delta0) / dt

    v = ego.vx
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    x = ego.x + v * c * dt
    y = ego.y + v * s * dt
    heading = _principal(ego.heading + v * math.tan(delta0) / wheelbase * dt)
    v_next = v + accel * dt
    lim = cfg.max_steering_angle
    delta = min(max(delta0 + steering_rate * dt, -lim), lim)
    yaw_rate = v_next * math.tan(delta) / wheelbase
    return EgoState(
        t=t_next, x=x, y=y, heading=heading, vx=v_next, vy=0.0, ax=accel, ay=0.0,
        steering=delta, steering_rate=steering_rate, yaw_rate=yaw_rate,
        yaw_accel=(yaw_rate - ego.yaw_rate) / dt,
    )


# ------------------------------------------------------------------------------- controllers
class LQRController:
    """nuPlan's two-stage controller: LQR tracker (C.4) followed by the kinematic bicycle (C.3)."""

    name = "lqr"

    def __init__(self, params: VehicleParams | None = None, cfg: ControllerConfig | None = None):
        self.params = params or VehicleParams()
        self.cfg = cfg or ControllerConfig()

    def commands(self, ego: EgoState, trajectory: Trajectory) -> tuple[float, float]:
        """The tracker's (acceleration m/s^2, steering rate rad/s) for the current state."""
        cfg = self.cfg
        dt = cfg.discretization_time
        n = cfg.tracking_horizon
        wheelbase = self.params.wheelbase
        t0 = ego.t

        # Initial errors against the trajectory interpolated at the current time.
        rx, ry, rh, _ = trajectory.at(t0)
        ex, ey = ego.x - rx, ego.y - ry
        lateral_error = -ex * math.sin(rh) + ey * math.cos(rh)
        heading_error = _principal(ego.heading - rh)
        v0 = ego.vx

        times, poses = resample_reference(trajectory, dt)
        if times.size < 3:
            raise DualadError(
                f"trajectory from t={trajectory.t[0]:.2f} s to {trajectory.t[-1]:.2f} s is too short "
                f"for the LQR tracker: it needs at least {2 * dt:.1f} s"
            )
        velocity, curvature = velocity_curvature_profiles(poses, cfg)
        profile_times = times[:-1]
        v_ref = float(np.interp(t0 + n * dt, profile_times, velocity))

        if v_ref <= cfg.stopping_velocity and v0 <= cfg.stopping_velocity:
            return -cfg.stopping_proportional_gain * (v0 - v_ref), 0.0

        # One-step longitudinal LQR with A = 1, B = n dt: a = -(BQB + R)^-1 B Q (v0 - v_ref).
        big_b = n * dt
        q_lon, r_lon = cfg.q_longitudinal, cfg.r_longitudinal
        accel = -(big_b * q_lon * (v0 - v_ref)) / (big_b * q_lon * big_b + r_lon)

        kappa = np.interp(t0 + dt * np.arange(n), profile_times, curvature)
        # Compose the n-step lateral system in floats. Each step's matrix is unit upper
        # triangular [[1, v dt, 0], [0, 1, v dt / L], [0, 0, 1]], which the products keep.
        a01 = a02 = a12 = 0.0
        b0 = b1 = b2 = 0.0
        g0 = g1 = 0.0
        for k in range(n):
            vk = v0 + k * dt * accel
            p, q = vk * dt, vk * dt / wheelbase
            a02 += p * a12
            a01 += p
            a12 += q
            b0, b1, b2 = b0 + p * b1, b1 + q * b2, b2 + dt
            g0, g1 = g0 + p * g1, g1 - vk * float(kappa[k]) * dt
        x0, x1, x2 = lateral_error, heading_error, ego.steering
        e0 = x0 + a01 * x1 + a02 * x2 + g0
        e1 = _principal(x1 + a12 * x2 + g1)
        e2 = _principal(x2)
        q0, q1, q2 = cfg.q_lateral
        steering_rate = -(b0 * q0 * e0 + b1 * q1 * e1 + b2 * q2 * e2) / (
            b0 * q0 * b0 + b1 * q1 * b1 + b2 * q2 * b2 + cfg.r_lateral)
        return accel, steering_rate

    def step(self, ego: EgoState, trajectory: Trajectory, t_next: float) -> EgoState:
        accel, steering_rate = self.commands(ego, trajectory)
        return propagate_bicycle(ego, accel, steering_rate, t_next - ego.t, t_next,
                                 self.params.wheelbase, self.cfg)


class PerfectTrackingController:
    """Places the ego exactly on the plan at ``t_next`` (nuPlan's PerfectTrackingController).

    Pose and speed are the trajectory's, interpolated; acceleration and yaw rate are finite
    differences of the trajectory between the current time and ``t_next``; the steering angle is
    the bicycle angle of that yaw rate. Lateral velocity and acceleration are 0, as the bicycle
    model's. Log replay with this controller reproduces the logged poses and speeds exactly.
    """

    name = "perfect"

    def __init__(self, params: VehicleParams | None = None, cfg: ControllerConfig | None = None):
        self.params = params or VehicleParams()
        self.cfg = cfg or ControllerConfig()

    def step(self, ego: EgoState, trajectory: Trajectory, t_next: float) -> EgoState:
        dt = t_next - ego.t
        x, y, heading, v = trajectory.at(t_next)
        _, _, heading0, v_prev = trajectory.at(ego.t)
        yaw_rate = (heading - heading0) / dt
        wheelbase = self.params.wheelbase
        lim = self.cfg.max_steering_angle
        steering = math.atan(wheelbase * yaw_rate / v) if abs(v) > 1e-3 else 0.0
        steering = min(max(steering, -lim), lim)
        return EgoState(
            t=t_next, x=x, y=y, heading=_principal(heading), vx=v, vy=0.0,
            ax=(v - v_prev) / dt, ay=0.0, steering=steering,
            steering_rate=(steering - ego.steering) / dt, yaw_rate=yaw_rate,
            yaw_accel=(yaw_rate - ego.yaw_rate) / dt,
        )


CONTROLLERS = {"lqr": LQRController, "perfect": PerfectTrackingController}


def build_controller(name: str, params: VehicleParams | None = None,
                     cfg: ControllerConfig | None = None) -> Controller:
    """A controller by plain name: ``lqr`` (nuPlan's two-stage controller) or ``perfect``."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise DualadError(
            f"unknown controller {name!r}; choose one of: {', '.join(CONTROLLERS)}"
        ) from None
    return cls(params, cfg)
