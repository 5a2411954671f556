"""The paper's text encoder and the raw ablation, on exact strings (dualad-reference.md §2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualad_cli.reasoning.encoder import (
    EncoderConfig,
    encode_paper,
    encode_raw,
    orientation_phrase,
    position_phrase,
    select_agents,
)
from dualad_cli.scenario.model import AgentKind
from tests.reasoning.scenes import PARAMS, STRAIGHT_PATH, agent, observation


def selected(agents, path=STRAIGHT_PATH, cfg=EncoderConfig(), **kw):
    return select_agents(observation(agents, **kw), path, PARAMS, cfg)


PAPER_SCENE = """\
consider a driving scenario: The origin (0,0) is where the ego vehicle is located.
            ### Scenario:
            #### Ego Vehicle:
            - **Ego Vehicle**: Positioned at (0, 0) with an orientation of 0 degrees.
            - **Speed**: 8.25 m/s
            ### Other Agents:
            **VEHICLE_lead**:
                - ID: VEHICLE_lead
                - Position: (12.3, 0.2) meters (12.3 meters ahead and directly in line with the ego)
                - Size: Width: 2.0 meters, Length: 4.5 meters
                - Speed: 3.14 m/s
                - Orientation: 0.0 rad (moving in the same direction as the ego vehicle)

            **PEDESTRIAN_p7**:
                - ID: PEDESTRIAN_p7
                - Position: (6.0, -4.0) meters (6.0 meters ahead and 4.0 meters right)
                - Size: Width: 0.6 meters, Length: 0.6 meters
                - Speed: 1.2 m/s
                - Orientation: 1.57 rad (moving towards the ego vehicle's planned trajectory)

            **TRAFFIC_CONE_c1**:
                - ID: TRAFFIC_CONE_c1
                - Position: (-0.5, 3.5) meters (parallel with the ego and 3.5 meters left)
                - Size: Width: 0.5 meters, Length: 0.5 meters
                - Speed: 0.0 m/s
                - Orientation: 0.0 rad (facing in the same direction as the ego vehicle)"""


def paper_scene_agents():
    return [
        agent("lead", 12.34, 0.2, speed=3.14159),
        agent("p7", 6.0, -4.0, speed=1.2, heading=math.pi / 2, kind=AgentKind.PEDESTRIAN,
              length=0.6, width=0.6),
        agent("c1", -0.5, 3.5, kind=AgentKind.TRAFFIC_CONE, length=0.5, width=0.5),
    ]


def test_paper_encoder_golden_scene():
    assert encode_paper(selected(paper_scene_agents(), ego_speed=8.25)) == PAPER_SCENE


def test_raw_encoder_gives_ego_frame_numbers_without_phrases():
    text = encode_raw(selected(paper_scene_agents(), ego_speed=8.25))
    assert "                - Position: (6.0, -4.0) meters\n" in text
    assert "                - Orientation: 1.57 rad\n" in text
    for phrase in ("ahead", "behind", "left", "right", "in line", "direction", "trajectory"):
        assert phrase not in text
    assert text.splitlines()[:6] == PAPER_SCENE.splitlines()[:6]


def test_raw_encoder_differs_from_frenet_on_a_curved_path():
    # A path turning left: an agent on it 20 m ahead is at d = 0 in Frenet, but y > 0 raw.
    a = np.linspace(0, math.pi / 4, 400)
    r = 60.0
    path = np.stack([r * np.sin(a), r * (1 - np.cos(a)), a], -1)
    x, y = r * math.sin(20 / r), r * (1 - math.cos(20 / r))
    sel = selected([agent("v", x, y, speed=5.0, heading=20 / r)], path=path)
    assert sel.d[0] == pytest.approx(0.0, abs=0.05)
    assert sel.s[0] == pytest.approx(20.0, abs=0.05)
    assert "directly in line with the ego" in encode_paper(sel)
    assert f"({round(x, 1)}, {round(y, 1)}) meters\n" in encode_raw(sel)


@pytest.mark.parametrize("s, d, phrase", [
    (12.0, 0.0, "12.0 meters ahead and directly in line with the ego"),
    (-7.25, 0.0, "7.2 meters behind and directly in line with the ego"),
    (0.5, 0.0, "parallel with the ego and directly in line with the ego"),
    (1.0, 1.0, "parallel with the ego and directly in line with the ego"),  # strict > 1
    (20.0, 3.5, "20.0 meters ahead and 3.5 meters left"),
    (20.0, -3.5, "20.0 meters ahead and 3.5 meters right"),
    (-1.01, -1.01, "1.0 meters behind and 1.0 meters right"),
])
def test_position_phrases(s, d, phrase):
    assert position_phrase(s, d) == phrase


@pytest.mark.parametrize("theta, d, speed, phrase", [
    (0.05, 0.0, 5.0, "moving in the same direction as the ego vehicle"),
    (-0.0599, 3.0, 5.0, "moving in the same direction as the ego vehicle"),
    (3.08, 0.0, 5.0, "moving in the opposite direction of the ego vehicle"),
    (-3.1, 0.0, 5.0, "moving in the opposite direction of the ego vehicle"),
    # Wrapped first: 2*pi - 0.01 is -0.01, the same direction.
    (2 * math.pi - 0.01, 0.0, 5.0, "moving in the same direction as the ego vehicle"),
    # Left of the path, heading right (negative): towards; heading left: away.
    (-0.5, 3.5, 5.0, "moving towards the ego vehicle's planned trajectory"),
    (0.5, 3.5, 5.0, "moving away from the ego vehicle's planned trajectory"),
    # Right of the path, heading left: towards; heading right: away.
    (1.0, -1.0, 5.0, "moving towards the ego vehicle's planned trajectory"),
    (-1.0, -3.5, 5.0, "moving away from the ego vehicle's planned trajectory"),
    # In line with an oblique heading is "away" (reference).
    (0.5, 0.5, 5.0, "moving away from the ego vehicle's planned trajectory"),
    # Below 0.01 m/s the agent is "facing", not "moving".
    (-0.5, 3.5, 0.009, "facing towards the ego vehicle's planned trajectory"),
    (0.0, 0.0, 0.01, "moving in the same direction as the ego vehicle"),
    (math.pi, 0.0, 0.0, "facing in the opposite direction of the ego vehicle"),
    (0.5, 3.5, 0.0, "facing away from the ego vehicle's planned trajectory"),
])
def test_orientation_phrases(theta, d, speed, phrase):
    assert orientation_phrase(theta, d, speed) == phrase


def test_orientation_is_printed_unwrapped_unless_the_flag_says_so():
    agents = [agent("v", 10.0, 0.0, speed=1.0, heading=2 * math.pi - 0.5)]
    assert "Orientation: 5.78 rad (moving away" in encode_paper(selected(agents))
    cfg = EncoderConfig(wrap_orientation=True)
    assert "Orientation: -0.5 rad (moving away" in encode_paper(selected(agents, cfg=cfg), cfg)


def test_selection_radius_kinds_and_kite():
    agents = [
        agent("near", 49.0, 0.0),            # inside 50 m and the kite
        agent("far", 50.5, 0.0),             # beyond the 50 m radius
        agent("generic", 10.0, 0.0, kind=AgentKind.GENERIC_OBJECT),  # excluded kind
        agent("barrier", 10.0, -2.0, kind=AgentKind.BARRIER),        # static objects kept
        agent("behind9", -9.0, 0.0),         # kite reaches 10 m behind
        agent("behind11", -11.0, 0.0),       # beyond the rear tip
        agent("wide", 5.0, 24.0),            # |d| < 25 but above d < -0.25 s + 25 = 23.75
        agent("wide_ok", 5.0, 23.5),
        agent("rear_side", -5.0, 13.0),      # above d < 2.5 s + 25 = 12.5
        agent("rear_side_ok", -5.0, 12.0),
    ]
    ids = selected(agents, cfg=EncoderConfig()).ids
    assert ids == ("near", "barrier", "behind9", "wide_ok", "rear_side_ok")


def test_agents_keep_observation_order_and_frenet_is_relative_to_the_ego():
    obs = observation([agent("b", 30.0, 1.0), agent("a", 5.0, -1.0)])
    sel = select_agents(obs, STRAIGHT_PATH + [0.0, 2.0, 0.0], PARAMS)  # path 2 m to the left
    assert sel.ids == ("b", "a")
    np.testing.assert_allclose(sel.s, [30.0, 5.0])
    np.testing.assert_allclose(sel.d, [1.0, -1.0])  # d relative to the ego's own offset


def test_no_reference_path_falls_back_to_the_ego_heading():
    sel = selected([agent("v", 20.0, 2.0)], path=None)
    np.testing.assert_allclose([sel.s[0], sel.d[0]], [20.0, 2.0])


def test_rear_agents_clamp_to_the_path_start_unless_the_path_is_extended():
    # A path starting at the ego's rear axle (as Lattice-IDM's): an agent 8 m behind
    # projects onto the first point (reference quirk); extend_back gives its real offset.
    path = STRAIGHT_PATH[STRAIGHT_PATH[:, 0] >= -PARAMS.rear_axle_to_center]
    obs = observation([agent("r", -8.0, 0.0)])
    assert select_agents(obs, path, PARAMS).s[0] == pytest.approx(path[0, 0])
    ext = select_agents(obs, path, PARAMS, EncoderConfig(extend_back=20.0))
    assert ext.s[0] == pytest.approx(-8.0)


def test_empty_scene_lists_no_agents():
    text = encode_paper(selected([]))
    assert text.endswith("### Other Agents:\n")
    assert "**Speed**: 10.0 m/s" in text
