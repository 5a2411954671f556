"""Argoverse 2: sensor logs moved into the map frame, the ego's cuboid not an agent, bad files named."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from dualad_cli.errors import DualadError
from dualad_cli.scenario.importers import av2
from tests.importers.conftest import require


def _log(name: str):
    return require("av2") / "sensor_logs" / name


def test_the_ego_cuboid_of_annotations_with_ego_is_not_an_agent():
    import pyarrow.feather as pf

    folder = _log("3b3570b4-7b0b-3268-a571-b0889dbf40b6")
    ann = pf.read_table(folder / "annotations_with_ego.feather").to_pandas()
    ego_ids = set(ann.loc[ann["category"] == "EGO_VEHICLE", "track_uuid"])
    sc = av2.import_sensor_log(folder)
    assert ego_ids and not ego_ids & set(sc.agents.ids)
    assert sc.ego.params.length == pytest.approx(4.877) and sc.ego.params.width == 2.0


def test_cuboids_are_moved_from_the_ego_frame_into_the_city_frame():
    sc = av2.import_sensor_log(_log("adcf7d18-0510-35b0-a2fa-b4cea13a6d76"))
    a = sc.agents
    # Parked cars and bollards stand still in the city frame while the ego drives past them.
    static = (a.kind >= 3) & a.valid.all(axis=0)
    assert static.any()
    spread = np.hypot(a.x[:, static].std(0), a.y[:, static].std(0))
    assert np.median(spread) < 0.2
    assert np.hypot(np.ptp(sc.ego.x), np.ptp(sc.ego.y)) > 20.0


def test_motion_forecasting_tracks_get_per_type_box_defaults_and_say_so():
    sc = av2.import_motion_forecasting(
        require("av2") / "motion_forecasting" / "0a1e6f0a-1817-4a98-b02e-db8c9327d151")
    assert "per-kind defaults" in dict(sc.source.defaults)["agents.length,agents.width"]
    assert "AV" not in sc.agents.ids
    assert sc.num_steps == 110 and sc.source.license.startswith("CC BY-NC-SA 4.0")


def test_a_truncated_feather_file_names_the_file(tmp_path):
    src = _log("7fab2350-7eaf-3b7e-a39d-6937a4c1bede")
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    ann = dst / "annotations.feather"
    ann.chmod(0o644)
    ann.write_bytes(ann.read_bytes()[:4000])
    with pytest.raises(DualadError, match=r"annotations\.feather: cannot read"):
        av2.import_folder(dst)


def test_a_broken_map_json_names_the_file(tmp_path):
    src = _log("7fab2350-7eaf-3b7e-a39d-6937a4c1bede")
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    m = next(dst.glob("log_map_archive_*.json"))
    m.chmod(0o644)
    m.write_text('{"lane_segments": {"1": {"id": 1}}}')
    with pytest.raises(DualadError, match=r"log_map_archive_.*\.json: lane_segments\[1\]"):
        av2.import_folder(dst)
