"""ego_is_comfortable (B.7) and the six comfort signals, smoothed as nuPlan's state_extractors.

Quirks reproduced by default (ScoreConfig): the accelerations are Savitzky-Golay smoothed with
an even window of 8; the jerk magnitude is the derivative of the smoothed *magnitude* of the
rear-axle acceleration; the yaw signals use a window of 5 (nuPlan drops its window argument);
the lon acceleration is shifted to the box centre with +d*omega^2 + d*alpha. Bounds are strict
and must hold at every sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from dualad_cli.geometry import unwrap_angle
from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.context import MetricContext, MetricResult
from dualad_cli.sim.state import EgoHistory

NAME = "ego_is_comfortable"

#: Signal names in nuPlan's order; ``comfort_failing_signal`` in the stats indexes this tuple.
COMFORT_SIGNALS = ("lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate")


def smooth(series: np.ndarray, cfg: ScoreConfig) -> np.ndarray | None:
    """nuPlan's accel(): SG smoothing, window min(8, n), poly 2, mode interp, 8 decimals.
    None when the series is too short for the polynomial."""
    w = min(cfg.accel_window, series.size)
    if w <= cfg.accel_poly:
        return None
    return np.round(savgol_filter(series, w, cfg.accel_poly, mode="interp"), cfg.comfort_round_decimals)


def derivative(y: np.ndarray | None, t: np.ndarray, window: int, poly: int, order: int) -> np.ndarray | None:
    """nuPlan's SG derivative with delta = mean dt (s); None when too short."""
    if y is None:
        return None
    w = min(window, y.size)
    if w <= poly or y.size < 2:
        return None
    return savgol_filter(y, w, poly, deriv=order, delta=float(np.mean(np.diff(t))), mode="interp")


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
