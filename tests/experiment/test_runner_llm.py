"""Runner and upper layer: every llm statistic lands in results.csv; pool workers run with
one-thread numerical libraries; old run folders resume."""

from __future__ import annotations

import os

import pytest
import yaml

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import ReasoningSettings, RunConfig
from dualad_cli.experiment.executors import THREAD_ENV, LocalPool
from dualad_cli.experiment.grid import Job
from dualad_cli.experiment.runner import LLM_COLUMNS, RESULTS_FILE, load_results, run_experiment
from dualad_cli.reasoning.advisor import STATS_KEYS
from dualad_cli.sim.state import Mode
from tests.experiment.conftest import NUM_STEPS

#: N log steps give N - 1 planning steps; the model is asked at steps 0, 10, 20, ...
PLANNING_STEPS = NUM_STEPS - 1
CONSULTATIONS = len(range(0, PLANNING_STEPS, 10))


def test_llm_columns_are_every_statistic_of_the_upper_layer_in_its_order():
    assert LLM_COLUMNS == STATS_KEYS


@pytest.mark.parametrize("trigger", ["always", "danger"])
def test_every_llm_statistic_is_in_its_column(two_scenes, tmp_path, trigger):
    res = run_experiment(RunConfig(scenarios=(str(two_scenes / "empty.json"),), planners=("idm",),
                                   llms=("rules",), modes=("nr",), workers=1, out=str(tmp_path),
                                   reasoning=ReasoningSettings(trigger=trigger)))
    with open(tmp_path / RESULTS_FILE) as fh:
        header = fh.readline().strip().split(",")
    assert [c for c in header if c.startswith("llm_")] == list(LLM_COLUMNS)
    (row,) = load_results(tmp_path)
    assert row["status"] == "ok", row["failure_reason"]
    got = {k: float(row[k]) for k in LLM_COLUMNS}
    # The rules advisor is not a model: no tokens, no requests, nothing cached.
    assert got["llm_tokens"] == got["llm_requests"] == got["llm_cache_hits"] == 0
    if trigger == "always":
        assert (got["llm_calls"], got["llm_calls_saved"]) == (CONSULTATIONS, 0)
    else:  # an empty road holds no conflict: every scheduled call is saved
        assert (got["llm_calls"], got["llm_calls_saved"]) == (0, CONSULTATIONS)
    assert res.rows == load_results(tmp_path)


def report_thread_env(job, cfg, resources):
    """A job function for the pool: the worker's thread settings as a results row."""
    row = {"scenario_id": job.scenario_id, "planner": job.planner, "llm": job.llm,
           "encoder": job.encoder, "mode": job.mode.value, "status": "ok"}
    row.update({k: os.environ.get(k, "") for k in THREAD_ENV})
    return row


def test_pool_workers_start_with_one_thread_numerical_libraries(monkeypatch):
    for k in THREAD_ENV:
        monkeypatch.setenv(k, "8")
    jobs = [Job("/x.json", f"s{i}", "t", "idm", "none", "none", Mode.REACTIVE)
            for i in range(4)]
    rows = list(LocalPool(2, fn=report_thread_env).run(jobs, RunConfig()))
    assert len(rows) == 4
    for r in rows:
        assert {k: r[k] for k in THREAD_ENV} == {k: "1" for k in THREAD_ENV}
    # The parent's environment is restored once the pool is gone.
    assert {k: os.environ[k] for k in THREAD_ENV} == {k: "8" for k in THREAD_ENV}


def _fresh_run(two_scenes, out, **reasoning):
    return run_experiment(RunConfig(scenarios=(str(two_scenes / "empty.json"),),
                                    planners=("log-replay",), modes=("nr",), workers=1,
                                    out=str(out), reasoning=ReasoningSettings(**reasoning)))


def test_a_folder_written_before_the_model_settings_were_recorded_resumes(two_scenes, tmp_path):
    _fresh_run(two_scenes, tmp_path)
    path = tmp_path / "run.yaml"
    rec = yaml.safe_load(path.read_text())
    rec["fingerprint"] = {k: rec["fingerprint"][k]
                          for k in ("controller", "llm_model", "parse", "every_n_steps")}
    path.write_text(yaml.safe_dump(rec))
    assert _fresh_run(two_scenes, tmp_path).jobs_skipped == 1
    with pytest.raises(DualadError, match="temperature: stored 0.0, now 0.5"):
        _fresh_run(two_scenes, tmp_path, temperature=0.5)
