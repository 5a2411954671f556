"""The compiled LQR tracker step (``sim.controller_kernel``) is bit for bit the numpy code it
replaced (``LQRController.commands_numpy``): at every controller call of closed-loop rollouts
(suite scenarios, several planners, both modes, and the shared real logs when present) the
commands are compared with ``==``, no tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim import controller
from dualad_cli.sim import controller_kernel as ck
from dualad_cli.sim.controller import LQRController, resample_reference, velocity_curvature_profiles
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import EgoState, Mode, Trajectory
from tests.importers.conftest import real_inputs

CASES = [("starting_left_turn", "idm", Mode.NON_REACTIVE),
         ("changing_lane", "lattice-idm", Mode.NON_REACTIVE),
         ("near_multiple_vehicles", "frenetix", Mode.REACTIVE),
         ("stopping_with_lead", "log-replay", Mode.REACTIVE),
         ("unprotected_left_turn_oncoming", "idm", Mode.REACTIVE),
         ("starting_right_turn", "log-replay", Mode.NON_REACTIVE)]


class Checked(LQRController):
    """Computes both the compiled and the numpy commands at every step and compares them."""

    def __init__(self, params):
        super().__init__(params)
        self.checked = 0
        self.stopping = 0

    def step(self, ego: EgoState, trajectory: Trajectory, t_next: float) -> EgoState:
        got = self.commands(ego, trajectory)
        want = self.commands_numpy(ego, trajectory)
        assert got == want, (ego.t, got, want)
        assert all(type(v) is float for v in got)
        self.checked += 1
        self.stopping += got[1] == 0.0
        # Also a trajectory whose heading winds across +-pi (np.unwrap changes it).
        wound = Trajectory(trajectory.t, trajectory.x, trajectory.y,
                           (trajectory.heading + 3.0) % (2 * math.pi) - math.pi, trajectory.v)
        assert self.commands(ego, wound) == self.commands_numpy(ego, wound), ego.t
        # The parts on their own, as PDM-Closed calls them: strided pose columns, no extra pose.
        dt = self.cfg.discretization_time
        for traj in (trajectory, wound):
            got_r, want_r = controller._resample(traj, dt, None), controller._resample_numpy(traj, dt, None)
            assert got_r[0] == want_r[0]
            for g, w in zip(got_r[1:], want_r[1:]):
                assert np.array_equal(g, w)
            _, poses = resample_reference(traj, dt)
            got_p = velocity_curvature_profiles(poses, self.cfg)
            want_p = controller._profiles_numpy(poses[:, 0], poses[:, 1], poses[:, 2],
                                                poses.shape[0], self.cfg)
            assert np.array_equal(got_p[0], want_p[0]) and np.array_equal(got_p[1], want_p[1])
        return super().step(ego, trajectory, t_next)


def _checked_rollout(sc, planner: str, mode: Mode) -> Checked:
    mi = MapIndex(sc.map)
    ctrl = Checked(sc.ego.params)
    rollout(sc, build_planner(planner, PlannerContext(sc, mi)), mode=mode, controller=ctrl,
            map_index=mi)
    return ctrl


@pytest.mark.parametrize(("scenario_type", "planner", "mode"), CASES)
def test_tracker_commands_are_the_numpy_code_bit_for_bit(scenario_type, planner, mode):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    ctrl = _checked_rollout(sc, planner, mode)
    assert ctrl.checked == sc.num_steps - 2


def test_tracker_commands_in_stopping_mode():
    # stopping_with_lead ends at a standstill: the stopping branch is compared too.
    sc = generate_scenario("stopping_with_lead", seed=0, index=0)
    assert _checked_rollout(sc, "idm", Mode.NON_REACTIVE).stopping > 0


REAL = real_inputs()[:3]


@pytest.mark.skipif(not REAL, reason="shared real data (../shared/data) not found")
@pytest.mark.parametrize("fmt,path", REAL, ids=[p.name for _, p in REAL])
def test_tracker_commands_on_real_logs(fmt, path):
    from dualad_cli.scenario.importers.batch import FORMATS
    from dualad_cli.scenario.importers.common import ImportConfig

    sc = FORMATS[fmt][1](path, ImportConfig(), None)
    for planner in ("log-replay", "idm"):
        assert _checked_rollout(sc, planner, Mode.NON_REACTIVE).checked == sc.num_steps - 2


def test_interp_is_numpys_on_ties_ends_and_duplicates():
    rng = np.random.default_rng(3)
    xp = np.cumsum(rng.uniform(0.0, 0.3, 40))
    xp[7] = xp[8]  # a repeated abscissa
    fp = rng.normal(size=40)
    fp[20] = np.inf  # an infinite ordinate (numpy's nan fallback)
    xs = np.concatenate([xp, rng.uniform(xp[0] - 1, xp[-1] + 1, 2000), [np.nan]])
    want = np.interp(xs, xp, fp)
    got = np.array([ck.interp(x, xp, fp) for x in xs])
    np.testing.assert_array_equal(got, want)
    one = np.array([2.0])
    assert [ck.interp(x, one, one * 3) for x in (1.0, 2.0, 3.0)] == [6.0, 6.0, 6.0]


def test_trig_and_remainder_agree_with_numpy_on_random_angles():
    # The kernel's cos / sin / % are libm's and Python's; the numpy code used np.cos, np.sin and
    # np.remainder: equal on this machine, checked here on many angles (not only rollouts').
    rng = np.random.default_rng(5)
    h = np.concatenate([rng.uniform(-10, 10, 20000), rng.normal(0, 1e-3, 2000),
                        [0.0, -0.0, math.pi, -math.pi, 2 * math.pi]])
    t = np.arange(h.size) * 0.1
    x, y = rng.normal(size=h.size), rng.normal(size=h.size)
    start_us, step_us = 0, 100_000
    _, xs, ys, hs = ck.resample(t, x, y, h, start_us, step_us, h.size, 0.0, False)
    rhs, dpsi = ck.profile_terms(xs, ys, hs, h.size, 0.1)
    m = h.size - 1
    hd = hs[:m]
    proj = np.cos(hd) * (xs[1:m + 1] - xs[:m])
    proj += np.sin(hd) * (ys[1:m + 1] - ys[:m])
    np.testing.assert_array_equal(rhs, 0.1 * proj)
    want = hs[1:m + 1] - hd
    want += math.pi
    want %= 2 * math.pi
    want -= math.pi
    np.testing.assert_array_equal(dpsi, want)


def test_compiled_solves_are_scipys_lapack_including_row_interchanges():
    from scipy.linalg.lapack import dgtsv, dpbtrs

    flags = controller.solve_flags()
    assert flags is not None, "the compiled banded solves reproduce neither rounding of LAPACK here"
    pb_fused, gt_fused = flags
    rng = np.random.default_rng(11)
    cfg = controller.ControllerConfig()
    for m in (1, 2, 3, 4, 17, 80, 150):
        factor, off = controller._fit_factors(m, 0.1, cfg.jerk_penalty, cfg.curvature_rate_penalty)
        for _ in range(20):
            b = rng.normal(size=m) * 10.0 ** rng.integers(-3, 3)
            assert np.array_equal(ck.pbtrs(factor, b, pb_fused), dpbtrs(factor, b)[0])
            if m == 1:
                continue  # scipy's dgtsv wrapper wants a non-empty off-diagonal
            # Diagonals below the off-diagonal's magnitude make dgtsv interchange rows.
            diag = rng.uniform(-2.0, 2.0, m) * (1.0 if rng.random() < 0.5 else 0.1)
            full = np.full(max(m - 1, 0), -1.0)
            assert np.array_equal(ck.gtsv(-1.0, diag, b, gt_fused), dgtsv(full, diag, full, b)[3])


def test_scipy_solves_where_the_compiled_ones_cannot_reproduce_lapack(monkeypatch):
    # On a machine where no rounding of the compiled solves matches (solve_flags() is None),
    # the fits use scipy's solves: still the numpy code bit for bit.
    monkeypatch.setattr(controller, "_solve_flags", None)
    sc = generate_scenario("changing_lane", seed=0, index=0)
    assert _checked_rollout(sc, "idm", Mode.NON_REACTIVE).checked == sc.num_steps - 2
