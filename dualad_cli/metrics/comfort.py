"""ego_is_comfortable (B.7) and the six comfort signals, smoothed as nuPlan's state_extractors.

Quirks reproduced by default (ScoreConfig): the accelerations are Savitzky-Golay smoothed with
an even window of 8; the jerk magnitude is the derivative of the smoothed *magnitude* of the
rear-axle acceleration; the yaw signals use a window of 5 (nuPlan drops its window argument);
the lon acceleration is shifted to the box centre with +d*omega^2 + d*alpha. Bounds are strict
and must hold at every sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import math
import warnings
from functools import lru_cache

import numpy as np
from scipy.linalg import lstsq
from scipy.linalg.lapack import _compute_lwork, get_lapack_funcs
from scipy.ndimage import convolve1d

from dualad_cli.geometry import unwrap_angle
from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.context import MetricContext, MetricResult
from dualad_cli.sim.state import EgoHistory

NAME = "ego_is_comfortable"

#: Signal names in nuPlan's order; ``comfort_failing_signal`` in the stats indexes this tuple.
COMFORT_SIGNALS = ("lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate")


def savgol_coeffs(window: int, poly: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """scipy's ``signal.savgol_coeffs(window, poly, deriv, delta)`` (pos None, use "conv"), the
    same operations: the flipped Vandermonde matrix (poly + 1, window) of the offsets from the
    window's centre, solved with ``scipy.linalg.lstsq`` at scipy's rcond (eps * max(shape)) for
    deriv! / delta ** deriv at row ``deriv``. Kept here because importing ``scipy.signal`` costs
    a worker ~1 CPU-s for this one function (tests compare it with scipy's)."""
    if poly >= window:
        raise ValueError("polyorder must be less than window_length.")
    half, rem = divmod(window, 2)
    pos = half - 0.5 if rem == 0 else half
    if deriv > poly:
        return np.zeros(window, dtype=np.float64)
    x = np.flip(np.arange(-pos, window - pos, dtype=np.float64))
    order = np.reshape(np.arange(poly + 1, dtype=np.float64), (-1, 1))
    a = x ** order
    y = np.zeros(poly + 1, dtype=np.float64)
    y[deriv] = (float(math.factorial(deriv)) if deriv < 171 else np.inf) / (delta ** deriv)
    return lstsq(a, y, cond=np.finfo(np.float64).eps * max(a.shape[-1], a.shape[-2]))[0]


@lru_cache(maxsize=32)
def _coefficients(window: int, poly: int, deriv: int, delta: float) -> np.ndarray:
    c = savgol_coeffs(window, poly, deriv=deriv, delta=delta)
    c.setflags(write=False)
    return c


@lru_cache(maxsize=32)
def _edge_design(window: int, poly: int) -> tuple[np.ndarray, np.ndarray]:
    """scipy polyfit's scaled Vandermonde matrix (window, poly + 1) of 0 .. window - 1 and its
    column scales: they depend only on the window and the order."""
    t = np.arange(0, window, dtype=float)
    powers = np.flip(np.arange(poly + 1, dtype=float))
    lhs = t[:, None] ** powers[None, :]
    scale = np.sqrt(np.sum(lhs * lhs, axis=0))
    lhs /= scale
    lhs.setflags(write=False)
    scale.setflags(write=False)
    return lhs, scale


@lru_cache(maxsize=64)
def _gelsd(m: int, n: int, nrhs: int, cond: float):
    """``scipy.linalg.lstsq``'s LAPACK driver (gelsd) for float64 (m, n) systems with ``nrhs``
    right-hand sides, and the workspace sizes lstsq computes for it: (driver, lwork, iwork)."""
    func, lwork_func = get_lapack_funcs(("gelsd", "gelsd_lwork"), (np.empty((m, n)), np.empty((m, nrhs))))
    lwork, iwork = _compute_lwork(lwork_func, m, n, nrhs, cond)
    return func, lwork, iwork


def _edge_poly(x: np.ndarray, start: int, stop: int, poly: int, deriv: int) -> np.ndarray:
    """scipy's ``_fit_edge`` fit along the last axis of rows ``x`` (P, T): one polynomial per
    row fitted to x[:, start:stop] (scipy's polyfit of the (window, P) slice: lstsq with rcond
    = window * eps), differentiated ``deriv`` times (scipy's ``_polyder``). Coefficients
    (order + 1 - deriv, P), highest power first. The solve is lstsq's own LAPACK call (gelsd,
    the same workspace), without its per-call checks and look-ups; non-finite input goes
    through lstsq itself, which raises."""
    w = stop - start
    lhs, scale = _edge_design(w, poly)
    rhs = x[:, start:stop].T
    cond = w * np.finfo(float).eps
    func, lwork, iwork = _gelsd(w, poly + 1, rhs.shape[1], cond)
    finite = bool(np.isfinite(rhs).all())
    if finite:
        sol, _, rank, info = func(lhs, rhs, lwork, iwork, cond, False, False)
        c = sol[:poly + 1]
    if not finite or info != 0:
        c, _, rank, _ = lstsq(lhs, rhs, cond=cond)
    c = (c.T / scale).T
    if rank != poly + 1:
        warnings.warn("Polyfit may be poorly conditioned", np.exceptions.RankWarning, stacklevel=3)
    if deriv > 0:  # scipy's _polyder
        n = c.shape[0]
        if n <= deriv:
            c = np.zeros_like(c[:1])
        else:
            c = c[:-deriv].copy()
            for k in range(deriv):
                c *= np.arange(n - k - 1, deriv - k - 1, -1, dtype=c.dtype).reshape(n - deriv, 1)
    return c


def _edge_values(c: np.ndarray, start: int, i_start: int, i_stop: int, deriv: int, delta: float,
                 y: np.ndarray) -> None:
    """scipy's ``_fit_edge`` evaluation: the polynomials ``c`` (``_edge_poly``) at i_start ..
    i_stop - 1 (Horner, scipy's polyval, from the window's ``start``), / delta ** deriv, written
    into ``y`` (P, T)."""
    u = np.arange(i_start - start, i_stop - start, dtype=c.dtype).reshape(-1, 1)
    v = np.zeros_like(u)
    for j in range(c.shape[0]):  # scipy's polyval
        v = v * u + c[j]
    y[:, i_start:i_stop] = (v / (delta ** deriv)).T


def savgol_rows(x: np.ndarray, window: int, poly: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """scipy's ``savgol_filter(x, window, poly, deriv, delta, axis=-1, mode="interp")`` of rows
    (P, T), ``window`` <= T, bit for bit (tests compare them), without its per-call overhead: the
    filter coefficients and the edge fits' design matrices are cached (they depend only on the
    arguments), the interior is the same convolution and each edge the same least-squares fit of
    all rows in one solve (one for both edges when the window is the whole series: scipy fits
    the same slice twice)."""
    n = x.shape[-1]
    y = convolve1d(x, _coefficients(window, poly, deriv, float(delta)), axis=-1, mode="constant")
    half = window // 2
    c = _edge_poly(x, 0, window, poly, deriv)
    _edge_values(c, 0, 0, half, deriv, delta, y)
    if n != window:
        c = _edge_poly(x, n - window, n, poly, deriv)
    _edge_values(c, n - window, n - half, n, deriv, delta, y)
    return y


def savgol_interp(x: np.ndarray, window: int, poly: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """scipy's ``savgol_filter(x, window, poly, deriv, delta, mode="interp")`` of a 1-D series,
    bit for bit: ``savgol_rows`` of the one row."""
    x = np.asarray(x, dtype=float)
    if window > x.shape[-1]:
        raise ValueError("If mode is 'interp', window_length must be less than or equal to the size of x.")
    return savgol_rows(x[None], window, poly, deriv, delta)[0]


def smooth(series: np.ndarray, cfg: ScoreConfig) -> np.ndarray | None:
    """nuPlan's accel(): SG smoothing, window min(8, n), poly 2, mode interp, 8 decimals.
    None when the series is too short for the polynomial."""
    w = min(cfg.accel_window, series.size)
    if w <= cfg.accel_poly:
        return None
    return np.round(savgol_interp(series, w, cfg.accel_poly), cfg.comfort_round_decimals)


def derivative(y: np.ndarray | None, t: np.ndarray, window: int, poly: int, order: int) -> np.ndarray | None:
    """nuPlan's SG derivative with delta = mean dt (s); None when too short."""
    if y is None:
        return None
    w = min(window, y.size)
    if w <= poly or y.size < 2:
        return None
    return savgol_interp(y, w, poly, order, float(np.mean(np.diff(t))))


def center_acceleration(ego: EgoHistory, d: float, cfg: ScoreConfig) -> tuple[np.ndarray, np.ndarray]:
    """Centre acceleration (x, y) in the vehicle frame, (S,) each, m/s^2."""
    w, al = ego.yaw_rate, ego.yaw_accel
    if cfg.corrected_center_accel:
        return ego.ax - d * w**2, ego.ay + d * al
    return ego.ax + d * w**2 + d * al, ego.ay.copy()


@dataclass(frozen=True, slots=True)
class ComfortSignals:
    """The six processed signals, (S,) each, or None when the history is too short."""

    lon_accel: np.ndarray | None
    lat_accel: np.ndarray | None
    jerk: np.ndarray | None
    lon_jerk: np.ndarray | None
    yaw_accel: np.ndarray | None
    yaw_rate: np.ndarray | None
    accel_magnitude: np.ndarray | None  # smoothed |rear-axle acceleration| (nuPlan ego_acceleration)


def comfort_signals(ego: EgoHistory, d: float, cfg: ScoreConfig) -> ComfortSignals:
    t = ego.t
    ax_c, ay_c = center_acceleration(ego, d, cfg)
    lon = smooth(ax_c, cfg)
    mag = smooth(np.hypot(ego.ax, ego.ay), cfg)
    heading = unwrap_angle(ego.heading)

    def rnd(x: np.ndarray | None) -> np.ndarray | None:
        return None if x is None else np.round(x, cfg.comfort_round_decimals)

    return ComfortSignals(
        lon_accel=lon,
        lat_accel=smooth(ay_c, cfg),
        jerk=rnd(derivative(mag, t, cfg.jerk_window, cfg.jerk_poly, 1)),
        lon_jerk=rnd(derivative(lon, t, cfg.jerk_window, cfg.jerk_poly, 1)),
        yaw_accel=derivative(heading, t, cfg.yaw_window, cfg.yaw_accel_poly, 2),
        yaw_rate=derivative(heading, t, cfg.yaw_window, cfg.yaw_rate_poly, 1),
        accel_magnitude=mag,
    )


def _bounds(cfg: ScoreConfig) -> dict[str, tuple[float, float]]:
    return {
        "lon_accel": (cfg.min_lon_accel, cfg.max_lon_accel),
        "lat_accel": (-cfg.max_abs_lat_accel, cfg.max_abs_lat_accel),
        "jerk": (-cfg.max_abs_jerk, cfg.max_abs_jerk),
        "lon_jerk": (-cfg.max_abs_lon_jerk, cfg.max_abs_lon_jerk),
        "yaw_accel": (-cfg.max_abs_yaw_accel, cfg.max_abs_yaw_accel),
        "yaw_rate": (-cfg.max_abs_yaw_rate, cfg.max_abs_yaw_rate),
    }


def ego_is_comfortable(ctx: MetricContext) -> MetricResult:
    """1 if all six signals stay strictly within their bounds at every sample, else 0."""
    cfg, t = ctx.cfg, ctx.ego.t
    sig = comfort_signals(ctx.rollout.ego, ctx.rollout.params.rear_axle_to_center, cfg)
    stats: dict[str, float] = {}
    fail_at = np.full(t.size, False)
    failing = -1
    for k, (name, (lo, hi)) in enumerate(_bounds(cfg).items()):
        x = getattr(sig, name)
        if x is None:
            continue
        if name == "lon_accel":
            stats["min_lon_accel_mps2"] = float(x.min())
            stats["max_lon_accel_mps2"] = float(x.max())
        else:
            unit = {"lat_accel": "mps2", "jerk": "mps3", "lon_jerk": "mps3",
                    "yaw_accel": "radps2", "yaw_rate": "radps"}[name]
            stats[f"max_abs_{name}_{unit}"] = float(np.abs(x).max())
        bad = ~((x > lo) & (x < hi))
        if bad.any() and failing < 0:
            failing = k
        fail_at |= bad
    stats["comfort_failing_signal"] = float(failing)
    stats["first_discomfort_s"] = float(t[np.argmax(fail_at)] - t[0]) if fail_at.any() else np.nan
    return MetricResult(NAME, 0.0 if fail_at.any() else 1.0, stats)
