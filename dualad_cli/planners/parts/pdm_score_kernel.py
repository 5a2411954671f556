"""Compiled array glue of the PDM scorer (``pdm_scorer.PDMScorer.score``).

``score`` starts from the proposals' rear-axle poses (P, T) and needs the box centres, the four
corners of every box and the rear axles as (P, T, 2) / (P, T, 4, 2) arrays: in numpy that is a
dozen broadcast products, sums and stacks per call. ``ego_boxes`` writes all three in one pass
with the same float operations in the same order (``geometry.box_corners``: corner = centre +
lon * cos - lat * sin, centre + lon * sin + lat * cos; centre = rear axle + d * cos, + d * sin),
from numpy's cos and sin of the headings. ``tests/planners/test_pdm_kernels.py`` compares it with
``==``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def ego_boxes(x, y, c, s, d, length, width, center, corners, rear):
    """Rear axles ``x``, ``y`` (P, T) (m), cos and sin of the headings ``c``, ``s`` (P, T), rear
    axle to centre ``d``, box ``length`` x ``width`` (m): ``center`` (P, T, 2) x + d c, y + d s;
    ``corners`` (P, T, 4, 2) FL, RL, RR, FR (``geometry.box_corners``); ``rear`` (P, T, 2)."""
    hl, hw = length / 2.0, width / 2.0
    lon = (hl, -hl, -hl, hl)
    lat = (hw, hw, -hw, -hw)
    for p in range(x.shape[0]):
        for t in range(x.shape[1]):
            cs, sn = c[p, t], s[p, t]
            cx = x[p, t] + d * cs
            cy = y[p, t] + d * sn
            center[p, t, 0], center[p, t, 1] = cx, cy
            rear[p, t, 0], rear[p, t, 1] = x[p, t], y[p, t]
            for k in range(4):
                corners[p, t, k, 0] = cx + lon[k] * cs - lat[k] * sn
                corners[p, t, k, 1] = cy + lon[k] * sn + lat[k] * cs


@njit(cache=True, nogil=True)
def ttc_centres(x, y, v, c, s, tau, d, heading, cx, cy, hd):
    """The time-to-collision check's projected boxes: for every state (p, t) of the rear axles
    ``x``, ``y``, speeds ``v``, cos and sin ``c``, ``s`` and ``heading`` (P, T), and every
    look-ahead ``tau[k]`` (K,) (s), column t K + k of ``cx``, ``cy`` (P, T K) the box centre
    (x + (tau v) c) + d c, (y + (tau v) s) + d s and of ``hd`` the heading (``_ttc``'s
    broadcast operations, in their order)."""
    num_k = tau.size
    for p in range(x.shape[0]):
        for t in range(x.shape[1]):
            cs, sn = c[p, t], s[p, t]
            for k in range(num_k):
                tv = tau[k] * v[p, t]
                j = t * num_k + k
                cx[p, j] = (x[p, t] + tv * cs) + d * cs
                cy[p, j] = (y[p, t] + tv * sn) + d * sn
                hd[p, j] = heading[p, t]


@njit(cache=True, nogil=True)
def oncoming_runs(center, oncoming, out):
    """``PDMScorer._direction``'s longest run of oncoming progress (m) per proposal into ``out``
    (P,): box centres ``center`` (P, T, 2), flags ``oncoming`` (P, T). The numpy operations in
    their order: step lengths hypot(diff) (libm's hypot, numpy's too), the running sum of the
    flagged steps from the second state on, the running maximum of its value at unflagged
    steps, the largest difference; NaN propagates as numpy's cumsum, maximum and max do; 0
    with fewer than two states."""
    for p in range(center.shape[0]):
        total = 0.0
        base = -np.inf
        best = -np.inf
        nan = False
        for t in range(1, center.shape[1]):
            on = oncoming[p, t]
            if on:
                total += np.hypot(center[p, t, 0] - center[p, t - 1, 0], center[p, t, 1] - center[p, t - 1, 1])
            b = 0.0 if on else total
            if np.isnan(b) or np.isnan(base):
                base = np.nan
            elif t == 1 or b > base:
                base = b
            run = total - base
            if np.isnan(run):
                nan = True
            elif run > best:
                best = run
        out[p] = np.nan if nan else (best if center.shape[1] > 1 else 0.0)
