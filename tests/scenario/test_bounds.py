"""Scenario-file bounds and file names: hostile files get one clean line, never a crash."""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.scenario import bounds
from dualad_cli.scenario.io import load_scenario, save_scenario, scenario_to_dict, validate_file
from dualad_cli.scenario.naming import MAX_STEM, safe_stem, scenario_path
from tests.factories import AgentSpec, straight_road_scenario

runner = CliRunner()
DOC = scenario_to_dict(straight_road_scenario([AgentSpec("a", 20.0, speed=5.0)], num_steps=21))


def _write(tmp_path: Path, doc, name="s.json") -> Path:
    f = tmp_path / name
    f.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return f


def _messages(f: Path) -> dict[str, str]:
    return {p.json_path: p.message for p in validate_file(f, runnable=True)}


def _doc(**changes):
    d = json.loads(json.dumps(DOC))
    for path, value in changes.items():
        node = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        if last.isdigit():
            node[int(last)] = value
        else:
            node[last] = value
    return d


@pytest.mark.parametrize("changes, where, text", [
    ({"id": "a\x07b"}, "id", "unprintable character U+0007"),
    ({"id": "a\u2028b"}, "id", "U+2028"),
    ({"id": "x" * 1000}, "id", "at most 256"),
    ({"id": ""}, "id", "is empty"),
    ({"agents.0.id": ""}, "agents[0].id", "is empty"),
    ({"agents.0.id": "l\nx"}, "agents[0].id", "unprintable"),
    ({"ego.x": [1e308] * 21}, "ego.x", "beyond"),
    ({"timestamps": [i * 0.1 for i in range(20)] + [1e300]}, "timestamps", "beyond"),
    ({"ego.vx": [1e6] * 21}, "ego.vx", "speed"),
    ({"map.lanes.0.speed_limit": 1e9}, "map.lanes[0].speed_limit", "beyond"),
    ({"map.drivable_areas": [[[0, 0], [1, 1], [2, 2]]]}, "map.drivable_areas[0]", "degenerate"),
    ({"timestamps": [i * 0.001 for i in range(21)]}, "timestamps[1]", "steps at 10 Hz"),
    ({"timestamps": [i * 0.1 + (0.03 if i % 2 else 0) for i in range(21)]}, "timestamps[1]",
     "resample"),
])
def test_out_of_bounds_values_are_named_by_their_json_path(tmp_path, changes, where, text):
    msgs = _messages(_write(tmp_path, _doc(**changes)))
    assert where in msgs and text in msgs[where], msgs


def test_a_reversed_or_degenerate_centreline_is_refused(tmp_path):
    lane = DOC["map"]["lanes"][0]
    msgs = _messages(_write(tmp_path, _doc(**{"map.lanes.0.centerline": lane["centerline"][::-1]})))
    assert "runs against" in msgs["map.lanes[0].centerline"]
    msgs = _messages(_write(tmp_path, _doc(**{"map.lanes.0.centerline": [lane["centerline"][0]] * 2})))
    assert "degenerate" in msgs["map.lanes[0].centerline"]


def test_a_self_intersecting_drivable_area_is_accepted_and_repaired_where_used(tmp_path):
    bowtie = [[0, 0], [10, 10], [10, 0], [0, 10]]
    assert _messages(_write(tmp_path, _doc(**{"map.drivable_areas": [bowtie]}))) == {}


def test_a_two_step_log_loads_but_validate_and_run_refuse_it(tmp_path):
    f = save_scenario(straight_road_scenario(num_steps=2), tmp_path / "two.json")
    load_scenario(f)  # the format allows it; the simulator does not
    assert "at least 11" in _messages(f)["timestamps"]


def test_a_lone_surrogate_in_the_id_is_a_clean_problem(tmp_path):
    text = json.dumps(DOC).replace(json.dumps(DOC["id"]), '"bad\\ud800"', 1)
    assert "U+D800" in _messages(_write(tmp_path, text))["id"]


def test_deep_nesting_is_a_clean_problem(tmp_path):
    f = _write(tmp_path, "[" * 200_000 + "]" * 200_000)
    assert "nested too deeply" in _messages(f)["$"]


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "f.json"
    os.mkfifo(fifo)
    assert "not a regular file" in _messages(fifo)["$"]
    res = runner.invoke(app, ["validate", str(fifo)])
    assert res.exit_code == 1 and "not a regular file" in res.output


def test_a_gzip_bomb_is_refused_at_the_decompressed_size_cap(tmp_path, monkeypatch):
    monkeypatch.setattr(bounds, "FILE", bounds.FileBounds(max_bytes=1 << 20))
    f = tmp_path / "b.json.gz"
    f.write_bytes(gzip.compress(b" " * (8 << 20)))
    assert f.stat().st_size < 100_000
    assert "decompresses to more than" in _messages(f)["$"]


def test_validate_and_run_find_files_in_sub_folders(tmp_path):
    (tmp_path / "a" / "b").mkdir(parents=True)
    save_scenario(straight_road_scenario(num_steps=11), tmp_path / "a" / "b" / "deep.json")
    (tmp_path / "a" / ".hidden").mkdir()
    save_scenario(straight_road_scenario(num_steps=11), tmp_path / "a" / ".hidden" / "x.json")
    res = runner.invoke(app, ["validate", str(tmp_path / "a")])
    assert res.exit_code == 0 and res.output.strip().endswith("1 files ok"), res.output


# ------------------------------------------------------------------- fuzzed scenario files
_JSON = st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
                     lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c,
                                                                         max_size=3),
                     max_leaves=8)
_PATHS = [("id",), ("timestamps",), ("timestamps", 3), ("ego", "x"), ("ego", "x", 2),
          ("agents", 0, "vx", 1), ("agents", 0, "id"), ("map", "lanes", 0, "centerline"),
          ("map", "lanes", 0, "centerline", 0), ("map", "lanes", 0, "speed_limit"),
          ("map", "drivable_areas"), ("traffic_lights",), ("mission_goal",), ("source",)]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(where=st.sampled_from(_PATHS), value=_JSON | st.floats(min_value=-1e308, max_value=1e308))
def test_fuzzed_scenario_files_give_exit_1_with_lines_naming_the_file_or_pass(tmp_path, where, value):
    doc = json.loads(json.dumps(DOC))
    node = doc
    try:
        for k in where[:-1]:
            node = node[k]
        node[where[-1]] = value
    except (KeyError, IndexError, TypeError):
        return
    f = tmp_path / "fuzz.json"
    f.write_text(json.dumps(doc))
    res = runner.invoke(app, ["validate", str(f)])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    lines = res.output.strip().splitlines()
    if res.exit_code == 0:
        load_scenario(f)
        assert lines[-1] == "1 files ok"
    else:
        assert res.exit_code == 1
        assert all(l.startswith(f"{f}: ") for l in lines[:-1]) and lines[-1] == "0 files ok, 1 invalid"


# ------------------------------------------------------------------- output file names
@settings(max_examples=200, deadline=None)
@given(st.text(min_size=0, max_size=300))
def test_any_id_gives_a_file_name_directly_inside_the_folder(sid):
    out = Path("/nonexistent-base/out")
    p = scenario_path(out, sid)
    assert p.parent == out and p.name.endswith(".json")
    stem = p.name[:-5]
    assert 0 < len(stem) <= MAX_STEM and not stem.startswith(".") and ".." not in stem
    assert set(stem) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


def test_plain_ids_keep_their_name_and_rewritten_ids_do_not_collide():
    assert safe_stem("nuplan-9e30155b8bb55fd9") == "nuplan-9e30155b8bb55fd9"
    assert safe_stem("a/b") != safe_stem("a_b") and safe_stem("a/b").startswith("a_b-")
    assert "/" not in safe_stem("../../x") and ".." not in safe_stem("../../x")
