"""`dualad compare BASE NEW` through the CLI: each exit code, tolerances, sets, the formats."""

from __future__ import annotations

import csv
import json
import re

from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.experiment.tables import write_summaries
from tests.experiment.rows import row

runner = CliRunner()

BASE = [
    row("a", 0.90, mode="nr", scenario_type="follow"),
    row("b", 0.50, mode="nr", scenario_type="turn"),
    row("a", 0.80, mode="nr", llm="rules", encoder="paper", scenario_type="follow"),
    row("b", 0.60, mode="nr", llm="rules", encoder="paper", scenario_type="turn"),
    row("a", 1.00, planner="log-replay", mode="nr", scenario_type="follow"),
    row("b", 1.00, planner="log-replay", mode="nr", scenario_type="turn"),
]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def folder(path, rows):
    """A results folder as a run leaves it: results.csv, summary.csv, summary.md."""
    path.mkdir(parents=True)
    cols = list(dict.fromkeys(c for r in rows for c in r))
    with open(path / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, restval="")
        w.writeheader()
        w.writerows(rows)
    write_summaries(rows, path)
    return path


def changed(rows, scenario, planner="idm", llm="none", **fields):
    out = []
    for r in rows:
        r = dict(r)
        if (r["scenario_id"], r["planner"], r["llm"]) == (scenario, planner, llm):
            r.update(fields)
        out.append(r)
    return out


def test_identical_runs_exit_0(tmp_path):
    res = invoke("compare", folder(tmp_path / "a", BASE), folder(tmp_path / "b", BASE))
    assert res.exit_code == 0, res.output
    assert "verdict: ok (exit 0)" in res.stdout
    assert "9 cells, 6 jobs; 0 regressions, 0 new failures" in res.stdout


def test_a_lower_score_is_a_regression_and_exits_1(tmp_path):
    new = changed(BASE, "b", score="0.4")  # idm cell: 70 -> 65 points, its turn cell 50 -> 40
    res = invoke("compare", folder(tmp_path / "a", BASE), folder(tmp_path / "b", new))
    assert res.exit_code == 1, res.output
    assert "cell idm / none / none / nr / all: 70.00 -> 65.00 (-5)" in res.stdout
    assert "cell idm / none / none / nr / turn: 50.00 -> 40.00 (-10)" in res.stdout
    assert "verdict: regression (exit 1)" in res.stdout


def test_tolerances_per_cell_and_per_scenario(tmp_path):
    base, new = folder(tmp_path / "a", BASE), folder(tmp_path / "b", changed(BASE, "b", score="0.4"))
    assert invoke("compare", base, new, "--tol", 10).exit_code == 0
    res = invoke("compare", base, new, "--tol", 10, "--tol-scenario", 5)
    assert res.exit_code == 1
    assert "job b / idm / none / none / nr: 50.00 -> 40.00 (-10)" in res.stdout
    assert invoke("compare", base, new, "--tol", 10, "--tol-scenario", 10).exit_code == 0
    up = folder(tmp_path / "c", changed(BASE, "b", score="0.6"))
    res = invoke("compare", base, up, "--tol-scenario", 0)
    assert res.exit_code == 0 and "improvements (3):" in res.stdout


def test_a_new_failure_exits_1_with_its_reason(tmp_path):
    new = changed(BASE, "a", llm="rules", status="failed", score="",
                  failure_reason="LLMCacheMiss: --cache-mode only: no cached answer")
    res = invoke("compare", folder(tmp_path / "a", BASE), folder(tmp_path / "b", new), "--tol", 100)
    assert res.exit_code == 1, res.output
    assert "new failures (1):" in res.stdout
    assert "job a / idm / rules / paper / nr: LLMCacheMiss: --cache-mode only" in res.stdout
    assert "cache misses (new) (1):" in res.stdout


def test_a_missing_planner_means_the_grids_differ_and_exits_2(tmp_path):
    new = [r for r in BASE if r["planner"] != "log-replay"]
    res = invoke("compare", folder(tmp_path / "a", BASE), folder(tmp_path / "b", new))
    assert res.exit_code == 2, res.output
    assert "only in base (5):" in res.stdout and "cell log-replay / none / none / nr / all" in res.stdout
    assert "verdict: grids differ (exit 2)" in res.stdout
    # the other way round as well: a new llm is no silent pass either
    extra = BASE + [row("a", 0.5, mode="nr", llm="local", encoder="paper", scenario_type="follow")]
    assert invoke("compare", folder(tmp_path / "c", BASE), folder(tmp_path / "d", extra)).exit_code == 2


def test_summary_csv_files_compare_cells_and_failed_counts(tmp_path):
    a, b = folder(tmp_path / "a", BASE), folder(tmp_path / "b", changed(
        BASE, "a", status="failed", score="", failure_reason="RuntimeError: x"))
    res = invoke("compare", a / "summary.csv", b / "summary.csv", "--tol", 100)
    assert res.exit_code == 1, res.output
    assert "jobs not compared (a summary.csv)" in res.stdout
    assert "cell idm / none / none / nr / all: failed jobs 0 -> 1" in res.stdout
    assert invoke("compare", a / "summary.csv", a).exit_code == 0


def test_rows_count_in_each_of_their_sets_and_a_missing_set_exits_2(tmp_path):
    with_sets = [dict(r, sets="hard;all-types" if r["scenario_id"] == "a" else "all-types")
                 for r in BASE]
    a = folder(tmp_path / "a", with_sets)
    assert invoke("compare", a, folder(tmp_path / "b", with_sets)).exit_code == 0
    only_one = [dict(r, sets="all-types") for r in BASE]
    res = invoke("compare", a, folder(tmp_path / "c", only_one))
    assert res.exit_code == 2
    assert "cell set 'hard' / idm / none / none / nr / all: only in base" in res.stdout
    # a lower score of scenario a shows in both of its sets
    low = changed(with_sets, "a", score="0.1")
    res = invoke("compare", a, folder(tmp_path / "d", low))
    assert res.exit_code == 1
    assert "cell set 'hard' / idm / none / none / nr / all" in res.stdout
    assert "cell set 'all-types' / idm / none / none / nr / all" in res.stdout


def test_markdown_is_short_and_json_is_complete(tmp_path):
    many = BASE + [row(f"s{i}", 0.5, mode="nr", scenario_type="follow") for i in range(30)]
    lower = [dict(r, score="0.25") if r["scenario_id"].startswith("s") else r for r in many]
    a, b = folder(tmp_path / "a", many), folder(tmp_path / "b", lower)
    md = invoke("compare", a, b, "--tol-scenario", 0, "--format", "markdown")
    assert md.exit_code == 1
    assert md.stdout.startswith("### dualad compare: FAIL, regression")
    assert "- ... and 22 more" in md.stdout and len(md.stdout.splitlines()) < 40
    js = invoke("compare", a, b, "--tol-scenario", 0, "--format", "json")
    assert js.exit_code == 1
    data = json.loads(js.stdout)
    assert data["verdict"] == "regression" and data["exit_code"] == 1
    jobs = [c for c in data["regressions"] if c["what"] == "job"]
    assert len(jobs) == 30 and jobs[0]["delta"] == -25.0
    assert set(jobs[0]["key"]) == {"scenario_id", "planner", "llm", "encoder", "mode"}


def test_a_missing_side_is_a_clean_error(tmp_path):
    res = invoke("compare", tmp_path / "nope", tmp_path)
    assert res.exit_code == 1 and "no such results folder or file" in res.stderr
    assert "Traceback" not in res.output


def help_text(*command) -> str:
    """The help of a command as one line of words (rich draws it in a box)."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", invoke(*command, "--help").stdout).split())


def test_help_lists_the_exit_codes():
    assert ("Exit codes: 0 within tolerance; 1 a regression or a new failure (with --any-change, "
            "any move); 2 the grids differ") in help_text("compare")
    run_help = help_text("run")
    assert "1 bad input or settings" in run_help and "2 usage error" in run_help
    assert "3 some jobs failed" in run_help and "130 interrupted" in run_help


def test_any_change_makes_a_rise_fail_too(tmp_path):
    base, up = folder(tmp_path / "a", BASE), folder(tmp_path / "b", changed(BASE, "b", score="0.6"))
    assert invoke("compare", base, up).exit_code == 0
    res = invoke("compare", base, up, "--any-change")
    assert res.exit_code == 1 and "verdict: changed (exit 1)" in res.stdout
    fixed = folder(tmp_path / "c", changed(BASE, "a", status="failed", score="", failure_reason="x"))
    assert invoke("compare", fixed, base, "--any-change").exit_code == 1
    assert invoke("compare", fixed, base).exit_code == 0
