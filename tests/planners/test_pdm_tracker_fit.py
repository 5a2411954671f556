"""PDM-Closed's proposal simulation fits its speeds as tuplan_garage's BatchLQRTracker does.

tuplan's ``batch_lqr_utils._make_banded_difference_matrix`` writes the -1 band over the +1 band,
so its velocity fit penalises the accelerations where nuPlan's penalises the jerk. The reference
below transcribes tuplan's batch fit line by line (dense pseudo-inverse of the normal matrix with
that banded matrix); ``tuplan_profiles`` must give its numbers.
"""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.planners.parts.pdm_tracker_fit import tuplan_profiles
from dualad_cli.sim.controller import ControllerConfig, velocity_curvature_profiles

DT, JERK, RATE, INITIAL = 0.1, 1e-4, 1e-2, 1e-10


def _tuplan_batch_fit(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """tuplan_garage batch_lqr_utils.get_velocity_curvature_profiles_with_derivatives_from_poses,
    transcribed (poses (P, N, 3) -> velocity, curvature (P, N-1))."""
    d = np.diff(poses, axis=1)
    xy, dpsi = d[..., :2], np.arctan2(np.sin(d[..., 2]), np.cos(d[..., 2]))
    b, m = poses.shape[0], poses.shape[1] - 1
    y = xy.reshape(b, -1)
    col = np.zeros(y.shape)
    col[:, 0::2], col[:, 1::2] = np.cos(poses[:, :-1, 2]), np.sin(poses[:, :-1, 2])
    a = np.repeat(col[..., None] * DT ** 2, m, axis=2)
    a[..., 0] = col * DT
    upper = np.repeat(np.triu(np.ones((m, m), dtype=bool), k=1), 2, axis=0)
    a[:, upper] = 0.0
    banded = np.zeros((m - 2, m - 1))
    eye = np.eye(m - 2)
    banded[:, 1:] = eye
    banded[:, :-1] = -eye
    r = np.repeat(np.block([np.zeros((m - 2, 1)), banded])[None], b, axis=0)
    at, rt = a.transpose(0, 2, 1), r.transpose(0, 2, 1)
    x = np.einsum("bij,bj->bi", np.linalg.pinv(at @ a + JERK * rt @ r) @ at, y)
    velocity = x[:, :1] + np.pad(np.cumsum(x[:, 1:] * DT, axis=-1), [(0, 0), (1, 0)])
    ac = np.repeat(np.tri(m)[None], b, axis=0)
    ac[:, :, 0] = velocity * DT
    ac[:, 1:, 1:] *= (velocity * DT ** 2)[:, None, 1:].transpose(0, 2, 1)
    q = RATE * np.eye(m)
    q[0, 0] = INITIAL
    act = ac.transpose(0, 2, 1)
    k = np.einsum("bij,bj->bi", np.linalg.pinv(act @ ac + q) @ act, dpsi)
    curvature = k[:, :1] + np.pad(np.cumsum(k[:, 1:] * DT, axis=-1), [(0, 0), (1, 0)])
    return velocity, curvature


def _braking_then_coasting(n: int = 41, v0: float = 12.0) -> np.ndarray:
    """Poses (1, n, 3) on a left curve: -3 m/s^2 for 2 s, then constant speed (an IDM kink)."""
    accel = np.where(np.arange(n - 1) < 20, -3.0, 0.0)
    v = v0 + np.concatenate([[0.0], np.cumsum(accel[:-1] * DT)])
    s = np.concatenate([[0.0], np.cumsum(v * DT)])
    heading = 0.01 * s
    x = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * v * DT)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1]) * v * DT)])
    return np.stack([x, y, heading], -1)[None]


@pytest.mark.parametrize("seed", [0, 1])
def test_the_fits_are_tuplans_batch_fits(seed):
    rng = np.random.default_rng(seed)
    random_walk = np.cumsum(rng.normal(size=(15, 41, 3)) * [1.0, 1.0, 0.05], axis=1)
    for poses in (random_walk, _braking_then_coasting()):
        want_v, want_k = _tuplan_batch_fit(poses)
        got_v, got_k = tuplan_profiles(poses, DT, JERK, RATE, INITIAL)
        np.testing.assert_allclose(got_v, want_v, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got_k, want_k, rtol=0, atol=1e-9)


def test_the_velocity_fit_is_not_nuplans_where_the_acceleration_changes():
    """The IDM's -3 m/s^2 followed by coasting: nuPlan's jerk-penalised fit smooths only the
    kink and starts on the data; tuplan's acceleration-penalised fit starts 0.1 m/s and more
    below it (it spreads the change over the whole horizon)."""
    poses = _braking_then_coasting()
    data = np.hypot(*np.diff(poses[0, :, :2], axis=0).T) / DT
    nuplan, _ = velocity_curvature_profiles(poses[0], ControllerConfig())
    tuplan, _ = tuplan_profiles(poses, DT, JERK, RATE, INITIAL)
    assert abs(nuplan[0] - data[0]) < 1e-3 and np.abs(nuplan - data)[:10].max() < 1e-3
    assert data[0] - tuplan[0, 0] > 0.1


def test_curvature_is_nuplans_fit_on_the_same_speeds():
    """At constant speed both velocity fits are exact, so the curvature fits agree."""
    n, v = 41, 8.0
    s = v * DT * np.arange(n)
    heading = 0.02 * s
    x = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * v * DT)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1]) * v * DT)])
    poses = np.stack([x, y, heading], -1)
    nu_v, nu_k = velocity_curvature_profiles(poses, ControllerConfig())
    tu_v, tu_k = tuplan_profiles(poses[None], DT, JERK, RATE, INITIAL)
    np.testing.assert_allclose(tu_v[0], nu_v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tu_k[0], nu_k, rtol=0, atol=1e-9)
