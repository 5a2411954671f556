"""Properties of the score over random straight-road scenes (hypothesis, modest counts)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dualad_cli.metrics.score import MULTIPLIER_NAMES, score_rollout
from dualad_cli.scenario.model import AgentKind
from tests.factories import DT, AgentSpec, straight_road_scenario
from tests.metrics.helpers import ego_history, make_rollout, moved_rollout

N_STEPS = 41

agent = st.builds(
    AgentSpec,
    id=st.uuids().map(str),
    x0=st.floats(-30.0, 80.0),
    y0=st.sampled_from([0.0, 3.5, 1.7]),
    speed=st.floats(0.0, 15.0),
    heading=st.sampled_from([0.0, 0.0, np.pi, 0.3]),
    kind=st.sampled_from(list(AgentKind)),
)


@st.composite
def rollouts(draw):
    agents = draw(st.lists(agent, max_size=4, unique_by=lambda a: a.id))
    sc = straight_road_scenario(agents, num_steps=N_STEPS, ego_speed=draw(st.floats(0.0, 15.0)))
    v0, acc = draw(st.floats(0.0, 20.0)), draw(st.floats(-3.0, 3.0))
    yaw = draw(st.floats(-0.1, 0.1))
    t = np.arange(N_STEPS - 1) * DT
    v = np.maximum(v0 + acc * t, 0.0)
    s = np.concatenate([[0.0], np.cumsum(v[:-1] * DT)])
    head = yaw * t
    ego = ego_history(s * np.cos(head), draw(st.floats(-1.0, 4.0)) + s * np.sin(head), head, v,
                      ax=np.where(v > 0, acc, 0.0), yaw_rate=yaw)
    return make_rollout(sc, ego)


SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(rollouts())
def test_scores_stay_in_unit_interval(r) -> None:
    s = score_rollout(r)
    assert 0.0 <= s.score <= 1.0
    for name, m in s.metrics.items():
        assert m is None or 0.0 <= m <= 1.0, name


@SETTINGS
@given(rollouts())
def test_scenario_score_never_exceeds_a_multiplier(r) -> None:
    s = score_rollout(r)
    for name in MULTIPLIER_NAMES:
        if s.metrics[name] is not None:
            assert s.score <= s.metrics[name] + 1e-12


@SETTINGS
@given(rollouts(), st.floats(-5e3, 5e3), st.floats(-5e3, 5e3), st.floats(-np.pi, np.pi))
def test_moving_the_whole_scene_leaves_every_score_unchanged(r, dx, dy, theta) -> None:
    a, b = score_rollout(r), score_rollout(moved_rollout(r, dx, dy, theta))
    assert b.metrics == pytest.approx(a.metrics, abs=1e-6)
    assert b.score == pytest.approx(a.score, abs=1e-6)
