"""The privileged expert of the built-in suite, on hand-built scenes."""

from __future__ import annotations

import numpy as np

from dualad_cli.scenario.model import AgentKind, LightStatus, VehicleParams
from dualad_cli.scenario.synth_expert import (
    EXPERT_CFG, RefPath, collides, comfortable, plan_expert, stop_line_obstacle,
)
from dualad_cli.scenario.synth_maps import arc_reference

from tests.factories import AgentSpec, tracks_from_specs

T, DT = 151, 0.1
P = VehicleParams()


def straight(length: float = 400.0, limit: float = 15.0) -> RefPath:
    x = np.arange(0.0, length + 1e-9, 1.0)
    return RefPath.from_xy(np.stack([x, np.zeros_like(x)], -1), limit)


def front_x(ego) -> np.ndarray:
    """x of the ego's front bumper on a path along +x."""
    return ego.x + P.front_length


def test_expert_stops_behind_a_stopped_car_keeping_its_gap():
    car = AgentSpec("car", x0=80.0, length=4.5)
    agents = tracks_from_specs([car], T)
    _, ego = plan_expert([straight()], 0.0, 10.0, agents, None, DT)
    rear_of_car = 80.0 - 4.5 / 2
    assert ego.vx[-1] < 0.3  # at (or creeping into) its standstill gap
    gap = rear_of_car - front_x(ego)[-1]
    assert EXPERT_CFG.lon_margin - 0.01 <= gap < EXPERT_CFG.lon_margin + 4.0
    assert comfortable(ego, DT) and not collides(ego, agents)


def test_expert_lets_a_crossing_pedestrian_pass_then_drives_on():
    # Walking across the lane at x = 50 from t = 1 s: in the ego's way from about 3.5 s to 7 s.
    ped = AgentSpec("ped", x0=50.0, y0=-6.0, speed=1.4, heading=np.pi / 2,
                    kind=AgentKind.PEDESTRIAN, length=0.6, width=0.6)
    agents = tracks_from_specs([ped], T)
    _, ego = plan_expert([straight()], 0.0, 10.0, agents, None, DT)
    assert not collides(ego, agents)
    ped_y = agents.y[:, 0]
    # Where the ego's front passes the crossing line, the pedestrian is clear of the ego's width.
    k = int(np.argmax(front_x(ego) > 50.0 - 0.3))
    assert abs(ped_y[k]) > P.width / 2 + 0.3
    assert ego.x[-1] > 60.0  # and it does go on


def test_expert_never_crosses_a_red_stop_line_and_goes_on_green():
    status = np.where(np.arange(T) * DT < 6.0, LightStatus.RED, LightStatus.GREEN).astype(np.int8)
    line = stop_line_obstacle(40.0, status, P)
    _, ego = plan_expert([straight()], 0.0, 8.0, tracks_from_specs([], T), [[line]], DT)
    red = status == LightStatus.RED
    assert np.all(front_x(ego)[red] <= 40.0)
    assert front_x(ego)[-1] > 60.0
    assert comfortable(ego, DT)


def test_expert_clears_a_yellow_it_cannot_stop_for():
    # Yellow from 1 s, red from 4 s: at 12 m/s with the line 20 m ahead it drives through.
    t = np.arange(T) * DT
    status = np.full(T, LightStatus.GREEN, np.int8)
    status[(t >= 1.0) & (t < 4.0)] = LightStatus.YELLOW
    status[t >= 4.0] = LightStatus.RED
    _, ego = plan_expert([straight()], 0.0, 12.0, tracks_from_specs([], T),
                         [[stop_line_obstacle(24.0, status, P)]], DT)
    k_red = int(np.argmax(t >= 4.0))
    assert front_x(ego)[k_red] > 24.0


def test_expert_anticipates_a_lead_that_brakes_hard():
    # Lead 20 m ahead at 12 m/s, braking at 7 m/s^2 from t = 3 s (known to the expert).
    v0, brake_t, decel = 12.0, 3.0, 7.0
    t = np.arange(T) * DT
    v_lead = np.clip(v0 - decel * np.clip(t - brake_t, 0, None), 0, None)
    x_lead = 20.0 + P.front_length + 2.25 + np.concatenate([[0.0], np.cumsum(v_lead[:-1] * DT)])
    agents = tracks_from_specs([AgentSpec("lead", x0=0.0)], T)
    agents = type(agents)(agents.ids, agents.kind, x_lead[:, None], agents.y, agents.heading,
                          v_lead[:, None], agents.vy, agents.length, agents.width, agents.valid)
    _, ego = plan_expert([straight()], 0.0, v0, agents, None, DT)
    assert not collides(ego, agents)
    assert ego.ax.min() >= -EXPERT_CFG.brake_max - 1e-9
    assert comfortable(ego, DT)


def test_expert_keeps_to_the_speed_limit_and_slows_for_a_tight_curve():
    radius = 30.0
    pieces = arc_reference(60.0, radius, np.pi / 2, 200.0)
    path = RefPath.from_xy(np.vstack(pieces), 15.0)
    _, ego = plan_expert([path], 0.0, 12.0, tracks_from_specs([], T), None, DT)
    assert ego.vx.max() <= 15.0 * EXPERT_CFG.limit_fraction + 1e-6
    kappa = np.abs(ego.ay) / np.maximum(ego.vx, 0.1) ** 2
    on_arc = kappa > 0.9 / radius
    v_curve = min(np.sqrt(EXPERT_CFG.lat_accel_max * radius), EXPERT_CFG.yaw_rate_max * radius)
    assert on_arc.any() and ego.vx[on_arc].max() <= v_curve * 1.05
    assert np.abs(ego.ay).max() <= EXPERT_CFG.lat_accel_max * 1.1
    assert comfortable(ego, DT)


def test_expert_prefers_its_lane_unless_a_lane_change_gains_progress():
    slow = AgentSpec("slow", x0=40.0, speed=3.0)
    agents = tracks_from_specs([slow], T)
    keep = straight()
    x = keep.xy[:, 0]
    y = 3.5 * np.clip((x - 10.0) / 40.0, 0, 1) ** 3 * (10 - 15 * np.clip((x - 10.0) / 40.0, 0, 1)
                                                      + 6 * np.clip((x - 10.0) / 40.0, 0, 1) ** 2)
    change = RefPath.from_xy(np.stack([x, y], -1), 15.0)
    idx, ego = plan_expert([keep, change], 0.0, 10.0, agents, None, DT)
    assert idx == 1 and ego.y[-1] > 3.4 and not collides(ego, agents)
    # With nobody ahead, it keeps its lane.
    idx, _ = plan_expert([keep, change], 0.0, 10.0, tracks_from_specs([], T), None, DT)
    assert idx == 0


def test_expert_reports_no_plan_when_a_collision_is_unavoidable():
    wrong_way = AgentSpec("ghost", x0=40.0, speed=15.0, heading=np.pi)
    assert plan_expert([straight()], 0.0, 10.0, tracks_from_specs([wrong_way], T), None, DT) is None
