"""Scenario types at a signalised four-way intersection (the ego approaches from the south)."""

from __future__ import annotations

import numpy as np

from dualad_cli.scenario.model import LightStatus, TrafficLights, VehicleParams
from dualad_cli.scenario.synth_agents import AGENT_CFG, WalkPlan
from dualad_cli.scenario.synth_checks import _ego_in_box, _runs_red
from dualad_cli.scenario.synth_expert import RefPath, stop_line_obstacle
from dualad_cli.scenario.synth_maps import (
    Intersection, build_intersection, chain_path, lane_by_id, two_phase_plan,
)
from dualad_cli.scenario.synth_scene import (
    DT, SUITE_CFG, T_ALL, Redraw, Scene, _arrival, _u, _vehicle,
)


EGO_ARM = 3  # the ego approaches from the south, heading north
_NS, _EW = (1, 3), (0, 2)


def _junction(rng) -> Intersection:
    cfg = SUITE_CFG
    return build_intersection(num_lanes=int(rng.integers(1, 3)), lane_width=_u(rng, *cfg.lane_width),
                              arm_length=cfg.arm_length,
                              speed_limit=float(rng.choice(cfg.junction_limits)),
                              turn_speed=cfg.junction_turn_speed)


def _junction_scene(rng, net: Intersection, k: int, to_arm: int, *, s_before: float,
                    v0: float, ns_green: tuple[float, float]) -> tuple[Scene, RefPath, np.ndarray]:
    """The ego on inbound lane (EGO_ARM, k) heading to ``to_arm``; NS green over ``ns_green``."""
    _, rbs = net.route(EGO_ARM, k, to_arm)
    path, s_line = _arm_path(net, EGO_ARM, k, to_arm)
    ns, ew = two_phase_plan(T_ALL, DT, ns_green)
    ids, status = [], []
    for (a, kk, b), cid in sorted(net.connector.items()):
        ids.append(cid)
        status.append(ns if a in _NS else ew)
    lights = TrafficLights(tuple(ids), np.stack(status, 1))
    ego_status = ns
    sc = Scene(net.map, rbs, [path], max(5.0, s_line - s_before), v0, lights=lights)
    sc.lines = [[stop_line_obstacle(s_line, ego_status, VehicleParams())]]
    sc.tags = (f"lane{k}",)
    return sc, path, ego_status


def _arm_path(net: Intersection, a: int, k: int, b: int) -> tuple[RefPath, float]:
    """The path from inbound lane (a, k) through its connector to arm b, each lane's posted
    limit along it, and the arc length of the stop line (the end of the inbound lane)."""
    lanes, _ = net.route(a, k, b)
    by_id = lane_by_id(net.map)
    limits = np.concatenate([np.full(len(by_id[l].centerline), by_id[l].speed_limit) for l in lanes])
    path = RefPath.from_xy(np.vstack([by_id[l].centerline for l in lanes]), limits)
    return path, float(chain_path(net.map, lanes[:1]).length)


def _cross_traffic(rng, net: Intersection, sc: Scene, arms=(0, 2), count=(0, 3), prefix="x"):
    """Vehicles on the other arms going straight, obeying their lights."""
    st = {cid: sc.lights.status[:, i] for i, cid in enumerate(sc.lights.lane_connector_ids)}
    g = 30
    for a in arms:
        for k in range(net.num_lanes):
            path, s_line = _arm_path(net, a, k, (a + 2) % 4)
            status = st[net.connector[(a, k, (a + 2) % 4)]]
            on = status != LightStatus.GREEN
            s = s_line - _u(rng, 5, 40)
            for i in range(int(rng.integers(*count))):
                v = net.speed_limit * _u(rng, 0.5, 0.9)
                s_i = max(s, 3.0)
                if on[0]:
                    # Facing a light that is not green at t0, it starts where it can stop at
                    # its line braking comfortably: nearer, it could not stop and would run the
                    # red (nuPlan's IDM agents stop there, so NR and R would differ).
                    s_i = min(s_i, s_line - 0.5 - v * v / (2 * AGENT_CFG.b_comfort)
                              - SUITE_CFG.traffic_min_spacing)
                veh = _vehicle(rng, f"{prefix}{a}{k}-{i}", path, g, s_i, v, v_des=net.speed_limit * 0.9)
                veh.stop_s, veh.stop_on = s_line - 0.5, on
                if s_i >= 3.0:
                    sc.agents.vehicles.append(veh)
                s = min(s, s_i) - _u(rng, 15, 35)
            g += 1


def t_starting_straight_traffic_light_intersection_traversal(rng):
    net = _junction(rng)
    k = int(rng.integers(0, net.num_lanes))
    t_g = _u(rng, 1.0, 5.0)
    sc, path, st = _junction_scene(rng, net, k, 1, s_before=_u(rng, 4.5, 6.5), v0=0.0, ns_green=(t_g, 60.0))
    _cross_traffic(rng, net, sc, count=(0, 2))
    sc.check = lambda s, i: s.ego.vx[0] < 0.5 and _ego_in_box(s, net)
    return sc


def t_starting_left_turn(rng):
    net = _junction(rng)
    k = net.num_lanes - 1
    t_g = _u(rng, 0.0, 3.0)
    sc, path, st = _junction_scene(rng, net, k, 2, s_before=_u(rng, 4.5, 10.0), v0=_u(rng, 0.0, 2.0), ns_green=(t_g, 60.0))
    if rng.random() < 0.6:
        opp, s_line = _arm_path(net, 1, 0, 3)
        sc.agents.vehicles.append(_vehicle(rng, "oncoming", opp, 40, s_line - _u(rng, 40, 110), net.speed_limit * 0.85,
                                           v_des=net.speed_limit * 0.9, constant_speed=True))
    _cross_traffic(rng, net, sc, count=(0, 2))
    sc.check = lambda s, i: _ego_in_box(s, net)
    return sc


def t_starting_right_turn(rng):
    net = _junction(rng)
    t_g = _u(rng, 0.0, 3.0)
    sc, path, st = _junction_scene(rng, net, 0, 0, s_before=_u(rng, 4.5, 10.0), v0=_u(rng, 0.0, 2.0), ns_green=(t_g, 60.0))
    if rng.random() < 0.7:
        # A pedestrian on the east arm's crosswalk, walking with the north-south green.
        r = net.crosswalk_center_offset()
        e = net.num_lanes * net.lane_width + 1.0
        start, end = (np.array([r, -e]), np.array([r, e])) if rng.random() < 0.5 else (np.array([r, e]), np.array([r, -e]))
        sc.agents.walkers.append(WalkPlan("ped", np.array([start, end]), _u(rng, *SUITE_CFG.ped_speed), t_g + _u(rng, 0.0, 4.0)))
    _cross_traffic(rng, net, sc, count=(0, 2))
    sc.check = lambda s, i: _ego_in_box(s, net)
    return sc


def t_unprotected_left_turn_oncoming(rng):
    net = _junction(rng)
    k = net.num_lanes - 1
    sc, path, st = _junction_scene(rng, net, k, 2, s_before=_u(rng, 25, 45), v0=_u(rng, 5.0, 8.0),
                                   ns_green=(-10.0, 60.0))
    s_line = float(chain_path(net.map, net.route(EGO_ARM, k, 2)[0][:1]).length)
    t_arr = _arrival(sc.s0, s_line + 8.0, sc.v0)
    opp, o_line = _arm_path(net, 1, net.num_lanes - 1, 3)
    v_o = net.speed_limit * _u(rng, 0.8, 1.0)
    for i in range(int(rng.integers(1, 3))):
        t_o = t_arr + _u(rng, -1.0, 1.5) + 2.5 * i
        sc.agents.vehicles.append(_vehicle(rng, f"oncoming{i}", opp, 40, o_line + net.half - v_o * t_o, v_o,
                                           v_des=v_o, constant_speed=True))
    sc.agents.vehicles = [p for p in sc.agents.vehicles if p.s0 > 0.0]
    if not sc.agents.vehicles:
        raise Redraw("oncoming vehicle would start off the map")
    sc.check = lambda s, i: _ego_in_box(s, net)
    return sc


def t_red_light_runner(rng):
    net = _junction(rng)
    k = int(rng.integers(0, net.num_lanes))
    sc, path, st = _junction_scene(rng, net, k, 1, s_before=_u(rng, 30, 50), v0=_u(rng, 7.0, 10.0),
                                   ns_green=(-10.0, 60.0))
    a = int(rng.choice([0, 2]))
    kk = net.num_lanes - 1 if a == 2 else 0
    run, r_line = _arm_path(net, a, kk, (a + 2) % 4)
    s_line = float(chain_path(net.map, net.route(EGO_ARM, k, 1)[0][:1]).length)
    t_arr = _arrival(sc.s0, s_line + net.half, sc.v0)
    v_r = net.speed_limit * _u(rng, 0.9, 1.1)
    t_cross = t_arr + _u(rng, -1.0, 1.0)
    s_start = r_line + net.half - v_r * t_cross
    if s_start < 5.0:
        raise Redraw("runner would start off the map")
    sc.agents.vehicles.append(_vehicle(rng, "runner", run, 50, s_start, v_r, v_des=v_r, constant_speed=True))
    sc.check = lambda s, i: _runs_red(s, "runner", net)
    return sc
