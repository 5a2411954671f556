"""The JSON scenario log (format v1): round trip, determinism, schema, and every class of bad input."""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from dualad_cli.errors import DualadError
from dualad_cli.scenario.io import (
    FORMAT_VERSION,
    LIMITS,
    PRECISION,
    Problem,
    ScenarioFormatError,
    iter_scenario_files,
    load_scenario,
    save_scenario,
    scenario_from_dict,
    scenario_to_dict,
    validate_file,
)
from dualad_cli.scenario.model import AgentKind, Scenario
from tests.factories import AgentSpec, intersection_scenario, straight_road_scenario

SCHEMA = Path(__file__).parents[2] / "dualad_cli" / "scenario" / "schema.json"
#: Half a unit of the coarsest kept decimal (1 mm): the most rounding may move a value.
ROUNDING_TOL = 0.5 * 10.0 ** -min(dataclasses.astuple(PRECISION)) + 1e-9


def scenes() -> dict[str, Scenario]:
    return {
        "empty-road": straight_road_scenario(num_steps=20),
        "straight-with-agents": straight_road_scenario(
            [AgentSpec("lead", 30.0, speed=5.0),
             AgentSpec("cut-in", 50.0, 3.5, speed=7.0, heading=-0.05, valid_steps=(5, 40)),
             AgentSpec("ped", 80.0, 5.0, kind=AgentKind.PEDESTRIAN, length=0.5, width=0.5,
                       valid_steps=(0, 10))],
            num_steps=151, speed_limit=None),
        "intersection": intersection_scenario(),
    }


def assert_same(a, b, where: str = "scenario") -> None:
    """Field-by-field equality, walking every dataclass field, with tolerance for rounding."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.shape == b.shape, where
        if a.dtype == bool or np.issubdtype(a.dtype, np.integer):
            assert b.dtype == a.dtype and np.array_equal(a, b), where
        else:
            np.testing.assert_allclose(b, a, rtol=0, atol=ROUNDING_TOL, err_msg=where)
    elif isinstance(a, (tuple, list)):
        assert isinstance(b, type(a)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float):
        assert isinstance(b, float) and abs(a - b) <= ROUNDING_TOL, where
    else:
        assert a == b and type(a) is type(b), where


def write_doc(tmp_path: Path, doc, name: str = "bad.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))  # json.dumps writes NaN / Infinity literals as given
    return path


def problems_at(path: Path) -> dict[str, str]:
    return {p.json_path: p.message for p in validate_file(path)}


# ------------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("name", list(scenes()))
def test_round_trip_keeps_every_field(tmp_path, name):
    scenario = scenes()[name]
    loaded = load_scenario(save_scenario(scenario, tmp_path / f"{name}.json"))
    assert_same(scenario, loaded)


def test_intersection_scene_exercises_every_optional_part():
    """Guards the round-trip test above: the rich scene really uses the optional fields."""
    s = intersection_scenario()
    assert any(l.is_connector for l in s.map.lanes) and any(l.speed_limit is None for l in s.map.lanes)
    assert s.map.stop_lines and s.map.crosswalks and s.map.intersections and s.map.carpark_areas
    assert len(set(s.traffic_lights.status.ravel().tolist())) == 4
    assert {AgentKind(k) for k in s.agents.kind} == set(AgentKind)
    assert not s.agents.valid.all() and s.mission_goal is not None and s.source.defaults


def test_samples_outside_the_validity_mask_are_null_in_the_file_and_zero_when_loaded(tmp_path):
    s = intersection_scenario()
    path = save_scenario(s, tmp_path / "j.json")
    doc = json.loads(path.read_text())
    ped = s.agents.ids.index("ped")
    agent = doc["agents"][ped]
    assert agent["valid"] == [[20, 90]]
    assert agent["x"][19] is None and agent["x"][20] is not None and agent["x"][90] is None
    loaded = load_scenario(path)
    assert not loaded.agents.valid[:20, ped].any() and loaded.agents.valid[20:90, ped].all()
    assert np.all(loaded.agents.x[~loaded.agents.valid] == 0.0)


def test_ego_vehicle_parameters_default_to_the_nuplan_ego_when_omitted(tmp_path):
    doc = scenario_to_dict(straight_road_scenario(num_steps=5))
    del doc["ego"]["params"]
    params = scenario_from_dict(doc).ego.params
    assert (params.width, params.front_length, params.rear_length, params.wheelbase) == (
        2.297, 4.049, 1.127, 3.089)


def test_positions_are_written_to_the_millimetre(tmp_path):
    s = straight_road_scenario(num_steps=3)
    ego = dataclasses.replace(s.ego, x=np.array([1.23456, -0.0001, 2.0]))
    doc = json.loads(save_scenario(dataclasses.replace(s, ego=ego), tmp_path / "s.json").read_text())
    assert doc["ego"]["x"] == [1.235, 0.0, 2.0]
    assert "-0.0" not in json.dumps(doc["ego"]["x"])


def test_format_version_and_top_level_keys_are_written_in_a_fixed_order(tmp_path):
    text = save_scenario(straight_road_scenario(num_steps=3), tmp_path / "s.json").read_text()
    doc = json.loads(text)
    assert doc["format_version"] == FORMAT_VERSION == 2
    assert list(doc)[:4] == ["format_version", "id", "scenario_type", "tags"]


# ------------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("suffix", [".json", ".json.gz"])
def test_equal_scenarios_give_byte_identical_files(tmp_path, suffix):
    a = save_scenario(intersection_scenario(), tmp_path / f"a{suffix}")
    b = save_scenario(intersection_scenario(), tmp_path / f"b{suffix}")  # built afresh, equal
    assert a.read_bytes() == b.read_bytes()


def test_load_then_save_reproduces_the_file_exactly(tmp_path):
    first = save_scenario(intersection_scenario(), tmp_path / "a.json")
    second = save_scenario(load_scenario(first), tmp_path / "b.json")
    assert first.read_bytes() == second.read_bytes()


def test_gzip_files_round_trip_and_are_compressed(tmp_path):
    s = intersection_scenario()
    gz = save_scenario(s, tmp_path / "s.json.gz")
    plain = save_scenario(s, tmp_path / "s.json")
    assert gzip.decompress(gz.read_bytes()) == plain.read_bytes()
    assert gz.stat().st_size < plain.stat().st_size / 3
    assert_same(s, load_scenario(gz))


@pytest.mark.parametrize("name", list(scenes()))
def test_written_files_conform_to_the_published_json_schema(tmp_path, name):
    jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (a [test] extra) checks the published schema")
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    doc = json.loads(save_scenario(scenes()[name], tmp_path / "s.json").read_text())
    jsonschema.Draft202012Validator(schema).validate(doc)


def test_the_schema_rejects_what_the_structure_forbids():
    """The schema is a real contract: an unknown kind and a missing key fail it too."""
    jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (a [test] extra) checks the published schema")
    validator = jsonschema.Draft202012Validator(json.loads(SCHEMA.read_text()))
    doc = scenario_to_dict(intersection_scenario())
    doc["agents"][0]["kind"] = "truck"
    del doc["ego"]["vx"]
    assert len(list(validator.iter_errors(doc))) == 2


def test_save_refuses_a_scenario_that_would_not_load(tmp_path):
    s = straight_road_scenario(num_steps=10)
    x = s.ego.x.copy()
    x[5] = np.nan
    bad = dataclasses.replace(s, ego=dataclasses.replace(s.ego, x=x))
    with pytest.raises(ScenarioFormatError, match=r"ego\.x\[5\]: not a finite number"):
        save_scenario(bad, tmp_path / "bad.json")
    assert not (tmp_path / "bad.json").exists()


# ------------------------------------------------------------------------------- bad input
def _set(path: str, value):
    """A mutation that sets doc[path] (dotted keys and [i] indices) to ``value``."""
    def mutate(doc):
        keys = path.replace("[", ".").replace("]", "").split(".")
        target = doc
        for k in keys[:-1]:
            target = target[int(k)] if k.isdigit() else target[k]
        last = keys[-1]
        target[int(last) if last.isdigit() else last] = value
    return mutate


def _delete(path: str):
    def mutate(doc):
        keys = path.split(".")
        target = doc
        for k in keys[:-1]:
            target = target[k]
        del target[keys[-1]]
    return mutate


def _shorten(agent: int, key: str):
    def mutate(doc):
        doc["agents"][agent][key] = doc["agents"][agent][key][:-1]
    return mutate


def _copy_id(section: str, src: int, dst: int):
    def mutate(doc):
        items = doc["map"]["lanes"] if section == "lanes" else doc["agents"]
        items[dst]["id"] = items[src]["id"]
    return mutate


def _repeat_timestamp(step: int):
    def mutate(doc):
        doc["timestamps"][step] = doc["timestamps"][step - 1]
    return mutate


# The intersection scene: agents 0 lead, 1 ped (valid 20..90), 2 bike, 3 cone ...;
# lanes 0 in0, 1 c0, 2 c1, 3 out0, 4 out1; 151 steps.
BAD_INPUTS = {
    "NaN": (_set("agents[3].x[12]", float("nan")), "agents[3].x[12]", "not a finite number"),
    "Infinity": (_set("ego.vx[7]", float("inf")), "ego.vx[7]", "not a finite number"),
    "overflowing number": (_set("ego.ax[0]", 1e308 * 10), "ego.ax[0]", "not a finite number"),
    "string for a number": (_set("ego.x[3]", "1.5"), "ego.x[3]", "must be a number"),
    "boolean for a number": (_set("agents[0].vy[4]", True), "agents[0].vy[4]", "must be a number"),
    "ragged agent array": (_shorten(0, "vx"), "agents[0].vx", "has 150 values, expected 151"),
    "ragged ego array": (_set("ego.heading", [0.0] * 10), "ego.heading", "has 10 values, expected 151"),
    "unknown kind": (_set("agents[2].kind", "truck"), "agents[2].kind", "unknown kind 'truck'"),
    "duplicate agent id": (_copy_id("agents", 0, 4), "agents[4].id", "duplicate agent id 'lead'"),
    "duplicate lane id": (_copy_id("lanes", 0, 3), "map.lanes[3].id", "duplicate lane id 'in0'"),
    "dangling successor": (_set("map.lanes[0].successors[1]", "c9"), "map.lanes[0].successors[1]",
                           "lane 'c9' is not in the map"),
    "dangling predecessor": (_set("map.lanes[3].predecessors[0]", "x"), "map.lanes[3].predecessors[0]",
                             "lane 'x' is not in the map"),
    "dangling neighbour": (_set("map.lanes[0].left_neighbor", "in9"), "map.lanes[0].left_neighbor",
                           "lane 'in9' is not in the map"),
    "route roadblock not in map": (_set("route_roadblock_ids[1]", "rb_nowhere"), "route_roadblock_ids[1]",
                                   "roadblock 'rb_nowhere' is not in the map"),
    "light on unknown connector": (_set("traffic_lights[1].lane_connector_id", "c7"),
                                   "traffic_lights[1].lane_connector_id", "lane connector 'c7' is not in the map"),
    "stop line on unknown connector": (_set("map.stop_lines[0].lane_connector_id", "c7"),
                                       "map.stop_lines[0].lane_connector_id", "not in the map"),
    "repeated timestamp": (_repeat_timestamp(10), "timestamps[10]", "not increasing"),
    "one-point polyline": (_set("map.lanes[2].centerline", [[0.0, 0.0]]), "map.lanes[2].centerline",
                           "at least 2 points, got 1"),
    "two-point polygon": (_set("map.crosswalks[0]", [[0, 0], [1, 1]]), "map.crosswalks[0]",
                          "at least 3 points, got 2"),
    "non-finite map point": (_set("map.lanes[1].left_boundary[3][1]", float("nan")),
                             "map.lanes[1].left_boundary[3]", "not a finite point"),
    "malformed point": (_set("map.drivable_areas[0][2]", [1.0]), "map.drivable_areas[0][2]",
                        "must be a point [x, y]"),
    "wrong format version": (_set("format_version", 3), "format_version", "unsupported format version 3"),
    "missing ego array": (_delete("ego.vx"), "ego.vx", "missing required key"),
    "missing map": (_delete("map"), "map", "missing required key"),
    "missing agent key": (lambda d: d["agents"][0].pop("width"), "agents[0].width", "missing required key"),
    "misspelt key": (_set("ego.heding", []), "ego.heding", "unknown key"),
    # Keys that would break the one-problem-a-line report are shown quoted and escaped.
    "key with a newline": (_set("ego.a\nb", []), 'ego."a\\nb"', "unknown key"),
    "empty key": (_set("ego.", []), 'ego.""', "unknown key"),
    "null at a valid step": (_set("agents[1].y[50]", None), "agents[1].y[50]", "missing value (null)"),
    "number at an invalid step": (_set("agents[1].y[5]", 1.0), "agents[1].y[5]", "must be null"),
    "validity interval past the end": (_set("agents[2].valid[0]", [0, 152]), "agents[2].valid[0]",
                                       "0 <= start < stop <= 151"),
    "unknown light letter": (_set("traffic_lights[0].status", "G" * 150 + "X"), "traffic_lights[0].status[150]",
                             "unknown status letter"),
    "light status of wrong length": (_set("traffic_lights[0].status", "GGG"), "traffic_lights[0].status",
                                     "has 3 steps, expected 151"),
    "non-positive box size": (_set("agents[0].length", 0), "agents[0].length", "must be positive"),
    "negative speed limit": (_set("map.lanes[0].speed_limit", -3.0), "map.lanes[0].speed_limit",
                             "must be positive"),
    "bad mission goal": (_set("mission_goal", [1.0, 2.0]), "mission_goal", "[x, y, heading]"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_each_class_of_bad_input_is_reported_at_its_json_path(tmp_path, case):
    mutate, json_path, message = BAD_INPUTS[case]
    doc = scenario_to_dict(intersection_scenario())
    mutate(doc)
    path = write_doc(tmp_path, doc)
    problems = validate_file(path)
    found = {p.json_path: p.message for p in problems}
    assert json_path in found, f"{case}: expected {json_path}, got {found}"
    assert message in found[json_path]
    assert [p.json_path for p in problems].count(json_path) == 1, "one mistake, one report"
    with pytest.raises(ScenarioFormatError) as info:
        load_scenario(path)
    assert f"{path}: {json_path}: " in str(info.value)
    assert isinstance(info.value, DualadError)


def test_the_good_document_itself_has_no_problems(tmp_path):
    """The baseline every bad-input case edits is valid, so each case tests exactly one mutation."""
    assert validate_file(write_doc(tmp_path, scenario_to_dict(intersection_scenario()))) == []


def test_a_document_that_is_not_an_object_is_rejected(tmp_path):
    assert problems_at(write_doc(tmp_path, [1, 2, 3])) == {"$": "the document must be a JSON object, got an array"}


def test_all_problems_are_reported_not_just_the_first(tmp_path):
    doc = scenario_to_dict(intersection_scenario())
    for case in ("NaN", "unknown kind", "duplicate lane id", "route roadblock not in map", "repeated timestamp"):
        BAD_INPUTS[case][0](doc)
    found = problems_at(write_doc(tmp_path, doc))
    assert {"agents[3].x[12]", "agents[2].kind", "map.lanes[3].id", "route_roadblock_ids[1]",
            "timestamps[10]"} <= set(found)


def test_many_bad_values_in_one_array_are_listed_a_few_then_counted(tmp_path):
    doc = scenario_to_dict(intersection_scenario())
    doc["ego"]["y"] = [float("nan")] * 151
    problems = validate_file(write_doc(tmp_path, doc))
    listed = [p for p in problems if p.json_path.startswith("ego.y[")]
    assert [p.json_path for p in listed] == [f"ego.y[{i}]" for i in range(LIMITS.per_array)]
    summary = [p for p in problems if p.json_path == "ego.y"]
    assert len(summary) == 1 and f"{151 - LIMITS.per_array} more" in summary[0].message


def test_the_error_message_lists_at_most_fifty_problems_and_counts_the_rest(tmp_path):
    doc = scenario_to_dict(intersection_scenario())
    for lane in doc["map"]["lanes"]:
        lane["successors"] = [f"ghost{i}" for i in range(20)]  # 100 dangling references
    path = write_doc(tmp_path, doc)
    with pytest.raises(ScenarioFormatError) as info:
        load_scenario(path)
    assert len(info.value.problems) == 100
    message = str(info.value)
    assert message.count("is not in the map") == LIMITS.message == 50
    assert "... and 50 more problems" in message


def test_invalid_json_reports_line_and_column(tmp_path):
    path = tmp_path / "s.json"
    path.write_text('{\n "format_version": 1,\n "id": "a"\n "scenario_type": "x"\n}\n')
    [problem] = validate_file(path)
    assert problem.json_path == "$"
    assert "invalid JSON at line 4, column 2" in problem.message


@pytest.mark.parametrize("suffix", [".json", ".json.gz"])
def test_a_truncated_file_is_reported_as_truncated(tmp_path, suffix):
    good = save_scenario(intersection_scenario(), tmp_path / f"good{suffix}").read_bytes()
    for cut in (len(good) // 3, len(good) // 2, len(good) - 30):
        path = tmp_path / f"cut{suffix}"
        path.write_bytes(good[:cut])
        [problem] = validate_file(path)
        assert problem.json_path == "$" and "truncated" in problem.message, (cut, problem)


@pytest.mark.parametrize("text", ['{"format_version": 1, "id": nul', '{"format_version": 1, "x": [1.5, -',
                                  '{"format_version": 1, "x": [1.5e', '{"format_version": 1, "id": "abc'])
def test_a_file_cut_inside_its_last_token_is_reported_as_truncated(tmp_path, text):
    path = tmp_path / "cut.json"
    path.write_text(text)
    [problem] = validate_file(path)
    assert "truncated" in problem.message, problem


def test_a_corrupt_gzip_file_is_a_problem_not_a_crash(tmp_path):
    path = tmp_path / "s.json.gz"
    path.write_bytes(b"\x1f\x8b\x08\x00" + b"\x00" * 6 + b"not deflate data at all")
    [problem] = validate_file(path)
    assert problem.json_path == "$" and problem.message.startswith("cannot read file")


def test_an_empty_file_and_a_missing_file_are_problems_not_crashes(tmp_path):
    empty = tmp_path / "empty.json"
    empty.write_text("")
    assert problems_at(empty) == {"$": "file is empty"}
    missing = tmp_path / "missing.json"
    assert validate_file(missing) == [Problem(str(missing), "$", "file not found")]
    with pytest.raises(DualadError, match="missing.json: \\$: file not found"):
        load_scenario(missing)


def test_scenario_from_dict_names_the_place_of_the_problem():
    doc = scenario_to_dict(straight_road_scenario(num_steps=5))
    doc["ego"]["y"][2] = None
    with pytest.raises(ScenarioFormatError, match=r"<dict>: ego\.y\[2\]: must be a number, got null"):
        scenario_from_dict(doc)


def test_problem_prints_as_file_path_message():
    assert str(Problem("a.json", "agents[3].x[12]", "not a finite number")) == \
        "a.json: agents[3].x[12]: not a finite number"


# ------------------------------------------------------------------------------- file discovery
def test_iter_scenario_files_expands_directories_in_sorted_order(tmp_path):
    s = straight_road_scenario(num_steps=3)
    for name in ("b.json", "a.json.gz", "c.json"):
        save_scenario(s, tmp_path / "d" / name)
    (tmp_path / "d" / "notes.txt").write_text("not a scenario")
    (tmp_path / "d" / "sub").mkdir()
    single = save_scenario(s, tmp_path / "z.json")
    files = iter_scenario_files([single, tmp_path / "d", single])
    assert [f.name for f in files] == ["z.json", "a.json.gz", "b.json", "c.json"]


def test_iter_scenario_files_rejects_a_missing_path(tmp_path):
    with pytest.raises(DualadError, match="nowhere: no such file or directory"):
        iter_scenario_files([tmp_path / "nowhere"])


def test_a_key_repeated_in_one_object_is_reported_not_silently_overwritten(tmp_path):
    text = json.dumps(scenario_to_dict(intersection_scenario()))
    text = text.replace('"scenario_type":', '"id": "again", "scenario_type":', 1)
    text = text.replace('"kind": "vehicle"', '"kind": "vehicle", "kind": "bicycle"', 1)
    path = tmp_path / "dup.json"
    path.write_text(text)
    found = problems_at(path)
    assert found["id"] == found["agents[0].kind"] == "key appears more than once in this object"


def test_the_example_in_the_format_docs_loads_and_is_in_the_canonical_layout(tmp_path):
    docs = Path(__file__).parents[2] / "docs" / "scenario-format.md"
    text = docs.read_text()
    example = text.split("```json\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "example.json"
    path.write_text(example)
    scenario = load_scenario(path)
    assert scenario.agents.valid[:, 1].tolist() == [False, True, True]
    assert save_scenario(scenario, tmp_path / "again.json").read_text() == example


#: (schema location, JSON path of that object in the intersection scene's document)
SCHEMA_OBJECTS = [
    (("properties",), ""),
    (("properties", "source"), "source"),
    (("properties", "ego"), "ego"),
    (("properties", "ego", "properties", "params"), "ego.params"),
    (("properties", "agents", "items"), "agents[0]"),
    (("properties", "map"), "map"),
    (("properties", "map", "properties", "lanes", "items"), "map.lanes[1]"),
    (("properties", "map", "properties", "stop_lines", "items"), "map.stop_lines[0]"),
    (("properties", "traffic_lights", "items"), "traffic_lights[0]"),
    (("properties", "future"), "future"),
    (("properties", "future", "properties", "ego"), "future.ego"),
    (("properties", "future", "properties", "agents", "items"), "future.agents[0]"),
]


def _scene_with_future():
    """The intersection scene cut at step 120, the rest kept as its logged future (format v2)."""
    from dualad_cli.scenario.future import split_future

    return split_future(intersection_scenario(), 120, None)


def _schema_node(schema: dict, where: tuple[str, ...]) -> dict:
    node = schema
    for key in where:
        node = node[key]
    return node if "properties" in node else {"properties": node, "required": schema["required"]}


def _doc_node(doc: dict, json_path: str) -> dict:
    node = doc
    for part in filter(None, json_path.replace("[", ".").replace("]", "").split(".")):
        node = node[int(part)] if part.isdigit() else node[part]
    return node


@pytest.mark.parametrize("where,json_path", SCHEMA_OBJECTS)
def test_the_loader_and_the_schema_agree_on_which_keys_are_required(where, json_path):
    schema = json.loads(SCHEMA.read_text())
    node = _schema_node(schema, where)
    required = set(node.get("required", ()))
    for key in node["properties"]:
        doc = scenario_to_dict(_scene_with_future())
        del _doc_node(doc, json_path)[key]
        full = f"{json_path}.{key}" if json_path else key
        try:
            scenario_from_dict(doc)
            problems = {}
        except ScenarioFormatError as exc:
            problems = {p.json_path: p.message for p in exc.problems}
        if key in required:
            assert problems.get(full) == "missing required key", (full, problems)
        else:
            assert full not in problems, (full, problems)
