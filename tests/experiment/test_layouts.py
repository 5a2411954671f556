"""The paper's tables (values, bold, deltas, footnotes), the per-metric table and the paired
statistics, on hand-built results with known numbers."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from dualad_cli.experiment.layouts import metrics_table, paper_tables
from dualad_cli.experiment.paired import bootstrap_ci, paired_stats
from dualad_cli.experiment.tables import summarize, write_summaries
from tests.experiment.rows import row


def r(sid, score, sets, **kw):
    out = row(sid, score, **kw)
    out["sets"] = sets
    return out


#: hard = {a, b, c}, super = {a}. idm bare 40 / 40; idm + rules 50 (+10) on both, one of its
#: three hard jobs failed; log-replay 90 (the reference, never bold).
ROWS = [
    r("a", 0.4, "hard;super"), r("b", 0.6, "hard"), r("c", 0.2, "hard"),
    r("a", 0.5, "hard;super", llm="rules", encoder="paper"),
    r("b", 0.5, "hard", llm="rules", encoder="paper"),
    r("c", None, "hard", llm="rules", encoder="paper", status="failed"),
    r("a", 0.9, "hard;super", planner="log-replay"), r("b", 0.9, "hard", planner="log-replay"),
    r("c", 0.9, "hard", planner="log-replay"),
]


def table(rows, name):
    return next(t for t in paper_tables(summarize(rows)) if t.name == name)


def test_table_one_has_sets_as_column_groups_bold_best_deltas_and_footnotes():
    t1 = table(ROWS, "paper_table1")
    lines = t1.markdown.splitlines()
    assert "| planner | hard R-CLS | super R-CLS |" in lines
    assert "| idm | 40.00 | 40.00 |" in lines
    assert "| idm + rules | **50.00** (+10.00)† | **50.00** (+10.00) |" in lines
    assert "| log-replay | 90.00 | 90.00 |" in lines
    assert ("† idm + rules, hard R-CLS: 1 of 3 simulations failed (33.3 %); the score is the "
            "mean over the 2 that finished, 33.33 with failures counted as 0.  ") in lines
    csv_row = t1.frame.set_index("row").loc["idm + rules"]
    assert csv_row["hard R-CLS"] == pytest.approx(50.0)
    assert csv_row["hard R-CLS delta"] == pytest.approx(10.0)
    assert (csv_row["hard R-CLS jobs"], csv_row["hard R-CLS failed"]) == (3, 1)


def test_tables_two_and_three_appear_only_when_the_grid_holds_them():
    assert [t.name for t in paper_tables(summarize(ROWS))] == ["paper_table1"]
    more = ROWS + [r("a", 0.3, "hard;super", llm="local", encoder="paper"),
                   r("a", 0.7, "hard;super", llm="local", encoder="raw")]
    tables = {t.name: t for t in paper_tables(summarize(more))}
    assert set(tables) == {"paper_table1", "paper_table2", "paper_table3"}
    t2 = tables["paper_table2"].markdown.splitlines()
    assert "| model | idm hard R-CLS | idm super R-CLS |" in t2
    assert "| no model | 40.00 | 40.00 |" in t2
    assert "| rules | **50.00** (+10.00)† | **50.00** (+10.00) |" in t2
    assert "| local | 30.00 (-10.00) | 30.00 (-10.00) |" in t2
    t3 = tables["paper_table3"].markdown.splitlines()
    assert "| idm + local (text encoder) | 30.00 (-10.00) | 30.00 (-10.00) |" in t3
    assert "| idm + local (raw state) | **70.00** (+30.00) | **70.00** (+30.00) |" in t3
    # Table I keeps the text-encoder row of each model; the raw one is Table III's.
    assert "| idm + local | 30.00 (-10.00) | 30.00 (-10.00) |" in tables["paper_table1"].markdown


def test_paired_counts_and_interval_by_hand():
    p = paired_stats(ROWS).set_index(["set", "scenario_type"])
    hard = p.loc[("hard", "all")]
    # Pairs a (+10) and b (-10); c is unpaired (the model job failed).
    assert (hard["pairs"], hard["wins"], hard["losses"], hard["ties"], hard["unpaired"]) == (2, 1, 1, 0, 1)
    assert hard["mean_delta"] == pytest.approx(0.0, abs=1e-9)
    # Resampled means of two deltas are -10, 0, +10 with probabilities 1/4, 1/2, 1/4, so the
    # 2.5 % and 97.5 % quantiles are the extremes.
    assert (hard["delta_ci_low"], hard["delta_ci_high"]) == pytest.approx((-10.0, 10.0))
    sup = p.loc[("super", "all")]
    assert (sup["pairs"], sup["wins"], sup["losses"]) == (1, 1, 0)
    assert (sup["delta_ci_low"], sup["delta_ci_high"]) == pytest.approx((10.0, 10.0))


def test_bootstrap_matches_the_exact_bootstrap_distribution():
    # Means of 3 draws from {0, 0, 3}: 0, 1, 2, 3 with probabilities 8, 12, 6, 1 / 27. The
    # 2.5 % quantile is 0; P(mean <= 2) = 26/27 < 0.975, so the 97.5 % quantile is 3.
    assert bootstrap_ci(np.array([0.0, 0.0, 3.0])) == pytest.approx((0.0, 3.0))
    # The interval is the quantiles of the resampled means, drawn as documented.
    d = np.array([1.0, -2.0, 4.0, 0.5])
    rng = np.random.default_rng(7)
    means = d[rng.integers(0, 4, size=(500, 4))].mean(1)
    assert bootstrap_ci(d, seed=7, resamples=500) == pytest.approx(tuple(np.quantile(means, [0.025, 0.975])))
    assert all(math.isnan(v) for v in bootstrap_ci(np.array([])))


def test_paired_statistics_are_deterministic_and_independent_of_other_groups():
    first = paired_stats(ROWS)
    more = paired_stats(ROWS + [r("a", 0.3, "hard;super", llm="local", encoder="paper")])
    keep = more[more["llm"] == "rules"].reset_index(drop=True)
    assert first.equals(paired_stats(ROWS))
    assert first[["delta_ci_low", "delta_ci_high"]].equals(keep[["delta_ci_low", "delta_ci_high"]])


def test_metrics_table_gives_rates_and_means_per_variant_and_set():
    rows = [dict(x) for x in ROWS[:3]]
    for x, coll, drive in zip(rows, ("0.0", "1.0", "1.0"), ("1.0", "1.0", "0.0")):
        x.update(no_ego_at_fault_collisions=coll, drivable_area_compliance=drive)
    m = metrics_table(rows).frame.set_index("set")
    assert m.loc["hard", "at-fault collisions %"] == pytest.approx(100 / 3)
    assert m.loc["hard", "drivable"] == pytest.approx(200 / 3)
    assert m.loc["super", "at-fault collisions %"] == pytest.approx(100.0)  # only a, which hit
    assert math.isnan(m.loc["hard", "comfort"])  # no values: not applicable, not 0


def test_summary_files_carry_every_layout_and_the_paired_columns(tmp_path):
    write_summaries(ROWS, tmp_path)
    md = (tmp_path / "summary.md").read_text()
    for heading in ("### Table I", "## Paired comparison with the bare planner",
                    "## Per-metric means"):
        assert heading in md
    assert "| hard | idm + rules (paper) | R-CLS | 2 | 1 | 1 | 0 | 1 | +0.00 | [-10.00, +10.00] |" in md
    with open(tmp_path / "summary.csv") as fh:
        recs = list(csv.DictReader(fh))
    rules = next(x for x in recs if x["set"] == "hard" and x["llm"] == "rules"
                 and x["scenario_type"] == "all")
    assert (rules["wins"], rules["losses"], rules["ties"], rules["unpaired"]) == ("1", "1", "0", "1")
    bare = next(x for x in recs if x["set"] == "hard" and x["llm"] == "none" and x["planner"] == "idm"
                and x["scenario_type"] == "all")
    assert bare["wins"] == "" and bare["score"] == "40.0"
    assert (tmp_path / "paper_table1.csv").is_file() and (tmp_path / "metrics.csv").is_file()
