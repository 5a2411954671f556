"""`dualad validate PATH...` through the real Typer app."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.scenario.io import save_scenario, scenario_to_dict
from tests.factories import AgentSpec, intersection_scenario, straight_road_scenario

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, ["validate", *args])


def test_valid_files_and_directories_pass_with_a_summary(tmp_path):
    save_scenario(straight_road_scenario([AgentSpec("a", 20.0)], num_steps=11), tmp_path / "d" / "a.json")
    save_scenario(intersection_scenario(), tmp_path / "d" / "b.json.gz")
    single = save_scenario(straight_road_scenario(num_steps=11), tmp_path / "c.json")
    result = invoke(str(tmp_path / "d"), str(single))
    assert result.exit_code == 0, result.output
    assert result.output.strip().splitlines()[-1] == "3 files ok"


def test_each_problem_is_printed_as_file_json_path_message_and_exit_code_is_1(tmp_path):
    good = save_scenario(straight_road_scenario(num_steps=11), tmp_path / "good.json")
    doc = scenario_to_dict(intersection_scenario())
    doc["agents"][3]["x"][12] = float("nan")
    doc["agents"][2]["kind"] = "truck"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    result = invoke(str(bad), str(good))
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert f"{bad}: agents[3].x[12]: not a finite number" in lines
    assert any(l.startswith(f"{bad}: agents[2].kind: unknown kind 'truck'") for l in lines)
    assert not any(l.startswith(str(good)) for l in lines)
    assert lines[-1] == "1 files ok, 1 invalid"


def test_invalid_json_is_reported_with_line_and_column_not_a_traceback(tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text('{"format_version": 1,,}')
    result = invoke(str(broken))
    assert result.exit_code == 1
    assert f"{broken}: $: invalid JSON at line 1, column 22" in result.output
    assert "Traceback" not in result.output
    assert isinstance(result.exception, SystemExit)  # a clean exit, not an uncaught error


def test_a_missing_path_is_a_clean_error(tmp_path):
    result = invoke(str(tmp_path / "nowhere"))
    assert result.exit_code == 1
    assert isinstance(result.exception, SystemExit)
    assert "no such file or directory" in result.output


def test_a_directory_without_scenarios_is_an_error(tmp_path):
    (tmp_path / "readme.txt").write_text("nothing here")
    result = invoke(str(tmp_path))
    assert result.exit_code == 1
    assert "no scenario files" in result.output
