"""The Frenet sampling planner: lane keeping, obstacles, feasibility, the speed cap."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.parts.frenet_sampling import quartic_velocity_keeping, quintic
from dualad_cli.planners.frenetix import FrenetixConfig, FrenetixPlanner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import initial_ego_state, rollout
from dualad_cli.sim.state import AgentsView, Mode, Observation
from tests.factories import AgentSpec, straight_road_scenario
from tests.planners.scenes import Capped, ego_speed, front_gap

CFG = FrenetixConfig()


def first_observation(scenario) -> Observation:
    return Observation(step=0, t=float(scenario.timestamps[0]), ego=initial_ego_state(scenario),
                       agents=AgentsView.from_tracks(scenario.agents, 0), history=(),
                       red_connectors=())


def closed_loop(scenario, cap: float | None = None):
    mi = MapIndex(scenario.map)
    planner = FrenetixPlanner(scenario, mi)
    r = rollout(scenario, planner if cap is None else Capped(planner, cap), mode=Mode.NON_REACTIVE,
                map_index=mi)
    return r, score_rollout(r, mi)


# ----------------------------------------------------------------------------- polynomials
def test_quartic_reaches_the_end_velocity_with_zero_acceleration():
    t = np.linspace(0.0, 4.0, 41)
    s, ds, dds = quartic_velocity_keeping(5.0, 10.0, 1.0, np.array([0.0, 15.0]), np.array([2.0, 3.0]), t)
    assert s[:, 0] == pytest.approx([5.0, 5.0]) and ds[:, 0] == pytest.approx([10.0, 10.0])
    assert dds[:, 0] == pytest.approx([1.0, 1.0])
    assert ds[0, 20] == pytest.approx(0.0, abs=1e-9) and ds[1, 30] == pytest.approx(15.0)
    assert dds[0, 20:] == pytest.approx(0.0, abs=1e-9)
    # Past the horizon the sample moves on at its end velocity.
    assert np.diff(s[1, 30:]) == pytest.approx(15.0 * 0.1)


def test_quintic_meets_its_boundary_conditions():
    u = np.linspace(0.0, 3.0, 301)
    d = quintic(1.0, 0.5, -0.2, np.array([-2.0]), np.array([3.0]), u)[0]
    d1, d2 = np.gradient(d, u), np.gradient(np.gradient(d, u), u)
    assert d[0] == pytest.approx(1.0) and d[-1] == pytest.approx(-2.0)
    assert d1[0] == pytest.approx(0.5, abs=2e-2) and d1[-1] == pytest.approx(0.0, abs=2e-2)
    assert d2[-1] == pytest.approx(0.0, abs=5e-2)


# ----------------------------------------------------------------------------- behaviour
def test_keeps_the_lane_at_the_speed_limit_on_a_free_road():
    scene = straight_road_scenario(num_steps=101, speed_limit=15.0)
    r, score = closed_loop(scene)
    assert np.abs(r.ego.y).max() < 0.05
    assert ego_speed(r)[-1] == pytest.approx(15.0, abs=0.3)
    assert ego_speed(r).max() <= 15.0 + 0.3
    assert score.score == pytest.approx(1.0)


def test_stops_for_a_stopped_car_when_it_cannot_pass():
    scene = straight_road_scenario([AgentSpec("stopped", 50.0)], num_lanes=1)
    r, score = closed_loop(scene)
    assert front_gap(r).min() > 0.0
    assert ego_speed(r)[-1] < 0.3
    assert score.metrics["no_ego_at_fault_collisions"] == 1.0


def test_swerves_around_a_stopped_car_when_the_next_lane_is_free():
    scene = straight_road_scenario([AgentSpec("stopped", 50.0)], num_lanes=2, num_steps=101)
    r, score = closed_loop(scene)
    assert r.ego.x[-1] > 60.0  # past the car
    assert r.ego.y.max() > 1.5  # in the next lane while passing
    assert score.metrics["no_ego_at_fault_collisions"] == 1.0
    assert score.metrics["drivable_area_compliance"] == 1.0


@pytest.mark.parametrize("agents, lanes", [
    ([], 1),
    ([AgentSpec("stopped", 30.0)], 1),
    ([AgentSpec("slow", 20.0, speed=3.0), AgentSpec("left", 5.0, 3.5, speed=12.0)], 2),
])
def test_never_plans_an_infeasible_acceleration(agents, lanes):
    """Over the sampled 3 s the planned acceleration stays within the sampling limits (nuPlan's
    comfort bounds -4.05 .. 2.40 m/s^2); only the emergency stop may brake harder, at the
    vehicle's physical limit (11.5 m/s^2), never beyond."""
    scene = straight_road_scenario(agents, num_lanes=lanes, num_steps=61)
    mi = MapIndex(scene.map)
    planner = FrenetixPlanner(scene, mi)
    normal, emergency = [], []

    class Spy:
        name = "spy"

        def plan(self, obs, speed_cap=np.inf):
            traj = planner.plan(obs, speed_cap)
            a = np.diff(traj.v[:CFG.num_steps + 1]) / CFG.dt
            (emergency if planner.last_info["frenetix_emergency"] else normal).append(a)
            return traj

        def reference_path(self):
            return planner.reference_path()

    rollout(scene, Spy(), mode=Mode.NON_REACTIVE, map_index=mi)
    a = np.concatenate(normal)
    assert a.min() >= CFG.a_min - 1e-6 and a.max() <= CFG.a_max + 1e-6
    if emergency:
        a = np.concatenate(emergency)
        assert a.min() >= -CFG.physical_a_max - 1e-6 and a.max() <= 1e-9


def test_honours_the_speed_cap_in_closed_loop():
    scene = straight_road_scenario(num_steps=81, ego_speed=4.0)
    r, _ = closed_loop(scene, cap=6.0)
    assert ego_speed(r).max() <= 6.0 + 0.1
    assert ego_speed(r)[-1] == pytest.approx(6.0, abs=0.3)


def test_reference_path_is_the_route_path():
    scene = straight_road_scenario(num_lanes=2)
    planner = FrenetixPlanner(scene, MapIndex(scene.map))
    planner.plan(first_observation(scene))
    path = planner.reference_path()
    assert np.allclose(path[:, 1], 0.0) and np.allclose(path[:, 2], 0.0)  # lane 0's centreline
    assert path[0, 0] <= 0.0 and path[-1, 0] >= 100.0


def test_output_covers_8_s_and_extends_at_the_end_speed():
    scene = straight_road_scenario(num_lanes=1)
    planner = FrenetixPlanner(scene, MapIndex(scene.map))
    traj = planner.plan(first_observation(scene), speed_cap=12.0)
    assert traj.duration == pytest.approx(8.0)
    tail = slice(CFG.num_steps, None)
    assert np.allclose(traj.v[tail], traj.v[CFG.num_steps])
    assert np.allclose(np.diff(traj.x[tail]), traj.v[CFG.num_steps] * CFG.dt)
    assert traj.v.max() <= 12.0


def test_stops_at_a_red_light():
    from tests.planners.scenes import CONNECTOR_START, connector_road_scenario

    r, _ = closed_loop(connector_road_scenario())
    front = r.ego.x + r.params.front_length
    assert front.max() <= CONNECTOR_START + 0.5
    assert ego_speed(r)[-1] < 0.5


# ----------------------------------------------------------------------------- turns and real roads
def left_turn_scenario(radius: float = 20.0, speed: float = 10.0, num_steps: int = 121):
    """A lane along +x into a left turn of ``radius`` metres onto a lane north; the drivable area
    is the lanes and the junction square between them, so a box that swings wide of the turn
    leaves it."""
    from dataclasses import replace

    from tests.factories import lane_from_centerline

    xs = np.arange(-80.0, 0.0 + 1e-9, 1.0)
    th = np.linspace(0.0, np.pi / 2, 40)
    ys = np.arange(radius, radius + 120.0, 1.0)
    lanes = (
        lane_from_centerline("in", np.stack([xs, np.zeros_like(xs)], -1), "rb_in", successors=("turn",)),
        lane_from_centerline("turn", np.stack([radius * np.sin(th), radius - radius * np.cos(th)], -1),
                             "rb_turn", is_connector=True, successors=("out",), predecessors=("in",)),
        lane_from_centerline("out", np.stack([np.full_like(ys, radius), ys], -1), "rb_out",
                             predecessors=("turn",)),
    )
    base = straight_road_scenario(num_steps=num_steps, ego_speed=speed, num_lanes=1)
    ego = replace(base.ego, x=base.ego.x - 40.0)
    from dualad_cli.scenario.model import MapData

    square = np.array([[0.0, -1.75], [radius + 1.75, -1.75], [radius + 1.75, radius], [0.0, radius]])
    return replace(base, ego=ego, map=MapData(lanes=lanes, intersections=(square,)),
                   route_roadblock_ids=("rb_in", "rb_turn", "rb_out"))


def test_takes_a_tight_left_turn_on_the_road_and_within_the_comfort_bounds():
    """The desired speed anticipates the turn (v <= sqrt(a_lat / kappa), omega_max / kappa), so
    the samples need not drift outwards to satisfy the yaw-rate bound, and the box corners stay in
    the drivable area (nuPlan: lateral acceleration <= 4.89 m/s^2, corners within 0.3 m)."""
    r, score = closed_loop(left_turn_scenario())
    assert r.ego.y[-1] > 40.0 and abs(r.ego.heading[-1] - np.pi / 2) < 0.15  # through the turn
    assert score.metrics["drivable_area_compliance"] == 1.0
    assert score.metrics["ego_is_comfortable"] == 1.0


def test_curve_speed_profile_brakes_towards_the_curve():
    """On an arc of radius R the profile is min(sqrt(a_lat R), omega_max R); before the arc it
    rises as sqrt(v_c^2 + 2 b x) with the distance x to the arc."""
    from dualad_cli.geometry import Polyline
    from dualad_cli.planners.parts.frenetix_feasibility import curve_speed_profile

    R = 20.0
    straight = np.stack([np.arange(-60.0, 0.0, 1.0), np.zeros(60)], -1)
    th = np.arange(0.0, np.pi, 1.0 / R)
    arc = np.stack([R * np.sin(th), R - R * np.cos(th)], -1)
    path = Polyline.from_xy(np.concatenate([straight, arc]))
    v = curve_speed_profile(path, CFG)
    v_c = min(np.sqrt(CFG.curve_lat_accel * R), CFG.max_yaw_rate * R)
    mid = 60 + len(th) // 2
    assert v[mid] == pytest.approx(v_c, rel=0.02)
    x = 40.0  # 40 m before the arc (its smoothing window starts a few metres earlier)
    assert v[60 - 40] == pytest.approx(np.sqrt(v_c**2 + 2 * CFG.curve_decel * x), rel=0.05)


def oncoming_road_scenario(agents):
    """A two-lane road whose left lane (y = 3.5) carries the other direction."""
    from dataclasses import replace

    from tests.factories import lane_from_centerline

    base = straight_road_scenario(agents, num_steps=101, num_lanes=2)
    own, other = base.map.lanes
    back = lane_from_centerline("oncoming", other.centerline[::-1].copy(), "rb1")
    return replace(base, map=replace(base.map, lanes=(replace(own, left_neighbor=None), back)))


def test_does_not_swerve_into_an_oncoming_lane():
    """With the next lane oncoming the ego stops behind the stopped car instead of passing it in
    that lane (nuPlan's driving_direction_compliance), though the road surface would allow it."""
    r, score = closed_loop(oncoming_road_scenario([AgentSpec("stopped", 50.0)]))
    center_y = r.ego.y + r.params.rear_axle_to_center * np.sin(r.ego.heading)
    assert center_y.max() < 1.75
    assert front_gap(r).min() > 0.0 and ego_speed(r)[-1] < 0.3
    assert score.metrics["driving_direction_compliance"] == 1.0
    assert score.metrics["no_ego_at_fault_collisions"] == 1.0


def test_drivable_raster_agrees_with_the_area_away_from_its_edge():
    """Cells are drivable by their centres: points agree with shapely except within half a
    cell diagonal of the boundary."""
    import shapely

    from dualad_cli.planners.parts.frenetix_feasibility import DrivableRaster

    scene = left_turn_scenario()
    mi = MapIndex(scene.map)
    planner = FrenetixPlanner(scene, mi)
    planner.plan(first_observation(scene))
    raster = DrivableRaster(planner._path, mi.drivable_area, 6.0, CFG.drivable_cell)
    rng = np.random.default_rng(0)
    k = rng.integers(0, len(planner._path.xy), 4000)
    pts = planner._path.xy[k] + rng.uniform(-5.0, 5.0, (4000, 2))
    truth = shapely.contains_xy(mi.drivable_area, pts[:, 0], pts[:, 1])
    edge = shapely.distance(mi.drivable_area.boundary, shapely.points(pts)) < CFG.drivable_cell * 0.71
    got = raster.contains(pts[:, 0], pts[:, 1])
    assert np.all(got[~edge] == truth[~edge])
    assert truth.any() and (~truth).any()



def beside_lane_scenario(heading: float, is_connector: bool, full_length: bool):
    """The one-lane road (lane centre y = 0, drivable up to y = 5.25) with one more lane or
    connector left of it running at ``heading`` (rad): along the whole road (y = 3.5) or as a
    4 m strip centred at (30, 4) (a connector of a crossing direction inside an intersection)."""
    from dataclasses import replace

    from tests.factories import lane_from_centerline

    base = straight_road_scenario([], num_steps=101, num_lanes=2)
    own = replace(base.map.lanes[0], left_neighbor=None)
    u = np.array([np.cos(heading), np.sin(heading)])
    if full_length:
        xs = np.arange(-50.0, 350.0 + 1e-9, 1.0)
        line = np.column_stack([xs, np.full_like(xs, 3.5)])
        line = line if u[0] > 0 else line[::-1].copy()
    else:
        line = np.array([30.0, 4.0]) + np.linspace(-2.0, 2.0, 9)[:, None] * u
    other = lane_from_centerline("other", line, "rb9", is_connector=is_connector)
    return replace(base, map=replace(base.map, lanes=(own, other)))


@pytest.mark.parametrize("heading, is_connector, full_length, closed", [
    (np.deg2rad(-110.0), False, False, True),   # a lane proper 110 deg off: oncoming
    (np.deg2rad(-110.0), True, False, False),   # a crossing connector 110 deg off: not oncoming
    (np.pi, True, True, True),                  # a connector running against the path: oncoming
])
def test_oncoming_run_is_closed_by_lanes_beyond_90_and_connectors_beyond_135_degrees(
        heading, is_connector, full_length, closed):
    """The lateral run free of oncoming lanes ends at the edge of a lane more than 90 deg off the
    path; connectors close it only beyond 135 deg, because inside an intersection connectors of
    crossing directions overlap the ego's own, and walled in by them the ego stops mid-turn."""
    from dualad_cli.planners.parts.frenetix_feasibility import direction_extent

    scene = beside_lane_scenario(heading, is_connector, full_length)
    mi = MapIndex(scene.map)
    planner = FrenetixPlanner(scene, mi)
    planner.plan(first_observation(scene))
    path = planner._path
    reach = max(abs(CFG.d_min), CFG.d_max) + CFG.direction_margin
    ext = direction_extent(path, mi, CFG.direction_step, reach, CFG.max_direction_deviation,
                           CFG.max_connector_deviation)
    at = np.flatnonzero(np.abs(path.xy[:, 0] - 30.0) < 1.0)
    assert np.all(ext[:, 0] == -reach)
    if closed:
        # The other lane's near edge is at y ~ 1.75 .. 2.3: the run ends within a probe of it.
        assert np.all(ext[at, 1] < 2.5) and np.all(ext[at, 1] >= 1.0)
    else:
        assert np.all(ext[:, 1] == reach)
