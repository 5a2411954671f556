"""One job, run where a worker runs it: load (once per worker, ``loaded``), build the planner (optionally wrapped in the
DualAD upper layer), roll out, score, and return the results row.

A job that raises becomes a ``failed`` row with its reason; it never stops the run. The row's
cells are the strings ``results.csv`` holds (full float precision).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Mapping

from dualad_cli.experiment import rollout_store
from dualad_cli.experiment import sets as set_names
from dualad_cli.experiment.config import NO_LLM, RunConfig
from dualad_cli.experiment.failures import STATUS_FAILED, STATUS_OK  # not tables: no pandas in workers
from dualad_cli.experiment.grid import Job
from dualad_cli.experiment.loaded import loaded
from dualad_cli.experiment.results import BASE_COLUMNS, LLM_COLUMNS, TAIL_COLUMNS
from dualad_cli.reasoning.resources import WorkerResources


def reasoning_config(cfg: RunConfig, job: Job):
    """The job's ReasoningConfig: its llm and encoder, and every resolved shared setting
    (None values included: a None temperature means the provider's default, not ours)."""
    from dualad_cli.reasoning.advisor import ReasoningConfig

    kw = cfg.reasoning.resolved()
    if kw["cache_dir"] is not None:
        kw["cache_dir"] = Path(kw["cache_dir"])
    return ReasoningConfig(llm=job.llm, encoder=job.encoder, **kw)


def _one_line(text: str) -> str:
    """Failure reasons are kept on one line: a CSV row then never spans lines."""
    return " ".join(str(text).split())


def _fmt(value: object) -> str:
    """CSV cell text: full float precision, empty for None."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _check_model_answered(planner: object) -> None:
    """Raise LLMNoAnswer when the job's model never gave a usable answer: the rollout is then
    the bare planner's, and a model row must not claim it (docs/llm.md)."""
    reason_fn = getattr(planner, "no_answer_reason", None)
    reason = reason_fn() if callable(reason_fn) else None
    if reason:
        from dualad_cli.reasoning.advisor import LLMNoAnswer

        raise LLMNoAnswer(reason)


def job_meta(job: Job, row: Mapping[str, object]) -> dict[str, object]:
    """What a saved rollout records about its job (the key, the sets, the score)."""
    return {"scenario_id": job.scenario_id, "scenario_type": job.scenario_type,
            "scenario_file": job.scenario_file, "planner": job.planner, "llm": job.llm,
            "encoder": job.encoder, "mode": job.mode.value, "sets": list(job.sets),
            "score": row.get("score")}


def run_job(job: Job, cfg: RunConfig, resources: WorkerResources) -> dict[str, str]:
    """Run one job and return its results row (CSV-ready strings). Never raises an Exception.

    ``resources`` are the worker's (model clients, cache connections; see
    ``reasoning.resources``): the job uses them and leaves them open for the worker's next job.
    """
    t0 = time.perf_counter()
    row: dict[str, object] = {
        "scenario_id": job.scenario_id, "scenario_type": job.scenario_type, "planner": job.planner,
        "llm": job.llm, "encoder": job.encoder, "mode": job.mode.value, "status": STATUS_OK,
        "failure_reason": "", "score": None, "scenario_file": job.scenario_file,
        set_names.SETS_COLUMN: set_names.join_sets(job.sets),
    }
    planner = None
    try:
        from dualad_cli.metrics.score import score_rollout
        from dualad_cli.planners.base import PlannerContext, build_planner
        from dualad_cli.sim.engine import rollout

        # Checked and indexed once per worker while its jobs share the file (``loaded``).
        scenario, map_index = loaded(job.scenario_file, job.scenario_id, job.scenario_type)
        ctx = PlannerContext(scenario, map_index)
        planner = build_planner(job.planner, ctx)
        if job.llm != NO_LLM:
            from dualad_cli.reasoning.advisor import wrap_planner

            planner = wrap_planner(planner, reasoning_config(cfg, job), ctx, resources)
        ro = rollout(scenario, planner, mode=job.mode, controller=cfg.controller, map_index=map_index)
        result = score_rollout(ro, map_index)
        _check_model_answered(planner)
        row["score"] = float(result.score)
        row.update({k: (None if v is None else float(v)) for k, v in result.metrics.items()})
        protected = set(BASE_COLUMNS) | set(LLM_COLUMNS) | set(TAIL_COLUMNS) | set(result.metrics)
        for k, v in result.stats.items():
            row[k if k not in protected else f"stat_{k}"] = float(v)
        if job.rollout_file is not None:
            rollout_store.save_rollout(job.rollout_file, ro, planner, job_meta(job, row))
    except Exception as exc:  # noqa: BLE001  (a job failure is data, not a crash)
        row["status"] = STATUS_FAILED
        row["score"] = None
        row["failure_reason"] = _one_line(f"{type(exc).__name__}: {exc}")
        if job.rollout_file is not None:
            rollout_store.discard(job.rollout_file)  # never leave an earlier job's rollout
    stats_fn = getattr(planner, "llm_stats", None)
    if callable(stats_fn):
        try:
            row.update({k: v for k, v in dict(stats_fn()).items() if k in LLM_COLUMNS})
        except Exception:  # noqa: BLE001  (statistics are best effort; the row must survive)
            pass
    row["runtime_s"] = time.perf_counter() - t0
    return {k: _fmt(v) for k, v in row.items()}
