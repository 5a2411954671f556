"""CommonRoad XML: a recorded vehicle becomes the ego, lights follow their cycles, signs set limits."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.errors import DualadError
from dualad_cli.scenario.importers import commonroad
from dualad_cli.scenario.model import LightStatus
from tests.importers.conftest import require


def _file(name: str):
    return require("commonroad_ngsim") / f"{name}.xml"


def test_the_promoted_vehicle_is_the_ego_and_not_an_agent():
    sc = commonroad.import_file(_file("USA_US101-4_1_T-1"))
    ego_id = sc.source.notes.rsplit("obstacle ", 1)[1]
    assert ego_id not in sc.agents.ids
    assert "promoted to ego" in dict(sc.source.defaults)["ego"]
    # The default pick is the longest track starting near the planning problem (at the origin).
    assert sc.num_steps == 101
    assert np.hypot(*sc.ego.center_xy[0]) < commonroad.EGO_SEARCH_RADIUS


def test_ego_id_picks_another_vehicle_and_an_unknown_one_is_an_error():
    other = commonroad.import_file(_file("USA_US101-4_1_T-1"), ego_id="475")
    assert other.source.notes.endswith("obstacle 475") and "475" not in other.agents.ids
    with pytest.raises(DualadError, match="--ego-id 424242 is not a dynamic vehicle"):
        commonroad.import_file(_file("USA_US101-4_1_T-1"), ego_id="424242")


def test_traffic_lights_follow_their_cycle_with_the_time_offset():
    sc = commonroad.import_file(_file("USA_Peach-4_8_T-1"))
    tl = sc.traffic_lights
    # Light 43920 (lanelet 43349 -> connector 43590): green 400, yellow 30, red 570 steps,
    # offset 590; phase = (step - 590) mod 1000, as commonroad-io's get_state_at_time_step.
    col = tl.lane_connector_ids.index("43590")
    steps = np.arange(sc.num_steps)  # the ego (obstacle 605) exists from step 0
    phase = (steps - 590) % 1000
    want = np.where(phase < 400, LightStatus.GREEN,
                    np.where(phase < 430, LightStatus.YELLOW, LightStatus.RED))
    assert np.array_equal(tl.status[:, col], want)
    assert {l.id: l.is_connector for l in sc.map.lanes}["43590"]


def test_speed_limits_come_from_signs_or_lanelets():
    peach = commonroad.import_file(_file("USA_Peach-4_8_T-1"))
    assert {round(l.speed_limit, 4) for l in peach.map.lanes} <= {15.6464, 11.176}
    lanker = commonroad.import_file(_file("USA_Lanker-1_1_T-1"))  # 2018b <speedLimit>
    assert 13.4112 in {round(l.speed_limit, 4) for l in lanker.map.lanes}
    assert "map.lanes.speed_limit" not in dict(lanker.source.defaults)


def test_malformed_xml_names_the_file(tmp_path):
    f = tmp_path / "broken.xml"
    f.write_text(_file("USA_US101-3_3_T-1").read_text()[:3000])
    with pytest.raises(DualadError, match=r"broken\.xml: not readable CommonRoad XML"):
        commonroad.import_file(f)
