"""`dualad import`: converts what it can, lists what it could not, exits 1 if anything failed."""

from __future__ import annotations

import shutil

from typer.testing import CliRunner

from dualad_cli.cli.main import app
from tests.importers.conftest import require

runner = CliRunner()


def test_a_folder_with_one_corrupt_file_converts_the_rest_and_exits_1(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    good = require("commonroad_ngsim") / "USA_US101-3_3_T-1.xml"
    shutil.copy(good, src / good.name)
    (src / "broken.xml").write_text("<commonRoad><lanelet id='1'>")
    res = runner.invoke(app, ["import", "commonroad", str(src), "--out", str(tmp_path / "out")])
    assert res.exit_code == 1
    assert "broken.xml" in res.stderr and "Traceback" not in res.output
    assert "1 of 2 inputs could not be imported" in res.stderr
    assert (tmp_path / "out" / "commonroad-USA_US101-3_3_T-1.json").is_file()


def test_import_with_plot_and_max_seconds_writes_a_valid_log_and_a_png(tmp_path):
    from dualad_cli.scenario.io import load_scenario, validate_file

    src = require("nuscenes_scenarionet") / "sd_nuscenes_v1.0-mini_scene-1100.pkl"
    res = runner.invoke(app, ["import", "scenarionet", str(src), "--out", str(tmp_path),
                              "--max-seconds", "15", "--plot"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "nuscenes-scene-1100.json"
    assert validate_file(out) == []
    assert load_scenario(out).num_steps == 151
    assert (tmp_path / "nuscenes-scene-1100.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_missing_source_is_a_clean_error(tmp_path):
    res = runner.invoke(app, ["import", "av2", str(tmp_path / "nope"), "--out", str(tmp_path)])
    assert res.exit_code == 1
    assert "no such file or folder" in res.stderr and "Traceback" not in res.output
