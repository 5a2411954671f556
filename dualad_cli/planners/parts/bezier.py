"""Cubic Bezier connectors between poses, the lattice planner's lane-change primitive.

GameFormer's state-lattice planner (used by DualAD's Lattice-IDM) joins the ego pose to a target
pose on a lane with a 4-point cubic Bezier whose inner control points lie one third of the chord
along each pose's heading, so the connector leaves and arrives tangentially.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from dualad_cli.planners.parts import lattice_kernel


@lru_cache(maxsize=64)
def _bernstein(num: int) -> tuple[np.ndarray, ...]:
    """The cubic Bernstein weights (num, 1) each at num parameters evenly in [0, 1] (read-only;
    the lattice asks for the same few counts at every step)."""
    t = np.linspace(0.0, 1.0, num)[:, None]
    u = 1.0 - t
    b = (u ** 3, 3 * u * u * t, 3 * u * t * t, t ** 3)
    for w in b:
        w.flags.writeable = False
    return b


def cubic_bezier(start: np.ndarray, end: np.ndarray, num: int) -> np.ndarray:
    """Points (num, 2) of the cubic Bezier from pose ``start`` to pose ``end`` (x, y, heading).

    Control distance = chord / 3 (GameFormer ``bezier_path.py``). ``start`` and ``end`` may carry
    leading batch dimensions (..., 3); the result is then (..., num, 2).
    """
    start, end = np.asarray(start, float), np.asarray(end, float)
    chord = np.hypot(end[..., 0] - start[..., 0], end[..., 1] - start[..., 1])[..., None]
    c = chord / 3.0
    p0 = start[..., :2]
    p3 = end[..., :2]
    p1 = p0 + c * np.stack([np.cos(start[..., 2]), np.sin(start[..., 2])], -1)
    p2 = p3 - c * np.stack([np.cos(end[..., 2]), np.sin(end[..., 2])], -1)
    b = _bernstein(num)
    return (b[0] * p0[..., None, :] + b[1] * p1[..., None, :] + b[2] * p2[..., None, :]
            + b[3] * p3[..., None, :])


@lru_cache(maxsize=16)
def _bernstein_table(nums: tuple[int, ...]) -> tuple[np.ndarray, dict[int, int]]:
    """The weights of ``_bernstein(n)`` for the counts ``nums`` side by side, (4, sum nums)
    (read-only), and each count's first column."""
    cols, first, at = [], {}, 0
    for n in nums:
        first[n] = at
        cols.append(np.vstack([w[:, 0] for w in _bernstein(n)]))
        at += n
    table = np.ascontiguousarray(np.hstack(cols))
    table.flags.writeable = False
    return table, first


def cubic_beziers_ragged(start: np.ndarray, ends: np.ndarray, nums: list[int]) -> list[np.ndarray]:
    """``cubic_bezier(start, ends[r], nums[r])`` for one start pose (3,) and R end poses (R, 3),
    each with its own point count: R arrays (nums[r], 2), bitwise the same (one compiled call:
    ``lattice_kernel.bezier_points_ragged``; the arrays are views of one buffer)."""
    if not len(nums):
        return []
    start, ends = np.asarray(start, float), np.asarray(ends, float)
    table, first = _bernstein_table(tuple(sorted(set(nums))))
    num = np.array(nums, np.int64)
    stops = np.cumsum(num)
    out = np.empty((int(stops[-1]), 2))
    lattice_kernel.bezier_points_ragged(
        float(start[0]), float(start[1]), float(np.cos(start[2])), float(np.sin(start[2])),
        ends[:, 0].copy(), ends[:, 1].copy(), np.cos(ends[:, 2]), np.sin(ends[:, 2]), table,
        np.array([first[n] for n in nums], np.int64), num, stops - num, out)
    return [out[b - n:b] for n, b in zip(nums, stops.tolist())]


def discrete_curvature(xy: np.ndarray) -> np.ndarray:
    """|curvature| (1/m) at the inner points of polylines (..., P, 2): heading change per metre.

    Shape (..., P - 2). Zero-length steps give 0 rather than a division by zero.
    """
    d = np.diff(xy, axis=-2)
    heading = np.arctan2(d[..., 1], d[..., 0])
    dh = np.abs((np.diff(heading, axis=-1) + np.pi) % (2 * np.pi) - np.pi)
    step = np.hypot(d[..., 0], d[..., 1])
    ds = 0.5 * (step[..., 1:] + step[..., :-1])
    return np.where(ds > 1e-9, dh / np.where(ds > 1e-9, ds, 1.0), 0.0)
