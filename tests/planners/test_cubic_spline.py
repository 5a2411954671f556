"""The trimmed not-a-knot spline (``parts.cubic_spline``) is bitwise scipy's ``CubicSpline``, and
the compiled knots of Lattice-IDM's smoothing (``lattice_kernel.spline_knots``) are bitwise the
numpy code they replace: on random paths, edge cases and every smoothing of real rollouts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.linalg import LinAlgError

from dualad_cli.planners import lattice_idm
from dualad_cli.planners.lattice_idm import LatticeIDMPlanner, _allclose
from dualad_cli.planners.parts.cubic_spline import spline_with_derivative
from dualad_cli.planners.parts.lattice_kernel import spline_knots
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode


def scipy_pair(x, y, q):
    spline = CubicSpline(x, y, axis=0)
    return spline(q), spline(q, 1)


def assert_same(x, y, q):
    got, want = spline_with_derivative(x, y, q), scipy_pair(x, y, q)
    for g, w in zip(got, want):
        assert g.shape == w.shape and g.dtype == w.dtype
        assert np.array_equal(g, w, equal_nan=True)


def numpy_knots(xy, every):
    """``LatticeIDMPlanner._spline_poses``' knots as numpy computed them (kept verbatim)."""
    pts = xy[::every]
    if len(pts) < 2 or not _allclose(pts[-1], xy[-1]):
        pts = np.vstack([pts, xy[-1:]])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-6])
    pts = pts[keep]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    return pts, s


def random_path(rng, n):
    y = np.cumsum(rng.normal(0.0, rng.uniform(0.1, 5.0), (n, 2)), 0) + rng.uniform(-1e4, 1e4, 2)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(y, axis=0).T))])
    return s, y


def test_equals_scipy_on_random_paths_of_every_size():
    rng = np.random.default_rng(0)
    for n in list(range(2, 40)) + [50, 57, 120, 121]:
        for _ in range(20):
            s, y = random_path(rng, n)
            assert_same(s, y, np.arange(0.0, s[-1], 0.1)[:1200])


def test_equals_scipy_at_the_knots_the_ends_beyond_them_and_at_nan():
    rng = np.random.default_rng(1)
    s, y = random_path(rng, 30)
    q = np.concatenate([s, [s[-1], s[0]], np.nextafter(s[1:], 0.0), [-5.0, -1e-300, s[-1] + 1e-9,
                        s[-1] + 40.0, np.nan], rng.uniform(-10, s[-1] + 10, 500)])
    assert_same(s, y, q)  # unsorted, out of range (extrapolated) and NaN samples
    assert_same(s, y, np.array([]))


def test_equals_scipy_on_uneven_and_straight_knots():
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.choice([1e-5, 1e-3, 1.0, 25.0], 60))
    assert_same(x, np.column_stack([np.sin(x), np.cos(x) * 1e3]), rng.uniform(x[0], x[-1], 300))
    x = np.arange(10.0)
    assert_same(x, np.column_stack([x, np.zeros(10)]), np.linspace(0.0, 9.0, 91))  # zeros, -0.0
    assert_same(x, np.column_stack([-x, np.full(10, -0.0)]), np.linspace(0.0, 9.0, 91))


def test_repeated_calls_give_the_same_answer():
    s, y = random_path(np.random.default_rng(3), 50)
    q = np.arange(0.0, s[-1], 0.1)
    first = spline_with_derivative(s, y, q)
    for _ in range(3):
        again = spline_with_derivative(s, y, q)
        assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert_same(s, y, q)


def test_rejects_what_scipy_rejects_with_its_message():
    s, y = random_path(np.random.default_rng(4), 12)
    q = np.linspace(0.0, s[-1], 5)
    cases = []
    for i, value in ((3, np.nan), (-1, np.inf), (4, s[3]), (4, s[3] - 1.0)):  # NaN, inf, repeated, back
        bad_x = s.copy()
        bad_x[i] = value
        cases.append((bad_x, y))
    bad_y = y.copy()
    bad_y[5, 1] = np.inf
    cases.append((s, bad_y))
    for x, yy in cases:
        with pytest.raises(ValueError) as want:
            scipy_pair(x, yy, q)
        with pytest.raises(ValueError) as got:
            spline_with_derivative(x, yy, q)
        assert str(got.value) == str(want.value)
    # Knot derivatives that overflow: scipy's CubicHermiteSpline (or its solver) rejects them.
    x, yy = np.arange(6.0) * 1e-300, np.full((6, 2), 1e300)
    yy[::2] *= -1
    with np.errstate(all="ignore"):
        with pytest.raises((ValueError, LinAlgError)) as want:
            scipy_pair(x, yy, q)
        with pytest.raises((ValueError, LinAlgError)) as got:
            spline_with_derivative(x, yy, q)
    assert type(got.value) is type(want.value) and str(got.value) == str(want.value)


def test_knots_equal_the_numpy_code():
    rng = np.random.default_rng(5)
    paths = []
    for n in (1, 2, 3, 9, 10, 11, 19, 20, 21, 57, 480):
        paths.append(np.cumsum(rng.normal(0.0, 0.25, (n, 2)), 0))
    xy = np.cumsum(rng.normal(0.0, 0.25, (101, 2)), 0)
    xy[-1] = xy[-11] + 1e-9  # the last point within allclose of the last kept one
    paths.append(xy)
    xy = np.repeat(np.cumsum(rng.normal(0.0, 2.0, (30, 2)), 0), 7, axis=0)  # repeated knots
    paths.append(xy)
    paths.append(np.zeros((25, 2)))
    for xy in paths:
        for every in (1, 10):
            got, want = spline_knots(xy, every), numpy_knots(xy, every)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


@pytest.mark.parametrize("scenario_type", ["changing_lane", "starting_left_turn",
                                           "high_lateral_acceleration", "near_multiple_vehicles"])
def test_every_smoothing_of_a_rollout_equals_scipy(scenario_type, monkeypatch):
    """The knots and the spline of every planning step of a closed-loop rollout."""
    calls = []

    def checked_knots(xy, every):
        got, want = spline_knots(xy, every), numpy_knots(xy, every)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        return got

    def checked_spline(x, y, q):
        got, want = spline_with_derivative(x, y, q), scipy_pair(x, y, q)
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
        calls.append(len(x))
        return got

    monkeypatch.setattr(lattice_idm, "spline_knots", checked_knots)
    monkeypatch.setattr(lattice_idm, "spline_with_derivative", checked_spline)
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    rollout(sc, LatticeIDMPlanner(sc, mi), mode=Mode.NON_REACTIVE, map_index=mi)
    assert len(calls) >= sc.num_steps // 2 and min(calls) >= 3


@pytest.mark.parametrize("scenario_type", ["changing_lane", "starting_right_turn"])
def test_smoothed_poses_equal_the_scipy_code(scenario_type, monkeypatch):
    """``_spline_poses`` against the scipy code it replaces (kept verbatim), at every step."""
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    planner = LatticeIDMPlanner(sc, mi)
    cfg, poses, calls = planner.cfg, planner._spline_poses, []

    def scipy_poses(xy):
        pts, s = numpy_knots(xy, cfg.spline_every)
        if len(pts) < 3:
            return None
        spline = CubicSpline(s, pts, axis=0)
        q = np.arange(0.0, s[-1], cfg.spline_spacing)[: cfg.max_points]
        p, dp = spline(q), spline(q, 1)
        return np.column_stack([p, np.arctan2(dp[:, 1], dp[:, 0])])

    def checked(xy):
        got, want = poses(xy), scipy_poses(xy)
        assert want is None or np.array_equal(got, want)
        calls.append(want is not None)
        return got

    planner._spline_poses = checked
    rollout(sc, planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert sum(calls) >= sc.num_steps // 2
