"""results.csv survives interruption: torn rows dropped, duplicates merged, columns widened."""

from __future__ import annotations

import csv

from dualad_cli.experiment.runner import ResultsStore, load_results
from tests.experiment.rows import row


def read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_rows_are_on_disk_as_soon_as_they_are_appended(tmp_path):
    store = ResultsStore(tmp_path / "results.csv")
    store.append(row("a", 0.5))
    assert [r["scenario_id"] for r in read(tmp_path / "results.csv")] == ["a"]
    store.append(row("b", 0.25))
    assert [r["score"] for r in read(tmp_path / "results.csv")] == ["0.5", "0.25"]
    store.close()


def test_a_torn_last_row_is_dropped_on_reopen(tmp_path):
    store = ResultsStore(tmp_path / "results.csv")
    store.append(row("a", 0.5))
    store.append(row("b", 0.25))
    store.close()
    p = tmp_path / "results.csv"
    p.write_text(p.read_text()[:-9])  # killed in the middle of writing row b
    store = ResultsStore(p)
    assert [k[0] for k in store.finished()] == ["a"]
    store.close()
    assert [r["scenario_id"] for r in load_results(tmp_path)] == ["a"]


def test_a_new_column_widens_the_file_and_keeps_earlier_rows(tmp_path):
    store = ResultsStore(tmp_path / "results.csv")
    store.append(row("a", 0.5))
    store.append({**row("b", 0.25), "ttc_min_s": "1.5"})
    store.close()
    rows = read(tmp_path / "results.csv")
    assert [(r["scenario_id"], r["ttc_min_s"]) for r in rows] == [("a", ""), ("b", "1.5")]


def test_the_same_job_twice_keeps_one_row(tmp_path):
    store = ResultsStore(tmp_path / "results.csv")
    store.append(row("a", None, status="failed"))
    store.append(row("a", 0.75))
    store.close()
    rows = read(tmp_path / "results.csv")
    assert [(r["scenario_id"], r["status"], r["score"]) for r in rows] == [("a", "ok", "0.75")]
