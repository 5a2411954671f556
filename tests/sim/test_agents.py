"""Background agents: log replay and nuPlan's reactive IDM agents (spec C.5, C.6)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dualad_cli.scenario.model import AgentKind
from dualad_cli.sim.agents import IDMAgentsConfig
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode
from tests.factories import AgentSpec, straight_road_scenario
from tests.sim.scenes import ConstantVelocity, StandStill, junction_scenario, light_schedule

EGO_REAR = -1.127  # the parked ego's rear bumper x (rear axle at 0, Pacifica rear length)


def col(r, agent_id):
    return r.scenario.agents.ids.index(agent_id)


def test_idm_constants_are_nuplans():
    c = IDMAgentsConfig()
    assert (c.target_velocity, c.min_gap_to_lead_agent, c.headway_time) == (10.0, 1.0, 1.5)
    assert (c.accel_max, c.decel_max, c.exponent) == (1.0, 2.0, 4.0)
    assert (c.minimum_path_length, c.radius, c.max_route_segments) == (20.0, 100.0, 5)


def test_a_reactive_agent_stops_behind_a_stopped_ego_at_about_its_min_gap():
    sc = straight_road_scenario([AgentSpec("car", -40.0, speed=10.0)], ego_speed=0.0, num_steps=201)
    r = rollout(sc, StandStill(), mode=Mode.REACTIVE)
    j = col(r, "car")
    front = r.agents.x[:, j] + 2.25
    gap = EGO_REAR - front
    assert r.agents.valid[:, j].all()
    assert gap.min() > 0.0  # never touches the ego
    assert r.agents.vx[-1, j] < 0.05
    assert 0.8 < gap[-1] < 2.0  # IDM min gap s0 = 1 m
    # In the log it would have driven through the ego: replay is not what happened.
    assert sc.agents.x[150, j] > 0.0


def test_reactive_agents_drive_at_the_lane_speed_limit_on_a_free_road():
    sc = straight_road_scenario([AgentSpec("car", 10.0, 3.5, speed=12.0)], num_steps=151,
                                speed_limit=13.0)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.REACTIVE)
    v = np.hypot(r.agents.vx[:, col(r, "car")], r.agents.vy[:, col(r, "car")])
    assert v[-1] == pytest.approx(13.0, abs=0.6)
    np.testing.assert_allclose(r.agents.y[:, col(r, "car")], 3.5, atol=1e-9)  # on its lane


def test_reactive_agents_follow_a_slower_agent_without_collision():
    sc = straight_road_scenario([AgentSpec("slow", 40.0, 3.5, speed=4.0),
                                 AgentSpec("fast", 10.0, 3.5, speed=12.0)], num_steps=151)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.REACTIVE)
    gap = r.agents.x[:, col(r, "slow")] - r.agents.x[:, col(r, "fast")] - 4.5
    assert gap.min() > 1.0
    # Both are IDM agents: the slow one speeds up towards the limit while the fast one brakes.
    assert r.agents.vx[:50, col(r, "fast")].min() < 6.5
    assert r.agents.vx[-1, col(r, "fast")] < r.agents.vx[-1, col(r, "slow")]


def test_reactive_agents_stop_at_a_red_light_and_go_on_green():
    light = light_schedule(201, green_from=120)
    sc = junction_scenario([AgentSpec("car", 0.0, speed=10.0)], light, num_steps=201, ego_x0=-20.0)
    r = rollout(sc, StandStill(), mode=Mode.REACTIVE)
    j = col(r, "car")
    assert r.agents.valid[:, j].all()
    x, vx = r.agents.x[:, j], r.agents.vx[:, j]
    front = x + 2.25
    assert front[:120].max() < 50.0  # never past the connector entry while red
    assert vx[115] < 0.1  # waiting
    assert 45.0 < front[115] < 50.0
    assert x[-1] > 55.0 and vx[-1] > 3.0  # through the junction on green


def test_reactive_agents_wait_while_the_light_stays_red():
    sc = junction_scenario([AgentSpec("car", 0.0, speed=10.0)], light_schedule(151, None))
    r = rollout(sc, StandStill(), mode=Mode.REACTIVE)
    assert (r.agents.x[:, col(r, "car")] + 2.25).max() < 50.0


def test_a_light_turning_red_ahead_stops_an_agent_whose_route_was_green():
    light = light_schedule(151, green_from=0)
    light[10:] = 2  # RED from 1 s on, 40 m before the line: enough to brake at 2 m/s^2
    sc = junction_scenario([AgentSpec("car", 0.0, speed=10.0)], light, ego_x0=-20.0)
    r = rollout(sc, StandStill(), mode=Mode.REACTIVE)
    front = r.agents.x[:, col(r, "car")] + 2.25
    assert front.max() < 50.0
    assert r.agents.vx[-1, col(r, "car")] < 0.5  # IDM creeps up to the line (~1 m before it)


def test_bicycles_vanish_and_pedestrians_replay_in_reactive_mode():
    specs = [AgentSpec("bike", 20.0, 3.5, 4.0, kind=AgentKind.BICYCLE, width=0.8, length=1.8),
             AgentSpec("ped", 30.0, -3.0, 1.0, heading=np.pi / 2, kind=AgentKind.PEDESTRIAN,
                       width=0.6, length=0.6),
             AgentSpec("cone", 50.0, 3.5, kind=AgentKind.TRAFFIC_CONE, width=0.5, length=0.5)]
    sc = straight_road_scenario(specs, num_steps=61)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.REACTIVE)
    assert not r.agents.valid[:, col(r, "bike")].any()
    for name in ("ped", "cone"):
        j = col(r, name)
        np.testing.assert_array_equal(r.agents.x[:, j], sc.agents.x[:60, j])
        np.testing.assert_array_equal(r.agents.y[:, j], sc.agents.y[:60, j])
    assert r.agents.num_steps == 60


def test_only_vehicles_present_at_the_start_are_simulated():
    sc = straight_road_scenario([AgentSpec("late", 30.0, 3.5, 5.0, valid_steps=(10, 61))], num_steps=61)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.REACTIVE)
    assert not r.agents.valid[:, 0].any()


def test_an_agent_overlapping_the_ego_is_not_spawned_and_off_map_agents_are_skipped():
    sc = straight_road_scenario([AgentSpec("on-ego", 2.0, 0.5, 5.0), AgentSpec("off-map", 30.0, 30.0, 5.0),
                                 AgentSpec("ok", 30.0, 3.5, 5.0)], num_steps=31)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.REACTIVE)
    assert not r.agents.valid[:, col(r, "on-ego")].any()
    assert not r.agents.valid[:, col(r, "off-map")].any()
    assert r.agents.valid[:, col(r, "ok")].all()


def test_a_vehicle_is_snapped_onto_its_lane_centre_with_the_lane_heading():
    sc = straight_road_scenario([AgentSpec("car", 30.0, 3.9, 5.0, heading=0.1)], num_steps=11)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.REACTIVE)
    j = col(r, "car")
    assert r.agents.y[0, j] == pytest.approx(3.5)
    assert r.agents.heading[0, j] == pytest.approx(0.0)
    assert r.agents.x[0, j] == pytest.approx(30.0)


def test_agents_farther_than_100_m_from_the_ego_are_deleted_for_good():
    sc = straight_road_scenario([AgentSpec("away", 80.0, 3.5, 14.0), AgentSpec("near", 20.0, 3.5, 10.0)],
                                ego_speed=0.0, num_steps=61, speed_limit=15.0)
    r = rollout(sc, StandStill(), mode=Mode.REACTIVE)
    j = col(r, "away")
    valid = r.agents.valid[:, j]
    first_gone = int(np.argmin(valid))
    assert 0 < first_gone and not valid[first_gone:].any()
    centre_dist = np.hypot(r.agents.x[first_gone - 1, j] - 1.461, r.agents.y[first_gone - 1, j])
    assert centre_dist > 100.0 and r.agents.x[first_gone - 2, j] - 1.461 < 100.0 + 1.5
    assert r.agents.valid[:, col(r, "near")].all()


def test_reactive_agents_react_to_the_ego_state_of_the_same_iteration():
    # Ego stands still right in front of the agent for the whole run: the agent brakes from the
    # first step (it sees ego_0), so its speed at step 1 is already below its initial speed.
    sc = straight_road_scenario([AgentSpec("car", -12.0, speed=8.0)], ego_speed=0.0, num_steps=21)
    r = rollout(sc, StandStill(), mode=Mode.REACTIVE)
    assert r.agents.vx[1, 0] < 8.0 - 0.1


# ------------------------------------------------------------------ batched internals (spec C.5)
def curved_lane_xy(radius: float = 40.0, sweep: float = 1.2, n: int = 60) -> np.ndarray:
    a = np.linspace(0.0, sweep, n)
    return np.stack([radius * np.sin(a), radius * (1.0 - np.cos(a))], -1)


def test_batched_lane_projection_and_interpolation_match_the_polyline_rules():
    from dataclasses import replace as dc_replace

    from dualad_cli.geometry import Polyline
    from dualad_cli.scenario.map_index import MapIndex
    from dualad_cli.sim.agents import _lane_cache
    from tests.factories import straight_road_map

    base = straight_road_map(num_lanes=1)
    xy = curved_lane_xy()
    curved = dc_replace(base.lanes[0], id="curve", centerline=xy,
                        left_boundary=xy + [0.0, 1.75], right_boundary=xy - [0.0, 1.75])
    mi = MapIndex(dc_replace(base, lanes=(base.lanes[0], curved)))
    cache = _lane_cache(mi, 1.0)
    rng = np.random.default_rng(3)
    lanes = np.array([0, 1, 1, 0, 1, 1])
    pts = np.array([[10.0, 0.4], [5.0, 1.0], [30.0, 14.0], [-60.0, 0.0], [20.0, 6.0], [0.0, -3.0]])
    pts = pts + rng.normal(0.0, 0.2, pts.shape)
    s, hd = cache.project(lanes, pts)
    for q, (lane, p) in enumerate(zip(lanes, pts)):
        path = cache.paths[lane]
        s_ref, _, k = path.project(p[None])
        assert s[q] == pytest.approx(s_ref[0], abs=1e-9)
        assert hd[q] == pytest.approx(path.heading[k[0]], abs=1e-12)
    x, y, h = cache.interpolate(lanes, s)
    for q, lane in enumerate(lanes):
        ref = cache.paths[lane].interpolate(s[q])
        np.testing.assert_allclose([x[q], y[q], h[q]], ref, atol=1e-9)
    assert isinstance(cache.paths[1], Polyline)


def test_a_vehicle_blocked_only_by_an_unspawned_vehicle_is_spawned():
    # "first" overlaps the ego and is skipped; "second" overlaps "first" but not the ego: only
    # already spawned agents block (nuPlan builds the agents one after another).
    sc = straight_road_scenario([AgentSpec("first", 4.5, 0.0, 5.0), AgentSpec("second", 8.0, 0.0, 5.0),
                                 AgentSpec("third", 10.0, 0.0, 5.0)], num_steps=11)
    r = rollout(sc, ConstantVelocity(10.0), mode=Mode.REACTIVE)
    assert not r.agents.valid[:, col(r, "first")].any()
    assert r.agents.valid[:, col(r, "second")].all()
    assert not r.agents.valid[:, col(r, "third")].any()  # overlaps the spawned "second"


def test_deleting_a_far_agent_leaves_the_others_as_they_were():
    follow = [AgentSpec("lead", 40.0, 3.5, 3.0), AgentSpec("follower", 20.0, 3.5, 9.0)]
    away = AgentSpec("away", 90.0, 0.0, 14.0)
    with_away = straight_road_scenario(follow + [away], ego_speed=0.0, num_steps=81, speed_limit=15.0)
    without = straight_road_scenario(follow, ego_speed=0.0, num_steps=81, speed_limit=15.0)
    r1 = rollout(with_away, StandStill(), mode=Mode.REACTIVE)
    r2 = rollout(without, StandStill(), mode=Mode.REACTIVE)
    assert not r1.agents.valid[-1, col(r1, "away")]  # deleted on the way
    for name in ("lead", "follower"):
        np.testing.assert_allclose(r1.agents.x[:, col(r1, name)], r2.agents.x[:, col(r2, name)], atol=1e-12)
        np.testing.assert_allclose(r1.agents.vx[:, col(r1, name)], r2.agents.vx[:, col(r2, name)], atol=1e-12)


def test_views_list_the_visible_agents_of_each_step_for_both_models():
    from dualad_cli.scenario.map_index import MapIndex
    from dualad_cli.sim.agents import LogReplayAgents, ReactiveAgents
    from dualad_cli.sim.state import AgentsView

    sc = straight_road_scenario([AgentSpec("car", 30.0, 3.5, 5.0),
                                 AgentSpec("late", 60.0, valid_steps=(10, 41)),
                                 AgentSpec("ped", 20.0, -3.0, kind=AgentKind.PEDESTRIAN, valid_steps=(0, 20))],
                                num_steps=41)
    replay = LogReplayAgents(sc, 40)
    for step in (0, 5, 15, 25, 39):
        got, ref = replay.view(step), AgentsView.from_tracks(sc.agents, step)
        assert got.ids == ref.ids
        for f in ("index", "kind", "x", "y", "heading", "vx", "vy", "length", "width"):
            np.testing.assert_array_equal(getattr(got, f), getattr(ref, f))
    reactive = ReactiveAgents(sc, MapIndex(sc.map), 40)
    v0 = reactive.view(0)
    assert v0.ids == ("car", "ped")  # the late vehicle is never spawned
    assert v0.x[0] == pytest.approx(30.0) and v0.y[0] == pytest.approx(3.5)
    with pytest.raises(ValueError):
        v0.length[0] = 1.0  # sizes are shared between views, so they are read-only


def _comings_and_goings():
    """Agents that appear, leave for good, or leave and come back."""
    specs = [AgentSpec("car", 30.0, 3.5, 5.0), AgentSpec("late", 60.0, valid_steps=(10, 41)),
             AgentSpec("ped", 20.0, -3.0, kind=AgentKind.PEDESTRIAN, valid_steps=(0, 20)),
             AgentSpec("blink", 40.0, 0.0, 2.0, valid_steps=(3, 4)),
             AgentSpec("tail", 80.0, 3.5, 1.0, valid_steps=(35, 41))]
    sc = straight_road_scenario(specs, num_steps=41)
    valid = sc.agents.valid.copy()
    valid[25:28, 0] = False  # "car" leaves for three steps and comes back
    return replace(sc, agents=replace(sc.agents, valid=valid))


@pytest.mark.parametrize("scene", ["comings_and_goings", "near_multiple_vehicles", "changing_lane"])
def test_log_replay_views_are_the_logs_columns_at_every_step_in_any_order(scene):
    """The views of a run of steps with the same visible agents are cut from one gather: every
    step's view is the log's valid columns at that step, field for field, read in order (as a
    rollout reads them), backwards and at random."""
    from dualad_cli.scenario.synth import generate_scenario
    from dualad_cli.sim.agents import LogReplayAgents
    from dualad_cli.sim.state import AgentsView

    if scene == "comings_and_goings":
        sc = _comings_and_goings()
        assert (sc.agents.valid[1:] != sc.agents.valid[:-1]).any(1).sum() >= 5
    else:
        sc = generate_scenario(scene, seed=0, index=0)
    n = sc.num_steps
    steps = list(range(n)) + list(range(n - 1, -1, -1))
    steps += np.random.default_rng(3).integers(0, n, 200).tolist()
    replay = LogReplayAgents(sc, n - 1)
    for step in steps:
        got, ref = replay.view(step), AgentsView.from_tracks(sc.agents, step)
        assert got.ids == ref.ids, step
        for f in ("index", "kind", "x", "y", "heading", "vx", "vy", "length", "width"):
            g, r = getattr(got, f), getattr(ref, f)
            assert g.dtype == r.dtype and np.array_equal(g, r), (step, f)
    with pytest.raises(IndexError):
        replay.view(n)


# ------------------------------------------------------------------ the leader rule (spec C.5 step 3)
def _leaders_after_one_step(specs):
    """Lead gap (gap - l_rear, m) and lead speed of every agent at the first step, with the ego
    parked on lane 0 behind them; and the agents model."""
    from dualad_cli.scenario.map_index import MapIndex
    from dualad_cli.sim.agents import ReactiveAgents
    from dualad_cli.sim.engine import initial_ego_state

    sc = straight_road_scenario(specs, ego_speed=0.0, num_steps=11)
    m = ReactiveAgents(sc, MapIndex(sc.map), 10)
    before = m.idm.progress.copy()
    m.advance(0, initial_ego_state(sc), 0.1)
    return m, before


def test_the_leader_is_the_nearest_box_meeting_the_corridor_with_its_gap_from_the_front():
    # Follower at x = 10 on lane 1 (y = 3.5), standing; a vehicle ahead at x = 40 doing 5 m/s.
    # At the first step no footprint is headway-extended yet (v T is stored after the update),
    # so the gap runs from the follower's front (10 + 2.25) to the leader's rear (40 - 2.25).
    m, _ = _leaders_after_one_step([AgentSpec("follower", 10.0, 3.5, 0.0), AgentSpec("lead", 40.0, 3.5, 5.0)])
    f, lead = 0, 1  # spawn order = log order
    assert m.now.gap[f] == pytest.approx(40.0 - 2.25 - (10.0 + 2.25), abs=1e-9)
    assert m.now.v_lead[f] == pytest.approx(5.0, abs=1e-12)  # its speed along the follower's path
    assert m.now.v_lead[lead] == 0.0  # the road ahead of the leader is free


@pytest.mark.parametrize("dy, leads", [(1.24, True), (1.26, False), (-1.24, True), (-1.26, False)])
def test_a_box_leads_only_when_it_overlaps_the_corridor_of_half_the_agents_width(dy, leads):
    # Cone (0.5 m square) 30 m ahead, offset sideways by dy: the corridor is +-1 m (width 2 m),
    # the cone's half width 0.25 m, so it leads exactly when |dy| <= 1.25 m.
    m, before = _leaders_after_one_step([AgentSpec("car", 10.0, 3.5, 0.0),
                                         AgentSpec("cone", 40.0, 3.5 + dy, kind=AgentKind.TRAFFIC_CONE,
                                                   length=0.5, width=0.5)])
    if leads:
        assert m.now.gap[0] == pytest.approx(40.0 - 0.25 - (10.0 + 2.25), abs=1e-9)
    else:  # the free road: the whole path left, minus l_rear
        assert m.now.gap[0] == pytest.approx(m.paths.length[0] - before[0] - 2.25, abs=1e-9)
    assert m.now.v_lead[0] == 0.0


# ------------------------------------------------------------------ the corridor prefilter is exact
class _RecordingAgents:
    """Runs ``ReactiveAgents`` on a fixed ego sequence and records every step's lead gap and
    lead speed, so two set-ups can be compared leader by leader."""

    def __init__(self, scenario, map_index, cfg=None):
        from dualad_cli.sim.agents import ReactiveAgents

        self.model = ReactiveAgents(scenario, map_index, scenario.num_steps - 1, cfg)
        self.leads: list[tuple[np.ndarray, np.ndarray]] = []

    def run(self, egos, dts):
        m = self.model
        for i, (ego, dt) in enumerate(zip(egos, dts)):
            m.advance(i, ego, dt)
            self.leads.append((m.now.gap.copy(), m.now.v_lead.copy()))
        return m.tracks()


def _ego_states(rollout_result):
    from dualad_cli.sim.state import EgoState

    e = rollout_result.ego
    return [EgoState(t=0.0, x=float(e.x[i]), y=float(e.y[i]), heading=float(e.heading[i]),
                     vx=float(e.vx[i]), vy=float(e.vy[i])) for i in range(len(e.x) - 1)]


def _assert_same_leaders(scenario, cfg=None, dts=None, egos=None):
    """Every (agent, obstacle) pair tested at every step vs the prefiltered pairs: identical gaps
    and lead speeds at every step and identical tracks, driven by the ego of an IDM rollout (it
    brakes, follows and changes speed). Returns how many agent-steps had a leader, so that a
    caller can check the comparison is not vacuous."""
    from dataclasses import replace as dc_replace

    from dualad_cli.planners.base import PlannerContext, build_planner
    from dualad_cli.scenario.map_index import MapIndex

    cfg = cfg or IDMAgentsConfig()
    mi = MapIndex(scenario.map)
    if egos is None:
        planner = build_planner("idm", PlannerContext(scenario, mi))
        egos = _ego_states(rollout(scenario, planner, mode=Mode.REACTIVE, map_index=mi, agents_cfg=cfg))
    dts = np.diff(scenario.timestamps)[:len(egos)] if dts is None else dts
    full = _RecordingAgents(scenario, mi, dc_replace(cfg, leader_prefilter=False))
    filtered = _RecordingAgents(scenario, mi, cfg)
    ta, tb = full.run(egos, dts), filtered.run(egos, dts)
    assert len(full.leads) == len(filtered.leads)
    led = 0
    for (ga, va), (gb, vb) in zip(full.leads, filtered.leads):
        np.testing.assert_array_equal(ga, gb)
        np.testing.assert_array_equal(va, vb)
        led += int(np.sum(va != 0.0))
    np.testing.assert_array_equal(ta.valid, tb.valid)
    for f in ("x", "y", "heading", "vx", "vy"):
        np.testing.assert_array_equal(getattr(ta, f), getattr(tb, f))
    return led


def dense_traffic_scenario():
    """Three lanes of traffic at mixed speeds with pedestrians crossing and cones on the road."""
    specs = [AgentSpec(f"car{i}", -30.0 + 11.0 * i, 3.5 * (i % 3), 6.0 + (i % 4)) for i in range(34)]
    specs += [AgentSpec(f"ped{i}", 10.0 + 15.0 * i, -4.0, 1.2, heading=np.pi / 2, kind=AgentKind.PEDESTRIAN,
                        length=0.6, width=0.6) for i in range(10)]
    specs += [AgentSpec(f"cone{i}", 60.0 + 20.0 * i, 8.6, kind=AgentKind.TRAFFIC_CONE, length=0.5, width=0.5)
              for i in range(6)]
    return straight_road_scenario(specs, num_steps=151, num_lanes=3)


def crossing_scenario():
    """A two-lane road along +x crossed at x = 40 by a lane along +y with fast traffic, whose
    headway-extended boxes sweep across the road's corridors sideways, and a cone 130 m ahead
    on lane 1 that enters a fast agent's 120 m corridor horizon from beyond it."""
    from dataclasses import replace as dc_replace

    from tests.factories import straight_road_map

    base = straight_road_scenario(
        [AgentSpec("slow", 15.0, 3.5, 3.0), AgentSpec("fast", -5.0, 3.5, 15.0),
         AgentSpec("cross0", 40.0, -60.0, 14.0, heading=np.pi / 2),
         AgentSpec("cross1", 40.0, -30.0, 12.0, heading=np.pi / 2),
         AgentSpec("cone", 125.0, 3.5, kind=AgentKind.TRAFFIC_CONE, length=0.5, width=0.5)],
        num_steps=121, ego_speed=2.0)
    road = straight_road_map(num_lanes=2)
    y = np.linspace(-80.0, 120.0, 41)
    xy = np.stack([np.full_like(y, 40.0), y], -1)
    cross = dc_replace(road.lanes[0], id="cross", centerline=xy, left_boundary=xy - [1.75, 0.0],
                       right_boundary=xy + [1.75, 0.0], roadblock_id="rb_cross")
    return dc_replace(base, map=dc_replace(road, lanes=road.lanes + (cross,)))


@pytest.mark.parametrize("stride", [1, IDMAgentsConfig().corridor_stride, 5])
def test_the_prefilter_gives_the_leaders_of_every_pair_on_dense_traffic(stride):
    led = _assert_same_leaders(dense_traffic_scenario(), IDMAgentsConfig(corridor_stride=stride))
    assert led > 100  # the comparison is not vacuous: agents do follow leaders


def test_the_prefilter_gives_the_leaders_of_every_pair_with_crossing_traffic():
    assert _assert_same_leaders(crossing_scenario()) > 50


def test_the_ego_is_a_leader_wherever_it_jumps():
    # The ego's motion is the planner's and has no bound: here it jumps onto the road and
    # crosses both lanes sideways at x = 40, in front of agents that must brake for it.
    from dualad_cli.sim.state import EgoState

    sc = crossing_scenario()
    egos = [EgoState(t=0.0, x=38.6 if i >= 37 else -200.0, y=-8.0 + 0.4 * max(i - 37, 0),
                     heading=np.pi / 2, vx=4.0) for i in range(sc.num_steps - 2)]
    cfg = IDMAgentsConfig(radius=1e4)  # nobody is deleted while it is away
    assert _assert_same_leaders(sc, cfg, egos=egos) > 50


def test_the_prefilter_gives_the_leaders_of_every_pair_on_generated_scenes(tmp_path):
    from dualad_cli.scenario.io import load_scenario
    from dualad_cli.scenario.synth import generate_suite

    # Junctions with lights, turns, dense and stop-and-go traffic, hard braking, a cyclist.
    types = ["near_multiple_vehicles", "starting_left_turn", "stopping_with_lead", "lead_vehicle_hard_braking",
             "cyclist_merging"]
    paths = generate_suite(tmp_path, len(types), seed=7, types=types, workers=1)
    assert sum(_assert_same_leaders(load_scenario(p)) for p in paths) > 100


def test_a_longer_time_step_than_the_logs_still_gives_the_leaders_of_every_pair():
    sc = dense_traffic_scenario()
    dts = np.where(np.arange(sc.num_steps - 2) % 7 == 3, 0.35, 0.1)
    _assert_same_leaders(sc, dts=dts)


def test_bad_path_settings_are_domain_errors():
    from dualad_cli.errors import DualadError

    with pytest.raises(DualadError, match="corridor_stride"):
        IDMAgentsConfig(corridor_stride=0)
    with pytest.raises(DualadError, match="path_resolution"):
        IDMAgentsConfig(path_resolution=0.0)


# ------------------------------------------------------------------ the compiled kernels' cache
_COLD_RUN = """
from dualad_cli.sim import agents_kernel
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode
from tests.factories import AgentSpec, straight_road_scenario
from tests.sim.scenes import ConstantVelocity

sc = straight_road_scenario([AgentSpec("a", 20.0, 3.5, 5.0), AgentSpec("b", 40.0, 3.5, 3.0)], num_steps=31)
r = rollout(sc, ConstantVelocity(), mode=Mode.REACTIVE)
hits = sum(agents_kernel.leaders.stats.cache_hits.values())
print(repr(r.agents.x[-1].tolist()), hits)
"""


@pytest.mark.slow
def test_cold_processes_compile_the_kernels_side_by_side_and_later_ones_load_them(tmp_path):
    # Parallel test workers start cold on one cache folder: both compile and write it at once;
    # a process started afterwards loads the machine code instead of compiling.
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(root)}

    def start():
        return subprocess.Popen([sys.executable, "-c", _COLD_RUN], env=env, cwd=root, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    first = [start(), start()]
    outs = [p.communicate(timeout=300) for p in first]
    assert all(p.returncode == 0 for p in first), [err for _, err in outs]
    (x1, hits1), (x2, _) = (out.rsplit(maxsplit=1) for out, _ in outs)
    assert x1 == x2 and int(hits1) == 0  # the same tracks; compiled, not loaded
    later = start()
    out, err = later.communicate(timeout=300)
    assert later.returncode == 0, err
    x3, hits3 = out.rsplit(maxsplit=1)
    assert x3 == x1 and int(hits3) > 0
