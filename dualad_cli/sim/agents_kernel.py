"""Compiled per-step kernels of the reactive IDM agents (spec C.5), used by ``sim.agents``.

One call of ``step`` moves every live agent by one iteration: its leader over all obstacles
(ego, the other agents' headway-extended boxes, open-loop objects, RED stop lines on its route),
the IDM update, the new pose on the path, and the recorded box. Plain loops over agents x
obstacles x corridor points are what a compiled kernel does best: a step of ~10-50 agents is tens
of microseconds, where the same work as array operations costs a fixed ~100 us of dispatch.

The kernels are compiled once per machine (``cache=True`` stores the machine code next to this
file; numba writes the cache files atomically, so parallel test workers may share it).
``nogil=True`` lets rollouts in threads run side by side.

Conventions: positions and directions are complex numbers x + iy (a rotation is one
multiplication); paths are the agents' padded (K, G) rows flattened to (K * G,), ``off[a]`` the
flat index of row a's first point.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualad_cli.scenario.model import LightStatus

#: The only light status a stop line leads on (a compile-time constant of the kernels).
RED = int(LightStatus.RED)


@njit(cache=True, nogil=True)
def pose(progress, plen, resolution, off, imax, pzf, psf, phf, puf, seg_len, seg_dz,
         cz, u, heading, j_out, p_out, togo):
    """Centre pose of every agent at its progress clamped to its path (K,): ``cz`` complex,
    ``u`` = exp(i heading), ``heading`` (rad), flat segment index ``j_out``, clamped progress
    ``p_out`` and path left ``togo`` (m), all written in place. Paths are evenly resampled, so
    the segment index is a division, not a search."""
    for a in range(progress.size):
        p = min(progress[a], plen[a])
        j = min(int(p / resolution) + off[a], imax[a])
        f = (p - psf[j]) / seg_len[j]
        cz[a] = pzf[j] + f * seg_dz[j]
        heading[a] = phf[j]
        u[a] = puf[j]
        j_out[a] = j
        p_out[a] = p
        togo[a] = plen[a] - p


@njit(cache=True, nogil=True)
def _lead_gap(qz, qu, hl, hw, win, win_s, w, a_u, a_hw, a_togo, a_front):
    """Gap (m) from agent a's headway-extended front to an obstacle box (centre ``qz``, heading
    unit ``qu``, half length ``hl``, half width ``hw``) when the box meets a's corridor, else inf.

    The corridor is the window ``win[:w]`` (the agent's centre, then every corridor_stride-th
    path point ahead) of half width ``a_hw``, from arc length 0 to ``a_togo``. The box centre is
    projected onto the two segments around the nearest window point (on a smooth, evenly
    sampled path the nearest segment is one of them); the box's half extents along and across
    the path at that point decide whether it is inside, and the gap runs from the footprint's
    front to the box's nearest extent along the path."""
    near = 0
    best = math.inf
    for i in range(w):
        dz = win[i] - qz
        d2 = dz.real * dz.real + dz.imag * dz.imag
        if d2 < best:
            best, near = d2, i
    r_best = math.inf
    s_c = 0.0
    d_c = 0.0
    sg_best = 0j
    seg_best = 0.0
    for k in range(2):
        i0 = min(max(near - 1 + k, 0), w - 2)
        z0 = win[i0]
        sg = win[i0 + 1] - z0
        l2 = sg.real * sg.real + sg.imag * sg.imag
        r0 = qz - z0
        t = min(max((r0.real * sg.real + r0.imag * sg.imag) / max(l2, 1e-12), 0.0), 1.0)
        r = r0 - t * sg
        rr = r.real * r.real + r.imag * r.imag
        if rr < r_best:  # the first nearest wins
            r_best = rr
            seg = math.sqrt(l2)
            s_c = win_s[i0] + t * seg
            d_c = abs(r)
            sg_best, seg_best = sg, seg
    # Path direction at the projection (the agent's heading on a zero-length segment, which only
    # a path's clamped end has).
    if seg_best > 1e-9:
        pu = sg_best / seg_best
    else:
        pu = a_u
    rel = qu * pu.conjugate()  # exp(i (obstacle heading - path heading))
    cr, sr = abs(rel.real), abs(rel.imag)
    e_lon = hl * cr + hw * sr  # the box's half extent along the path
    e_lat = hl * sr + hw * cr  # and across it
    if d_c <= a_hw + e_lat and s_c + e_lon >= 0.0 and s_c - e_lon <= a_togo:
        return max(s_c - e_lon - a_front, 0.0)
    return math.inf


@njit(cache=True, nogil=True)
def leaders(ecz, eu, e_speed, e_hl, e_hw,
            cz, u, v, ext, half_l, half_w, togo, p, j, ilast, pzf, psf, win_offsets,
            t_ol, ol_z, ol_u, ol_valid, ol_hl, ol_hw,
            stop_s, status_row, route_slot, route_lit, prefilter, slack, gap, v_lead):
    """Lead gap minus l_rear (m) and lead speed (m/s) of every agent (spec C.5 step 3), written
    to ``gap`` and ``v_lead`` (K,).

    Obstacles in order: the ego box (centre ``ecz``, heading unit ``eu``) at this step, the
    other agents' headway-extended boxes from the previous step (box lengthened forward by the
    extension ``ext``), open-loop objects at the next step (row ``t_ol`` of ``ol_z``, ``ol_u``,
    ``ol_valid`` (T, L); sizes ``ol_hl``, ``ol_hw`` (L,); invalid ones skipped), then the RED
    stop lines of the route (``stop_s`` (K, R) arc lengths, NaN for lanes; their light status
    is ``status_row[route_slot]`` (K, R), the statuses at the next step). The nearest by gap wins,
    the first of equals (so an obstacle beats a stop line at the same gap, as in nuPlan's
    order). Without one, the free road: (remaining path - l_rear, 0).

    ``prefilter``: skip an obstacle whose centre lies farther from the corridor window's
    bounding box than half_w + its circumradius (+ ``slack``) along x or y. Such a box cannot
    pass the corridor test (its lateral half extent is at most its circumradius and the
    projection lies in the window's hull), so the leaders are those of testing every pair.
    """
    k = cz.size
    n_ol = ol_z.shape[1]
    h = win_offsets.size
    w = h + 1
    win = np.empty(w, dtype=np.complex128)
    win_s = np.empty(w)
    for a in range(k):
        # Corridor window: the centre at arc length 0, then every corridor_stride-th path point
        # ahead, clamped to the path's end.
        win[0] = cz[a]
        win_s[0] = 0.0
        xlo = xhi = cz[a].real
        ylo = yhi = cz[a].imag
        for i in range(h):
            q = min(j[a] + win_offsets[i], ilast[a])
            z = pzf[q]
            win[i + 1] = z
            win_s[i + 1] = psf[q] - p[a]
            xlo, xhi = min(xlo, z.real), max(xhi, z.real)
            ylo, yhi = min(ylo, z.imag), max(yhi, z.imag)
        a_u, a_hw, a_togo = u[a], half_w[a], togo[a]
        front = half_l[a] + ext[a]  # the headway-extended footprint's front
        best = math.inf
        best_speed = 0.0
        best_u = 1.0 + 0j
        for o in range(1 + k + n_ol):
            if o == 0:
                qz, qu, hl, hw, sp = ecz, eu, e_hl, e_hw, e_speed
            elif o <= k:
                b = o - 1
                if b == a:  # an agent is never its own leader
                    continue
                he = 0.5 * ext[b]
                qz, qu, hl, hw, sp = cz[b] + he * u[b], u[b], half_l[b] + he, half_w[b], v[b]
            else:
                c = o - 1 - k
                if not ol_valid[t_ol, c]:
                    continue
                qz, qu, hl, hw, sp = ol_z[t_ol, c], ol_u[t_ol, c], ol_hl[c], ol_hw[c], 0.0
            if prefilter:
                reach = a_hw + math.sqrt(hl * hl + hw * hw) + slack
                if (qz.real < xlo - reach or qz.real > xhi + reach
                        or qz.imag < ylo - reach or qz.imag > yhi + reach):
                    continue
            g = _lead_gap(qz, qu, hl, hw, win, win_s, w, a_u, a_hw, a_togo, front)
            if g < best:
                best, best_speed, best_u = g, sp, qu
        if route_lit:
            for r in range(stop_s.shape[1]):
                ahead = stop_s[a, r] - p[a]
                if status_row[route_slot[a, r]] == RED and ahead >= 0.0:
                    g = max(ahead - front, 0.0)
                    if g < best:
                        best, best_speed, best_u = g, 0.0, 1.0 + 0j
        if best == math.inf:
            gap[a] = togo[a] - half_l[a]
            v_lead[a] = 0.0
        else:
            gap[a] = best
            v_lead[a] = best_speed * (best_u * a_u.conjugate()).real


@njit(cache=True, nogil=True)
def idm(gap, v_lead, v, v_target, progress, ext, dt, s0, headway, accel_max, decel_max, exponent):
    """nuPlan's IDM policy with forward Euler, in place on ``v``, ``progress`` and the headway
    extension ``ext`` = v T (K,); progress moves with the old speed; v >= 0. ``gap`` is already
    gap - l_rear (m)."""
    root = 2.0 * math.sqrt(accel_max * decel_max)
    for a in range(v.size):
        va = v[a]
        s_star = s0 + va * headway + va * (va - v_lead[a]) / root
        s_gap = max(gap[a], s0)
        ratio = s_star / s_gap
        dv = accel_max * (1.0 - (va / v_target[a]) ** exponent - ratio * ratio)
        dv = min(max(dv, -decel_max), accel_max)
        progress[a] = progress[a] + va * dt
        nv = max(0.0, va + dt * dv)
        v[a] = nv
        ext[a] = nv * headway


@njit(cache=True, nogil=True)
def record(rec, valid, step, cols, cz, heading, u, v):
    """Write the agents' boxes at ``step`` into ``rec`` (S, 5, N) = x, y, heading, vx, vy and
    mark them in ``valid`` (S, N): path pose, velocity v (cos, sin) heading."""
    for a in range(cols.size):
        c = cols[a]
        vel = v[a] * u[a]
        rec[step, 0, c] = cz[a].real
        rec[step, 1, c] = cz[a].imag
        rec[step, 2, c] = heading[a]
        rec[step, 3, c] = vel.real
        rec[step, 4, c] = vel.imag
        valid[step, c] = True


@njit(cache=True, nogil=True)
def farthest(cz, ecz):
    """Largest distance (m) of an agent centre from the ego centre ``ecz``; 0 without agents."""
    d = 0.0
    for a in range(cz.size):
        d = max(d, abs(cz[a] - ecz))
    return d


@njit(cache=True, nogil=True)
def needs_route(togo, need):
    """True when some agent has less path left than it needs (its route is extended)."""
    for a in range(togo.size):
        if togo[a] < need[a]:
            return True
    return False


@njit(cache=True, nogil=True)
def project(xy, s, hd, n, lanes, points, s_out, hd_out):
    """Arc length (m) and nearest-segment heading (rad) of points (Q, 2), each projected onto
    the padded path ``lanes[q]`` of ``xy`` (L, G, 2), ``s``, ``hd`` (L, G) with ``n`` (L,)
    points, written to ``s_out`` and ``hd_out`` (Q,). ``Polyline.project``'s rule: every
    segment, parameter clamped, the first nearest wins."""
    for q in range(lanes.size):
        lane = lanes[q]
        px, py = points[q, 0], points[q, 1]
        best, bk, bt, bl2 = math.inf, 0, 0.0, 0.0
        for i in range(n[lane] - 1):
            ax, ay = xy[lane, i, 0], xy[lane, i, 1]
            bx, by = xy[lane, i + 1, 0] - ax, xy[lane, i + 1, 1] - ay
            l2 = max(bx * bx + by * by, 1e-12)
            t = min(max(((px - ax) * bx + (py - ay) * by) / l2, 0.0), 1.0)
            dx, dy = px - (ax + t * bx), py - (ay + t * by)
            d2 = dx * dx + dy * dy
            if d2 < best:
                best, bk, bt, bl2 = d2, i, t, l2
        s_out[q] = s[lane, bk] + bt * math.sqrt(bl2)
        hd_out[q] = hd[lane, bk]
