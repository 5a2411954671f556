"""The IDM planner's compiled corridor geometry (``idm_kernel``) is bit for bit the numpy code it
replaced (kept in ``tests/planners/reference/idm_v1.py``): at every step of closed-loop rollouts,
the progress and every recorded obstacle field are compared with ``==`` (no tolerance)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.planners.idm import CorridorObstacles, IDMPlanner, project_ego_and_agents
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode
from tests.planners.reference import idm_v1

TYPES = ("starting_left_turn", "near_multiple_vehicles", "pedestrian_behind_parked_vehicle",
         "stopping_with_lead", "changing_lane", "blocked_lane")


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def as_list(obstacles, name: str) -> list:
    """A recorded field as the reference's list: arrays (the agent boxes) with -1 as None."""
    v = getattr(obstacles, name)
    if not isinstance(v, np.ndarray):
        return v
    assert v.dtype == (np.int64 if name in ("corners", "world") else np.float64), name
    return [None if c < 0 else c for c in v.tolist()] if name in ("corners", "world") else v.tolist()


def as_reference(obstacles) -> idm_v1.CorridorObstacles:
    """The recorded obstacles as the reference's lists (what its plain-float loop reads)."""
    ref = idm_v1.CorridorObstacles(**{f: as_list(obstacles, f) for f in
                                      ("s_lo", "s_hi", "speed", "heading", "corners", "world")})
    ref.frenet, ref.world_corners, ref.reach = (obstacles.frenet, obstacles.world_corners,
                                                obstacles.reach)
    return ref


class Checked(IDMPlanner):
    """Runs the new and the reference corridor geometry on every observation, then plans."""

    checked = 0

    def plan(self, obs, speed_cap=math.inf):
        p = self._params
        center = obs.ego.center(p)
        # The planner's radius, and one equal to numpy's distance of an agent's centre: that box
        # lies on the radius (not near, strict <), which the kernel leaves to numpy's abs.
        dist = np.abs(obs.agents.x + 1j * obs.agents.y - complex(*center))
        radii = [self.cfg.occupancy_radius] + ([float(dist[len(dist) // 2])] if len(dist) else [])
        for keep, radius in ((k, r) for k in (False, True) for r in radii):
            got, want = CorridorObstacles(), idm_v1.CorridorObstacles()
            g = project_ego_and_agents(self._projector, obs.agents, center, radius, p.width / 2,
                                       got, keep)
            w = idm_v1.project_ego_and_agents(self._projector, obs.agents, center, radius,
                                              p.width / 2, want, keep)
            assert same(g, w), obs.step
            for f in ("s_lo", "s_hi", "speed", "heading", "corners", "world"):
                assert as_list(got, f) == getattr(want, f), (obs.step, f)
            assert got.reach == want.reach, obs.step
            if want.frenet is not None:
                assert np.array_equal(got.frenet[0], want.frenet[0]), obs.step
                assert np.array_equal(got.frenet[1], want.frenet[1]), obs.step
                assert np.array_equal(got.world_corners, want.world_corners), obs.step
            self.checked += len(want.s_lo)
        return super().plan(obs, speed_cap)


@pytest.mark.parametrize("scenario_type", TYPES)
def test_corridor_geometry_is_the_numpy_code_bit_for_bit(scenario_type):
    sc = generate_scenario(scenario_type, seed=0, index=0)
    mi = MapIndex(sc.map)
    planner = Checked(sc, mi)
    rollout(sc, planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert planner.checked > 0  # obstacles met the corridor, so the comparison had content


def test_corridor_geometry_on_the_busy_road():
    from benchmarks.bench_planners import busy_road

    sc = busy_road()
    mi = MapIndex(sc.map)
    planner = Checked(sc, mi)
    rollout(sc, planner, mode=Mode.NON_REACTIVE, map_index=mi)
    assert planner.checked > 0


@pytest.mark.parametrize("interpolate", [False, True])
def test_trajectory_on_path_is_the_numpy_code_bit_for_bit(interpolate):
    from dualad_cli.geometry import Polyline
    from dualad_cli.planners.idm import trajectory_on_path
    from dualad_cli.scenario.model import VehicleParams

    rng = np.random.default_rng(7)
    params = VehicleParams()
    for trial in range(40):
        n = int(rng.integers(3, 60))
        # Winding paths whose headings cross +-pi, uneven spacing, progress beyond both ends.
        step = rng.uniform(0.2, 3.0, n)
        turn = np.cumsum(rng.normal(0.0, 0.6, n)) + rng.uniform(-4, 4)
        xy = np.cumsum(np.column_stack([step * np.cos(turn), step * np.sin(turn)]), axis=0)
        path = Polyline.from_xy(xy)
        progress = rng.uniform(-5.0, path.length + 5.0, 17).tolist()
        progress[0] = 0.0
        progress[1] = float(path.s[min(2, len(path.s) - 1)])  # exactly on a vertex
        speed = rng.uniform(-0.1, 20.0, 17).tolist()
        # np.clip's edge cases: signed zeros, the cap itself, NaN, infinities.
        cap = [float(rng.uniform(0.0, 25.0)), 0.0, -1.0, math.inf][trial % 4]
        speed[2:7] = [-0.0, 0.0, max(cap, 0.0), math.nan, math.inf][: 5]
        t0 = [1.5, 0.1 * trial, 3.3][trial % 3]
        got = trajectory_on_path(path, t0, 0.1 if trial % 2 else 0.5, progress, speed, cap,
                                 params, interpolate)
        want = idm_v1.trajectory_on_path(path, t0, 0.1 if trial % 2 else 0.5, progress, speed,
                                         cap, params, interpolate)
        for f in ("t", "x", "y", "heading", "v"):
            g, w = getattr(got, f), getattr(want, f)
            assert np.array_equal(g, w, equal_nan=True), (trial, f)
            assert np.array_equal(np.signbit(g), np.signbit(w)), (trial, f)


PROFILE_CASES = [("idm", "polygon"), ("idm", "corridor"), ("lattice-idm", None)]


@pytest.mark.parametrize(("planner", "gap"), PROFILE_CASES)
def test_idm_profile_is_the_python_loop_bit_for_bit(planner, gap, monkeypatch):
    """Every ``idm_profile`` call of closed-loop rollouts (IDM with either gap, Lattice-IDM) gives
    the progress, speeds, first gap and lead speed of the reference's plain-float loop."""
    from benchmarks.bench_planners import busy_road
    from dualad_cli.planners import idm, lattice_idm
    from dualad_cli.planners.base import PlannerContext, build_planner

    calls: list[int] = []
    target = idm if planner == "idm" else lattice_idm
    new = target.idm_profile

    def checked(*args, **kwargs):
        got = new(*args, **kwargs)
        want = idm_v1.idm_profile(args[0], args[1], as_reference(args[2]), *args[3:], **kwargs)
        assert got.progress.tolist() == want.progress, len(calls)
        assert got.speed.tolist() == want.speed, len(calls)
        assert same(got.lead_gap, want.lead_gap) and got.lead_speed == want.lead_speed, len(calls)
        calls.append(len(args[2].s_lo))
        return got

    monkeypatch.setattr(target, "idm_profile", checked)
    spec = planner if gap is None else f"{planner}:gap={gap}"
    for sc in (busy_road(), generate_scenario("stopping_with_lead", seed=0, index=0),
               generate_scenario("starting_left_turn", seed=0, index=0)):
        mi = MapIndex(sc.map)
        rollout(sc, build_planner(spec, PlannerContext(sc, mi)), mode=Mode.NON_REACTIVE,
                map_index=mi)
    assert calls and max(calls) > 0  # calls with obstacles were compared



def test_stable_order_is_numpys_stable_argsort():
    """The Euler loop's obstacle order (``idm_kernel.stable_order``) against numpy's on ties,
    signed zeros, NaN and infinities."""
    from dualad_cli.planners.parts.idm_kernel import stable_order

    rng = np.random.default_rng(3)
    special = np.array([0.0, -0.0, math.nan, math.inf, -math.inf, 1.0, 1.0])
    for trial in range(500):
        n = int(rng.integers(0, 30))
        key = np.round(rng.normal(0.0, 3.0, n), int(rng.integers(0, 3)))  # many ties
        if n and trial % 2:
            key[rng.integers(0, n, max(1, n // 3))] = rng.choice(special, max(1, n // 3))
        assert np.array_equal(stable_order(key), np.argsort(key, kind="stable")), key
