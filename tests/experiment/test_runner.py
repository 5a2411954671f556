"""The job runner: rows as jobs finish, failures recorded, invalid files skipped, resume."""

from __future__ import annotations

import csv
import math

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.runner import RESULTS_FILE, load_results, run_experiment
from dualad_cli.metrics.score import METRIC_NAMES

VOLATILE = ("runtime_s",)


def stable(rows):
    """Rows without wall-clock columns, sorted by job key, for comparing two runs."""
    keep = [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]
    return sorted(keep, key=lambda r: (r["scenario_id"], r["planner"], r["llm"], r["mode"]))


class Exploding:
    name = "test-exploding"

    def plan(self, obs, speed_cap=math.inf):
        raise RuntimeError("planner exploded")

    def reference_path(self):
        return None


def cfg(scenes, out, **kw):
    return RunConfig(scenarios=(str(scenes),), out=str(out), workers=1, **kw)


@pytest.fixture(scope="module")
def full_run(two_scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    return run_experiment(cfg(two_scenes, out, planners=("idm", "log-replay")))


def test_end_to_end_two_scenes_two_planners_both_modes(full_run):
    rows = load_results(full_run.out_dir)
    assert len(rows) == 2 * 2 * 2
    assert {(r["scenario_id"], r["planner"], r["mode"]) for r in rows} == {
        (s, p, m) for s in ("lead", "empty") for p in ("idm", "log-replay") for m in ("nr", "r")}
    assert all(r["status"] == "ok" for r in rows), [r["failure_reason"] for r in rows]
    for r in rows:
        assert 0.0 <= float(r["score"]) <= 1.0
        assert float(r["runtime_s"]) > 0
        assert set(METRIC_NAMES) <= set(r)
        assert r["llm"] == "none" and r["llm_calls"] == ""
    for name in ("summary.csv", "summary.md", "run.yaml"):
        assert (full_run.out_dir / name).is_file()


def test_summary_is_the_mean_of_the_rows_times_100(full_run):
    rows = load_results(full_run.out_dir)
    wide = full_run.summary.wide.set_index("planner")
    for planner in ("idm", "log-replay"):
        for mode, col in (("nr", "NR-CLS"), ("r", "R-CLS")):
            scores = [float(r["score"]) for r in rows if r["planner"] == planner and r["mode"] == mode]
            assert wide.loc[planner, col] == pytest.approx(100 * sum(scores) / len(scores))


def test_a_planner_that_raises_is_a_failed_row_and_the_run_goes_on(two_scenes, tmp_path, register_planner):
    register_planner("test-exploding", lambda ctx: Exploding())
    res = run_experiment(cfg(two_scenes, tmp_path, planners=("test-exploding", "log-replay"), modes=("nr",)))
    rows = {(r["scenario_id"], r["planner"]): r for r in res.rows}
    bad = rows[("lead", "test-exploding")]
    assert bad["status"] == "failed" and bad["score"] == ""
    assert bad["failure_reason"] == "RuntimeError: planner exploded"
    assert rows[("lead", "log-replay")]["status"] == "ok"
    assert res.summary.wide.set_index("planner").loc["test-exploding", "NR-CLS failed"] == 2


def test_an_invalid_file_is_skipped_with_the_validate_message(two_scenes, tmp_path):
    bad = tmp_path / "broken.json"
    bad.write_text('{"format_version": 1, "id": "x"')
    from dualad_cli.scenario.io import validate_file

    expected = [str(p) for p in validate_file(bad)]
    res = run_experiment(RunConfig(scenarios=(str(bad), str(two_scenes / "empty.json")),
                                   planners=("log-replay",), modes=("nr",), workers=1,
                                   out=str(tmp_path / "out")))
    assert res.invalid == expected and expected
    assert [r["scenario_id"] for r in res.rows] == ["empty"]


def test_interrupt_then_resume_gives_the_same_rows_without_duplicates(two_scenes, tmp_path, full_run,
                                                                      register_planner):
    def interrupting(ctx):
        raise KeyboardInterrupt  # what Ctrl-C does in the middle of a job

    register_planner("test-ctrl-c", interrupting)
    out = tmp_path / "run"
    first = run_experiment(cfg(two_scenes, out, planners=("idm", "test-ctrl-c")))
    assert first.interrupted
    assert [(r["scenario_id"], r["planner"], r["mode"]) for r in load_results(out)] == [
        ("empty", "idm", "nr"), ("empty", "idm", "r")]
    again = run_experiment(cfg(two_scenes, out, planners=("idm", "log-replay")))
    assert (again.jobs_skipped, again.jobs_run) == (2, 6)
    assert stable(load_results(out)) == stable(load_results(full_run.out_dir))


def test_deleted_rows_are_rerun_and_nothing_else(two_scenes, tmp_path, full_run):
    out = tmp_path / "run"
    out.mkdir()
    src = (full_run.out_dir / RESULTS_FILE).read_text().splitlines(keepends=True)
    (out / RESULTS_FILE).write_text("".join(src[:4]))  # header + 3 rows survive
    (out / "run.yaml").write_text((full_run.out_dir / "run.yaml").read_text())
    res = run_experiment(cfg(two_scenes, out, planners=("idm", "log-replay")))
    assert (res.jobs_skipped, res.jobs_run) == (3, 5)
    with open(out / RESULTS_FILE, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8
    assert stable(rows) == stable(load_results(full_run.out_dir))


def test_resuming_with_another_controller_is_refused(two_scenes, full_run):
    with pytest.raises(DualadError, match="controller: stored 'lqr', now 'perfect'"):
        run_experiment(cfg(two_scenes, full_run.out_dir, planners=("idm",), controller="perfect"))


def test_unknown_planner_is_an_error_before_anything_runs(two_scenes, tmp_path):
    with pytest.raises(DualadError, match="unknown planner\\(s\\) nope"):
        run_experiment(cfg(two_scenes, tmp_path / "out", planners=("nope",)))
    assert not (tmp_path / "out").exists()


def test_two_workers_give_the_same_rows_as_one(two_scenes, tmp_path, full_run):
    res = run_experiment(RunConfig(scenarios=(str(two_scenes),), planners=("idm", "log-replay"),
                                   workers=2, out=str(tmp_path / "pool")))
    assert res.jobs_run == 8
    assert stable(res.rows) == stable(load_results(full_run.out_dir))


def test_no_scenarios_means_the_built_in_suite(two_scenes, tmp_path, monkeypatch):
    from dualad_cli.experiment import scenario_sets

    monkeypatch.setattr(scenario_sets, "default_suite_dir", lambda: two_scenes)
    res = run_experiment(RunConfig(planners=("log-replay",), modes=("nr",), workers=1,
                                   out=str(tmp_path / "o")))
    assert sorted(r["scenario_id"] for r in res.rows) == ["empty", "lead"]
    import yaml

    record = yaml.safe_load((tmp_path / "o" / "run.yaml").read_text())
    assert record["scenarios"][0].startswith("<default suite")
    assert record["default_suite"] is True  # recorded, not read back from the label
    assert record["package_version"] and record["fingerprint"]["controller"] == "lqr"
    given = run_experiment(RunConfig(scenarios=(str(two_scenes),), planners=("log-replay",),
                                     modes=("nr",), workers=1, out=str(tmp_path / "g")))
    assert yaml.safe_load((given.out_dir / "run.yaml").read_text())["default_suite"] is False


def test_a_file_bad_deep_inside_fails_its_jobs_with_the_file_and_place(two_scenes, tmp_path):
    """The scan reads headers only (experiment.scan), so a file whose header is fine but whose
    data are not fails each of its jobs, named; the other scenarios run; a rerun after the fix
    with --retry-failed runs it."""
    import json
    import shutil

    scenes = tmp_path / "scenes"
    scenes.mkdir()
    shutil.copyfile(two_scenes / "empty.json", scenes / "empty.json")
    bad = scenes / "lead.json"
    doc = json.loads((two_scenes / "lead.json").read_text())
    doc["agents"][0]["x"][3] = "oops"
    bad.write_text(json.dumps(doc))
    run = cfg(scenes, tmp_path / "out", planners=("idm", "log-replay"))
    res = run_experiment(run)
    failed = [r for r in res.rows if r["status"] != "ok"]
    assert {r["scenario_id"] for r in failed} == {"lead"} and len(failed) == 4 == len(res.failed_rows)
    assert all(r["failure_reason"] == f"ScenarioFormatError: {bad}: invalid scenario (1 problem): "
               f"{bad}: agents[0].x[3]: must be a number" for r in failed)
    assert all(r["status"] == "ok" for r in res.rows if r["scenario_id"] == "empty")
    assert res.invalid == []

    shutil.copyfile(two_scenes / "lead.json", bad)  # fixed
    again = run_experiment(run, retry_failed=True)
    assert again.jobs_run == 4 and all(r["status"] == "ok" for r in again.rows)
