"""`dualad run`, `dualad report` and `dualad select-hard` through Typer's CliRunner."""

from __future__ import annotations

import shutil

import pytest
import yaml
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.experiment.runner import load_results
from dualad_cli.experiment.scenario_sets import load_set_file

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def run_dir(two_scenes, tmp_path_factory):
    """One CLI run: idm and log-replay, non-reactive, on the two scenes."""
    out = tmp_path_factory.mktemp("cli") / "run"
    res = invoke("run", "-s", two_scenes, "--planners", "idm,log-replay", "--modes", "nr",
                 "--workers", 1, "--out", out, "--no-progress")
    assert res.exit_code == 0, res.output
    return out, res


def test_run_writes_results_and_prints_the_table(run_dir):
    out, res = run_dir
    rows = load_results(out)
    assert len(rows) == 4 and {r["mode"] for r in rows} == {"nr"}
    assert "NR-CLS" in res.stdout and "log-replay" in res.stdout
    assert "4 jobs run, 0 already done" in res.stderr
    for name in ("summary.csv", "summary.md", "run.yaml"):
        assert (out / name).is_file()


def test_rerun_into_the_same_folder_runs_nothing(run_dir, two_scenes):
    out, _ = run_dir
    res = invoke("run", "-s", two_scenes, "--planners", "idm,log-replay", "--modes", "nr",
                 "--workers", 1, "--out", out, "--no-progress")
    assert res.exit_code == 0, res.output
    assert "0 jobs run, 4 already done" in res.stderr
    assert len(load_results(out)) == 4


def test_another_controller_on_an_existing_run_is_a_clean_error(run_dir, two_scenes):
    out, _ = run_dir
    res = invoke("run", "-s", two_scenes, "--planners", "idm", "--controller", "perfect",
                 "--out", out, "--no-progress")
    assert res.exit_code == 1
    assert "error:" in res.stderr and "controller: stored 'lqr', now 'perfect'" in res.stderr
    assert "Traceback" not in res.output


def test_unknown_key_in_the_experiment_file_is_a_clean_error(tmp_path):
    cfg = tmp_path / "exp.yaml"
    cfg.write_text("planners: [idm]\nplaners: [idm]\n")
    res = invoke("run", "--config", cfg, "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 1
    assert "exp.yaml: unknown key(s) planers" in res.stderr
    assert "Traceback" not in res.output


def test_experiment_file_with_flag_override(tmp_path, two_scenes):
    cfg = tmp_path / "exp.yaml"
    cfg.write_text(f"scenarios: [{two_scenes / 'empty.json'}]\nplanners: [idm, log-replay]\nmodes: [nr, r]\n")
    res = invoke("run", "--config", cfg, "--planners", "log-replay", "--modes", "r",
                 "--workers", 1, "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 0, res.output
    assert [(r["planner"], r["mode"]) for r in load_results(tmp_path / "o")] == [("log-replay", "r")]


def test_invalid_files_are_skipped_with_the_validate_message(tmp_path, two_scenes):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    shutil.copy(two_scenes / "empty.json", tmp_path / "empty.json")
    res = invoke("run", "-s", tmp_path, "--planners", "log-replay", "--modes", "nr",
                 "--workers", 1, "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 0, res.output
    validate = invoke("validate", bad)
    problems = [l for l in validate.stdout.splitlines() if l.startswith(str(bad))]
    assert problems
    for line in problems:
        assert line in res.stderr
    assert [r["scenario_id"] for r in load_results(tmp_path / "o")] == ["empty"]


def test_a_file_bad_deep_inside_fails_its_jobs_and_the_run_says_where(tmp_path, two_scenes):
    import json

    bad = tmp_path / "bad.json"
    doc = json.loads((two_scenes / "lead.json").read_text())
    doc["agents"][0]["heading"][5] = None
    bad.write_text(json.dumps(doc))
    shutil.copy(two_scenes / "empty.json", tmp_path / "empty.json")
    res = invoke("run", "-s", tmp_path, "--planners", "log-replay", "--modes", "nr",
                 "--workers", 1, "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 3, res.output
    assert "1 of 2 jobs failed" in res.stderr
    assert f"{bad}: agents[0].heading[5]: missing value (null) at a valid step" in res.stderr
    assert {r["scenario_id"]: r["status"] for r in load_results(tmp_path / "o")} == \
        {"lead": "failed", "empty": "ok"}


def test_report_rebuilds_the_summary_from_results(run_dir):
    out, _ = run_dir
    md = (out / "summary.md").read_text()
    (out / "summary.md").unlink()
    res = invoke("report", out)
    assert res.exit_code == 0, res.output
    assert (out / "summary.md").read_text() == md
    assert "NR-CLS" in res.stdout


def test_report_on_a_folder_without_results_is_a_clean_error(tmp_path):
    res = invoke("report", tmp_path)
    assert res.exit_code == 1 and "no such results file" in res.stderr


def test_select_hard_from_results_then_run_exactly_that_set(run_dir, tmp_path):
    out, _ = run_dir
    set_file = tmp_path / "hard1.yaml"
    res = invoke("select-hard", "--planner", "log-replay", "--score", "nr-cls", "--count", 1,
                 "--results", out, "--out", set_file)
    assert res.exit_code == 0, res.output
    rows = {r["scenario_id"]: float(r["score"]) for r in load_results(out)
            if r["planner"] == "log-replay"}
    worst = min(rows, key=lambda k: (rows[k], k))
    sset = load_set_file(set_file)
    assert [(e.id, e.score) for e in sset.entries] == [(worst, rows[worst])]
    assert sset.selection["planner"] == "log-replay" and sset.selection["score"] == "nr-cls"
    # The set lies in another folder than the scenes: running it needs the explicit flag.
    res = invoke("run", "-s", set_file, "--planners", "idm", "--modes", "nr", "--workers", 1,
                 "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 1 and "--allow-outside-set-paths" in res.output
    res = invoke("run", "-s", set_file, "--planners", "idm", "--modes", "nr", "--workers", 1,
                 "--out", tmp_path / "o", "--no-progress", "--allow-outside-set-paths")
    assert res.exit_code == 0, res.output
    assert [r["scenario_id"] for r in load_results(tmp_path / "o")] == [worst]


def test_select_hard_runs_the_planner_when_there_are_no_results(two_scenes, tmp_path):
    set_file = tmp_path / "hard.yaml"
    res = invoke("select-hard", "--planner", "idm", "--score", "r-cls", "--count", 5,
                 "-s", two_scenes, "--results", tmp_path / "sel", "--out", set_file, "--workers", 1,
                 "--no-progress")
    assert res.exit_code == 0, res.output
    rows = load_results(tmp_path / "sel")
    assert {(r["planner"], r["llm"], r["mode"]) for r in rows} == {("idm", "none", "r")}
    sset = load_set_file(set_file)
    got = [(e.id, e.score) for e in sset.entries]
    assert got == sorted(((r["scenario_id"], float(r["score"])) for r in rows),
                         key=lambda t: (t[1], t[0]))
    assert "fewer than --count 5" in res.stderr


def test_from_ids_builds_a_set_and_lists_unknown_ids_as_missing(two_scenes, tmp_path):
    ids = tmp_path / "ids.txt"
    ids.write_text("# tokens\n9e30155b8bb55fd9\nlead\n")
    set_file = tmp_path / "listed.yaml"
    res = invoke("select-hard", "--from-ids", ids, "-s", two_scenes, "--out", set_file)
    assert res.exit_code == 0, res.output
    data = yaml.safe_load(set_file.read_text())
    assert [e["id"] for e in data["scenarios"]] == ["lead"]
    assert data["missing"] == ["9e30155b8bb55fd9"]
    assert "1 of 2 ids are not among the available scenarios" in res.stderr
