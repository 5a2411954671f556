"""Oriented-box overlap by the separating-axis theorem, vectorised over box pairs.

Two rectangles overlap (touching counts, as shapely's ``intersects``) unless one of the four
edge directions separates their projections. TTC tests thousands of box pairs per rollout, so
this stays in numpy instead of building shapely polygons for every future step.
"""

from __future__ import annotations

import numpy as np


def box_axes(corners: np.ndarray) -> np.ndarray:
    """Unit edge directions of rectangles (P, 4, 2) -> (P, 2, 2): FL->RL and RL->RR."""
    e = np.stack([corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 1]], 1)
    n = np.hypot(e[..., 0], e[..., 1])[..., None]
    return e / np.where(n > 0, n, 1.0)


def _project(corners: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of corners (P, 4, 2) projected on axes (P, A, 2) -> (P, A) each."""
    p = (corners[:, None, :, 0] * axes[:, :, None, 0] + corners[:, None, :, 1] * axes[:, :, None, 1])
    return p.min(-1), p.max(-1)


def overlap_offsets(a: np.ndarray, b: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Whether rectangle ``a`` overlaps rectangle ``b`` moved by each shift.

    ``a``, ``b``: corners (P, 4, 2); ``shifts``: (P, J, 2) translations of ``b``.
    Returns (P, J) bool. One projection per axis and corner; a shift is then a dot product.
    """
    axes = np.concatenate([box_axes(a), box_axes(b)], axis=1)  # (P, 4, 2)
    a_lo, a_hi = _project(a, axes)
    b_lo, b_hi = _project(b, axes)
    ds = shifts[:, :, None, 0] * axes[:, None, :, 0] + shifts[:, :, None, 1] * axes[:, None, :, 1]
    sep = (b_lo[:, None] + ds > a_hi[:, None]) | (b_hi[:, None] + ds < a_lo[:, None])
    return ~sep.any(-1)


def overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether rectangles a[i] and b[i] overlap; corners (P, 4, 2) -> (P,) bool."""
    axes = np.concatenate([box_axes(a), box_axes(b)], axis=1)
    a_lo, a_hi = _project(a, axes)
    b_lo, b_hi = _project(b, axes)
    return ~((b_lo > a_hi) | (b_hi < a_lo)).any(-1)


def circles_may_touch(ca: np.ndarray, ra: np.ndarray, cb: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Bounding-circle pre-check (nuPlan's in_collision does the same): centres (P, 2), radii (P,)."""
    d = ca - cb
    return d[:, 0] ** 2 + d[:, 1] ** 2 <= (ra + rb) ** 2
