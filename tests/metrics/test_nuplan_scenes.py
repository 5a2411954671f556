"""nuPlan's own metric scenes (nuplan-devkit test JSON): our statistics against ``expected``,
compared to nuPlan's two-decimal rounding. Only the map-free parts: the nuPlan maps are not
available, so no scene has lanes (the ego is never "in lane", which is what makes nuPlan's
lateral-collision scene at fault as well)."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.metrics.collisions import CollisionType, no_ego_at_fault_collisions
from dualad_cli.metrics.comfort import comfort_signals, ego_is_comfortable
from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.context import MetricContext
from dualad_cli.metrics.ttc import time_to_collision_within_bound, ttc_series
from dualad_cli.scenario.model import STATIC_KINDS, VEHICLE_KINDS, VRU_KINDS
from tests.metrics.helpers import load_scene, scene_rollout

R2 = dict(abs=0.005 + 1e-9)  # nuPlan's fixtures are rounded to 2 decimals


def values(scene: dict) -> list:
    return [v for _, v in scene["expected"]["statistics"]]


COLLISION_SCENES = {
    "active_front_collision": CollisionType.ACTIVE_FRONT,
    "active_lateral_collision": CollisionType.ACTIVE_LATERAL,
    "active_rear_collision": CollisionType.ACTIVE_REAR,
    "no_collision": None,
    "stopped_ego_collision": CollisionType.STOPPED_EGO,
    "stopped_track_collision": CollisionType.STOPPED_TRACK,
}


@pytest.mark.parametrize("name", sorted(COLLISION_SCENES))
def test_collision_scene_matches_nuplan(name: str) -> None:
    scene = load_scene(f"no_ego_at_fault_collision/{name}.json")
    ctx = MetricContext.build(scene_rollout(scene))
    ev = ctx.collisions
    expected_type = COLLISION_SCENES[name]
    assert list(ev.ctype) == ([] if expected_type is None else [expected_type])
    res = no_ego_at_fault_collisions(ctx)
    exp = values(scene)
    # nuPlan order: no-at-fault boolean, total, VRUs, vehicles, objects, then energies.
    assert (res.stats["n_at_fault_collisions"] == 0) == exp[0]
    assert res.stats["n_at_fault_collisions"] == exp[1]
    assert res.stats["n_at_fault_collisions_vru"] == exp[2]
    assert res.stats["n_at_fault_collisions_vehicle"] == exp[3]
    assert res.stats["n_at_fault_collisions_object"] == exp[4]
    energies = []
    for group in (VRU_KINDS, VEHICLE_KINDS, STATIC_KINDS):
        e = ev.energy_mps[ev.at_fault & np.isin(ev.kind, [int(k) for k in group])]
        if e.size:
            energies += [e.max(), e.min(), e.mean()]
    assert energies == pytest.approx(exp[5:], **R2)


@pytest.mark.parametrize("name", ["ego_stopped", "in_collision", "no_collisions", "no_relevant_tracks"])
def test_ttc_scene_matches_nuplan(name: str) -> None:
    scene = load_scene(f"time_to_collision_within_bound/{name}.json")
    p = scene["metric_parameters"]
    cfg = ScoreConfig(ttc_step_s=p["time_step_size"], ttc_horizon_s=p["time_horizon"],
                      ttc_min_s=p["least_min_ttc"])
    ctx = MetricContext.build(scene_rollout(scene), cfg=cfg)
    min_ttc, ok = values(scene)
    series = ttc_series(ctx)
    assert list(series) == scene["expected"]["time_series"]["values"]
    res = time_to_collision_within_bound(ctx)
    assert res.stats["min_ttc_s"] == min_ttc
    assert (res.score == 1.0) == ok


def _summary(x: np.ndarray) -> list[float]:
    """nuPlan's MAX, MIN, MEAN, P90 of a time series."""
    return [x.max(), x.min(), x.mean(), np.percentile(x, 90)]


# scene -> (signal, the code's bound (lo, hi) or None when the scene reports no boolean). The
# bounds are ScoreConfig's, so the scenes' expected within-bound booleans check the constants
# the metric uses, not copies of them.
_C = ScoreConfig()
SIGNAL_SCENES = {
    "ego_acceleration": ("accel_magnitude", None),
    "ego_jerk": ("jerk", (-_C.max_abs_jerk, _C.max_abs_jerk)),
    "ego_lat_acceleration": ("lat_accel", (-_C.max_abs_lat_accel, _C.max_abs_lat_accel)),
    "ego_lon_acceleration": ("lon_accel", (_C.min_lon_accel, _C.max_lon_accel)),
    "ego_lon_jerk": ("lon_jerk", (-_C.max_abs_lon_jerk, _C.max_abs_lon_jerk)),
    "ego_yaw_acceleration": ("yaw_accel", (-_C.max_abs_yaw_accel, _C.max_abs_yaw_accel)),
}


@pytest.mark.parametrize("name", sorted(SIGNAL_SCENES))
def test_comfort_signal_scene_matches_nuplan(name: str) -> None:
    scene = load_scene(f"{name}/{name}.json")
    r = scene_rollout(scene)
    signal, bound = SIGNAL_SCENES[name]
    x = getattr(comfort_signals(r.ego, r.params.rear_axle_to_center, ScoreConfig()), signal)
    assert x == pytest.approx(scene["expected"]["time_series"]["values"], **R2)
    exp = values(scene)
    # MAX and MIN to nuPlan's rounding. MEAN (and P90) only to 0.01: the fixtures' MEAN is
    # inconsistent with their own time series (it sits up to 0.01 below the series' mean, and
    # P90 below its percentile), so a tighter check would test the fixture, not the code.
    assert _summary(x)[:2] == pytest.approx(exp[:2], **R2)
    assert x.mean() == pytest.approx(exp[2], abs=0.01)
    if x.size >= 10:  # on the 5-sample yaw scene the fixture's P90 is the maximum
        assert np.percentile(x, 90) == pytest.approx(exp[3], abs=0.01)
    if bound is not None:
        assert bool(np.all((x > bound[0]) & (x < bound[1]))) == exp[4]


def test_ego_is_comfortable_scene_is_comfortable_by_its_signals() -> None:
    """nuPlan's expected ``False`` for this scene is an artefact of its test harness.

    nuPlan's EgoIsComfortableStatistics reads ``within_bound_status`` of the six low-level
    metrics it is given; its unit test builds those metrics but never computes them, so every
    status is unset and ``np.all([None] * 6)`` is False. The scene's own signals (0-1 m/s^2,
    constant heading, 1 s steps) are all within bounds, so a metric that evaluates them, as
    nuPlan's closed-loop runs do, says comfortable.
    """
    scene = load_scene("ego_is_comfortable/ego_is_comfortable.json")
    assert values(scene)[0] is False
    ctx = MetricContext.build(scene_rollout(scene))
    assert ego_is_comfortable(ctx).score == 1.0


def test_mean_speed_scene_matches_nuplan() -> None:
    scene = load_scene("ego_mean_speed/ego_mean_speed.json")
    r = scene_rollout(scene)
    assert float(np.mean(np.hypot(r.ego.vx, r.ego.vy))) == pytest.approx(values(scene)[0], **R2)
