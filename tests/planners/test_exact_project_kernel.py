"""Lattice-IDM's compiled corridor projection (``exact_project_kernel``) is bit for bit the numpy
code it replaced, kept here verbatim: ``Polyline.project`` + ``route.extend_ends`` (the former
``ExactProjector.project_complex``) and ``idm._project_ego_and_agents_numpy`` with its
``strip_extent`` and ``_record``. Compared with ``==`` (NaN equal to NaN), on random points and at
every step of closed-loop Lattice-IDM rollouts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.geometry import Polyline
from dualad_cli.planners import lattice_idm
from dualad_cli.planners.idm import _IS_STATIC, CorridorObstacles, project_ego_and_agents
from dualad_cli.planners.lattice_idm import LatticeIDMPlanner
from dualad_cli.planners.parts.exact_project_kernel import project_on_path, project_plain
from dualad_cli.planners.parts.route import ExactProjector
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode

# ---------------------------------------------------------------- the numpy code, verbatim


def polyline_project(self, points):
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    ax, ay = self.xy[:-1, 0], self.xy[:-1, 1]
    bx, by = self.xy[1:, 0] - ax, self.xy[1:, 1] - ay
    seg_len2 = np.maximum(bx * bx + by * by, 1e-12)
    dx = pts[:, :1] - ax
    dy = pts[:, 1:] - ay
    t = (dx * bx + dy * by) / seg_len2
    np.clip(t, 0.0, 1.0, out=t)
    ex = dx - t * bx
    ey = dy - t * by
    dist2 = ex * ex + ey * ey
    k = np.argmin(dist2, axis=1)
    rows = np.arange(len(pts))
    tk = t[rows, k]
    s = self.s[k] + tk * np.sqrt(seg_len2[k])
    rx, ry = ex[rows, k], ey[rows, k]
    cross = bx[k] * ry - by[k] * rx
    d = np.sign(cross) * np.sqrt(dist2[rows, k])
    return s, d, k


def extend_ends(path, z, s, d):
    for end, seg in ((0.0, 0), (path.length, len(path.xy) - 2)):
        at = np.abs(s - end) < 1e-9
        if not at.any():
            continue
        u = complex(*(path.xy[seg + 1] - path.xy[seg]))
        u /= abs(u) if abs(u) > 0 else 1.0
        rel = (z[at] - complex(*path.xy[0 if seg == 0 else -1])) * u.conjugate()
        s[at], d[at] = end + rel.real, rel.imag


def numpy_project_complex(path, z):
    s, d, k = polyline_project(path, np.column_stack([z.real, z.imag]))
    extend_ends(path, z, s, d)
    return s, d, path.heading[k]


_NEXT_CORNER = np.array([1, 2, 3, 0])
_CORNER_LON = np.array([1.0, -1.0, -1.0, 1.0])
_CORNER_LAT = np.array([1.0, 1.0, -1.0, -1.0])


def strip_extent(s, d, half_width):
    bad = ~np.isfinite(d).all(1)
    if bad.any():
        s, d = np.where(bad[:, None], 0.0, s), np.where(bad[:, None], 1e9, d)
    dd = d[:, _NEXT_CORNER] - d
    ds = s[:, _NEXT_CORNER] - s
    safe = np.where(dd == 0.0, np.nan, dd)
    t_hi = (half_width - d) / safe
    t_lo = (-half_width - d) / safe
    cand = np.hstack([s, s + t_hi * ds, s + t_lo * ds])
    ok = np.hstack([np.abs(d) <= half_width, (t_hi >= 0.0) & (t_hi <= 1.0),
                    (t_lo >= 0.0) & (t_lo <= 1.0)])
    return np.where(ok, cand, np.inf).min(1), np.where(ok, cand, -np.inf).max(1)


def numpy_project_ego_and_agents(path, agents, center, radius, half_width, out, keep_corners=False):
    zc = complex(center[0], center[1])
    z = agents.x + 1j * agents.y
    near = np.flatnonzero(np.abs(z - zc) < radius)
    if near.size == 0:
        return float(numpy_project_complex(path, np.array([zc]))[0][0])
    local = (agents.length[near, None] * (0.5 * _CORNER_LON)
             + 1j * (agents.width[near, None] * (0.5 * _CORNER_LAT)))
    corners = z[near, None] + np.exp(1j * agents.heading[near])[:, None] * local  # (K, 4)
    pts = np.empty(4 * near.size + 1, complex)
    pts[0] = zc
    pts[1:] = corners.ravel()
    s, d, _ = numpy_project_complex(path, pts)
    p0 = float(s[0])
    s, d = s[1:].reshape(-1, 4), d[1:].reshape(-1, 4)
    meets = (d.min(1) <= half_width) & (d.max(1) >= -half_width)
    if not meets.any():
        return p0
    idx = near[meets]
    s_lo, s_hi = strip_extent(s[meets], d[meets], half_width)
    hit = np.isfinite(s_lo)
    boxes = (s[meets][hit], d[meets][hit], corners[meets][hit]) if keep_corners else None
    _record(out, agents, idx[hit], s_lo[hit], s_hi[hit], boxes)
    return p0


def _record(out, agents, idx, s_lo, s_hi, boxes):
    speed = np.where(_IS_STATIC[agents.kind[idx]], 0.0, np.hypot(agents.vx[idx], agents.vy[idx]))
    rows = np.arange(len(idx))
    if boxes is None:
        none = np.full(len(idx), -1, np.int64)
        out.store(s_lo, s_hi, speed, agents.heading[idx], none, none)
        return
    sm, dm, world = boxes
    ext = s_lo - sm.min(1)
    tilted = ext > 1e-9
    out.store(s_lo, s_hi, speed, agents.heading[idx], np.where(tilted, rows, -1), rows)
    out.frenet, out.world_corners = (sm, dm), world
    if tilted.any():
        out.reach = float(ext[tilted].max())


# ---------------------------------------------------------------- comparisons


def same_array(a, b) -> bool:
    """Equal shapes, dtypes and values (NaN equal to NaN); -0.0 and 0.0 told apart."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind in "fc":
        return bool(np.all((a == b) | (np.isnan(a) & np.isnan(b)))
                    and np.array_equal(np.signbit(a.real), np.signbit(b.real))
                    and np.array_equal(np.signbit(np.imag(a)), np.signbit(np.imag(b))))
    return np.array_equal(a, b)


def assert_same_obstacles(got: CorridorObstacles, want: CorridorObstacles) -> None:
    for f in ("s_lo", "s_hi", "speed", "heading", "corners", "world"):
        g, w = getattr(got, f), getattr(want, f)
        assert type(g) is type(w), f
        assert same_array(g, w), f
    assert got.reach == want.reach
    assert (got.frenet is None) == (want.frenet is None)
    if want.frenet is not None:
        assert same_array(got.frenet[0], want.frenet[0]) and same_array(got.frenet[1], want.frenet[1])
        assert same_array(got.world_corners, want.world_corners)


def random_paths():
    rng = np.random.default_rng(1)
    out = [Polyline.from_xy(np.column_stack([np.arange(50.0), np.zeros(50)])),
           Polyline.from_xy(np.array([[0.0, 0.0], [1.0, 0.0]])),
           Polyline.from_xy(np.array([[3.0, 4.0]])),  # one point: a 1 mm stub
           Polyline.from_xy(np.array([[0.0, 0.0], [0.0, 1e-7], [5.0, 5.0], [5.0, -5.0]]))]
    for n in (3, 20, 130):
        out.append(Polyline.from_xy(np.cumsum(rng.normal(0.0, 1.5, (n, 2)), 0)))
    # A U-turn: points between the legs are equally near both (the first segment wins).
    out.append(Polyline.from_xy(np.concatenate([np.column_stack([np.arange(0.0, 60.0), np.zeros(60)]),
                                                np.column_stack([np.arange(59.0, -1.0, -1.0), np.full(60, 2.0)])])))
    # A long spiral (pruned blocks on every side).
    a = np.linspace(0.0, 6 * np.pi, 700)
    out.append(Polyline.from_xy(np.column_stack([(5 + 2 * a) * np.cos(a), (5 + 2 * a) * np.sin(a)])))
    # A curved path at 1 m as Lattice's IDM path, far from the origin.
    a = np.linspace(0.0, 2.0, 121)
    out.append(Polyline.from_xy(np.column_stack([664400.0 + 60 * np.cos(a), 3997000.0 + 60 * np.sin(a)])))
    return out


@pytest.mark.parametrize("path", random_paths())
def test_project_on_path_is_polyline_project_and_extend_ends(path):
    """Random points around the path, its vertices, points behind and beyond both ends (on the
    axis, where d is +-0), equidistant points, and NaN."""
    rng = np.random.default_rng(2)
    lo, hi = path.xy.min(0) - 10.0, path.xy.max(0) + 10.0
    xy = [rng.uniform(lo, hi, (400, 2)), path.xy, 0.5 * (path.xy[1:] + path.xy[:-1])]
    for a, b in ((0, 1), (-1, -2)):
        u = path.xy[a] - path.xy[b]
        xy.append(path.xy[a] + np.outer([0.0, 1e-10, 0.5, 3.0, 40.0], u))
        xy.append(path.xy[a] + np.outer([0.5, 3.0], u) + [[0.0, 1.0], [-1.0, 0.0]])
    xy.append(np.array([[np.nan, 0.0], [0.0, np.nan], [np.inf, 0.0], [1e300, -1e300]]))
    xy.append(np.column_stack([rng.uniform(-1.0, 61.0, 200), np.full(200, 1.0)]))  # the U's middle
    pts = np.concatenate(xy)
    z = pts[:, 0] + 1j * pts[:, 1]
    with np.errstate(all="ignore"):
        want = numpy_project_complex(path, z.copy())
    got = ExactProjector(path).project_complex(z)
    for g, w in zip(got, want):
        assert same_array(g, w)
    s, d, k = np.empty(z.size), np.empty(z.size), np.empty(z.size, np.int64)
    project_on_path(path.xy, path.s, z, s, d, k)
    assert same_array(s, want[0]) and same_array(d, want[1])
    # Without the end extension: Polyline.project itself (Frenetix-style's far corners).
    with np.errstate(all="ignore"):
        plain = path.project(pts)
    project_plain(path.xy, path.s, z, s, d, k)
    assert same_array(s, plain[0]) and same_array(d, plain[1]) and same_array(k, plain[2])
    assert not same_array(s, want[0])  # the points beyond the ends tell the two apart


class Agents:
    """An ``AgentsView``'s fields for the corridor projection."""

    def __init__(self, x, y, heading, length, width, vx, vy, kind):
        self.x, self.y, self.heading, self.length, self.width = x, y, heading, length, width
        self.vx, self.vy, self.kind = vx, vy, kind


def compare(path, agents, center, radius, half_width) -> int:
    """Both codes with and without corners; returns the boxes recorded."""
    count = 0
    for keep in (False, True):
        got, want = CorridorObstacles(), CorridorObstacles()
        g = project_ego_and_agents(ExactProjector(path), agents, center, radius, half_width, got, keep)
        w = numpy_project_ego_and_agents(path, agents, center, radius, half_width, want, keep)
        assert g == w or (math.isnan(g) and math.isnan(w))
        assert_same_obstacles(got, want)
        count += len(want.s_lo)
    return count


def test_random_boxes_around_random_paths_are_recorded_as_numpy_did():
    """Boxes of every heading across, along and beyond the ends of paths, some touching the strip
    edge; no box, all far, and centres exactly on the radius (numpy's abs decides)."""
    rng = np.random.default_rng(3)
    recorded = 0
    for path in random_paths():
        for trial in range(20):
            n = int(rng.integers(0, 40))
            base = path.xy[rng.integers(0, len(path.xy), n)]
            x, y = base[:, 0] + rng.normal(0, 3, n), base[:, 1] + rng.normal(0, 3, n)
            heading = rng.uniform(-np.pi, np.pi, n)
            if trial % 4 == 0:
                heading[: n // 2] = np.round(heading[: n // 2] / (np.pi / 2)) * (np.pi / 2)
            agents = Agents(x, y, heading, rng.uniform(0.5, 6, n), rng.uniform(0.5, 2.5, n),
                            rng.normal(0, 3, n), rng.normal(0, 3, n), rng.integers(0, 4, n))
            center = tuple(path.xy[int(rng.integers(0, len(path.xy)))] + rng.normal(0, 1, 2))
            radii = [50.0, 5.0]
            if n:
                radii.append(float(np.abs(x + 1j * y - complex(*center))[n // 2]))
            for radius in radii:
                recorded += compare(path, agents, center, radius, float(rng.choice([0.5, 1.0, 1.1])))
    assert recorded > 500


@pytest.mark.parametrize("scenario_type", ["near_multiple_vehicles", "blocked_lane", "changing_lane",
                                           "starting_left_turn", "pedestrian_behind_parked_vehicle",
                                           "stopping_with_lead"])
def test_corridor_projection_of_every_rollout_step_is_the_numpy_code(scenario_type, monkeypatch):
    """Every step of a closed-loop Lattice-IDM rollout: its IDM path and agents, at the planner's
    radius and at one equal to numpy's distance of an agent's centre."""
    steps, recorded = [], []

    def checked(projector, agents, center, radius, half_width, out, keep_corners=False):
        dist = np.abs(agents.x + 1j * agents.y - complex(*center))
        radii = [radius] + ([float(dist[len(dist) // 2])] if len(dist) else [])
        for r in radii:
            recorded.append(compare(projector.path, agents, center, r, half_width))
        steps.append(1)
        return project_ego_and_agents(projector, agents, center, radius, half_width, out, keep_corners)

    monkeypatch.setattr(lattice_idm, "project_ego_and_agents", checked)
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    rollout(sc, LatticeIDMPlanner(sc, mi), mode=Mode.NON_REACTIVE, map_index=mi)
    assert len(steps) >= sc.num_steps - 1 and sum(recorded) > 0
