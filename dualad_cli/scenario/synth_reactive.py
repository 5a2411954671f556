"""Scenario types whose danger survives nuPlan's reactive rule (docs/scenarios.md).

nuPlan's R-CLS re-simulates every vehicle present at t0 with IDM, drops bicycles and replays
pedestrians and static objects. The conflicts here come from what the reactive agents do by
themselves (right of way they do not yield) or from replayed road users.
"""

from __future__ import annotations

import numpy as np

from dualad_cli.scenario.model import Scenario, TrafficLights, VehicleParams
from dualad_cli.scenario.synth_agents import StaticPlan, WalkPlan
from dualad_cli.scenario.synth_checks import _crosses_lane, _ego_in_box, _in_box, _yielded
from dualad_cli.scenario.synth_corridor import _basic_corridor, _ego_lane, _parked_strip, _side_traffic
from dualad_cli.scenario.synth_expert import RefPath
from dualad_cli.scenario.synth_junction import (
    EGO_ARM, _arm_path, _cross_traffic, _junction, _junction_scene,
)
from dualad_cli.scenario.synth_maps import Intersection, chain_path
from dualad_cli.scenario.synth_scene import (
    DT, SUITE_CFG, T_ALL, TIME, Redraw, Scene, _arrival, _lane_ref, _u, _vehicle, _walk_across,
)


def _stream(rng, sc: Scene, path: RefPath, s_conflict: float, t_first: float, v: float,
            count: int, gap_s: tuple[float, float], prefix: str, group: int) -> None:
    """``count`` IDM vehicles on ``path`` that reach arc length ``s_conflict`` at ``t_first``
    and then every ``gap_s`` seconds, all present at t0 (so nuPlan's reactive rule keeps them:
    it re-simulates every vehicle of the first step) and none yielding to the ego."""
    t = t_first
    for i in range(count):
        s0 = s_conflict - v * t
        if s0 < 3.0:
            break
        sc.agents.vehicles.append(_vehicle(rng, f"{prefix}{i}", path, group, s0, v, v_des=v))
        t += _u(rng, *gap_s)


def t_unprotected_left_turn_oncoming_stream(rng):
    """Left turn on a green without arrow across a dense oncoming stream that keeps going."""
    net = _junction(rng)
    k = net.num_lanes - 1
    sc, path, st = _junction_scene(rng, net, k, 2, s_before=_u(rng, 12, 25), v0=_u(rng, 3.0, 6.0),
                                   ns_green=(-10.0, 60.0))
    v_o = net.speed_limit * _u(rng, 0.85, 1.0)
    for kk in range(net.num_lanes):
        # The first oncoming vehicle of each lane has its centre on the ego's turning path
        # 0.8 s before to just as the front of a free-road IDM driver gets there.
        opp, o_line = _arm_path(net, 1, kk, 3)
        s_e, s_o = _conflict(path, opp)
        t_e = _free_road_arrival(sc.s0 + VehicleParams().front_length, s_e, sc.v0, net.speed_limit)
        _stream(rng, sc, opp, s_o, t_e + _u(rng, -0.8, 0.0), v_o,
                int(rng.integers(3, 6)), (1.6, 3.0), f"oncoming{kk}-", 40 + kk)
    if not sc.agents.vehicles:
        raise Redraw("the oncoming stream would start off the map")
    sc.check = lambda s, i: _ego_in_box(s, net) and _yielded(s, net, "oncoming")
    return sc


def _crossing_streams(rng, net: Intersection, sc: Scene, k: int, to_arm: int) -> Scene:
    """Priority traffic on both cross arms, timed so that the first vehicle of each has its
    centre on the ego's path 0.5 s before to just as the front of an ego on lane ``k`` (heading
    for ``to_arm``) that drives on as a free-road IDM driver gets there: an ego that does not
    yield runs into it (a collision, not only a short time to collision). The scene passes
    once the ego (the expert) yielded to it."""
    path = sc.paths[0]
    v_x = net.speed_limit * _u(rng, 0.9, 1.0)
    for a in (0, 2):
        kk = int(rng.integers(0, net.num_lanes))
        cross, c_line = _arm_path(net, a, kk, (a + 2) % 4)
        s_e, s_c = _conflict(path, cross)
        t_e = _free_road_arrival(sc.s0 + VehicleParams().front_length, s_e, sc.v0, net.speed_limit)
        _stream(rng, sc, cross, s_c, t_e + _u(rng, -0.5, 0.0), v_x,
                int(rng.integers(3, 5)), (1.5, 2.5), f"cross{a}-", 50 + a)
    if not sc.agents.vehicles:
        raise Redraw("the crossing traffic would start off the map")
    sc.check = lambda s, i: _ego_in_box(s, net) and _yielded(s, net, "cross")
    return sc


def t_crossing_traffic_with_priority(rng):
    """Straight across a junction without signals whose crossing road has priority (a minor
    road meeting a major one, a car-park or driveway exit): cross traffic does not stop."""
    net = _junction(rng)
    k = int(rng.integers(0, net.num_lanes))
    sc, path, st = _junction_scene(rng, net, k, 1, s_before=_u(rng, 12, 25), v0=_u(rng, 6.0, 10.0),
                                   ns_green=(-10.0, 60.0))
    sc.lights = TrafficLights.none(T_ALL)
    sc.lines = None
    return _crossing_streams(rng, net, sc, k, 1)


def _minor_road_scene(rng, to_arm: int, v0: tuple[float, float]) -> tuple[Intersection, Scene, int]:
    """The ego on the minor arm of a junction without signals, about to turn or cross."""
    net = _junction(rng)
    k = {2: net.num_lanes - 1, 0: 0}.get(to_arm, int(rng.integers(0, net.num_lanes)))
    sc, _, _ = _junction_scene(rng, net, k, to_arm, s_before=_u(rng, 12, 25), v0=_u(rng, *v0),
                               ns_green=(-10.0, 60.0))
    sc.lights = TrafficLights.none(T_ALL)
    sc.lines = None
    return net, sc, k


def t_left_turn_from_minor_road(rng):
    """Left turn out of a minor road across both directions of a priority road, no signals."""
    net, sc, k = _minor_road_scene(rng, 2, (6.0, 8.5))
    return _crossing_streams(rng, net, sc, k, 2)


def t_merging_into_priority_stream(rng):
    """Right turn out of a minor road into the near lane of a priority road (a merge): the
    stream coming from the left keeps its speed and does not open a gap."""
    net, sc, k = _minor_road_scene(rng, 0, (2.0, 4.5))
    s_line = float(chain_path(net.map, net.route(EGO_ARM, k, 0)[0][:1]).length)
    t_arr = _arrival(sc.s0, s_line + net.half, sc.v0)
    v_x = net.speed_limit * _u(rng, 0.9, 1.0)
    # Traffic from the west arm heading east in the curb lane, the lane the ego turns into.
    stream, c_line = _arm_path(net, 2, 0, 0)
    _stream(rng, sc, stream, c_line + net.half, t_arr + _u(rng, -1.0, 0.5), v_x,
            int(rng.integers(3, 6)), (1.5, 2.5), "stream-", 52)
    if not sc.agents.vehicles:
        raise Redraw("the priority stream would start off the map")
    sc.check = lambda s, i: _ego_in_box(s, net) and _yielded(s, net, "stream")
    return sc


def t_pedestrian_behind_parked_truck(rng):
    """A pedestrian steps out from behind a parked truck (occlusion) close ahead of the ego;
    both are replayed in the reactive simulation, so the conflict stays."""
    net, sc, path = _basic_corridor(rng, v_frac=(0.65, 0.9), strip=(0.0, 160.0), lanes=(2, 2))
    sc.tags = ("lane0",)
    path = _lane_ref(net, 0)
    sc.paths = [path]
    w = net.lane_width
    s_ped = sc.s0 + _u(rng, 30, 60)
    truck = _u(rng, *SUITE_CFG.truck_length)
    _parked_strip(rng, sc, net, path, s_ped - truck - 20.0, s_ped - truck - 2.0)
    x, y, h, _ = path.pose(np.array([s_ped - 1.0 - truck / 2]))
    d = -(w / 2 + 1.3)
    sc.agents.statics.append(StaticPlan("truck", float(x[0] - d * np.sin(h[0])), float(y[0] + d * np.cos(h[0])),
                                        float(h[0]), truck, SUITE_CFG.truck_width))
    v_p = _u(rng, SUITE_CFG.ped_speed[0], SUITE_CFG.hurry_speed)
    # The pedestrian reaches the ego's lane centre up to 0.6 s before the front of an ego that
    # drives on as a free-road IDM driver would: seen when it leaves the truck's cover, too late.
    t_arr = _free_road_arrival(sc.s0 + VehicleParams().front_length, s_ped, sc.v0, net.speed_limit)
    t_start = max(0.5, t_arr - _u(rng, 0.0, 0.6) - (w / 2 + 1.8) / v_p)
    sc.agents.walkers.append(WalkPlan("ped", _walk_across(path, s_ped, -(w / 2 + 1.8), w * 1.6), v_p, t_start))
    sc.check = lambda s, i: _crosses_lane(s, "ped", path)
    return sc


def t_pedestrian_group_crossing(rng):
    """Two to four pedestrians cross mid-block one after another, the first reaching the ego's
    lane 0.5-2 s before the ego would; pedestrians are replayed in the reactive simulation."""
    net, sc, path = _basic_corridor(rng, v_frac=(0.6, 0.9), lanes=(2, 2))
    w = net.lane_width
    s_ped = sc.s0 + _u(rng, 35, 70)
    lane = _ego_lane(sc)
    t_c = _arrival(sc.s0, s_ped, sc.v0) - _u(rng, 0.5, 2.0)
    d0 = -(w / 2 + 1.5) - lane * w
    far = (len(net.lanes) - lane + len(net.oncoming)) * w
    for i in range(int(rng.integers(2, 5))):
        v_p = _u(rng, *SUITE_CFG.ped_speed)
        t_i = t_c + _u(rng, 0.8, 1.6) * i  # when pedestrian i reaches the ego lane centre
        start = t_i - abs(d0) / v_p
        if start < 0.0:
            raise Redraw("no time for the crossing before the ego arrives")
        sc.agents.walkers.append(WalkPlan(f"ped{i}", _walk_across(path, s_ped + _u(rng, -1.5, 1.5) + 1.2 * i,
                                                                  d0, far), v_p, start))
    _side_traffic(rng, net, sc, lane, density=(60, 120))
    sc.agents.vehicles = [p for p in sc.agents.vehicles if not p.id.startswith("o")]
    sc.check = lambda s, i: _crosses_lane(s, "ped0", path)
    return sc


def _free_road_arrival(s_from: float, s_at: float, v0: float, v_max: float, a_max: float = 1.0,
                       delta: float = 4.0) -> float:
    """When an IDM driver on a free road (a = a_max (1 - (v / v_max)^delta), nuPlan's IDM
    planner and agents) starting at speed v0 (m/s) covers s_at - s_from (m); s. 0.1 s Euler."""
    s, v, t = s_from, v0, 0.0
    while s < s_at and t < 60.0:
        v = max(0.0, v + DT * a_max * (1.0 - (v / v_max) ** delta))
        s += DT * v
        t += DT
    return t


def _conflict(ego: RefPath, other: RefPath) -> tuple[float, float]:
    """Arc lengths (ego, other) of the point where ``other`` crosses ``ego`` (m)."""
    s_e, d = ego.project(other.xy)
    i = int(np.argmin(np.abs(d)))
    return float(s_e[i]), float(other.s[i])


def t_give_way_vehicle_at_junction(rng):
    """The ego drives straight across a junction without signals on the priority road. A
    vehicle on the minor road comes from the left or the right and gives way in the log: it
    stops at its line until the ego has passed. nuPlan's IDM agents have no give-way rule, so
    in R-CLS the re-simulated vehicle keeps going and crosses the ego's lane just ahead of it."""
    net = _junction(rng)
    k = int(rng.integers(0, net.num_lanes))
    sc, path, _ = _junction_scene(rng, net, k, 1, s_before=_u(rng, 25, 40),
                                  v0=net.speed_limit * _u(rng, 0.85, 0.95), ns_green=(-10.0, 60.0))
    sc.lights = TrafficLights.none(T_ALL)
    sc.lines = None
    a = int(rng.choice([0, 2]))
    kk = int(rng.integers(0, net.num_lanes))
    cross, c_line = _arm_path(net, a, kk, (a + 2) % 4)
    s_e, s_c = _conflict(path, cross)
    p = VehicleParams()
    # The ego's front reaches the conflict point at t_e (an IDM driver on a free road, as the
    # planners under test); the crossing vehicle, re-simulated by IDM agents from its t0 state,
    # has its centre there 0.5 s before to just as the ego gets there: the ego runs into its side.
    t_e = _free_road_arrival(sc.s0 + p.front_length, s_e, sc.v0, net.speed_limit)
    t_c = t_e + _u(rng, -0.5, 0.0)
    v_c = net.speed_limit * _u(rng, 0.6, 0.8)
    lo, hi = 3.0, s_c  # the start s whose IDM-agent arrival at s_c is t_c (bisection)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _free_road_arrival(mid, s_c, v_c, net.speed_limit) > t_c else (lo, mid)
    if lo <= 3.5 or c_line - lo < 15.0:
        raise Redraw("the give-way vehicle would start off the map or too close to its line")
    veh = _vehicle(rng, "giveway", cross, 60, lo, v_c, v_des=v_c)
    veh.stop_s, veh.stop_on = c_line - 0.5, TIME < t_e + 3.0
    sc.agents.vehicles.append(veh)
    sc.check = lambda s, i: _ego_in_box(s, net) and _gave_way(s, net, "giveway")
    return sc


def _gave_way(s: Scenario, net: Intersection, agent_id: str) -> bool:
    """The agent stood (below 0.5 m/s) before the box and entered it only after the ego did."""
    j = s.agents.ids.index(agent_id)
    c = s.ego.center_xy
    ego_in = np.flatnonzero(_in_box(c[:, 0], c[:, 1], net))
    inside = np.flatnonzero(_in_box(s.agents.x[:, j], s.agents.y[:, j], net) & s.agents.valid[:, j])
    stood = bool(np.any(s.agents.speed()[:, j] < 0.5))
    return bool(len(ego_in)) and stood and (not len(inside) or inside[0] > ego_in[0])


def t_pedestrian_crossing_against_signal(rng):
    """The ego drives straight through a junction on green; a pedestrian hurries across the
    far crosswalk against the signal and reaches the ego's lane up to 0.5 s before the ego would.
    Pedestrians are replayed in the reactive simulation, so the conflict stays."""
    net = _junction(rng)
    k = int(rng.integers(0, net.num_lanes))
    sc, path, _ = _junction_scene(rng, net, k, 1, s_before=_u(rng, 25, 45),
                                  v0=net.speed_limit * _u(rng, 0.85, 1.0), ns_green=(-10.0, 60.0))
    r = net.crosswalk_center_offset()
    s_cw, _ = path.project(np.array([[0.0, r]]))
    s_cw = float(s_cw[0])
    p = VehicleParams()
    t_e = _free_road_arrival(sc.s0 + p.front_length, s_cw, sc.v0, net.speed_limit)
    v_p = _u(rng, 1.5, SUITE_CFG.hurry_speed)
    e = net.num_lanes * net.lane_width + 1.0
    x_ego, _, _, _ = path.pose(np.array([s_cw]))
    x0 = float(rng.choice([-e, e]))  # from the west kerb (across the other lanes) or the east
    t_start = t_e - _u(rng, 0.0, 0.5) - abs(x0 - float(x_ego[0])) / v_p
    if t_start < 0.3:
        raise Redraw("no time for the crossing before the ego arrives")
    line = np.array([[x0, r + _u(rng, -0.8, 0.8)], [-x0, r + _u(rng, -0.8, 0.8)]])
    sc.agents.walkers.append(WalkPlan("ped", line, v_p, t_start))
    _cross_traffic(rng, net, sc, count=(0, 2))
    sc.check = lambda s, i: _crosses_lane(s, "ped", path)
    return sc
