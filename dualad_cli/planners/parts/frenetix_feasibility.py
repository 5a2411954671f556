"""Feasibility of the Frenetix-style samples: what the road and the vehicle allow.

Built once per job from the route path (``lateral_extent``, ``direction_extent``,
``curve_speed_profile``, ``DrivableRaster``, bundled in ``RoadCheck``) and evaluated every step on
the samples: the longitudinal limits per profile (``longitudinal_feasible``), the Cartesian speed,
curvature and yaw rate of the poses (``cartesian_feasible``), and the box corners on the drivable
raster with the centre out of oncoming lanes (``RoadCheck.bad_steps``). Shapes: P path vertices,
L samples, K time steps; SI units, headings in rad.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import shapely

from dualad_cli.geometry import Polyline
from dualad_cli.planners.parts import frenetix_eval_kernel as eval_kernel
from dualad_cli.planners.parts import frenetix_kernel as kernel
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import VehicleParams

if TYPE_CHECKING:
    from dualad_cli.planners.frenetix import FrenetixConfig


def lateral_extent(path: Polyline, drivable: shapely.Geometry, step: float, reach: float) -> np.ndarray:
    """Drivable lateral interval [d_right, d_left] (m) at every path vertex, shape (P, 2).

    Probes offsets -reach .. reach every ``step`` along each vertex's normal (one vectorised
    ``contains_xy``) and keeps the contiguous run around d = 0 (the path itself counts as drivable).
    """
    offs = np.arange(-reach, reach + 1e-9, step)
    normal = np.stack([-np.sin(path.heading), np.cos(path.heading)], -1)
    pts = path.xy[:, None, :] + offs[None, :, None] * normal[:, None, :]
    inside = shapely.contains_xy(drivable, pts[..., 0], pts[..., 1])
    zero = int(np.argmin(np.abs(offs)))
    inside[:, zero] = True
    # Walk outwards from d = 0: the first outside probe on each side ends the run.
    right = inside[:, :zero + 1][:, ::-1]
    left = inside[:, zero:]
    n_r = np.where(right.all(1), right.shape[1], np.argmin(right, 1))
    n_l = np.where(left.all(1), left.shape[1], np.argmin(left, 1))
    return np.stack([offs[zero - n_r + 1], offs[zero + n_l - 1]], -1)


def _contiguous_run(inside: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """[d_lo, d_hi] (P, 2) of the run of True probes (P, O) around offset 0 (forced True)."""
    zero = int(np.argmin(np.abs(offs)))
    inside = inside.copy()
    inside[:, zero] = True
    right = inside[:, :zero + 1][:, ::-1]
    left = inside[:, zero:]
    n_r = np.where(right.all(1), right.shape[1], np.argmin(right, 1))
    n_l = np.where(left.all(1), left.shape[1], np.argmin(left, 1))
    return np.stack([offs[zero - n_r + 1], offs[zero + n_l - 1]], -1)


def direction_extent(path: Polyline, map_index: MapIndex, step: float, reach: float,
                     max_deviation: float, max_connector_deviation: float | None = None) -> np.ndarray:
    """Lateral interval [d_right, d_left] (m) at every path vertex, shape (P, 2), in which no
    oncoming lane lies.

    A probe on a vertex's normal is oncoming when it lies in some lane and every lane containing
    it runs more than ``max_deviation`` off the path's heading there (on a wide road surface the
    drivable area alone would let a sample offset into the lanes of the other direction). Probes
    in no lane are fine here (the drivable-area check judges them). One spatial-index query and
    one vectorised baseline projection for all probes; built once per job.
    """
    if max_connector_deviation is None:
        max_connector_deviation = max_deviation
    offs = np.arange(-reach, reach + 1e-9, step)
    normal = np.stack([-np.sin(path.heading), np.cos(path.heading)], -1)
    pts = (path.xy[:, None, :] + offs[None, :, None] * normal[:, None, :]).reshape(-1, 2)
    hdg = np.repeat(path.heading, offs.size)
    points = shapely.points(pts)
    hit_pt, hit_lane = map_index.points_within_lanes(points)
    in_lane = np.zeros(len(pts), bool)
    agrees = np.zeros(len(pts), bool)
    if hit_pt.size:
        # The lane's direction at the probe: the chord over half a metre ahead (behind at its
        # end), as shapely's line_locate_point and line_interpolate_point on the baseline give
        # it (compiled: ``frenetix_kernel.lane_chords``).
        verts = [b.xy for b in map_index.baselines]
        first = np.concatenate([[0], np.cumsum([len(v) for v in verts])]).astype(np.int64)
        vx = np.ascontiguousarray(np.concatenate([v[:, 0] for v in verts]), float)
        vy = np.ascontiguousarray(np.concatenate([v[:, 1] for v in verts]), float)
        chord = np.empty((hit_pt.size, 4))
        kernel.lane_chords(vx, vy, first, hit_lane.astype(np.int64), pts[hit_pt, 0].copy(),
                           pts[hit_pt, 1].copy(), 0.5, chord)
        p0, p1 = chord[:, :2], chord[:, 2:]
        lane_hd = np.arctan2(p1[:, 1] - p0[:, 1], p1[:, 0] - p0[:, 0])
        dev = np.abs(np.remainder(lane_hd - hdg[hit_pt] + math.pi, 2.0 * math.pi) - math.pi)
        # Connectors cross each other inside intersections: a connector makes a probe oncoming
        # only when it runs against the path (beyond max_connector_deviation), a lane proper
        # already beyond max_deviation; any agreeing lane or connector containing it clears it.
        conn = map_index.is_connector[hit_lane]
        against = np.where(conn, dev > max_connector_deviation, dev > max_deviation)
        in_lane[hit_pt[against]] = True
        agrees[hit_pt[dev <= max_deviation]] = True
    ok = (~in_lane | agrees).reshape(len(path.xy), offs.size)
    return _contiguous_run(ok, offs)


def curve_speed_profile(path: Polyline, cfg: "FrenetixConfig") -> np.ndarray:
    """Highest speed (m/s) at every path vertex, shape (P,), from which the ego can slow at
    ``curve_decel`` to the curve speed of every vertex ahead.

    The samples only look 3 s ahead and the yaw-rate feasibility then leaves only those that
    drift to the outside of a turn taken too fast; anticipating the curve keeps them on it.
    v_c(s) = min(sqrt(a_lat / kappa), omega_max / kappa); the profile is
    v(s)^2 = min over s' >= s of v_c(s')^2 + 2 b (s' - s), a reversed running minimum.
    """
    hd = np.unwrap(path.heading)
    kappa = np.abs(np.gradient(hd, path.s)) if len(hd) > 1 else np.zeros(len(hd))
    spacing = float(np.mean(np.diff(path.s))) if len(hd) > 1 else 1.0
    win = max(1, int(round(cfg.curvature_window / max(spacing, 1e-6))))
    kappa = np.convolve(kappa, np.ones(win) / win, mode="same")
    kappa = np.maximum(kappa, 1e-9)
    v_c = np.minimum(np.sqrt(cfg.curve_lat_accel / kappa), cfg.max_yaw_rate / kappa)
    reach = v_c**2 + 2.0 * cfg.curve_decel * path.s
    return np.sqrt(np.maximum(np.minimum.accumulate(reach[::-1])[::-1] - 2.0 * cfg.curve_decel * path.s, 0.0))


#: Block sizes (cells) of ``_label_cells``' coarse-to-fine passes: 16 x 16, 4 x 4, single cells.
_BLOCKS = (16, 4, 1)


def _label_cells(drivable: shapely.Geometry, near: np.ndarray, lo: np.ndarray, cell: float) -> np.ndarray:
    """Whether the centre of each ``near`` cell (X, Y) lies in ``drivable`` (others False): the
    same labels as ``contains_xy`` on every near centre, lo + (index + 0.5) cell.

    Coarse to fine: a block of cells whose closed square lies in the drivable area's interior
    (GEOS's exact ``contains_properly``) has all its centres inside, one that does not
    intersect it none; the other blocks, on the boundary, are split (``_BLOCKS``), down to
    single cells, which ``contains_xy`` labels one by one. Only cells near the road's edges
    get there."""
    big = _BLOCKS[0]
    shape = np.array(near.shape)
    nb = -(-shape // big)
    padded = np.zeros(tuple(nb * big), bool)
    padded[:shape[0], :shape[1]] = near
    grid = np.zeros_like(padded)
    shapely.prepare(drivable)
    # The 16-blocks holding a near cell (along y, a block row's 16 bytes read as two words).
    rows = (padded.view(np.uint64).reshape(padded.shape[0], nb[1], -1) != 0).any(2)
    bx, by = np.nonzero(rows.reshape(nb[0], big, nb[1]).any(1))
    for size, finer in zip(_BLOCKS[:-1], _BLOCKS[1:]):
        x0, y0 = bx * size, by * size
        boxes = shapely.box(lo[0] + x0 * cell, lo[1] + y0 * cell, lo[0] + (x0 + size) * cell,
                            lo[1] + (y0 + size) * cell)
        inside = shapely.contains_properly(drivable, boxes)
        touch = ~inside & shapely.intersects(drivable, boxes)
        free = ~touch
        inside = inside[free]
        n = padded.shape[0] // size, padded.shape[1] // size
        blocks_near = padded.reshape(n[0], size, n[1], size)
        blocks_grid = grid.reshape(n[0], size, n[1], size)
        ix, iy = bx[free][inside], by[free][inside]
        blocks_grid[ix, :, iy, :] = blocks_near[ix, :, iy, :]
        # The touching blocks' sub-blocks that hold a near cell.
        k = size // finer
        sub = np.arange(k)
        sx = (bx[touch][:, None, None] * k + sub[None, :, None]).repeat(k, 2).ravel()
        sy = (by[touch][:, None, None] * k + sub[None, None, :]).repeat(k, 1).ravel()
        m = padded.shape[0] // finer, padded.shape[1] // finer
        keep = padded.reshape(m[0], finer, m[1], finer)[sx, :, sy, :].reshape(sx.size, -1).any(1)
        bx, by = sx[keep], sy[keep]
    # Single cells: contains_xy on each near centre.
    cx, cy = bx, by
    centres = lo + (np.column_stack([cx, cy]) + 0.5) * cell
    grid[cx, cy] = shapely.contains_xy(drivable, centres[:, 0], centres[:, 1])
    return np.ascontiguousarray(grid[:shape[0], :shape[1]])


class DrivableRaster:
    """Occupancy raster of the drivable area in the band around a path, for O(1) look-ups of
    many points per call (one vectorised ``contains_xy`` at build; cells off the band are
    not drivable: no sample reaches them).

    Cells are labelled around every path vertex over the band's width (the union of the
    vertices' squares covers the band of a path resampled at about ``cell`` .. 1 m spacing)."""

    def __init__(self, path: Polyline, drivable: shapely.Geometry, band: float, cell: float):
        xy = path.xy
        lo = xy.min(0) - band - cell
        hi = xy.max(0) + band + cell
        shape = np.ceil((hi - lo) / cell).astype(np.int64) + 1
        # Coarsen on huge boxes so that the grid's memory stays bounded (16 M cells).
        while np.prod(shape) > 16_000_000:
            cell *= 2.0
            shape = np.ceil((hi - lo) / cell).astype(np.int64) + 1
        self._origin, self._cell, self._shape = lo, cell, shape
        spacing = float(np.max(np.diff(path.s))) if len(xy) > 1 else cell
        r = int(np.ceil(max(band, spacing) / cell))
        base = np.floor((xy - lo) / cell).astype(np.int64)
        # The cells within r of some vertex (clipped to the grid), marked square by square: the
        # marked cells in row-major order are the sorted set of their flat indices.
        near = np.zeros(tuple(shape), bool)
        x0, y0 = (base - r).clip(0, shape - 1).T
        x1, y1 = (base + r).clip(0, shape - 1).T + 1
        for xa, xb, ya, yb in zip(x0.tolist(), x1.tolist(), y0.tolist(), y1.tolist()):
            near[xa:xb, ya:yb] = True
        self._grid = _label_cells(drivable, near, lo, cell)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether points lie on drivable cells; shapes broadcast, out-of-box points are not."""
        ix = np.floor((x - self._origin[0]) / self._cell).astype(np.int64)
        iy = np.floor((y - self._origin[1]) / self._cell).astype(np.int64)
        inside = (ix >= 0) & (iy >= 0) & (ix < self._shape[0]) & (iy < self._shape[1])
        return inside & self._grid[np.clip(ix, 0, self._shape[0] - 1), np.clip(iy, 0, self._shape[1] - 1)]


def longitudinal_feasible(ds: np.ndarray, dds: np.ndarray, cfg: "FrenetixConfig") -> np.ndarray:
    """Per longitudinal profile (V*T,) of s'(t), s''(t) (V*T, K): acceleration within the comfort
    bounds (and the physical limit above the switching speed), no reversing."""
    c = cfg
    out = np.empty(ds.shape[0], bool)
    # Compiled (``frenetix_eval_kernel.longitudinal_ok``): a_up = min(a_max, physical limit *
    # min(1, v_switch / max(s', 1e-3))), 1e-9 slack on both bounds, s' >= -1e-6.
    eval_kernel.longitudinal_ok(np.ascontiguousarray(ds, float), np.ascontiguousarray(dds, float),
                                float(c.a_max), float(c.physical_a_max), float(c.v_switch),
                                float(c.a_min), out)
    return out


def cartesian_feasible(frame: tuple[np.ndarray, ...], rows: np.ndarray, d: np.ndarray,
                       drows: np.ndarray, cfg: "FrenetixConfig", wheelbase: float):
    """Rear-axle points, steps and feasibility of L samples every ``cfg.dt``: path curvature
    within the bicycle's steering limit and yaw rate within the comfort bound, by finite
    differences of the poses (exact enough at 0.1 s and robust to the path's own curvature).

    ``frame`` (x, y, sin, cos of the path heading), each (R, K), at the longitudinal profiles'
    s; sample l uses row ``rows[l]`` of it and row ``drows[l]`` of the lateral profiles ``d``
    (D, K). Returns the points ``px``, ``py`` (L, K), the speed (L, K-1) m/s and heading
    (L, K-1) rad of each step and the feasibility (L,). Compiled (``frenetix_kernel``)."""
    num_l, num_k = rows.size, d.shape[1]
    px, py = np.empty((num_l, num_k)), np.empty((num_l, num_k))
    dx, dy, speed = np.empty((num_l, num_k - 1)), np.empty((num_l, num_k - 1)), np.empty((num_l, num_k - 1))
    fx, fy, fsin, fcos = frame
    kernel.sample_steps(fx, fy, fsin, fcos, rows, d, drows, cfg.dt, px, py, dx, dy, speed)
    # numpy's vectorised arctan2 rounds differently from the C library's: it stays here.
    heading = np.arctan2(dy, dx)
    kappa_max = math.tan(cfg.max_steering) / wheelbase
    ok = kernel.cartesian_ok(speed, heading, cfg.dt, kappa_max, cfg.max_yaw_rate)
    return px, py, speed, heading, ok


class RoadCheck:
    """The road around the route path, built once per job: drivable raster, oncoming-lane
    extents, curve speeds. ``bad_steps`` judges samples' poses against it."""

    def __init__(self, path: Polyline, unwrapped: np.ndarray, map_index: MapIndex,
                 params: VehicleParams, cfg: "FrenetixConfig"):
        c, p = cfg, params
        self._path, self._unwrapped, self._params = path, unwrapped, params
        self.extent = lateral_extent(path, map_index.drivable_area, c.extent_step, c.extent_reach)
        # The end vertices lie on the drivable area's boundary; they take their neighbours' extent.
        self.extent[0], self.extent[-1] = self.extent[1], self.extent[-2]
        self.direction = direction_extent(path, map_index, c.direction_step,
                                          max(abs(c.d_min), c.d_max) + c.direction_margin,
                                          c.max_direction_deviation, c.max_connector_deviation)
        self.curve_speed = curve_speed_profile(path, c)
        self._unwrapped_rows = np.ascontiguousarray(unwrapped[None], float)
        self._direction_rows = np.ascontiguousarray(self.direction.T, float)
        # The band every sampled box corner can reach: the largest offset plus the box's
        # farthest corner from the rear axle.
        corner_reach = math.hypot(max(p.front_length, p.rear_length), p.width / 2.0)
        self.road = DrivableRaster(path, map_index.drivable_area,
                                   max(abs(c.d_min), c.d_max) + corner_reach + 1.0, c.drivable_cell)

    def bad_steps(self, idx: np.ndarray, px: np.ndarray, py: np.ndarray, speed: np.ndarray,
                  heading: np.ndarray, s: np.ndarray, rows: np.ndarray, d: np.ndarray,
                  drows: np.ndarray, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Off-road and wrong-way flags (F, k) of the F samples ``idx`` at the checked steps
        ``ks`` (k,).

        ``px``, ``py`` (L, K): the rear axles, ``speed``, ``heading`` (L, K-1) of the steps
        (``cartesian_feasible``); ``s`` (R, K), ``d`` (D, K) the Frenet profiles, sample l
        using rows ``rows[l]`` and ``drows[l]``. Each checked pose takes the heading of the step
        leading to it, the path's where standing; its box corners must lie on drivable cells
        and its centre out of oncoming lanes. Compiled (``frenetix_kernel.road_flags``)."""
        p, r = self._params, self.road
        lon_c = np.array([p.front_length, -p.rear_length, -p.rear_length, p.front_length])
        lat_c = np.array([p.width, p.width, -p.width, -p.width]) / 2.0
        ps, s_k = self._path.s, np.ascontiguousarray(s[:, ks], float)
        # Per longitudinal profile: the path heading (standing poses) and the oncoming-free
        # extent at the centre (np.interp, compiled: ``frenetix_eval_kernel.interp``).
        path_hd = np.empty((1,) + s_k.shape)
        eval_kernel.interp(s_k.reshape(-1), ps, self._unwrapped_rows, path_hd.reshape(1, -1))
        sc = s_k + p.rear_axle_to_center
        lo_hi = np.empty((2,) + s_k.shape)
        eval_kernel.interp(sc.reshape(-1), ps, self._direction_rows, lo_hi.reshape(2, -1))
        path_hd, lo, hi = path_hd[0], lo_hi[0], lo_hi[1]
        off_road = np.empty((idx.size, ks.size), bool)
        wrong_way = np.empty((idx.size, ks.size), bool)
        kernel.road_flags(idx, px, py, speed, heading, rows, d, drows, ks, path_hd, lon_c, lat_c,
                          float(r._origin[0]), float(r._origin[1]), float(r._cell), r._grid, lo, hi,
                          off_road, wrong_way)
        return off_road, wrong_way
