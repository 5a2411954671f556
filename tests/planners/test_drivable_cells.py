"""``DrivableCells.contains`` is bitwise ``MapIndex.in_drivable_area`` (strictly inside the
drivable area): on random points over suite maps, on the area's vertices and edges, on cell
borders and the area's bounds, on NaN, with cells known or met for the first time, and for every
query of Lattice-IDM rollouts."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from dualad_cli.planners.lattice_idm import LatticeIDMPlanner
from dualad_cli.planners.parts.drivable_cells import EDGE, INSIDE, OUTSIDE, DrivableCells
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode

MAPS = ("starting_left_turn", "changing_lane", "high_lateral_acceleration", "blocked_lane",
        "near_multiple_vehicles")


def boundary_points(area: shapely.Geometry) -> np.ndarray:
    """The vertices of the area's rings and points halfway along their edges."""
    rings = shapely.get_rings(shapely.get_parts(area))
    xy = np.concatenate([shapely.get_coordinates(r) for r in rings])
    return np.concatenate([xy, 0.5 * (xy[1:] + xy[:-1])])


@pytest.mark.parametrize("scenario_type", MAPS)
@pytest.mark.parametrize("size", [2.0, 0.7])
def test_contains_is_in_drivable_area(scenario_type, size):
    mi = MapIndex(generate_scenario(scenario_type, seed=0, index=0).map)
    cells = DrivableCells(mi.drivable_area, size)
    rng = np.random.default_rng(0)
    minx, miny, maxx, maxy = shapely.bounds(mi.drivable_area)
    x0, y0 = minx, miny
    rand = np.column_stack([rng.uniform(minx - 5, maxx + 5, 6000), rng.uniform(miny - 5, maxy + 5, 6000)])
    edges = boundary_points(mi.drivable_area)
    # Cell borders and corners (x0 + k size exactly), the bounds, and NaN.
    k = rng.integers(0, int((maxx - minx) / size) + 1, 500)
    j = rng.integers(0, int((maxy - miny) / size) + 1, 500)
    borders = np.column_stack([x0 + k * size, y0 + j * size])
    borders = np.concatenate([borders, borders + [0.3 * size, 0.0], borders + [0.0, 0.3 * size],
                              np.nextafter(borders, -np.inf)])
    bounds = np.array([[minx, 0.5 * (miny + maxy)], [maxx, 0.5 * (miny + maxy)],
                       [0.5 * (minx + maxx), miny], [0.5 * (minx + maxx), maxy],
                       [np.nan, miny + 1.0], [minx + 1.0, np.nan], [np.inf, 0.0]])
    # Lane centre lines: the points Lattice-IDM asks about.
    lanes = np.concatenate([lane.centerline for lane in mi.lanes])
    for pts in (rand, edges, borders, bounds, lanes, rand[::7] + 0.01, np.empty((0, 2))):
        for _ in range(2):  # the cells met for the first time, then known
            got = cells.contains(pts)
            assert got.dtype == bool
            assert np.array_equal(got, mi.in_drivable_area(pts))
    states = np.bincount(cells._grid.ravel(), minlength=4)
    assert states[INSIDE] and states[OUTSIDE] and states[EDGE]


def test_an_empty_area_contains_nothing():
    cells = DrivableCells(shapely.Polygon())
    assert not cells.contains(np.array([[0.0, 0.0], [1.0, 2.0]])).any()


@pytest.mark.parametrize("scenario_type", ["blocked_lane", "starting_left_turn", "changing_lane"])
def test_every_query_of_a_rollout_is_in_drivable_area(scenario_type, monkeypatch):
    calls = []
    original = DrivableCells.contains

    def checked(self, xy):
        got = original(self, xy)
        assert np.array_equal(got, self_map.in_drivable_area(xy))
        calls.append(len(got))
        return got

    monkeypatch.setattr(DrivableCells, "contains", checked)
    sc = generate_scenario(scenario_type, seed=0, index=0)
    self_map = MapIndex(sc.map)
    rollout(sc, LatticeIDMPlanner(sc, self_map), mode=Mode.NON_REACTIVE, map_index=self_map)
    assert len(calls) >= sc.num_steps - 1 and sum(calls) > len(calls)
