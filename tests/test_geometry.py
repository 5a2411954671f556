"""Shared planar geometry: box corners, angles, polylines and their Frenet projection."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from dualad_cli.geometry import (
    Polyline,
    box_corners,
    box_polygons,
    resample_polyline,
    unwrap_angle,
    wrap_angle,
)


def test_box_corners_follow_nuplan_order_front_left_first():
    c = box_corners(10.0, 5.0, math.pi / 2, 4.0, 2.0)  # facing +y
    # FL, RL, RR, FR: front is +y, left is -x.
    assert c == pytest.approx(np.array([[9.0, 7.0], [9.0, 3.0], [11.0, 3.0], [11.0, 7.0]]))


def test_box_polygons_have_the_box_area_and_broadcast():
    polys = box_polygons(np.zeros(3), np.arange(3.0), 0.3, 4.5, np.array([2.0, 1.0, 0.5]))
    assert shapely.area(polys) == pytest.approx([9.0, 4.5, 2.25])


def test_wrap_angle_maps_into_half_open_interval():
    assert wrap_angle(np.array([math.pi, -math.pi, 3 * math.pi, 0.5])) == pytest.approx(
        [-math.pi, -math.pi, -math.pi, 0.5])


def test_unwrap_keeps_successive_differences_within_pi():
    a = wrap_angle(np.linspace(0, 6 * math.pi, 50))
    u = unwrap_angle(a)
    assert np.abs(np.diff(u)).max() < math.pi
    assert u[-1] == pytest.approx(6 * math.pi)


def test_polyline_interpolates_pose_and_clips_to_its_ends():
    line = Polyline.from_xy(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]))
    assert line.length == pytest.approx(20.0)
    assert line.interpolate([-5.0, 5.0, 15.0, 99.0]) == pytest.approx(
        np.array([[0, 0, 0], [5, 0, 0], [10, 5, math.pi / 2], [10, 10, math.pi / 2]]))


def test_polyline_drops_repeated_points():
    line = Polyline.from_xy(np.array([[0.0, 0.0], [0.0, 0.0], [3.0, 4.0]]))
    assert len(line.xy) == 2 and line.length == pytest.approx(5.0)


def test_projection_signs_left_positive_and_clamps_before_the_start():
    line = Polyline.from_xy(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]))
    s, d, k = line.project(np.array([[5.0, 1.0], [11.0, 5.0], [-1.0, -1.0]]))
    assert s == pytest.approx([5.0, 15.0, 0.0])
    assert d == pytest.approx([1.0, -1.0, -math.sqrt(2.0)])
    assert list(k) == [0, 1, 0]


def _brute_force(line: Polyline, p: np.ndarray) -> tuple[float, float]:
    """Nearest point over all segments, one at a time (the reference's Frenet helper)."""
    best = (math.inf, 0.0, 0.0)
    for i in range(len(line.xy) - 1):
        a, b = line.xy[i], line.xy[i + 1]
        ab = b - a
        t = min(1.0, max(0.0, float(np.dot(p - a, ab) / np.dot(ab, ab))))
        q = a + t * ab
        dist = float(np.hypot(*(p - q)))
        if dist < best[0]:
            side = np.sign(ab[0] * (p - q)[1] - ab[1] * (p - q)[0])
            best = (dist, line.s[i] + t * float(np.hypot(*ab)), side * dist)
    return best[1], best[2]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_vectorised_projection_matches_the_segment_by_segment_definition(seed):
    rng = np.random.default_rng(seed)
    xy = np.cumsum(rng.normal(size=(12, 2)) * 5.0, axis=0)
    line = Polyline.from_xy(xy)
    pts = rng.uniform(xy.min(0) - 10, xy.max(0) + 10, size=(7, 2))
    s, d, _ = line.project(pts)
    for j, p in enumerate(pts):
        s_ref, d_ref = _brute_force(line, p)
        assert abs(d[j]) == pytest.approx(abs(d_ref), abs=1e-9)
        # On a tie between two segments either answer is right; compare the distances then.
        if s[j] != pytest.approx(s_ref, abs=1e-6):
            assert np.hypot(*(line.interpolate(s[j])[:2] - p)) == pytest.approx(abs(d_ref), abs=1e-9)


def test_resample_keeps_the_ends_and_spacing():
    out = resample_polyline(np.array([[0.0, 0.0], [10.0, 0.0]]), 3.0)
    assert out[0] == pytest.approx([0, 0]) and out[-1] == pytest.approx([10, 0])
    assert np.diff(out[:, 0]).max() <= 3.0
