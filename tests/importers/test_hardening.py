"""Hostile importer inputs: names that climb out of --out, bombs, wrong types, untrusted XML,
and nuPlan tokens through ScenarioNet."""

from __future__ import annotations

import copy
import io
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.errors import DualadError
from dualad_cli.scenario.importers import scenarionet
from dualad_cli.scenario.importers.batch import import_source
from dualad_cli.scenario.io import load_scenario
from tests.importers.conftest import require

runner = CliRunner()
NUSCENES = "sd_nuscenes_v1.0-mini_scene-0061.pkl"
NGSIM = "USA_US101-3_3_T-1.xml"


@pytest.fixture(scope="module")
def scene() -> dict:
    raw = (require("nuscenes_scenarionet") / NUSCENES).read_bytes()
    return scenarionet.SafeUnpickler(io.BytesIO(raw)).load()


def _nuplan_layout(data: dict, token: str) -> dict:
    """A scenario in the layout of ScenarioNet's nuPlan converter (``convert_one_scenario``):
    ``id`` and ``metadata.scenario_token`` / ``scenario_id`` are the nuPlan token, the dataset
    is ``nuplan``, the ego track is ``ego``, ``ts`` steps 0.1 s."""
    d = copy.deepcopy(data)
    sdc = d["metadata"]["sdc_id"]
    d["tracks"]["ego"] = d["tracks"].pop(sdc)
    T = len(d["tracks"]["ego"]["state"]["position"])
    d["id"] = token
    d["version"] = "nuplanv1.1"
    d["metadata"] = {"dataset": "nuplan", "map": "us-nv-las-vegas-strip", "map_version":
                     "nuplan-maps-v1.0", "log_name": "2021.07.16.20.45.29_veh-35_01095_01486",
                     "scenario_token": token, "scenario_id": token,
                     "scenario_type": "starting_left_turn", "sample_rate": 0.1, "sdc_id": "ego",
                     "ts": np.arange(T) * 0.1, "coordinate": "right-handed"}
    return d


# ------------------------------------------------------------------- security: file names
def test_an_id_that_climbs_out_of_out_is_written_inside_it_with_the_id_kept(scene, tmp_path):
    data = dict(scene, id="x/../../../../elsewhere/NAME")
    src = tmp_path / "in" / "a.pkl"
    src.parent.mkdir()
    src.write_bytes(pickle.dumps(data))
    out = tmp_path / "deep" / "out"
    report = import_source("scenarionet", src, out)
    assert report.ok
    [done] = report.done
    assert done.output.parent == out and ".." not in done.output.name
    assert not list(tmp_path.rglob("NAME.json")) and not (tmp_path / "elsewhere").exists()
    assert load_scenario(done.output).id == "nuscenes-x/../../../../elsewhere/NAME"


def test_a_commonroad_benchmark_id_with_dot_dot_stays_inside_out(tmp_path):
    text = (require("commonroad_ngsim") / NGSIM).read_text()
    text = re.sub(r'benchmarkID="[^"]*"', 'benchmarkID="../../../evil"', text, count=1)
    src = tmp_path / "a.xml"
    src.write_text(text)
    res = runner.invoke(app, ["import", "commonroad", str(src), "--out", str(tmp_path / "o" / "p")])
    assert res.exit_code == 0, res.output
    assert [p.parent for p in tmp_path.rglob("*.json")] == [tmp_path / "o" / "p"]


# ------------------------------------------------------------------- untrusted XML
def test_xml_entity_expansion_and_external_entities_are_refused(tmp_path):
    ents = "".join(f'<!ENTITY e{i} "{("&e%d;" % (i - 1)) * 10 if i else "lol"}">'
                   for i in range(9))
    bomb = tmp_path / "bomb.xml"
    bomb.write_text(f'<!DOCTYPE r [{ents}]><commonRoad timeStepSize="0.1">&e8;</commonRoad>')
    ext = tmp_path / "ext.xml"
    ext.write_text('<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
                   '<commonRoad timeStepSize="0.1">&x;</commonRoad>')
    for f in (bomb, ext):
        res = runner.invoke(app, ["import", "commonroad", str(f), "--out", str(tmp_path / "o")])
        assert res.exit_code == 1 and f"{f}: refused XML construct" in res.output
        assert "root:" not in res.output


@pytest.mark.parametrize("old, new, match", [
    (r"<x>[^<]*</x>", "<x>abc</x>", "is not a number"),
    (r"<x>[^<]*</x>", "<x>nan</x>", "not a finite number"),
    (r'timeStepSize="[^"]*"', 'timeStepSize="fast"', "timeStepSize: 'fast' is not a number"),
])
def test_commonroad_numbers_that_are_text_or_nan_name_the_file(tmp_path, old, new, match):
    text = re.sub(old, new, (require("commonroad_ngsim") / NGSIM).read_text(), count=1)
    f = tmp_path / "a.xml"
    f.write_text(text)
    report = import_source("commonroad", f, tmp_path / "o")
    [(path, msg)] = report.failed
    assert msg.startswith(str(f)) and re.search(match, msg) and "\n" not in msg


# ------------------------------------------------------------------- pickles
def _import_pickle(tmp_path: Path, blob: bytes):
    f = tmp_path / "a.pkl"
    f.write_bytes(blob)
    return f, import_source("scenarionet", f, tmp_path / "o")


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.__setitem__("map_features", list(d["map_features"].values())), "map_features: must be"),
    (lambda d: d.__setitem__("metadata", "nuscenes"), "metadata: must be a mapping"),
    (lambda d: d.__setitem__("tracks", 5), "tracks: must be"),
    (lambda d: d["tracks"][d["metadata"]["sdc_id"]]["state"]["position"].__setitem__(
        slice(None), np.nan), "position: must be"),
])
def test_wrong_types_in_a_scenarionet_pickle_are_one_line_naming_the_file(scene, tmp_path, mutate, match):
    d = copy.deepcopy(scene)
    mutate(d)
    f, report = _import_pickle(tmp_path, pickle.dumps(d))
    [(_, msg)] = report.failed
    assert msg.startswith(f"{f}: ") and re.search(match, msg) and "\n" not in msg


def test_a_memo_bomb_of_shared_nested_lists_is_refused_quickly(scene, tmp_path):
    inner: list = [0.0, 0.0]
    for _ in range(24):  # 2^25 floats for anything that walks it, in a few hundred bytes
        inner = [inner, inner]
    blob = pickle.dumps(dict(scene, extra=inner))
    f, report = _import_pickle(tmp_path, blob)
    [(_, msg)] = report.failed
    assert "holds more than" in msg and msg.startswith(str(f))
    deeper = inner
    for _ in range(20):
        deeper = [deeper, deeper]
    f, report = _import_pickle(tmp_path, pickle.dumps(dict(scene, extra=deeper)))
    assert "nested deeper than" in report.failed[0][1]


class _BigBytes:
    def __reduce__(self):
        return (bytearray, (10**11,))  # 100 GB asked for in a few bytes


def test_huge_allocations_asked_for_while_unpickling_are_refused(tmp_path):
    f, report = _import_pickle(tmp_path, pickle.dumps({"tracks": {}, "map_features": {},
                                                       "x": _BigBytes()}))
    [(_, msg)] = report.failed
    assert "refused" in msg and msg.startswith(str(f))


def test_a_numpy_array_of_absurd_shape_is_refused_while_unpickling(tmp_path):
    class Huge:
        def __reduce__(self):
            from numpy._core.multiarray import _reconstruct  # noqa: PLC0415
            return (_reconstruct, (np.ndarray, (10**6, 10**6), b"b"))
    try:
        blob = pickle.dumps({"tracks": {}, "map_features": {}, "x": Huge()})
    except (ImportError, AttributeError):
        pytest.skip("numpy without numpy._core")
    with pytest.raises(DualadError, match="refused"):
        scenarionet.safe_load(_import_pickle(tmp_path, blob)[0])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_pickles_give_one_line_naming_the_file_or_import(scene, tmp_path_factory, data):
    """Replace one value somewhere in a real scenario by a random one: the importer either
    converts it or fails with one line naming the file, never a traceback."""
    d = copy.deepcopy(scene)
    node = d
    path = []
    for _ in range(data.draw(st.integers(1, 4))):
        if not isinstance(node, dict) or not node:
            break
        key = data.draw(st.sampled_from(sorted(node, key=str)))
        path.append(key)
        parent, node = node, node[key]
    if not path:
        return
    parent[path[-1]] = data.draw(st.none() | st.integers() | st.floats() | st.text(max_size=4)
                                 | st.lists(st.integers(), max_size=3)
                                 | st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))
    tmp = tmp_path_factory.mktemp("fuzz")
    f, report = _import_pickle(tmp, pickle.dumps(d))
    for _, msg in report.failed:
        assert msg.startswith(f"{f}: ") and "\n" not in msg


# ------------------------------------------------------------------- nuPlan tokens
def test_a_nuplan_scenario_keeps_its_token_as_the_id_and_matches_a_token_list(scene, tmp_path):
    token = "9e30155b8bb55fd9"  # the first of the paper's Hard-55
    src = tmp_path / "in" / f"sd_nuplan_v1.1_{token}.pkl"
    src.parent.mkdir()
    src.write_bytes(pickle.dumps(_nuplan_layout(scene, token)))
    out = tmp_path / "out"
    res = runner.invoke(app, ["import", "scenarionet", str(src.parent), "--out", str(out)])
    assert res.exit_code == 0, res.output
    sc = load_scenario(out / f"{token}.json")
    assert sc.id == token and sc.source.original_id == token
    assert sc.scenario_type == "nuplan_log" and "nuPlan" in sc.source.license
    ids = tmp_path / "hard.txt"
    ids.write_text(f"# Hard-55\n{token}\nffffffffffffffff\n")
    res = runner.invoke(app, ["select-hard", "--from-ids", str(ids), "-s", str(out),
                              "--out", str(tmp_path / "hard.yaml")])
    assert res.exit_code == 0, res.output
    from dualad_cli.experiment.scenario_sets import load_set_file

    s = load_set_file(tmp_path / "hard.yaml")
    assert [e.id for e in s.entries] == [token] and list(s.missing) == ["ffffffffffffffff"]


# ------------------------------------------------------------------- AV2
def _av2_copy(tmp_path: Path) -> Path:
    import shutil

    src = [p for p in sorted((require("av2") / "motion_forecasting").iterdir()) if p.is_dir()][0]
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize("column, value", [("position_x", np.nan), ("timestep", "t"),
                                           ("heading", "north")])
def test_av2_wrong_column_types_and_nan_positions_are_one_line(tmp_path, column, value):
    import pyarrow as pa
    import pyarrow.parquet as pq

    dst = _av2_copy(tmp_path)
    f = next(dst.glob("scenario_*.parquet"))
    df = pq.read_table(f).to_pandas()
    df[column] = value
    pq.write_table(pa.Table.from_pandas(df), f)
    report = import_source("av2", dst, tmp_path / "o")
    [(_, msg)] = report.failed
    assert str(dst.name) in msg and "\n" not in msg


def test_an_av2_map_nested_too_deeply_is_one_line(tmp_path):
    dst = _av2_copy(tmp_path)
    m = next(dst.glob("log_map_archive_*.json"))
    m.write_text('{"lane_segments": ' + "[" * 100_000 + "]" * 100_000 + "}")
    report = import_source("av2", dst, tmp_path / "o")
    [(_, msg)] = report.failed
    assert str(dst.name) in msg and "\n" not in msg
