"""Scenario sets: every job knows its sets; a scenario in two sets runs once, counts in both."""

from __future__ import annotations

import shutil

import pandas as pd
import pytest
import yaml

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import RunConfig, load_experiment
from dualad_cli.experiment.runner import load_results, run_experiment
from dualad_cli.experiment.scenario_sets import resolve_scenarios
from dualad_cli.experiment.sets import expand_sets, relabel, split_sets
from dualad_cli.experiment.tables import summarize


def write_set(path, *entries):
    path.write_text(yaml.safe_dump({"dualad_scenario_set": 1, "name": path.stem,
                                    "scenarios": [{"id": i, "path": p} for i, p in entries]}))
    return path


@pytest.fixture
def two_sets(two_scenes, tmp_path):
    """hardA = {lead, empty}, hardB = {lead}: 'lead' is in both. The set files sit in the
    scenes' folder: set files name files below their own folder (docs/cli.md)."""
    a = write_set(two_scenes / "hardA.yaml", ("lead", "lead.json"), ("empty", "empty.json"))
    b = write_set(two_scenes / "hardB.yaml", ("lead", "lead.json"))
    yield a, b
    a.unlink()
    b.unlink()


def test_expand_sets_gives_one_row_per_set_and_old_files_one_unnamed_set():
    df = pd.DataFrame({"scenario_id": ["x", "y", "z"], "sets": ["a;b", "a", ""]})
    out = expand_sets(df)
    assert list(zip(out["scenario_id"], out["set"])) == [("x", "a"), ("x", "b"), ("y", "a"), ("z", "")]
    legacy = expand_sets(pd.DataFrame({"scenario_id": ["x"]}))
    assert list(legacy["set"]) == [""]
    assert split_sets(None) == [""] and split_sets("a;a;b") == ["a", "b"]


def test_set_names_come_from_the_set_file_and_the_folder(two_scenes, two_sets):
    a, b = two_sets
    res = resolve_scenarios([str(a), str(b), str(two_scenes)])
    lead = (two_scenes / "lead.json").resolve()
    empty = (two_scenes / "empty.json").resolve()
    assert res.files == (lead, empty)
    assert res.file_sets[lead] == ("hardA", "hardB", two_scenes.name)
    assert res.file_sets[empty] == ("hardA", two_scenes.name)
    assert set(res.set_members) == {"hardA", "hardB", two_scenes.name}


def test_two_folders_of_the_same_name_are_an_error(two_scenes, tmp_path):
    other = tmp_path / "x" / two_scenes.name
    other.mkdir(parents=True)
    shutil.copy(two_scenes / "empty.json", other / "e2.json")
    with pytest.raises(DualadError, match="gives a set of the same name"):
        resolve_scenarios([str(two_scenes), str(other)])


def test_a_scenario_in_two_sets_runs_once_and_counts_in_both(two_sets, tmp_path):
    a, b = two_sets
    res = run_experiment(RunConfig(scenarios=(str(a), str(b)), planners=("log-replay",),
                                   modes=("nr",), workers=1, out=str(tmp_path / "o")))
    rows = load_results(tmp_path / "o")
    assert res.jobs_run == 2 and len(rows) == 2
    assert {r["scenario_id"]: r["sets"] for r in rows} == {"lead": "hardA;hardB", "empty": "hardA"}
    wide = summarize(rows).wide.set_index("set")
    assert wide.loc["hardA", "NR-CLS n"] == 2 and wide.loc["hardB", "NR-CLS n"] == 1
    scores = {r["scenario_id"]: float(r["score"]) * 100 for r in rows}
    assert wide.loc["hardB", "NR-CLS"] == pytest.approx(scores["lead"])
    assert wide.loc["hardA", "NR-CLS"] == pytest.approx((scores["lead"] + scores["empty"]) / 2)
    record = yaml.safe_load((tmp_path / "o" / "run.yaml").read_text())
    assert record["sets"] == ["hardA", "hardB"]
    assert set(record["fingerprint"]["sets"]) == {"hardA", "hardB"}


def test_experiment_files_take_a_list_of_sets(two_sets, tmp_path):
    a, b = two_sets
    exp = tmp_path / "exp.yaml"
    exp.write_text(f"scenarios: [{a}, {b}]\nplanners: [log-replay]\nmodes: [nr]\n")
    cfg = load_experiment(exp)
    assert cfg.scenarios == (str(a.resolve()), str(b.resolve()))


def test_resume_with_a_second_set_relabels_earlier_rows_and_runs_nothing_twice(two_sets, tmp_path):
    a, b = two_sets
    out = tmp_path / "o"
    first = run_experiment(RunConfig(scenarios=(str(a),), planners=("log-replay",), modes=("nr",),
                                     workers=1, out=str(out)))
    assert {r["sets"] for r in first.rows} == {"hardA"}
    again = run_experiment(RunConfig(scenarios=(str(a), str(b)), planners=("log-replay",),
                                     modes=("nr",), workers=1, out=str(out)))
    assert (again.jobs_run, again.jobs_skipped) == (0, 2)
    assert {r["scenario_id"]: r["sets"] for r in load_results(out)} == {
        "lead": "hardA;hardB", "empty": "hardA"}
    # Resuming with only hardB keeps the hardA labels of earlier rows.
    run_experiment(RunConfig(scenarios=(str(b),), planners=("log-replay",), modes=("nr",),
                             workers=1, out=str(out)))
    assert {r["scenario_id"]: r["sets"] for r in load_results(out)} == {
        "lead": "hardA;hardB", "empty": "hardA"}


def test_resume_with_a_set_of_the_same_name_but_other_scenarios_is_refused(two_sets, two_scenes,
                                                                           tmp_path):
    a, _ = two_sets
    out = tmp_path / "o"
    run_experiment(RunConfig(scenarios=(str(a),), planners=("log-replay",), modes=("nr",),
                             workers=1, out=str(out)))
    write_set(a, ("lead", str(two_scenes / "lead.json")))  # hardA now holds one scenario
    with pytest.raises(DualadError, match="'hardA': stored 2:.*now 1:"):
        run_experiment(RunConfig(scenarios=(str(a),), planners=("log-replay",), modes=("nr",),
                                 workers=1, out=str(out)))


def test_a_results_file_without_the_sets_column_is_one_unnamed_set(tmp_path):
    from tests.experiment.rows import row

    wide = summarize([row("a", 0.5), row("b", 1.0)]).wide
    assert list(wide["set"]) == [""] and wide["R-CLS"].iloc[0] == pytest.approx(75.0)


def test_relabel_adds_the_new_sets_and_keeps_stored_ones():
    rows = {("x",): {"scenario_id": "x", "sets": "old"}, ("y",): {"scenario_id": "y", "sets": ""},
            ("z",): {"scenario_id": "z", "sets": "old"}}
    changed = relabel(rows, {"x": ("new",), "y": ("new",)}, ["old", "new"])
    assert changed == {("x",): "old;new", ("y",): "new"}
