"""PDM-Closed simulates its proposals as tuplan_garage's PDMSimulator does for any ego vehicle.

tuplan's ``PDMSimulator.simulate_proposals`` hands the ego's vehicle parameters to its
``BatchKinematicBicycleModel`` (``self._motion_model._vehicle = ...``) but not to its
``BatchLQRTracker``, whose lateral model keeps the wheelbase of the vehicle it was built with:
nuPlan's default, ``get_pacifica_parameters()`` (wheel_base 3.089 m). On logs whose ego is not a
Pacifica (nuScenes' 2.435 m, for example) the tracker's model and the bicycle disagree. The
reference below transcribes one ``BatchLQRTracker.track_trajectory`` + ``propagate_state`` step
from tuplan's code (einsum form) with the two wheelbases apart; ``simulate_proposals`` must give its
states with ``tracker_wheelbase`` set, and the planner must set it by default.
"""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.planners.parts.pdm_tracker_fit import tuplan_profiles
from dualad_cli.planners.pdm_closed import PDMConfig, PDMOptions, simulate_proposals
from dualad_cli.scenario.model import VehicleParams
from dualad_cli.sim.controller import ControllerConfig
from dualad_cli.sim.state import EgoState

#: nuPlan's get_pacifica_parameters().wheel_base (vehicle_parameters.py).
PACIFICA_WHEEL_BASE = 3.089
#: A nuScenes ego as our importer builds it (Renault Zoe box, wheelbase 2.435 m).
NUSCENES = VehicleParams(width=1.73, front_length=3.192, rear_length=0.888, rear_axle_to_center=1.152,
                         wheelbase=2.435)


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def _tuplan_simulation(ego: EgoState, poses: np.ndarray, velocity: np.ndarray, curvature: np.ndarray,
                       cfg: ControllerConfig, tracker_wb: float, bicycle_wb: float, dt: float):
    """tuplan_garage BatchLQRTracker.track_trajectory + BatchKinematicBicycleModel.propagate_state,
    transcribed, over the profiles' horizon. Returns x, y, heading, v (P, T+1)."""
    num_p, num_k, _ = poses.shape
    n, m = cfg.tracking_horizon, velocity.shape[1]
    x, y, h = (np.full(num_p, float(v)) for v in (ego.x, ego.y, ego.heading))
    v, a, delta = np.full(num_p, ego.vx), np.full(num_p, ego.ax), np.full(num_p, ego.steering)
    out = np.empty((4, num_p, num_k))
    out[:, :, 0] = x, y, h, v
    q_lat, r_lat = np.diag(cfg.q_lateral), np.diag([cfg.r_lateral])
    for i in range(num_k - 1):
        # _compute_initial_velocity_and_lateral_state
        ex, ey, rh = x - poses[:, i, 0], y - poses[:, i, 1], poses[:, i, 2]
        lateral = np.stack([-ex * np.sin(rh) + ey * np.cos(rh), _wrap(h - rh), delta], -1)
        # _compute_reference_velocity_and_curvature_profile
        ref = min(i + n, m - 1)
        v_ref = velocity[:, ref]
        kappa = np.zeros((num_p, n))
        kappa[:, :ref - i] = curvature[:, i:ref]
        kappa[:, ref - i:] = curvature[:, ref, None]
        # _longitudinal_lqr_controller (B = N dt)
        big_b = n * dt
        accel = -1 / (big_b * cfg.q_longitudinal * big_b + cfg.r_longitudinal) * big_b \
            * cfg.q_longitudinal * (v - v_ref)
        vel = v[:, None] + np.concatenate([np.zeros((num_p, 1)), np.cumsum(
            np.repeat(accel[:, None], n, -1) * dt, -1)], -1)[:, :n]
        # _lateral_lqr_controller: the tracker's own wheelbase
        eye = np.eye(3)
        in_matrix = np.zeros((3, 1))
        in_matrix[2] = dt
        step_a = np.tile(eye[None, None], [n, num_p, 1, 1])
        step_a[:, :, 0, 1] = vel.T * dt
        step_a[:, :, 1, 2] = vel.T * dt / tracker_wb
        affine = np.zeros((n, num_p, 3))
        affine[:, :, 1] = -vel.T * kappa.T * dt
        big_a, b, g = np.tile(eye[None], [num_p, 1, 1]), np.zeros((num_p, 3, 1)), np.zeros((num_p, 3))
        for sa, af in zip(step_a, affine):
            big_a = np.einsum("bij, bjk -> bik", sa, big_a)
            b = np.einsum("bij, bjk -> bik", sa, b) + in_matrix
            g = np.einsum("bij, bj -> bi", sa, g) + af
        err = np.einsum("bij, bj -> bi", big_a, lateral) + g
        err[:, 1:] = _wrap(err[:, 1:])
        bt_q = np.einsum("bij, jk -> bik", b.transpose(0, 2, 1), q_lat)
        rate_cmd = (-1 / (np.einsum("bij, bji -> bi", bt_q, b) + r_lat) * np.einsum("bij, bj -> bi", bt_q, err))[:, 0]
        stop = (v_ref <= cfg.stopping_velocity) & (v <= cfg.stopping_velocity)
        accel = np.where(stop, -cfg.stopping_proportional_gain * (v - v_ref), accel)
        rate_cmd = np.where(stop, 0.0, rate_cmd)
        # BatchKinematicBicycleModel: the ego's wheelbase
        a_new = dt / (dt + cfg.accel_time_constant) * (accel - a) + a
        ideal = dt * rate_cmd + delta
        lagged = dt / (dt + cfg.steering_angle_time_constant) * (ideal - delta) + delta
        rate = (lagged - delta) / dt
        x, y = x + v * np.cos(h) * dt, y + v * np.sin(h) * dt
        h = _wrap(h + v * np.tan(delta) / bicycle_wb * dt)
        v = v + a_new * dt
        a = a_new
        delta = np.clip(delta + rate * dt, -cfg.max_steering_angle, cfg.max_steering_angle)
        out[:, :, i + 1] = x, y, h, v
    return out


def _proposals(seed: int):
    """15 proposals (41 poses) on arcs at 0..12 m/s, the ego off the references."""
    rng = np.random.default_rng(seed)
    num_p, num_k, dt = 15, 41, 0.1
    speed = rng.uniform(0.5, 12.0, num_p)
    kappa = rng.uniform(-0.08, 0.08, num_p)
    s = speed[:, None] * dt * np.arange(num_k)
    hd = 0.3 + kappa[:, None] * s
    xy = np.cumsum(np.stack([np.cos(hd), np.sin(hd)], -1) * (speed[:, None, None] * dt), 1)
    poses = np.concatenate([xy, hd[..., None]], -1)
    ego = EgoState(t=0.0, x=float(poses[0, 0, 0]) + 0.3, y=float(poses[0, 0, 1]) - 0.2, heading=0.25,
                   vx=4.0, ax=0.1, steering=0.03)
    return ego, poses, dt


@pytest.mark.parametrize("whole_loop", [True, False], ids=["one-call", "per-step"])
@pytest.mark.parametrize("seed", [0, 1])
def test_proposals_are_simulated_with_the_tracker_keeping_the_pacifica_wheelbase(seed, whole_loop,
                                                                                 monkeypatch):
    """Both simulation paths (the whole loop in one compiled call, and the per-step loop used
    where numpy's SVML routines cannot be called) hand the tracker its wheelbase."""
    import dualad_cli.planners.pdm_closed as pdm_module

    if whole_loop and not pdm_module.svml_exact():
        pytest.skip("numpy does not run its AVX-512 SVML loops here: only the per-step loop runs")
    if not whole_loop:
        monkeypatch.setattr(pdm_module, "svml_exact", lambda: False)
    ego, poses, dt = _proposals(seed)
    cfg = ControllerConfig()
    velocity, curvature = tuplan_profiles(poses, dt, cfg.jerk_penalty, cfg.curvature_rate_penalty,
                                          cfg.initial_curvature_penalty)
    want = _tuplan_simulation(ego, poses, velocity, curvature, cfg, PACIFICA_WHEEL_BASE,
                              NUSCENES.wheelbase, dt)
    got = simulate_proposals(ego, poses, dt, NUSCENES, cfg, tracker_wheelbase=PACIFICA_WHEEL_BASE)
    for k, f in enumerate(("x", "y", "heading", "v")):
        assert np.allclose(getattr(got, f), want[k], rtol=0.0, atol=1e-9), f
    # The ego's wheelbase in both (the simulation before) is centimetres off tuplan's.
    same = simulate_proposals(ego, poses, dt, NUSCENES, cfg)
    assert np.hypot(same.x - want[0], same.y - want[1]).max() > 1e-2


def test_for_a_pacifica_ego_the_tracker_wheelbase_changes_nothing():
    ego, poses, dt = _proposals(2)
    cfg, pacifica = ControllerConfig(), VehicleParams()
    a = simulate_proposals(ego, poses, dt, pacifica, cfg, tracker_wheelbase=PACIFICA_WHEEL_BASE)
    b = simulate_proposals(ego, poses, dt, pacifica, cfg)
    for f in ("x", "y", "heading", "v", "ax"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_the_planner_simulates_with_tuplans_tracker_vehicle_by_default(monkeypatch):
    """PDMClosedPlanner hands nuPlan's default wheelbase to the tracker unless
    ``tracker_vehicle=ego``; the bicycle always gets the scenario's vehicle."""
    import dataclasses

    from dualad_cli.planners import pdm_closed
    from dualad_cli.planners.base import PlannerContext, build_planner
    from dualad_cli.scenario.map_index import MapIndex
    from tests.factories import straight_road_scenario
    from tests.planners.test_pdm_closed import first_observation

    assert PDMConfig().tracker_wheelbase == PACIFICA_WHEEL_BASE
    assert PDMOptions().tracker_vehicle == "pacifica"
    base = straight_road_scenario(num_steps=30)
    scenario = dataclasses.replace(base, ego=dataclasses.replace(base.ego, params=NUSCENES))
    seen = []
    real = pdm_closed.simulate_proposals

    def spy(ego, poses, dt, params, cfg, fit="tuplan", tracker_wheelbase=None):
        seen.append((params.wheelbase, tracker_wheelbase))
        return real(ego, poses, dt, params, cfg, fit, tracker_wheelbase)

    monkeypatch.setattr(pdm_closed, "simulate_proposals", spy)
    for spec, want in (("pdm-closed", PACIFICA_WHEEL_BASE), ("pdm-closed:tracker_vehicle=ego", None)):
        planner = build_planner(spec, PlannerContext(scenario, MapIndex(scenario.map)))
        planner.plan(first_observation(scenario))
        assert seen[-1] == (NUSCENES.wheelbase, want)
