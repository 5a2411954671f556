"""Scenario types on corridors: nuPlan's challenge types and critical types along one road."""

from __future__ import annotations

import numpy as np

from dualad_cli.scenario.model import AgentKind
from dualad_cli.scenario.synth_agents import StaticPlan, WalkPlan
from dualad_cli.scenario.synth_checks import (
    _count_near, _crosses_lane, _enters_lane_ahead, _min_gap_ahead, _speed,
)
from dualad_cli.scenario.synth_expert import EXPERT_CFG, RefPath
from dualad_cli.scenario.synth_maps import Corridor
from dualad_cli.scenario.synth_scene import (
    DT, SUITE_CFG, TIME, Redraw, Scene, _arrival, _car, _corridor, _ego_followers, _lane_change_path,
    _lane_ref, _traffic, _u, _vehicle, _walk_across, smoothstep,
)


def _basic_corridor(rng, *, v_frac=(0.6, 0.95), **kw) -> tuple[Corridor, Scene, RefPath]:
    net = _corridor(rng, **kw)
    ego_lane = 0 if len(net.lanes) == 2 else int(rng.integers(0, 2))
    path = _lane_ref(net, ego_lane)
    sc = Scene(net.map, net.roadblocks, [path], _u(rng, *SUITE_CFG.ego_start),
               net.speed_limit * _u(rng, *v_frac))
    sc.tags = (f"lane{ego_lane}",)
    return net, sc, path


def _side_traffic(rng, net: Corridor, sc: Scene, ego_lane: int, density=(20.0, 60.0)) -> None:
    for k in range(len(net.lanes)):
        if k == ego_lane:
            continue
        p = _lane_ref(net, k)
        _traffic(rng, sc.agents, p, 10 + k, f"l{k}-", max(0.0, sc.s0 - 50), min(p.length - 80, sc.s0 + 200),
                 net.speed_limit * _u(rng, 0.6, 0.95), gap=density)
    for k in range(len(net.oncoming)):
        p = RefPath.from_xy(net.oncoming_path(k).xy, net.speed_limit)
        # Oncoming traffic that will meet the ego within the log.
        s_meet = p.length - sc.s0
        _traffic(rng, sc.agents, p, 20 + k, f"o{k}-", max(0.0, s_meet - 400), s_meet - 20,
                 net.speed_limit * _u(rng, 0.6, 0.95), gap=(25, 70))


def _ego_lane(sc: Scene) -> int:
    return int(sc.tags[0][4:])


def t_following_lane_with_lead(rng):
    net, sc, path = _basic_corridor(rng)
    lane = _ego_lane(sc)
    v = sc.v0
    # A lead cruising at 70-100 % of the ego's speed, starting 15-30 m ahead.
    sc.agents.vehicles.append(_vehicle(rng, "lead", path, 0, sc.s0 + _u(rng, 15, 30),
                                       v * _u(rng, 0.8, 1.0), v_des=v * _u(rng, 0.7, 1.0)))
    _side_traffic(rng, net, sc, lane)
    _ego_followers(rng, sc, path, 0, v)
    sc.check = lambda s, i: _min_gap_ahead(s, "lead") < 60.0
    return sc


def t_stopping_with_lead(rng):
    net, sc, path = _basic_corridor(rng)
    v = sc.v0
    lead = _vehicle(rng, "lead", path, 0, sc.s0 + _u(rng, 18, 35), v)
    lead.brake_at, lead.brake_decel = _u(rng, 2.0, 6.0), _u(rng, 1.5, 2.8)
    sc.agents.vehicles.append(lead)
    _side_traffic(rng, net, sc, _ego_lane(sc))
    sc.check = lambda s, i: s.ego.vx[-1] < 0.3 and _speed(s, "lead")[-1] < 0.05
    return sc


def t_lead_vehicle_hard_braking(rng):
    net, sc, path = _basic_corridor(rng, v_frac=(0.75, 0.95))
    v = sc.v0
    lead = _vehicle(rng, "lead", path, 0, sc.s0 + 5.2 + v * _u(rng, 1.2, 2.0), v)
    lead.brake_at, lead.brake_decel = _u(rng, 3.0, 7.0), _u(rng, 5.0, 7.5)
    sc.agents.vehicles.append(lead)
    _side_traffic(rng, net, sc, _ego_lane(sc))
    sc.check = lambda s, i: float(np.min(np.diff(_speed(s, "lead")))) / DT < -4.9
    return sc


def t_behind_long_vehicle(rng):
    net, sc, path = _basic_corridor(rng, v_frac=(0.45, 0.7))
    v = sc.v0
    size = (_u(rng, *SUITE_CFG.truck_length), SUITE_CFG.truck_width)
    sc.agents.vehicles.append(_vehicle(rng, "truck", path, 0, sc.s0 + size[0] / 2 + _u(rng, 10, 20), v,
                                       v_des=v * _u(rng, 0.9, 1.1), size=size))
    _side_traffic(rng, net, sc, _ego_lane(sc))
    sc.check = lambda s, i: _min_gap_ahead(s, "truck") < 40.0
    return sc


def t_low_magnitude_speed(rng):
    net, sc, path = _basic_corridor(rng, limits=(8.4, 11.2))
    v = _u(rng, 1.5, 3.5)
    sc.v0 = v
    lead = _vehicle(rng, "lead", path, 0, sc.s0 + _u(rng, 9, 14), v, v_des=_u(rng, 1.5, 4.0))
    sc.agents.vehicles.append(lead)
    _side_traffic(rng, net, sc, _ego_lane(sc), density=(8, 15))
    sc.check = lambda s, i: float(np.mean(s.ego.vx)) < 5.0
    return sc


def t_high_magnitude_speed(rng):
    net, sc, path = _basic_corridor(rng, limits=(22.2, 25.0, 27.8), v_frac=(0.85, 0.95),
                                    radius=_u(rng, 600, 1200), angle=_u(rng, -0.3, 0.3),
                                    length_in=120.0)
    _side_traffic(rng, net, sc, _ego_lane(sc), density=(40, 120))
    sc.check = lambda s, i: float(np.max(s.ego.vx)) > 19.0
    return sc


def t_high_lateral_acceleration(rng):
    radius = _u(rng, 45, 90)
    net, sc, path = _basic_corridor(rng, limits=(13.9, 16.7), radius=radius,
                                    angle=float(rng.choice([-1, 1])) * _u(rng, 1.2, 1.6),
                                    length_in=_u(rng, 70, 100))
    sc.v0 = min(sc.v0, np.sqrt(EXPERT_CFG.lat_accel_max * radius))
    _side_traffic(rng, net, sc, _ego_lane(sc), density=(40, 90))
    sc.check = lambda s, i: float(np.max(np.abs(s.ego.ay))) > 1.4
    return sc


def t_near_multiple_vehicles(rng):
    net, sc, path = _basic_corridor(rng, lanes=(3, 3), v_frac=(0.4, 0.7))
    lane = _ego_lane(sc)
    sc.agents.vehicles.append(_vehicle(rng, "lead", path, 0, sc.s0 + _u(rng, 14, 22), sc.v0))
    _side_traffic(rng, net, sc, lane, density=(4, 12))
    _ego_followers(rng, sc, path, 0, sc.v0)
    sc.check = lambda s, i: _count_near(s, 15.0) >= 4
    return sc


def t_stationary_in_traffic(rng):
    net, sc, path = _basic_corridor(rng)
    sc.v0 = 0.0
    t_go = _u(rng, 5.0, 16.0)  # beyond the log: the queue never moves
    on = TIME < t_go
    s = sc.s0 + 5.2 / 2 + 1.461 + _u(rng, 4.0, 6.0)
    for i in range(int(rng.integers(3, 7))):
        length, width = _car(rng)
        s += length / 2
        veh = _vehicle(rng, f"queue{i}", path, 0, s, 0.0, v_des=net.speed_limit * 0.8, size=(length, width))
        veh.stop_s, veh.stop_on = s + length / 2 + 0.5 + i * 0.3, on
        sc.agents.vehicles.append(veh)
        s += length / 2 + _u(rng, 2.0, 4.0)
    for k in range(len(net.lanes)):
        if k != _ego_lane(sc):
            p = _lane_ref(net, k)
            ss = sc.s0 - 10
            for i in range(int(rng.integers(2, 6))):
                length, width = _car(rng)
                veh = _vehicle(rng, f"side{k}-{i}", p, 10 + k, ss, 0.0, v_des=net.speed_limit * 0.8, size=(length, width))
                veh.stop_s, veh.stop_on = ss + length / 2 + 0.5, TIME < t_go + _u(rng, -2, 2)
                sc.agents.vehicles.append(veh)
                ss += length + _u(rng, 2.0, 4.0)
    sc.check = lambda s, i: float(np.mean(s.ego.vx < 0.1)) > 0.3
    return sc


def t_changing_lane(rng):
    net, sc, path = _basic_corridor(rng, lanes=(2, 2), v_frac=(0.75, 0.95))
    w = net.lane_width
    sc.agents.vehicles.append(_vehicle(rng, "slow", path, 0, sc.s0 + _u(rng, 25, 45), sc.v0 * _u(rng, 0.3, 0.5)))
    other = _lane_ref(net, 1)
    _traffic(rng, sc.agents, other, 11, "l1-", sc.s0 + 60, other.length - 60, net.speed_limit * 0.9, gap=(40, 80))
    sc.paths += [_lane_change_path(path, w, sc.s0 + d, max(40.0, 3.0 * sc.v0)) for d in (5.0, 20.0, 40.0)]
    sc.check = lambda s, i: i > 0
    return sc


def t_blocked_lane(rng):
    net, sc, path = _basic_corridor(rng, lanes=(2, 2), v_frac=(0.6, 0.9))
    w = net.lane_width
    s_b = sc.s0 + _u(rng, 50, 90)
    x, y, h, _ = path.pose(np.array([s_b]))
    if rng.random() < 0.5:
        sc.agents.statics.append(StaticPlan("stalled", float(x[0]), float(y[0]), float(h[0]), *_car(rng)))
    else:
        for i, ds in enumerate(np.arange(-8.0, 8.1, 4.0)):
            xx, yy, hh, _ = path.pose(np.array([s_b + ds]))
            lat = -0.2 + 0.3 * (ds + 8) / 16
            sc.agents.statics.append(StaticPlan(f"cone{i}", float(xx[0] - lat * np.sin(hh[0])),
                                                float(yy[0] + lat * np.cos(hh[0])), float(hh[0]),
                                                0.4, 0.4, AgentKind.TRAFFIC_CONE))
        sc.agents.statics.append(StaticPlan("barrier", float(x[0] + 10 * np.cos(h[0])), float(y[0] + 10 * np.sin(h[0])),
                                            float(h[0] + np.pi / 2), 2.5, 0.5, AgentKind.BARRIER))
    other = _lane_ref(net, 1)
    _traffic(rng, sc.agents, other, 11, "l1-", 0.0, other.length - 60, net.speed_limit * 0.85, gap=(25, 60))
    sc.paths += [_lane_change_path(path, w, s, max(35.0, 3.0 * sc.v0)) for s in
                 np.arange(sc.s0 + 5.0, s_b - 40.0, 10.0)][:5]
    sc.check = lambda s, i: i > 0 or s.ego.vx[-1] < 0.1  # around the blocker, or waiting
    return sc


def t_short_gap_cut_in(rng):
    net, sc, path = _basic_corridor(rng, lanes=(2, 3), v_frac=(0.7, 0.95))
    lane = _ego_lane(sc)
    k = lane + 1
    w = net.lane_width
    t_c, dur = _u(rng, 1.5, 5.0), _u(rng, 2.5, 3.5)
    v_cut = sc.v0 - _u(rng, 1.0, 4.0)
    # Place it so that its rear is 3-10 m ahead of the ego front when it crosses over.
    s_cut = sc.s0 + sc.v0 * (t_c + dur / 2) + 1.46 + 2.6 + 2.5 + _u(rng, 3.0, 10.0) - v_cut * (t_c + dur / 2)
    off = w * (1.0 - smoothstep(TIME, t_c, dur)) if k < len(net.lanes) else -w * (1.0 - smoothstep(TIME, t_c, dur))
    sc.agents.vehicles.append(_vehicle(rng, "cutter", path, 0, s_cut, v_cut, v_des=v_cut, offset=off))
    if rng.random() < 0.5:
        sc.agents.vehicles.append(_vehicle(rng, "lead", path, 0, s_cut + _u(rng, 25, 45), sc.v0))
    sc.check = lambda s, i: _enters_lane_ahead(s, "cutter", path, 20.0)
    return sc


def t_cyclist_merging(rng):
    net, sc, path = _basic_corridor(rng, v_frac=(0.6, 0.9), strip=(0.0, 150.0))
    path = _lane_ref(net, 0)  # the cyclist comes from the kerb strip, next to lane 0
    sc.paths, sc.tags = [path], ("lane0",)
    w = net.lane_width
    t_m, dur = _u(rng, 2.0, 6.0), _u(rng, 2.0, 3.0)
    v_b = _u(rng, 3.5, 6.0)
    s_b = sc.s0 + sc.v0 * (t_m + dur) - v_b * (t_m + dur) + _u(rng, 8.0, 20.0)
    d_from = -(w / 2 + 1.0)
    off = d_from + (d_from * -1 - 0.6) * smoothstep(TIME, t_m, dur)
    sc.agents.vehicles.append(_vehicle(rng, "cyclist", path, 0, s_b, v_b, v_des=v_b, offset=off,
                                       size=(SUITE_CFG.bike_length, SUITE_CFG.bike_width),
                                       kind=AgentKind.BICYCLE))
    _side_traffic(rng, net, sc, 0)
    sc.check = lambda s, i: _enters_lane_ahead(s, "cyclist", path, 40.0)
    return sc


def _parked_strip(rng, sc: Scene, net: Corridor, path: RefPath, s_from: float, s_to: float,
                  prefix: str = "parked") -> list[tuple[float, float]]:
    """Parked cars in the kerb strip; returns their (s, length)."""
    out = []
    s = s_from
    w = net.lane_width
    d = -(w / 2 + 1.3)
    i = 0
    while s < s_to:
        length, width = _car(rng)
        x, y, h, _ = path.pose(np.array([s]))
        sc.agents.statics.append(StaticPlan(f"{prefix}{i}", float(x[0] - d * np.sin(h[0])),
                                            float(y[0] + d * np.cos(h[0])), float(h[0]), length, width))
        out.append((s, length))
        s += length + _u(rng, 1.0, 8.0)
        i += 1
    return out


def t_pedestrian_behind_parked_vehicle(rng):
    net, sc, path = _basic_corridor(rng, v_frac=(0.6, 0.85), strip=(0.0, 160.0), lanes=(2, 2))
    sc.tags = ("lane0",)
    path = _lane_ref(net, 0)
    sc.paths = [path]
    w = net.lane_width
    s_ped = sc.s0 + _u(rng, 35, 70)
    _parked_strip(rng, sc, net, path, s_ped - 25, s_ped - 3.5)
    # A van right where the pedestrian steps out.
    x, y, h, _ = path.pose(np.array([s_ped - 3.5]))
    d = -(w / 2 + 1.3)
    sc.agents.statics.append(StaticPlan("van", float(x[0] - d * np.sin(h[0])), float(y[0] + d * np.cos(h[0])),
                                        float(h[0]), 5.6, 2.1))
    v_p = _u(rng, *SUITE_CFG.ped_speed)
    t_arr = _arrival(sc.s0, s_ped, sc.v0)
    t_start = max(0.5, t_arr - _u(rng, 1.5, 4.0) - (w / 2 + 1.6) / v_p)
    sc.agents.walkers.append(WalkPlan("ped", _walk_across(path, s_ped, -(w / 2 + 1.8), w * 1.6), v_p, t_start))
    sc.check = lambda s, i: _crosses_lane(s, "ped", path)
    return sc


def t_jaywalker(rng):
    net, sc, path = _basic_corridor(rng, v_frac=(0.6, 0.9))
    w = net.lane_width
    s_ped = sc.s0 + _u(rng, 40, 80)
    v_p = _u(rng, *SUITE_CFG.ped_speed)
    lane = _ego_lane(sc)
    far = (len(net.lanes) - lane + len(net.oncoming)) * w
    sign = 1.0 if rng.random() < 0.5 else -1.0  # from the left (across oncoming) or the kerb
    d_side = far if sign > 0 else w / 2 + 1.5
    # The pedestrian reaches the ego lane centre 0.5-3 s before the ego would at its speed.
    t_c = _arrival(sc.s0, s_ped, sc.v0) - _u(rng, 0.5, 3.0)
    if t_c < 1.0:
        raise Redraw("no time for the crossing before the ego arrives")
    d0 = sign * min(d_side, v_p * t_c)
    d1 = -sign * (w / 2 + 1.5 if sign > 0 else far)
    t_start = t_c - abs(d0) / v_p
    sc.agents.walkers.append(WalkPlan("jaywalker", _walk_across(path, s_ped, d0, d1), v_p, t_start))
    _side_traffic(rng, net, sc, lane, density=(60, 120))
    sc.agents.vehicles = [p for p in sc.agents.vehicles if not p.id.startswith("o")]
    sc.check = lambda s, i: _crosses_lane(s, "jaywalker", path)
    return sc


def t_waiting_for_pedestrian_to_cross(rng):
    s_cw = _u(rng, 90, 130)
    net = _corridor(rng, crosswalk_s=s_cw, length_in=s_cw + 40, lanes=(2, 2), radius=None)
    path = _lane_ref(net, 0)
    sc = Scene(net.map, net.roadblocks, [path], s_cw - _u(rng, 35, 70), net.speed_limit * _u(rng, 0.4, 0.7))
    sc.tags = ("lane0",)
    w = net.lane_width
    t_arr = _arrival(sc.s0, s_cw, sc.v0)
    for i in range(int(rng.integers(1, 4))):
        v_p = _u(rng, *SUITE_CFG.ped_speed)
        t0 = max(0.0, t_arr - _u(rng, 3.0, 6.0) + 1.5 * i)
        line = _walk_across(path, s_cw + _u(rng, -1.0, 1.0), -(w / 2 + 2.0), (len(net.lanes) + len(net.oncoming)) * w)
        sc.agents.walkers.append(WalkPlan(f"ped{i}", line, v_p, t0))
    sc.check = lambda s, i: float(np.min(s.ego.vx)) < 1.0
    return sc


def t_traversing_pickup_dropoff(rng):
    net, sc, path = _basic_corridor(rng, v_frac=(0.4, 0.7), lanes=(2, 2), bay=(40.0, 140.0),
                                    radius=None)
    sc.tags = ("lane0",)
    path = _lane_ref(net, 0)
    sc.paths = [path]
    sc.s0 = _u(rng, 20, 40)
    w = net.lane_width
    _parked_strip(rng, sc, net, path, 45.0, 135.0)
    # Free bays between the parked cars.
    sc.agents.statics = [o for i, o in enumerate(sc.agents.statics) if i % 3 != 1]
    t_p, dur = _u(rng, 1.0, 5.0), _u(rng, 3.0, 4.0)
    s_pull = sc.s0 + _u(rng, 30, 55)
    d0 = -(w / 2 + 1.3)
    off = d0 * (1.0 - smoothstep(TIME, t_p, dur))
    v_target = net.speed_limit * 0.6
    puller = _vehicle(rng, "pullout", path, 0, s_pull, 0.0, v_des=v_target, offset=off)
    puller.stop_s, puller.stop_on = s_pull + 3.0, TIME < t_p
    # Clear the bay around the car that pulls out.
    px, py, _, _ = path.pose(np.array([s_pull]))
    sc.agents.statics = [o for o in sc.agents.statics if np.hypot(o.x - px[0], o.y - py[0]) > 7.0]
    sc.agents.vehicles.append(puller)
    sc.check = lambda s, i: _enters_lane_ahead(s, "pullout", path, 60.0)
    return sc
