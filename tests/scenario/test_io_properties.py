"""Round-trip properties of the scenario log over random tracks (hypothesis)."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dualad_cli.scenario.io import PRECISION, load_scenario, save_scenario, scenario_to_dict
from dualad_cli.scenario.model import AgentKind, LightStatus, Tracks, TrafficLights
from tests.factories import straight_road_scenario


@st.composite
def random_scenarios(draw):
    """Random agents (any kind, any validity pattern) at UTM-sized coordinates, random lights."""
    num_steps = draw(st.integers(1, 30))
    n = draw(st.integers(0, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    valid = rng.random((num_steps, n)) < draw(st.sampled_from([0.0, 0.5, 1.0]))
    offset = draw(st.sampled_from([0.0, 6.6e5]))  # UTM eastings are ~660 km

    def field(scale):
        return np.where(valid, rng.normal(0, scale, (num_steps, n)), 0.0)

    agents = Tracks(
        ids=tuple(f"a{j}" for j in range(n)), kind=rng.integers(0, len(AgentKind), n).astype(np.int8),
        x=np.where(valid, field(100) + offset, 0.0), y=field(100), heading=field(3), vx=field(10),
        vy=field(10), length=rng.uniform(0.1, 20, n), width=rng.uniform(0.1, 4, n), valid=valid,
    )
    base = straight_road_scenario(num_steps=num_steps)
    lights = TrafficLights(("lane0",), rng.integers(0, len(LightStatus), (num_steps, 1)).astype(np.int8))
    return dataclasses.replace(base, agents=agents, traffic_lights=lights,
                               timestamps=np.cumsum(rng.uniform(0.01, 0.2, num_steps)))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(scenario=random_scenarios())
def test_random_scenarios_round_trip_within_the_written_precision(tmp_path, scenario):
    loaded = load_scenario(save_scenario(scenario, tmp_path / "s.json"))
    a, b = scenario.agents, loaded.agents
    assert b.ids == a.ids and np.array_equal(b.kind, a.kind) and np.array_equal(b.valid, a.valid)
    half_mm = 0.5 * 10.0 ** -PRECISION.position + 1e-9
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=half_mm)
    np.testing.assert_allclose(b.heading, a.heading, rtol=0, atol=0.5 * 10.0 ** -PRECISION.heading + 1e-12)
    assert np.all(b.x[~b.valid] == 0.0)
    assert np.array_equal(loaded.traffic_lights.status, scenario.traffic_lights.status)
    np.testing.assert_allclose(loaded.timestamps, scenario.timestamps, rtol=0, atol=0.5e-6 + 1e-12)
    # Rounding is idempotent: the loaded scenario writes exactly the document the original did.
    assert scenario_to_dict(loaded) == scenario_to_dict(scenario)
