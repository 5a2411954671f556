"""Hard-set selection: exactly the N worst, ties by id, failures count as 0; id lists."""

from __future__ import annotations

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.experiment.scenario_sets import (load_set_file, read_id_list, resolve_scenarios,
                                                 write_set_file)
from dualad_cli.experiment.select import hard_set, select_worst, planner_scores, set_from_ids
from dualad_cli.sim.state import Mode
from tests.experiment.rows import row


def scored(rows, planner="idm", mode=Mode.REACTIVE):
    return planner_scores(rows, planner, mode)


def test_keeps_exactly_the_n_worst_and_breaks_ties_by_id():
    rows = [row("e", 0.5), row("d", 0.2), row("c", 0.2), row("b", 0.9), row("a", 0.2)]
    assert [s.id for s in select_worst(scored(rows), 2)] == ["a", "c"]
    assert [s.id for s in select_worst(scored(rows), 4)] == ["a", "c", "d", "e"]


def test_a_failed_job_counts_as_zero():
    rows = [row("a", 0.1), row("b", None, status="failed"), row("c", 0.05)]
    worst = select_worst(scored(rows), 2)
    assert [(s.id, s.score) for s in worst] == [("b", 0.0), ("c", 0.05)]


def test_only_the_bare_planner_in_the_chosen_mode_is_ranked():
    rows = [row("a", 0.9), row("b", 0.8),
            row("a", 0.0, mode="nr"), row("b", 0.0, llm="rules", encoder="paper"),
            row("a", 0.0, planner="log-replay")]
    assert [(s.id, s.score) for s in select_worst(scored(rows), 5)] == [("b", 0.8), ("a", 0.9)]


def test_count_larger_than_the_candidates_keeps_them_all():
    assert len(select_worst(scored([row("a", 0.3)]), 55)) == 1


def test_hard_set_records_rule_scores_and_relative_paths_and_round_trips(tmp_path):
    data = tmp_path / "suite"
    data.mkdir()
    for sid in "abc":
        (data / f"{sid}.json").write_text("{}")
    rows = [row(s, v, scenario_file=str(data / f"{s}.json")) for s, v in (("a", .7), ("b", .1), ("c", .4))]
    out = tmp_path / "sets" / "hard2.yaml"
    sset = hard_set(rows, planner="idm", score="r-cls", count=2, set_path=out, suite_version="1", seed=7)
    write_set_file(sset, out)
    back = load_set_file(out)
    assert [(e.id, e.path, e.score) for e in back.entries] == [("b", "../suite/b.json", 0.1),
                                                               ("c", "../suite/c.json", 0.4)]
    assert back.selection["planner"] == "idm" and back.selection["score"] == "r-cls"
    assert (back.suite_version, back.seed) == ("1", 7)
    with pytest.raises(DualadError, match="outside the set file's folder"):
        resolve_scenarios([out])  # ../suite climbs out of the set's folder: only with the flag
    resolved = resolve_scenarios([out], allow_outside=True)
    assert resolved.files == ((data / "b.json").resolve(), (data / "c.json").resolve())
    assert resolved.expected_ids == {(data / "b.json").resolve(): "b", (data / "c.json").resolve(): "c"}


def test_no_rows_of_the_planner_is_an_error(tmp_path):
    with pytest.raises(DualadError, match="no results of planner 'pdm-closed'"):
        hard_set([row("a", 0.5)], planner="pdm-closed", score="r-cls", count=1,
                 set_path=tmp_path / "s.yaml")


def test_bad_score_name_is_an_error(tmp_path):
    with pytest.raises(DualadError, match="--score: 'cls'"):
        hard_set([row("a", 0.5)], planner="idm", score="cls", count=1, set_path=tmp_path / "s.yaml")


def test_id_list_reads_tokens_and_skips_comments(tmp_path):
    p = tmp_path / "ids.txt"
    p.write_text("# header\n9e30155b8bb55fd9\n\n a59a8c3490f154e2  # note\n9e30155b8bb55fd9\n")
    assert read_id_list(p) == ["9e30155b8bb55fd9", "a59a8c3490f154e2"]


def test_set_from_ids_lists_unknown_ids_as_missing(tmp_path):
    (tmp_path / "x.json").write_text("{}")
    sset = set_from_ids(["x", "nuplan-token"], {"x": tmp_path / "x.json"}, set_path=tmp_path / "s.yaml")
    assert [e.id for e in sset.entries] == ["x"]
    assert sset.missing == ("nuplan-token",)
    write_set_file(sset, tmp_path / "s.yaml")
    resolved = resolve_scenarios([tmp_path / "s.yaml"])
    assert resolved.missing == ("nuplan-token",)
    assert resolved.files == ((tmp_path / "x.json").resolve(),)


def test_set_file_errors_name_the_file_and_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("dualad_scenario_set: 1\nscenarios:\n  - {id: a, scroe: 1}\n")
    with pytest.raises(DualadError, match=r"bad\.yaml: scenarios\[0\]: unknown key\(s\) scroe"):
        load_set_file(p)
    p.write_text("planners: [idm]\n")
    with pytest.raises(DualadError, match="not a scenario set file"):
        load_set_file(p)


def test_a_path_that_does_not_exist_is_an_error(tmp_path):
    with pytest.raises(DualadError, match="no such scenario file"):
        resolve_scenarios([tmp_path / "nope.json"])


def test_suite_scenarios_are_named_relative_to_the_suite_and_found_there(tmp_path, monkeypatch):
    from dualad_cli.experiment import scenario_sets

    suite = tmp_path / "cache" / "suite" / "1.0.0-0-2"
    suite.mkdir(parents=True)
    (suite / "a.json").write_text("{}")
    monkeypatch.setattr(scenario_sets, "_suite_root", lambda: tmp_path / "cache" / "suite")
    monkeypatch.setattr(scenario_sets, "default_suite_dir", lambda: suite)
    set_file = tmp_path / "elsewhere" / "s.yaml"
    sset = set_from_ids(["a"], {"a": suite / "a.json"}, set_path=set_file)
    assert sset.entries[0].path == "a.json"
    write_set_file(sset, set_file)
    assert resolve_scenarios([set_file]).files == ((suite / "a.json").resolve(),)
