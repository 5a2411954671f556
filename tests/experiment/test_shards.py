"""--shard I/N and dualad merge: three shards merged equal one unsharded run, row for row."""

from __future__ import annotations

import itertools
import sys

import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.merge import merge_runs
from dualad_cli.experiment.runner import RESULTS_FILE, load_results, row_key, run_experiment
from dualad_cli.experiment.tables import GROUP_KEYS
from dualad_cli.experiment.shards import Shard, parse_shard, shard_of

#: Columns that differ between two runs of the same job (wall times).
TIMING = ("runtime_s", "llm_latency_s")


def _by_key(rows):
    return {row_key(r): {k: v for k, v in r.items() if k not in TIMING} for r in rows}


def _cfg(scenes, out, **kw):
    return RunConfig(scenarios=(str(scenes),), planners=("log-replay", "idm"), modes=("nr",),
                     llms=("none", "rules"), workers=1, out=str(out), **kw)


@pytest.mark.parametrize("text", ["0/3", "4/3", "1/0", "a/b", "3", "1/2/3", "", "-1/2"])
def test_a_shard_that_is_not_i_of_n_is_refused(text):
    with pytest.raises(DualadError, match="not a shard I/N"):
        parse_shard(text)


def test_shards_are_disjoint_cover_the_grid_and_depend_on_the_key_alone():
    keys = [(f"s{i}", p, llm, "none", m) for i, p, llm, m in
            itertools.product(range(40), ("idm", "pdm-closed"), ("none", "rules"), ("nr", "r"))]
    n = 3
    owners = [[i for i in range(1, n + 1) if Shard(i, n).holds(k)] for k in keys]
    assert all(len(o) == 1 for o in owners)  # each job in exactly one shard
    sizes = [sum(o == [i] for o in owners) for i in range(1, n + 1)]
    assert min(sizes) > len(keys) / n / 2  # no shard is left (almost) empty
    # The same key lands in the same shard whatever else the grid holds, in any order.
    assert [shard_of(k, n) for k in reversed(keys)] == [shard_of(k, n) for k in keys][::-1]
    assert shard_of(("s0", "idm", "none", "none", "nr"), n) == shard_of(keys[0], n)


def test_three_shards_merged_equal_one_unsharded_run_row_for_row(two_scenes, tmp_path):
    whole = run_experiment(_cfg(two_scenes, tmp_path / "whole"))
    parts = [run_experiment(_cfg(two_scenes, tmp_path / f"part{i}", shard=f"{i}/3"))
             for i in (1, 2, 3)]
    assert sum(p.jobs_total for p in parts) == whole.jobs_total == 8
    merged = merge_runs(tmp_path / "merged", [tmp_path / f"part{i}" for i in (1, 2, 3)])
    assert _by_key(load_results(tmp_path / "merged")) == _by_key(whole.rows)
    assert merged.duplicates == 0 and merged.warnings == []
    # The summary is rebuilt: the same table as the unsharded run's (rows come in another
    # order, so a mean may differ in its last bit).
    keys = list(GROUP_KEYS)
    pd.testing.assert_frame_equal(
        merged.summary.long.sort_values(keys).reset_index(drop=True),
        whole.summary.long.sort_values(keys).reset_index(drop=True), check_exact=False, rtol=1e-12)
    assert (tmp_path / "merged" / "summary.md").is_file()
    # The merged run record replays as a complete run: nothing left to do.
    again = run_experiment(_cfg(two_scenes, tmp_path / "merged"))
    assert (again.jobs_run, again.jobs_skipped) == (0, 8)


def test_a_shard_resumes_within_its_own_jobs(two_scenes, tmp_path):
    first = run_experiment(_cfg(two_scenes, tmp_path / "p", shard="2/3"))
    again = run_experiment(_cfg(two_scenes, tmp_path / "p", shard="2/3"))
    assert again.jobs_run == 0 and again.jobs_skipped == first.jobs_total
    assert yaml.safe_load((tmp_path / "p" / "run.yaml").read_text())["shard"] == "2/3"


def test_merge_keeps_an_identical_duplicate_once_and_warns_of_a_missing_shard(two_scenes, tmp_path):
    run_experiment(_cfg(two_scenes, tmp_path / "a", shard="1/3"))
    run_experiment(_cfg(two_scenes, tmp_path / "b", shard="1/3"))  # the same shard run twice
    res = merge_runs(tmp_path / "m", [tmp_path / "a", tmp_path / "b"])
    assert res.duplicates == len(load_results(tmp_path / "a")) == len(res.rows)
    assert any("2/3, 3/3" in w for w in res.warnings)


def test_merge_refuses_another_experiment_naming_the_folder(two_scenes, tmp_path):
    run_experiment(_cfg(two_scenes, tmp_path / "a", shard="1/2"))
    run_experiment(_cfg(two_scenes, tmp_path / "b", shard="2/2", controller="perfect"))
    with pytest.raises(DualadError, match=r"b/run.yaml: fingerprint: .*controller: 'lqr' there, 'perfect' here"):
        merge_runs(tmp_path / "m", [tmp_path / "a", tmp_path / "b"])
    assert not (tmp_path / "m" / RESULTS_FILE).exists()


def test_merge_refuses_a_job_with_two_different_results(two_scenes, tmp_path):
    run_experiment(_cfg(two_scenes, tmp_path / "a", shard="1/2"))
    run_experiment(_cfg(two_scenes, tmp_path / "b", shard="1/2"))
    path = tmp_path / "b" / RESULTS_FILE
    lines = path.read_text().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    cells = lines[1].rstrip("\n").split(",")
    cells[header.index("score")] = "0.125"
    path.write_text(lines[0] + ",".join(cells) + "\n" + "".join(lines[2:]))
    with pytest.raises(DualadError, match=r"results.csv: job .*also in .*a with another result"):
        merge_runs(tmp_path / "m", [tmp_path / "a", tmp_path / "b"])


def test_merge_cli_errors_name_the_folder_and_exit_1(two_scenes, tmp_path):
    run_experiment(_cfg(two_scenes, tmp_path / "a", shard="1/2"))
    runner = CliRunner()
    res = runner.invoke(app, ["merge", str(tmp_path / "m"), str(tmp_path / "a"), str(tmp_path / "nope")])
    assert res.exit_code == 1
    assert "nope: no such results folder" in " ".join(res.output.split())
    ok = runner.invoke(app, ["merge", str(tmp_path / "m"), str(tmp_path / "a")])
    assert ok.exit_code == 0, ok.output
    again = runner.invoke(app, ["merge", str(tmp_path / "m"), str(tmp_path / "a")])
    assert again.exit_code == 1 and "merge into a new or empty folder" in " ".join(again.output.split())


def test_shard_flag_and_experiment_key(two_scenes, tmp_path):
    exp = tmp_path / "exp.yaml"
    exp.write_text(yaml.safe_dump({"scenarios": [str(two_scenes)], "planners": ["log-replay"],
                                   "modes": ["nr"], "shard": "1/2", "executor": "local",
                                   "workers": 1, "out": str(tmp_path / "o")}))
    res = CliRunner().invoke(app, ["run", "--config", str(exp), "--no-progress"])
    assert res.exit_code == 0, res.output
    rows = load_results(tmp_path / "o")
    assert all(shard_of(row_key(r), 2) == 1 for r in rows)
    bad = CliRunner().invoke(app, ["run", "--config", str(exp), "--shard", "3/2", "--no-progress"])
    assert bad.exit_code == 1 and "not a shard I/N" in bad.output


def test_executor_ray_without_ray_is_one_clear_line(two_scenes, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    res = CliRunner().invoke(app, ["run", "-s", str(two_scenes), "--planners", "log-replay",
                                   "--modes", "nr", "--executor", "ray", "--out",
                                   str(tmp_path / "o"), "--no-progress"])
    assert res.exit_code == 1
    assert "pip install 'dualad[ray]'" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "o" / RESULTS_FILE).exists()
    bad = CliRunner().invoke(app, ["run", "-s", str(two_scenes), "--executor", "dask",
                                   "--out", str(tmp_path / "o2"), "--no-progress"])
    assert bad.exit_code == 1 and "executor: 'dask' is not one of local, ray" in bad.output
