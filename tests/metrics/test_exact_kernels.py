"""The scoring's fast kernels give bit for bit what the library calls nuPlan uses give.

Scores must match nuPlan's to the last digit, so each replacement is compared with ``==``
(never a tolerance) against the call it replaces, on the inputs where rounding could tell them
apart: exact ties between segments, points on vertices and segments, duplicate vertices,
boundary points of polygons, random series.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.signal import savgol_coeffs as scipy_savgol_coeffs
from scipy.signal import savgol_filter

from dualad_cli.metrics.comfort import savgol_coeffs, savgol_interp
from dualad_cli.metrics.locate import locate_on_line
from dualad_cli.scenario.map_index import MapIndex
from tests.factories import straight_road_scenario
from tests.planners.scenes import connector_road_scenario


def _lines(rng):
    yield np.column_stack([np.linspace(0.0, 100.0, 41), np.zeros(41)])  # straight, even
    th = np.linspace(0.0, 4.0, 90)
    yield np.column_stack([20.0 * np.cos(th), 20.0 * np.sin(th)]) + [3.0e3, -7.0e3]  # far arc
    for _ in range(30):
        yield np.cumsum(rng.normal(size=(int(rng.integers(2, 50)), 2)) * 3.0, 0)
    for _ in range(30):  # integer grid: many exact ties; a duplicate vertex: zero-length segment
        g = np.round(rng.uniform(-10.0, 10.0, (int(rng.integers(3, 30)), 2)))
        g[int(rng.integers(1, len(g)))] = g[0]
        yield np.insert(g, 1, g[1], axis=0)


@pytest.mark.parametrize("seed", [0, 1])
def test_locate_on_line_is_shapelys_line_locate_point_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    for line in _lines(rng):
        lo, hi = line.min(0) - 5.0, line.max(0) + 5.0
        pts = np.vstack([rng.uniform(lo, hi, (150, 2)), np.round(rng.uniform(lo, hi, (150, 2))),
                         line, 0.5 * (line[:-1] + line[1:]),
                         line[1:-1] + rng.normal(size=(len(line) - 2, 2)) * 1e-9])
        ref = shapely.line_locate_point(shapely.LineString(line), shapely.points(pts))
        got = locate_on_line(line, pts)
        assert np.array_equal(got, ref), np.flatnonzero(got != ref)[:5]


def test_locate_on_line_edge_cases():
    assert locate_on_line(np.array([[0.0, 0.0], [1.0, 0.0]]), np.zeros((0, 2))).shape == (0,)
    # Before the start, beyond the end, exactly on the middle vertex.
    got = locate_on_line(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]]),
                         np.array([[-3.0, 0.0], [5.0, 9.0], [1.0, 0.0]]))
    assert got.tolist() == [0.0, 3.0, 1.0]


@pytest.mark.parametrize("n", [8, 9, 21, 150])
@pytest.mark.parametrize("window, poly, deriv, delta", [(8, 2, 0, 1.0), (15, 2, 1, 0.1),
                                                         (5, 2, 1, 0.1), (5, 3, 2, 0.1)])
def test_savgol_interp_is_scipys_savgol_filter_bit_for_bit(n, window, poly, deriv, delta):
    rng = np.random.default_rng(n + window)
    w = min(window, n)
    for _ in range(20):
        x = np.cumsum(rng.normal(size=n)) * rng.uniform(0.1, 10.0)
        ref = savgol_filter(x, w, poly, deriv=deriv, delta=delta, mode="interp")
        assert np.array_equal(savgol_interp(x, w, poly, deriv, delta), ref)


def test_savgol_coeffs_is_scipys_bit_for_bit():
    """Every window, order and derivative up to 160 samples (the scores' and PDM's windows are
    2 .. 150), at the spacings the scores use and odd ones, and the signed zeros of the result."""
    for delta in (1.0, 0.1, 0.05, 0.3, 2.5):
        for window in range(2, 161):
            for poly in range(min(window, 5)):
                for deriv in range(poly + 2):
                    got = savgol_coeffs(window, poly, deriv, delta)
                    ref = scipy_savgol_coeffs(window, poly, deriv=deriv, delta=delta)
                    assert got.dtype == ref.dtype and got.shape == ref.shape
                    assert np.array_equal(got, ref) and np.array_equal(np.signbit(got), np.signbit(ref)), \
                        (window, poly, deriv, delta)
    with pytest.raises(ValueError, match="polyorder"):
        savgol_coeffs(3, 3)


@pytest.mark.parametrize("scene", [straight_road_scenario(num_lanes=3), connector_road_scenario(None)])
def test_points_within_lanes_is_the_strtree_within_query(scene):
    mi = MapIndex(scene.map)
    rng = np.random.default_rng(3)
    bounds = shapely.bounds(mi.lane_polygons)
    lo, hi = bounds[:, :2].min(0) - 2.0, bounds[:, 2:].max(0) + 2.0
    verts = shapely.get_coordinates(shapely.boundary(mi.lane_polygons))
    pts = np.vstack([rng.uniform(lo, hi, (3000, 2)), verts, 0.5 * (verts[:-1] + verts[1:])])
    ref = mi.lane_tree.query(shapely.points(pts), predicate="within")
    assert ref.shape[1] > 0
    assert np.array_equal(mi.points_within_lanes(pts), ref)
    assert np.array_equal(mi.points_within_lanes(pts), ref)  # and once prepared


@pytest.mark.parametrize("scenario_type", ["starting_left_turn", "changing_lane",
                                           "unprotected_left_turn_oncoming"])
def test_locate_on_line_is_shapelys_on_the_scores_own_inputs(scenario_type, monkeypatch):
    # Every projection the score makes on a closed-loop rollout (route progress, lane
    # direction), compared with shapely's line_locate_point with ==.
    from dualad_cli.metrics import direction, progress
    from dualad_cli.metrics.score import score_rollout
    from dualad_cli.planners.base import PlannerContext, build_planner
    from dualad_cli.scenario.synth import generate_scenario
    from dualad_cli.sim.engine import rollout
    from dualad_cli.sim.state import Mode

    calls = []

    def checked(line_xy, points):
        got = locate_on_line(line_xy, points)
        line = np.asarray(line_xy, dtype=float).reshape(-1, 2)
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        ref = shapely.line_locate_point(shapely.LineString(line), shapely.points(pts))
        assert np.array_equal(got, ref)
        calls.append(len(got))
        return got

    monkeypatch.setattr(progress, "locate_on_line", checked)
    monkeypatch.setattr(direction, "locate_on_line", checked)
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    r = rollout(sc, build_planner("idm", PlannerContext(sc, mi)), mode=Mode.NON_REACTIVE,
                map_index=mi)
    score_rollout(r, mi)
    assert sum(calls) > 0
