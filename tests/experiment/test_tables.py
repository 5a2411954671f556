"""Summary tables: mean over completed jobs x 100, failures counted, and scored as 0."""

from __future__ import annotations

import csv
import math

import pytest

from dualad_cli.experiment.tables import summarize, write_summaries
from tests.experiment.rows import row

ROWS = [
    row("a", 0.9, mode="nr", scenario_type="follow"),
    row("b", 0.5, mode="nr", scenario_type="turn"),
    row("c", None, mode="nr", status="failed", scenario_type="turn"),
    row("a", 0.6, mode="r", scenario_type="follow"),
    row("b", 0.2, mode="r", scenario_type="turn"),
    row("c", 0.1, mode="r", scenario_type="turn"),
    row("a", 1.0, planner="log-replay", mode="nr", scenario_type="follow"),
]


def test_overall_score_is_the_mean_of_completed_rows_times_100():
    wide = summarize(ROWS).wide.set_index("planner")
    assert wide.loc["idm", "NR-CLS"] == pytest.approx((0.9 + 0.5) / 2 * 100)
    assert wide.loc["idm", "R-CLS"] == pytest.approx((0.6 + 0.2 + 0.1) / 3 * 100)
    assert wide.loc["log-replay", "NR-CLS"] == pytest.approx(100.0)


def test_failed_jobs_are_counted_and_scored_as_zero_in_their_own_column():
    wide = summarize(ROWS).wide.set_index("planner")
    assert wide.loc["idm", "NR-CLS n"] == 3
    assert wide.loc["idm", "NR-CLS failed"] == 1
    assert wide.loc["idm", "NR-CLS (fail=0)"] == pytest.approx((0.9 + 0.5 + 0.0) / 3 * 100)
    assert wide.loc["idm", "R-CLS failed"] == 0


def test_a_mode_a_planner_never_ran_is_empty_not_zero():
    wide = summarize(ROWS).wide.set_index("planner")
    assert math.isnan(wide.loc["log-replay", "R-CLS"])
    assert wide.loc["log-replay", "R-CLS n"] == 0


def test_per_type_breakdown():
    by_type = summarize(ROWS).by_type.set_index(["planner", "scenario_type"])
    assert by_type.loc[("idm", "turn"), "NR-CLS"] == pytest.approx(50.0)
    assert by_type.loc[("idm", "turn"), "NR-CLS failed"] == 1
    assert by_type.loc[("idm", "turn"), "R-CLS"] == pytest.approx(15.0)


def test_summary_files_hold_the_same_numbers(tmp_path):
    write_summaries(ROWS, tmp_path)
    with open(tmp_path / "summary.csv") as fh:
        recs = list(csv.DictReader(fh))
    idm_nr = next(r for r in recs if r["planner"] == "idm" and r["mode"] == "nr"
                  and r["scenario_type"] == "all")
    assert float(idm_nr["score"]) == pytest.approx(70.0)
    assert float(idm_nr["score_failed_as_0"]) == pytest.approx(140 / 3)
    assert (idm_nr["scenarios"], idm_nr["completed"], idm_nr["failed"]) == ("3", "2", "1")
    md = (tmp_path / "summary.md").read_text()
    assert "| idm | none | none | 70.00 | - | 46.67 | 3 | 1 | 30.00 | - | 30.00 | 3 | 0 |" in md
    assert "## Per scenario type" in md


def test_no_rows_gives_empty_tables(tmp_path):
    s = write_summaries([], tmp_path)
    assert s.wide.empty
    assert "_no results_" in (tmp_path / "summary.md").read_text()


WITH_LLM = ROWS + [
    row("a", 0.95, llm="rules", encoder="paper", mode="nr", scenario_type="follow"),
    row("b", 0.65, llm="rules", encoder="paper", mode="nr", scenario_type="turn"),
    row("a", 0.3, llm="rules", encoder="raw", mode="r", scenario_type="follow"),
    row("a", 0.8, planner="pdm", llm="rules", encoder="paper", mode="nr", scenario_type="follow"),
]


def test_each_planner_shows_its_bare_row_then_one_row_per_llm_and_encoder():
    wide = summarize(WITH_LLM).wide
    assert list(zip(wide["planner"], wide["llm"], wide["encoder"])) == [
        ("idm", "none", "none"), ("idm", "rules", "paper"), ("idm", "rules", "raw"),
        ("log-replay", "none", "none"), ("pdm", "rules", "paper")]


def test_delta_is_the_variants_score_minus_the_bare_planners():
    wide = summarize(WITH_LLM).wide.set_index(["planner", "llm", "encoder"])
    # idm bare NR-CLS = (0.9 + 0.5) / 2 = 70; with rules (0.95 + 0.65) / 2 = 80.
    assert wide.loc[("idm", "rules", "paper"), "NR-CLS delta"] == pytest.approx(10.0)
    # idm bare R-CLS = 30; the raw variant ran one scenario at 30.
    assert wide.loc[("idm", "rules", "raw"), "R-CLS delta"] == pytest.approx(0.0)
    assert math.isnan(wide.loc[("idm", "none", "none"), "NR-CLS delta"])
    # No bare pdm row: no delta rather than a made-up one.
    assert math.isnan(wide.loc[("pdm", "rules", "paper"), "NR-CLS delta"])
    by_type = summarize(WITH_LLM).by_type.set_index(["planner", "llm", "encoder", "scenario_type"])
    # Per type against the bare planner of the same type: turn 65 - 50, follow 95 - 90.
    assert by_type.loc[("idm", "rules", "paper", "turn"), "NR-CLS delta"] == pytest.approx(15.0)
    assert by_type.loc[("idm", "rules", "paper", "follow"), "NR-CLS delta"] == pytest.approx(5.0)


def test_markdown_prints_the_delta_signed_next_to_its_score(tmp_path):
    write_summaries(WITH_LLM, tmp_path)
    md = (tmp_path / "summary.md").read_text()
    assert "| idm | rules | paper | 80.00 | +10.00 | 80.00 | 2 | 0 | - | - | - | 0 | 0 |" in md
    assert "| idm | rules | raw | follow | - | - | - | 0 | 0 | 30.00 | -30.00 |" in md
