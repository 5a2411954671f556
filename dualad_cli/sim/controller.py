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

Speed matters: this runs 150 times per rollout, so a step is a fixed, small number of numpy and
LAPACK calls with nothing on the Python side that grows with the horizon. Both least-squares
fits are solved for the profiles themselves (velocity, curvature), a change of variables under
which their normal equations become banded; the velocity fit's matrix does not depend on the data
(headings enter as unit vectors), so its banded Cholesky factor is computed once per length M and
reused, which yields the same numbers as factorising afresh. One query array resamples x, y and
heading and also gives the reference pose at the current time; the heading is unwrapped only when
it jumps by more than pi. The fits keep the whole horizon (results are nuPlan's, not a truncated
approximation); the 3x3 lateral problem is solved in plain floats. The step runs as three
compiled calls (``controller_kernel``: resampling, fits, LQR laws), bit for bit the numpy and
LAPACK code kept beside them (``_resample_numpy``, ``_profiles_numpy``, ``commands_numpy``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import numpy as np
from scipy.linalg.lapack import dgtsv as _gtsv
from scipy.linalg.lapack import dpbtrf as _pbtrf
from scipy.linalg.lapack import dpbtrs as _pbtrs

from dualad_cli.errors import DualadError
from dualad_cli.scenario.model import VehicleParams
from dualad_cli.sim import controller_kernel as _ck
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
def _velocity_bands(m: int, dt: float, jerk_penalty: float) -> np.ndarray:
    """Normal matrix (M, M) of the velocity fit in LAPACK upper band storage (3, M), kd = 2.

    nuPlan minimises sum_k |dp_k - u_k dt v_k|^2 + jerk_penalty sum_j (a_{j+1} - a_j)^2 over the
    initial speed and the accelerations, where v_k = v0 + dt sum_{j<k} a_j and u_k is the unit
    heading vector. As |u_k| = 1 the data term is sum_k (dt v_k - u_k . dp_k)^2 + const, and with
    a_j = (v_{j+1} - v_j) / dt (a bijection) the regulariser is jerk_penalty / dt^2 times the
    squared second differences of v. The normal equations in v are pentadiagonal, positive
    definite and, since headings enter only as unit vectors, independent of the data.
    """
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
    return np.stack([off2, off1, diag])


# The lru_caches of this module memoise pure functions of their (hashable) arguments and hand
# out read-only arrays: no state of a job or a run, so process-wide memos are fine.
@lru_cache(maxsize=512)
def _fit_factors(m: int, dt: float, jerk_penalty: float,
                 rate_penalty: float) -> tuple[np.ndarray, np.ndarray]:
    """Data-independent parts of both fits for M pose differences, computed once per (M, dt).

    Returns the banded Cholesky factor (3, M) of the velocity fit's normal matrix (LAPACK dpbsv
    is exactly dpbtrf followed by dpbtrs, so solving with the cached factor gives the same
    numbers as a fresh factorisation) and the constant off-diagonal (M-1,) of the curvature fit.
    Both arrays are read-only: they are shared by every call with the same M.
    """
    factor, info = _pbtrf(_velocity_bands(m, dt, jerk_penalty))
    if info != 0:  # cannot happen for dt > 0: the matrix is dt^2 I plus a PSD regulariser
        raise DualadError(f"velocity fit: normal matrix of size {m} is not positive definite")
    off = np.full(max(m - 1, 0), -rate_penalty / (dt * dt))
    factor.setflags(write=False)
    off.setflags(write=False)
    return factor, off


def _curvature_fit(dpsi: np.ndarray, velocity: np.ndarray, dt: float, rate_penalty: float,
                   initial_penalty: float, off: np.ndarray | None = None) -> np.ndarray:
    """nuPlan's curvature fit, solved for the curvature profile c (M,) 1/m directly.

    nuPlan minimises sum_k (dpsi_k - dt v_k c_k)^2 + rate_penalty sum_j kdot_j^2
    + initial_penalty kappa0^2 over kappa0 and the curvature rates kdot, where
    c_k = kappa0 + dt sum_{j<k} kdot_j. Substituting kdot_j = (c_{j+1} - c_j) / dt is a bijection,
    so the minimiser is the same, and in c the normal equations are tridiagonal: one O(M) LAPACK
    call instead of a dense (M, M) solve. Only the diagonal depends on the data (through v);
    ``off`` is the constant off-diagonal (M-1,), -rate_penalty / dt^2, if the caller has it cached.
    """
    m = dpsi.shape[0]
    w = velocity * dt
    mu = rate_penalty / (dt * dt)
    diag = w * w
    diag += 2.0 * mu
    if m == 1:
        diag[0] = w[0] * w[0] + initial_penalty
    else:
        diag[0] += initial_penalty - mu
        diag[-1] -= mu
    if off is None:
        off = np.full(max(m - 1, 0), -mu)
    # dgtsv copies dl and du (overwrite flags off), so the shared ``off`` is not modified.
    return _gtsv(off, diag, off, w * dpsi)[3]


def _sample_count(start_us: int, end_us: int, step_us: int) -> int:
    """Number of resample times from start to end every step (integer microseconds, nuPlan).

    Samples start + k step that are < end, plus one more if it fits exactly (<= end); a
    trajectory shorter than one step still yields its start time.
    """
    count = max(0, -(-(end_us - start_us) // step_us))
    if count == 0 or start_us + count * step_us <= end_us:
        count += 1
    return count


@lru_cache(maxsize=512)
def _sample_offsets(count: int, step_us: int) -> np.ndarray:
    """Offsets k * step (count,) in integer microseconds; read-only, shared."""
    offsets = np.arange(count, dtype=np.int64) * step_us
    offsets.setflags(write=False)
    return offsets


def _unwrapped(heading: np.ndarray) -> np.ndarray:
    """``np.unwrap(heading)``, skipping the work in the usual case where no step exceeds pi.

    With no jump above pi np.unwrap returns its input unchanged, so this is exact either way.
    """
    dh = heading[1:] - heading[:-1]
    if dh.size and (dh.max() > math.pi or dh.min() < -math.pi):
        return np.unwrap(heading)
    return heading


def _resample(trajectory: Trajectory, dt: float, t_extra: float | None
              ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Resampled rear-axle poses as three arrays, optionally with one more pose at ``t_extra``.

    Returns (R, times, x, y, heading); the arrays have R entries (R + 1 with ``t_extra``, whose
    time and pose are the last entry), heading unwrapped. One query array serves all
    three interpolations, so the tracker's reference pose at the current time costs nothing extra.
    Compiled (``controller_kernel.resample``); ``_resample_numpy`` is the same in numpy.
    """
    t = np.asarray(trajectory.t, dtype=float)
    start_us, end_us = int(round(float(t[0]) * 1e6)), int(round(float(t[-1]) * 1e6))
    step_us = int(round(dt * 1e6))
    count = _sample_count(start_us, end_us, step_us)
    heading = np.asarray(trajectory.heading, dtype=float)
    if _ck.needs_unwrap(heading):
        heading = np.unwrap(heading)
    query, xs, ys, hs = _ck.resample(
        t, np.asarray(trajectory.x, dtype=float), np.asarray(trajectory.y, dtype=float), heading,
        start_us, step_us, count, 0.0 if t_extra is None else float(t_extra), t_extra is not None)
    return count, query, xs, ys, hs


def _resample_numpy(trajectory: Trajectory, dt: float, t_extra: float | None
                    ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``_resample`` in numpy: the reference of the compiled one (``test_controller_kernel``)."""
    t = np.asarray(trajectory.t, dtype=float)
    start_us, end_us = int(round(float(t[0]) * 1e6)), int(round(float(t[-1]) * 1e6))
    step_us = int(round(dt * 1e6))
    count = _sample_count(start_us, end_us, step_us)
    query = np.empty(count + (t_extra is not None))
    # Times as nuPlan's TimePoint: integer microseconds, converted to seconds at the end.
    np.multiply(start_us + _sample_offsets(count, step_us), 1e-6, out=query[:count])
    if t_extra is not None:
        query[count] = t_extra
    xs = np.interp(query, t, trajectory.x)
    ys = np.interp(query, t, trajectory.y)
    hs = np.interp(query, t, _unwrapped(np.asarray(trajectory.heading, dtype=float)))
    return count, query, xs, ys, hs


def resample_reference(trajectory: Trajectory, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Rear-axle poses of the trajectory every ``dt`` from its start to its end time.

    Times are built in integer microseconds, as nuPlan's TimePoint arithmetic, so that the last
    sample is added exactly when it fits. Returns times (R,) s and poses (R, 3); heading unwrapped.
    """
    _, times, xs, ys, hs = _resample(trajectory, dt, None)
    return times, np.column_stack([xs, ys, hs])


def solve_flags(trials: int = 24) -> tuple[bool, bool] | None:
    """How this machine's scipy rounds the fits' two banded solves: (dpbtrs fused, dgtsv
    fused), or None when no rounding of the compiled solves reproduces it.

    OpenBLAS picks its BLAS kernels for the CPU at run time, and its AVX2 / AVX-512 dot and
    axpy kernels (inside dpbtrs) fuse multiply-adds while plain ones do not; the reference
    Fortran of dgtsv is built without FMA here. So the compiled profiles are compared with
    ``_profiles_numpy`` (scipy's LAPACK) on random pose sets of the controller's sizes (a wrong
    rounding differs on nearly every one), and the rounding that matches every time is used.
    """
    rng = np.random.default_rng(20261217)
    cfg = ControllerConfig()
    dt = cfg.discretization_time
    ok = {(pb, gt): True for pb in (True, False) for gt in (True, False)}
    for _ in range(trials):
        r = int(rng.integers(4, 160))
        hs = np.cumsum(rng.normal(0.0, 0.05, r))
        step = rng.uniform(0.0, 2.0, r)
        xs, ys = np.cumsum(step * np.cos(hs)), np.cumsum(step * np.sin(hs))
        want = _profiles_numpy(xs, ys, hs, r, cfg)
        factor, _ = _fit_factors(r - 1, dt, cfg.jerk_penalty, cfg.curvature_rate_penalty)
        for flags in ok:
            got = _ck.profiles(xs, ys, hs, r, dt, factor, cfg.curvature_rate_penalty,
                               cfg.initial_curvature_penalty, *flags)
            ok[flags] &= bool(np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]))
    matching = [flags for flags, good in ok.items() if good]
    return matching[0] if len(matching) == 1 else None


#: ``solve_flags()``, found at the first fit of the process (not at import: ``dualad --help``
#: should not pay for it); ``_UNKNOWN`` until then.
_UNKNOWN = object()
_solve_flags: object = _UNKNOWN


def _profiles(xs: np.ndarray, ys: np.ndarray, hs: np.ndarray, count: int,
              cfg: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (M,) and curvature (M,) profiles from the first ``count`` = M + 1 poses.

    Compiled (``controller_kernel.profiles``: the data terms, both banded solves, the
    curvature system), bit for bit ``_profiles_numpy`` with scipy's LAPACK; where the compiled
    solves cannot reproduce this machine's LAPACK (``solve_flags``), the solves are scipy's."""
    global _solve_flags
    if _solve_flags is _UNKNOWN:
        _solve_flags = solve_flags()
    dt = cfg.discretization_time
    factor, off = _fit_factors(count - 1, dt, cfg.jerk_penalty, cfg.curvature_rate_penalty)
    if _solve_flags is not None:
        return _ck.profiles(xs, ys, hs, count, dt, factor, cfg.curvature_rate_penalty,
                            cfg.initial_curvature_penalty, *_solve_flags)
    rhs, dpsi = _ck.profile_terms(xs, ys, hs, count, dt)
    velocity = _pbtrs(factor, rhs)[0]
    diag, b = _ck.curvature_system(velocity, dpsi, dt, cfg.curvature_rate_penalty,
                                   cfg.initial_curvature_penalty)
    # dgtsv copies dl and du (overwrite flags off), so the shared ``off`` is not modified.
    return velocity, _gtsv(off, diag, off, b)[3]


def _profiles_numpy(xs: np.ndarray, ys: np.ndarray, hs: np.ndarray, count: int,
                    cfg: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
    """``_profiles`` in numpy: the reference of the compiled one (``test_controller_kernel``)."""
    dt = cfg.discretization_time
    m = count - 1
    factor, off = _fit_factors(m, dt, cfg.jerk_penalty, cfg.curvature_rate_penalty)
    hd = hs[:m]
    proj = np.cos(hd) * (xs[1:count] - xs[:m])
    proj += np.sin(hd) * (ys[1:count] - ys[:m])
    velocity = _pbtrs(factor, dt * proj)[0]
    dpsi = hs[1:count] - hd
    dpsi += math.pi
    dpsi %= _TWO_PI
    dpsi -= math.pi
    curvature = _curvature_fit(dpsi, velocity, dt, cfg.curvature_rate_penalty,
                               cfg.initial_curvature_penalty, off)
    return velocity, curvature


def velocity_curvature_profiles(poses: np.ndarray, cfg: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
    """nuPlan's regularised least-squares fits on resampled poses (R, 3).

    Returns the velocity profile (M,) m/s and the curvature profile (M,) 1/m, M = R - 1.
    """
    return _profiles(poses[:, 0], poses[:, 1], poses[:, 2], poses.shape[0], cfg)


@lru_cache(maxsize=64)
def _horizon_offsets(n: int, dt: float) -> np.ndarray:
    """dt * k for k < n (n,) s: the tracker's curvature look-ups after t0; read-only, shared."""
    offsets = dt * np.arange(n)
    offsets.setflags(write=False)
    return offsets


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
        """The tracker's (acceleration m/s^2, steering rate rad/s) for the current state.

        The resampling, the fits' data terms and the two LQR laws are compiled
        (``controller_kernel``), the banded solves are LAPACK's; ``commands_numpy`` is the same
        step in numpy and plain floats, bit for bit (``tests/sim/test_controller_kernel.py``)."""
        cfg = self.cfg
        dt = cfg.discretization_time
        # The usual case in one compiled call (``controller_kernel.lqr_step``: the same parts in
        # the same order); the parts one by one below when the heading must be unwrapped, the
        # trajectory is too short, or the solves are scipy's (``solve_flags``).
        t = np.asarray(trajectory.t, dtype=float)
        start_us, end_us = int(round(float(t[0]) * 1e6)), int(round(float(t[-1]) * 1e6))
        step_us = int(round(dt * 1e6))
        count = _sample_count(start_us, end_us, step_us)
        global _solve_flags
        if _solve_flags is _UNKNOWN:
            _solve_flags = solve_flags()
        if count >= 3 and _solve_flags is not None:
            factor, _ = _fit_factors(count - 1, dt, cfg.jerk_penalty, cfg.curvature_rate_penalty)
            q0, q1, q2 = cfg.q_lateral
            done, accel, steering_rate = _ck.lqr_step(
                t, np.asarray(trajectory.x, dtype=float), np.asarray(trajectory.y, dtype=float),
                np.asarray(trajectory.heading, dtype=float), start_us, step_us, count, ego.t,
                factor, dt, cfg.curvature_rate_penalty, cfg.initial_curvature_penalty,
                *_solve_flags, ego.x, ego.y, ego.heading, ego.vx, ego.steering,
                cfg.tracking_horizon, self.params.wheelbase, cfg.q_longitudinal,
                cfg.r_longitudinal, q0, q1, q2, cfg.r_lateral, cfg.stopping_velocity,
                cfg.stopping_proportional_gain)
            if done:
                return accel, steering_rate
        # The reference pose at t0 rides along as the last query of the resampling.
        count, times, xs, ys, hs = _resample(trajectory, dt, ego.t)
        if count < 3:
            raise DualadError(
                f"trajectory from t={trajectory.t[0]:.2f} s to {trajectory.t[-1]:.2f} s is too short "
                f"for the LQR tracker: it needs at least {2 * dt:.1f} s"
            )
        velocity, curvature = _profiles(xs, ys, hs, count, cfg)
        q0, q1, q2 = cfg.q_lateral
        return _ck.lqr_commands(
            times, xs, ys, hs, count, velocity, curvature, ego.t, ego.x, ego.y, ego.heading,
            ego.vx, ego.steering, dt, cfg.tracking_horizon, self.params.wheelbase,
            cfg.q_longitudinal, cfg.r_longitudinal, q0, q1, q2, cfg.r_lateral,
            cfg.stopping_velocity, cfg.stopping_proportional_gain)

    def commands_numpy(self, ego: EgoState, trajectory: Trajectory) -> tuple[float, float]:
        """``commands`` in numpy and plain floats: the reference of the compiled step."""
        cfg = self.cfg
        dt = cfg.discretization_time
        n = cfg.tracking_horizon
        wheelbase = self.params.wheelbase
        t0 = ego.t

        # The reference pose at t0 rides along as the last query of the resampling.
        count, times, xs, ys, hs = _resample_numpy(trajectory, dt, t0)
        if count < 3:
            raise DualadError(
                f"trajectory from t={trajectory.t[0]:.2f} s to {trajectory.t[-1]:.2f} s is too short "
                f"for the LQR tracker: it needs at least {2 * dt:.1f} s"
            )
        velocity, curvature = _profiles_numpy(xs, ys, hs, count, cfg)
        # Profile times are the resample times without the last one (spec C.4.4).
        profile_times = times[: count - 1]
        v_ref = float(np.interp(t0 + n * dt, profile_times, velocity))
        v0 = ego.vx

        if v_ref <= cfg.stopping_velocity and v0 <= cfg.stopping_velocity:
            return -cfg.stopping_proportional_gain * (v0 - v_ref), 0.0

        # One-step longitudinal LQR with A = 1, B = n dt: a = -(BQB + R)^-1 B Q (v0 - v_ref).
        big_b = n * dt
        q_lon, r_lon = cfg.q_longitudinal, cfg.r_longitudinal
        accel = -(big_b * q_lon * (v0 - v_ref)) / (big_b * q_lon * big_b + r_lon)

        # Initial errors against the trajectory interpolated at the current time.
        rx, ry, rh = xs.item(count), ys.item(count), hs.item(count)
        ex, ey = ego.x - rx, ego.y - ry
        lateral_error = -ex * math.sin(rh) + ey * math.cos(rh)
        heading_error = _principal(ego.heading - rh)

        kappa = np.interp(t0 + _horizon_offsets(n, dt), profile_times, curvature).tolist()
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
            g0, g1 = g0 + p * g1, g1 - vk * kappa[k] * dt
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
