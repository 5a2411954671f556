"""The built-in scenario suite: determinism, validity, expert quality, and each type's event."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.signal import savgol_filter
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.errors import DualadError
from dualad_cli.geometry import Polyline, box_polygons, unwrap_angle
from dualad_cli.scenario.io import load_scenario, save_scenario, validate_file
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, LightStatus, Scenario
from dualad_cli.scenario.synth import (
    CHALLENGE_TYPES, CRITICAL_TYPES, REACTIVE_TYPES, SCENARIO_TYPES, SUITE_VERSION,
    ensure_default_suite, generate_scenario, generate_suite, scenario_id,
)

# ------------------------------------------------- nuPlan's definitions applied to the log
#: nuPlan ego_is_comfortable bounds (nuplan-closed-loop.md, B.7).
LON_ACCEL = (-4.05, 2.40)
LAT_ACCEL = 4.89
LON_JERK = 4.13
JERK = 8.37
YAW_RATE = 0.95
YAW_ACCEL = 1.93
#: nuPlan's speed-limit metric starts counting at any overspeed; allow rounding only.
SPEED_TOL = 0.01


def _accel(series: np.ndarray) -> np.ndarray:
    return np.round(savgol_filter(series, min(8, len(series)), 2, mode="interp"), 8)


def _deriv(y: np.ndarray, dt: float, window: int, poly: int, order: int) -> np.ndarray:
    return savgol_filter(y, min(window, len(y)), poly, deriv=order, delta=dt, mode="interp")


def comfort_signals(s: Scenario) -> dict[str, np.ndarray]:
    """nuPlan's six comfort signals of the logged ego (B.0/B.7), rear axle -> centre shift."""
    e, dt = s.ego, s.dt
    d = e.params.rear_axle_to_center
    heading = unwrap_angle(e.heading)
    yaw_rate = _deriv(heading, dt, 5, 2, 1)
    yaw_acc = _deriv(heading, dt, 5, 3, 2)
    lon = e.ax + d * yaw_rate ** 2 + d * yaw_acc
    return {
        "lon_accel": _accel(lon),
        "lat_accel": _accel(e.ay),
        "lon_jerk": np.round(_deriv(_accel(lon), dt, 15, 2, 1), 8),
        "jerk": np.round(_deriv(_accel(np.hypot(e.ax, e.ay)), dt, 15, 2, 1), 8),
        "yaw_rate": yaw_rate,
        "yaw_accel": yaw_acc,
    }


def comfort_violations(s: Scenario) -> list[str]:
    c = comfort_signals(s)
    bad = []
    if not (np.all(c["lon_accel"] > LON_ACCEL[0]) and np.all(c["lon_accel"] < LON_ACCEL[1])):
        bad.append(f"lon accel in [{c['lon_accel'].min():.2f}, {c['lon_accel'].max():.2f}]")
    for key, bound in (("lat_accel", LAT_ACCEL), ("lon_jerk", LON_JERK), ("jerk", JERK),
                       ("yaw_rate", YAW_RATE), ("yaw_accel", YAW_ACCEL)):
        if np.abs(c[key]).max() >= bound:
            bad.append(f"|{key}| reaches {np.abs(c[key]).max():.2f} (bound {bound})")
    return bad


def ego_overlaps(s: Scenario) -> list[tuple[int, str]]:
    """(step, agent id) of every overlap of the ego box with a valid agent box."""
    cx, cy = s.ego.center_xy.T
    p = s.ego.params
    ego = box_polygons(cx, cy, s.ego.heading, p.length, p.width)
    a = s.agents
    t, j = np.nonzero(a.valid)
    boxes = box_polygons(a.x[t, j], a.y[t, j], a.heading[t, j], a.length[j], a.width[j])
    hit = shapely.intersects(ego[t], boxes)
    return [(int(tt), a.ids[jj]) for tt, jj in zip(t[hit], j[hit])]


def overspeed(s: Scenario, mi: MapIndex | None = None) -> float:
    """Largest ego speed above the limit of the lane under the ego centre (m/s); for a lane
    connector the limit is the max over its incoming and outgoing lanes (nuPlan B.6)."""
    mi = mi or MapIndex(s.map)
    worst = 0.0
    for step, lanes in enumerate(mi.lanes_containing(s.ego.center_xy)):
        if not lanes:
            continue
        limits = []
        for li in lanes:
            lane = mi.lanes[li]
            if lane.is_connector:
                nbrs = [*mi.incoming[lane.id], *mi.outgoing[lane.id]]
                limits.append(max(mi.lanes[mi.index_of[n]].speed_limit for n in nbrs))
            else:
                limits.append(lane.speed_limit)
        worst = max(worst, float(s.ego.vx[step]) - max(limits))
    return worst


SEED = 7
_CACHE: dict[tuple[str, int], Scenario] = {}


def scenario(kind: str, index: int | None = None) -> Scenario:
    """One scenario per type (memoised: generation is the slow part of these tests)."""
    index = SCENARIO_TYPES.index(kind) if index is None else index
    key = (kind, index)
    if key not in _CACHE:
        _CACHE[key] = generate_scenario(kind, SEED, index)
    return _CACHE[key]


def lane_path(s: Scenario, lane_id: str) -> Polyline:
    """A corridor lane followed through all roadblocks (``rb-fwd-0-k`` -> ``rb-fwd-2-k``)."""
    by_id = {l.id: l for l in s.map.lanes}
    k = lane_id.rsplit("-", 1)[1]
    ids = [f"rb-fwd-{i}-{k}" for i in range(3)] if lane_id.startswith("rb-fwd") else [lane_id]
    return Polyline.from_xy(np.vstack([by_id[i].centerline for i in ids]))


def project(line: Polyline, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length and lateral offset (left +) of points on a line."""
    s, d, _ = line.project(xy)
    return s, d


def ego_lane_offset(s: Scenario, lane_id: str) -> np.ndarray:
    """Lateral offset (m, left +) of the ego centre from a lane centreline, per step."""
    return project(lane_path(s, lane_id), s.ego.center_xy)[1]


def col(s: Scenario, agent_id: str) -> int:
    return s.agents.ids.index(agent_id)


def agent_xy(s: Scenario, agent_id: str) -> np.ndarray:
    j = col(s, agent_id)
    return np.stack([s.agents.x[:, j], s.agents.y[:, j]], -1)


# ---------------------------------------------------------------------------- the type list
def test_the_suite_has_nuplans_14_challenge_types_and_the_critical_ones():
    assert len(CHALLENGE_TYPES) == 14 and "starting_left_turn" in CHALLENGE_TYPES
    assert set(CRITICAL_TYPES) == {
        "pedestrian_behind_parked_vehicle", "jaywalker", "short_gap_cut_in",
        "lead_vehicle_hard_braking", "unprotected_left_turn_oncoming", "cyclist_merging",
        "red_light_runner", "blocked_lane"}
    assert set(REACTIVE_TYPES) == {
        "unprotected_left_turn_oncoming_stream", "crossing_traffic_with_priority",
        "left_turn_from_minor_road", "merging_into_priority_stream", "pedestrian_behind_parked_truck",
        "pedestrian_group_crossing", "give_way_vehicle_at_junction", "pedestrian_crossing_against_signal"}
    assert SCENARIO_TYPES == CHALLENGE_TYPES + CRITICAL_TYPES + REACTIVE_TYPES


# ------------------------------------------------------------------------------ determinism
def test_same_seed_gives_byte_identical_files_whatever_the_process_count(tmp_path):
    kinds = ("jaywalker", "red_light_runner")
    a = generate_suite(tmp_path / "a", 3, seed=11, types=kinds, workers=1)
    b = generate_suite(tmp_path / "b", 3, seed=11, types=kinds, workers=2)
    assert [p.name for p in a] == [p.name for p in b]
    assert all(pa.read_bytes() == pb.read_bytes() for pa, pb in zip(a, b))


def test_a_different_seed_gives_different_scenarios(tmp_path):
    a = generate_suite(tmp_path / "a", 1, seed=1, types=["jaywalker"], workers=1)[0]
    b = generate_suite(tmp_path / "b", 1, seed=2, types=["jaywalker"], workers=1)[0]
    assert a.read_bytes() != b.read_bytes()


def test_scenario_index_does_not_depend_on_the_suite_size(tmp_path):
    small = generate_suite(tmp_path / "s", 2, seed=5, types="jaywalker,blocked_lane", workers=1)
    big = generate_suite(tmp_path / "b", 4, seed=5, types="jaywalker,blocked_lane", workers=1)
    assert small[1].read_bytes() == big[1].read_bytes()


def test_ids_types_and_source_are_readable_and_stable(tmp_path):
    paths = generate_suite(tmp_path, 3, seed=4, types=["jaywalker", "blocked_lane"], workers=1)
    assert [p.stem for p in paths] == [scenario_id("jaywalker", 4, 0),
                                       scenario_id("blocked_lane", 4, 1),
                                       scenario_id("jaywalker", 4, 2)]
    s = load_scenario(paths[1])
    assert s.id == "synth-blocked_lane-4-00001" and s.scenario_type == "blocked_lane"
    assert s.source.dataset == "dualad-synth" and s.source.license == "CC0-1.0"
    assert SUITE_VERSION in s.source.notes


def test_unknown_types_and_counts_are_domain_errors(tmp_path):
    with pytest.raises(DualadError, match="unknown scenario type"):
        generate_suite(tmp_path, 1, types="jaywalker,flying_car")
    with pytest.raises(DualadError, match="count"):
        generate_suite(tmp_path, 0)


# --------------------------------------------------------------------------- every type
@pytest.mark.parametrize("kind", SCENARIO_TYPES)
def test_every_type_is_a_valid_15_s_log_with_a_safe_comfortable_lawful_expert(kind, tmp_path):
    s = scenario(kind)
    path = save_scenario(s, tmp_path / f"{s.id}.json")
    assert validate_file(path) == []
    assert s.num_steps == 151 and np.allclose(s.timestamps, np.arange(151) * 0.1)
    # The expert: no overlap with any agent box, nuPlan-comfortable, never over the limit.
    assert ego_overlaps(s) == []
    assert comfort_violations(s) == []
    assert overspeed(s) <= 0.01
    # Ego log fields are consistent with the motion: vx is the rear-axle speed, vy 0.
    e = s.ego
    step = np.hypot(np.diff(e.x), np.diff(e.y)) / 0.1
    assert np.allclose(step, (e.vx[:-1] + e.vx[1:]) / 2, atol=0.05)
    assert np.allclose(np.diff(e.vx) / 0.1, e.ax[:-1], atol=1e-6)
    assert np.all(e.vy == 0) and np.all(e.vx >= 0)
    # The map: lanes with limits, boundaries, a route of known roadblocks, a goal ahead.
    mi = MapIndex(s.map)
    assert all(l.speed_limit and l.speed_limit > 0 for l in s.map.lanes)
    assert set(s.route_roadblock_ids) <= set(mi.roadblock_lanes)
    assert mi.in_drivable_area(s.ego.center_xy).all()
    gx, gy, _ = s.mission_goal
    assert np.hypot(gx - e.x[-1], gy - e.y[-1]) > 5.0
    # Agents have per-kind sizes: pedestrians under 1 m, vehicles car- or truck-sized.
    kinds = s.agents.kind
    assert np.all(s.agents.length[kinds == AgentKind.PEDESTRIAN] < 1.0)
    veh = kinds == AgentKind.VEHICLE
    assert np.all((s.agents.length[veh] > 3.5) & (s.agents.length[veh] < 17.0))


def test_agent_motion_is_physical_bounded_acceleration_and_yaw_rate():
    for kind in ("near_multiple_vehicles", "stopping_with_lead", "starting_left_turn"):
        s = scenario(kind)
        a = s.agents
        moving = (a.kind == AgentKind.VEHICLE)
        both = a.valid[1:] & a.valid[:-1]
        acc = np.diff(a.speed(), axis=0) / 0.1
        assert np.all(np.abs(acc[:, moving][both[:, moving]]) < 8.0)
        yaw = np.abs(np.angle(np.exp(1j * np.diff(a.heading, axis=0)))) / 0.1
        assert np.all(yaw[:, moving][both[:, moving]] < 1.2)


# ------------------------------------------------------------------------ defining events
def test_jaywalker_crosses_the_ego_lane_ahead_of_the_ego():
    s = scenario("jaywalker")
    lane = next(l.id for l in s.map.lanes if l.roadblock_id == "rb-fwd-0" and
                abs(ego_lane_offset(s, l.id)[0]) < 0.5)
    s_p, d_p = project(lane_path(s, lane), agent_xy(s, "jaywalker"))
    assert d_p.min() < -1.0 and d_p.max() > 1.0  # from one side of the lane to the other
    s_e = project(lane_path(s, lane), s.ego.center_xy)[0]
    on_lane = np.abs(d_p) < 1.0
    assert np.all(s_p[on_lane] > s_e[on_lane])  # while the ego is still behind it


def test_red_light_runner_enters_the_intersection_on_red():
    s = scenario("red_light_runner")
    xy = agent_xy(s, "runner")
    half = np.abs(s.map.intersections[0]).max()
    inside = np.flatnonzero((np.abs(xy[:, 0]) < half) & (np.abs(xy[:, 1]) < half))
    assert len(inside)
    # Its light: the east-west connectors' status when it enters.
    ids = s.traffic_lights.lane_connector_ids
    ew = [i for i, c in enumerate(ids) if c.startswith(("lc-e", "lc-w"))]
    assert np.all(s.traffic_lights.status[inside[0], ew] == LightStatus.RED)
    # ... while the ego has green on its route connector.
    route_conn = [i for i, c in enumerate(ids) if c.startswith("lc-s")]
    assert np.all(s.traffic_lights.status[inside[0], route_conn] == LightStatus.GREEN)


def test_short_gap_cut_in_moves_into_the_ego_lane_close_ahead():
    s = scenario("short_gap_cut_in")
    ego_lane = next(l for l in s.map.lanes if l.roadblock_id == "rb-fwd-0"
                    and abs(ego_lane_offset(s, l.id)[0]) < 0.5)
    line = lane_path(s, ego_lane.id)
    s_c, d_c = project(line, agent_xy(s, "cutter"))
    assert abs(d_c[0]) > 2.5 and abs(d_c[-1]) < 0.3
    k = int(np.argmax(np.abs(d_c) < 1.75))  # crosses the lane boundary
    s_e = project(line, s.ego.center_xy)[0]
    gap = s_c[k] - s_e[k] - (s.agents.length[col(s, "cutter")] + s.ego.params.length) / 2
    assert 0.0 < gap < 20.0


def test_lead_vehicle_brakes_harder_than_idm_can():
    s = scenario("lead_vehicle_hard_braking")
    decel = -np.diff(s.agents.speed()[:, col(s, "lead")]) / 0.1
    assert decel.max() > 4.9  # IDM brakes at most 3 m/s^2
    assert s.ego.vx.min() < s.ego.vx[0] - 3.0  # and the expert slows well down too


def test_pedestrian_steps_out_from_behind_a_parked_vehicle_into_the_ego_lane():
    s = scenario("pedestrian_behind_parked_vehicle")
    ped = agent_xy(s, "ped")
    van = np.array([s.agents.x[0, col(s, "van")], s.agents.y[0, col(s, "van")]])
    assert np.hypot(*(ped[0] - van)) < 4.0  # starts right next to the van
    d = project(lane_path(s, "rb-fwd-0-0"), ped)[1]
    assert d.min() < -2.5 and d.max() > 0.0  # from the kerb past the lane centre


def test_cyclist_merges_from_the_kerb_into_the_ego_lane():
    s = scenario("cyclist_merging")
    j = col(s, "cyclist")
    assert s.agents.kind[j] == AgentKind.BICYCLE
    lane = next(l.id for l in s.map.lanes if l.roadblock_id == "rb-fwd-0" and
                abs(ego_lane_offset(s, l.id)[0]) < 0.5)
    d = project(lane_path(s, lane), agent_xy(s, "cyclist"))[1]
    assert d[0] < -2.0 and abs(d[-1]) < 1.0


def test_unprotected_left_turn_meets_oncoming_traffic_on_green():
    s = scenario("unprotected_left_turn_oncoming")
    turn = np.unwrap(s.ego.heading)
    assert turn[-1] - turn[0] == pytest.approx(np.pi / 2, abs=0.15)  # the ego turns left
    oncoming = [i for i in s.agents.ids if i.startswith("oncoming")]
    assert oncoming
    half = np.abs(s.map.intersections[0]).max()
    xy = agent_xy(s, oncoming[0])
    assert ((np.abs(xy[:, 0]) < half) & (np.abs(xy[:, 1]) < half)).any()
    ids = s.traffic_lights.lane_connector_ids
    assert np.all(s.traffic_lights.status[:, [i for i, c in enumerate(ids) if c.startswith("lc-s")]]
                  == LightStatus.GREEN)


def test_starting_types_start_slow_and_turn_the_right_way():
    for kind, angle in (("starting_left_turn", np.pi / 2), ("starting_right_turn", -np.pi / 2),
                        ("starting_straight_traffic_light_intersection_traversal", 0.0)):
        s = scenario(kind)
        h = np.unwrap(s.ego.heading)
        assert s.ego.vx[0] <= 2.0
        assert h[-1] - h[0] == pytest.approx(angle, abs=0.15), kind


def test_changing_lane_ends_in_the_neighbouring_lane():
    s = scenario("changing_lane")
    d = ego_lane_offset(s, "rb-fwd-0-0")
    w = np.hypot(*(s.map.lanes[1].centerline[0] - s.map.lanes[0].centerline[0]))
    assert abs(d[0]) < 0.3 and abs(d[-1] - w) < 0.3


def test_blocked_lane_is_passed_in_the_other_lane_or_waited_behind():
    s = scenario("blocked_lane")
    static = np.isin(s.agents.kind, [AgentKind.VEHICLE, AgentKind.TRAFFIC_CONE])
    line = lane_path(s, "rb-fwd-0-0")
    s_b = project(line, np.stack([s.agents.x[0, static], s.agents.y[0, static]], -1))
    blocker = s_b[0][np.abs(s_b[1]) < 1.0].min()
    s_e, d_e = project(line, s.ego.center_xy)
    assert (s_e[-1] > blocker and d_e[-1] > 2.5) or s.ego.vx[-1] < 0.1


def test_stationary_in_traffic_keeps_the_ego_stopped_in_a_queue():
    s = scenario("stationary_in_traffic")
    assert s.ego.vx[0] == 0.0 and np.mean(s.ego.vx < 0.1) > 0.3
    queue = [i for i in s.agents.ids if i.startswith("queue")]
    assert len(queue) >= 3


def test_waiting_for_pedestrian_to_cross_stops_at_the_crosswalk():
    s = scenario("waiting_for_pedestrian_to_cross")
    assert s.map.crosswalks and s.ego.vx.min() < 1.0
    peds = s.agents.kind == AgentKind.PEDESTRIAN
    assert peds.any()


def test_pickup_dropoff_has_a_bay_and_a_car_pulling_out_of_it():
    s = scenario("traversing_pickup_dropoff")
    assert s.map.carpark_areas
    d = project(lane_path(s, "rb-fwd-0-0"), agent_xy(s, "pullout"))[1]
    assert d[0] < -2.5 and abs(d[-1]) < 0.3


def test_intersections_have_connectors_lights_stop_lines_and_crosswalks():
    s = scenario("starting_straight_traffic_light_intersection_traversal")
    conns = [l for l in s.map.lanes if l.is_connector]
    assert conns and all(l.roadblock_id.startswith("rbc-") for l in conns)
    assert all(l.predecessors and l.successors for l in conns)
    assert len(s.map.crosswalks) == 4 and s.map.stop_lines and s.map.intersections
    assert set(s.traffic_lights.lane_connector_ids) == {l.id for l in conns}
    status = s.traffic_lights.status
    route_conn = [i for i, c in enumerate(s.traffic_lights.lane_connector_ids) if c.startswith("lc-s")]
    # The ego starts on red and gets green: a signal cycle, not a constant.
    assert status[0, route_conn[0]] == LightStatus.RED and (status[:, route_conn[0]] == LightStatus.GREEN).any()
    # Crossing directions never have green together.
    ew = [i for i, c in enumerate(s.traffic_lights.lane_connector_ids) if c.startswith(("lc-e", "lc-w"))]
    both = (status[:, route_conn[0]] == LightStatus.GREEN) & (status[:, ew[0]] == LightStatus.GREEN)
    assert not both.any()


# ---------------------------------------------------------------------- default suite, CLI
def test_default_suite_is_generated_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DUALAD_CACHE_DIR", str(tmp_path))
    first = ensure_default_suite(seed=3, count=2, workers=1)
    assert first.is_dir() and first.parent.parent == tmp_path
    files = sorted(first.glob("*.json"))
    assert len(files) == 2
    stamp = files[0].stat().st_mtime_ns
    assert ensure_default_suite(seed=3, count=2, workers=1) == first
    assert files[0].stat().st_mtime_ns == stamp  # not regenerated
    assert [p.name for p in first.parent.iterdir()] == [first.name]  # no half-built folders


def test_generate_command_writes_the_requested_scenarios(tmp_path):
    r = CliRunner().invoke(app, ["generate", "--out", str(tmp_path), "--count", "2", "--seed", "9",
                                 "--types", "jaywalker,short_gap_cut_in", "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in tmp_path.glob("*.json")) == [
        "synth-jaywalker-9-00000.json", "synth-short_gap_cut_in-9-00001.json"]


def test_generate_command_reports_an_unknown_type_cleanly(tmp_path):
    r = CliRunner().invoke(app, ["generate", "--out", str(tmp_path), "--types", "flying_car"])
    assert r.exit_code == 1
    assert "flying_car" in r.output and "Traceback" not in r.output
