"""The job runner: plan the job grid, run jobs in-process or in a process pool, store rows.

One job = (scenario file, planner, llm, encoder, mode): load the scenario, build its MapIndex and
the planner, optionally wrap the planner in the DualAD upper layer, roll out, score. A job that
raises becomes a ``failed`` row with its reason; it never stops the run.

Results are appended to ``results.csv`` and flushed as each job finishes, so an interrupted run
keeps what it finished. Running again into the same folder resumes: finished jobs are skipped,
and a run whose job-defining settings (controller and the model settings of
``RunConfig.fingerprint``) differ from the stored ``run.yaml`` is refused rather than mixed
into the same table.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import os
import platform
import signal
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Iterator, Mapping, Sequence

import yaml

import dualad_cli
from dualad_cli.errors import DualadError
from dualad_cli.experiment import rollout_store, shards, tables
from dualad_cli.experiment import sets as set_names
from dualad_cli.experiment.config import NO_LLM, RunConfig
from dualad_cli.experiment.failures import is_failed
from dualad_cli.experiment.preflight import check_settings
from dualad_cli.reasoning.local import configure_workers
from dualad_cli.experiment.scenario_sets import ResolvedScenarios, resolve_scenarios, suite_version
from dualad_cli.sim.state import Mode

RESULTS_FILE = "results.csv"
RUN_FILE = "run.yaml"
#: The identity of a job; resume skips rows with the same key.
KEY_COLUMNS = ("scenario_id", "planner", "llm", "encoder", "mode")
BASE_COLUMNS = ("scenario_id", "scenario_type", "planner", "llm", "encoder", "mode", "status",
                "failure_reason", "score")
#: Every statistic of ``ReasoningPlanner.llm_stats()`` (advisor.STATS_KEYS), in this order:
#: consultations, cache hits, failures (no usable speed), of them format failures, seconds
#: waiting for answers, prompt / completion / total tokens, requests sent, retries, calls saved
#: by the danger trigger. Empty for bare planners.
LLM_COLUMNS = ("llm_calls", "llm_cache_hits", "llm_failures", "llm_format_failures",
               "llm_latency_s", "llm_prompt_tokens", "llm_completion_tokens", "llm_tokens",
               "llm_requests", "llm_retries", "llm_calls_saved")
TAIL_COLUMNS = ("runtime_s", "scenario_file")
#: Thread pools of numerical libraries are pinned to one thread in pool workers: N processes
#: on N cores each starting N BLAS threads only thrash.
_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

Key = tuple[str, str, str, str, str]


def metric_names() -> tuple[str, ...]:
    """nuPlan metric names of the score module (empty until it is importable)."""
    try:
        from dualad_cli.metrics.score import METRIC_NAMES
    except ImportError:
        return ()
    return tuple(METRIC_NAMES)


def row_key(row: Mapping[str, object]) -> Key:
    return tuple(str(row.get(k, "")) for k in KEY_COLUMNS)  # type: ignore[return-value]


# --------------------------------------------------------------------------- scenarios and jobs


@dataclass(frozen=True, slots=True)
class ScenarioInfo:
    """A scenario file that passed validation, with the id and type read from it."""

    path: str
    id: str
    scenario_type: str
    #: The sets this file came from (``experiment.sets``).
    sets: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Job:
    """One closed-loop job; picklable, so it can be shipped to a worker process."""

    scenario_file: str
    scenario_id: str
    scenario_type: str
    planner: str
    llm: str
    encoder: str
    mode: Mode
    #: The sets the scenario belongs to (the row's ``sets`` column; not part of the key).
    sets: tuple[str, ...] = ()
    #: Where to save the rollout (``rollout_store``); None = not saved.
    rollout_file: str | None = None

    @property
    def key(self) -> Key:
        return (self.scenario_id, self.planner, self.llm, self.encoder, self.mode.value)


def scan_scenarios(resolved: ResolvedScenarios) -> tuple[list[ScenarioInfo], list[str]]:
    """Load every file once; returns the valid scenarios and the problems of the invalid ones.

    Two files holding the same scenario id are an error: results are keyed by id.
    """
    from dualad_cli.scenario.bounds import simulation_problems
    from dualad_cli.scenario.io import ScenarioFormatError, load_scenario

    infos: list[ScenarioInfo] = []
    invalid: list[str] = []
    by_id: dict[str, str] = {}
    for f in resolved.files:
        try:
            sc = load_scenario(f)
        except ScenarioFormatError as exc:
            # str(Problem) is the line ``dualad validate`` prints: FILE: JSON_PATH: message.
            invalid.extend(str(p) for p in exc.problems)
            continue
        unsteppable = simulation_problems(sc, str(f))
        if unsteppable:
            invalid.extend(str(p) for p in unsteppable)
            continue
        expected = resolved.expected_ids.get(f)
        if expected is not None and expected != sc.id:
            invalid.append(f"{f}: id: the set file names this file {expected!r} but it holds {sc.id!r}")
            continue
        if sc.id in by_id:
            raise DualadError(f"{f}: id: scenario id {sc.id!r} is also used by {by_id[sc.id]}; "
                              "results are keyed by id, so ids must be unique in a run")
        by_id[sc.id] = str(f)
        infos.append(ScenarioInfo(str(f), sc.id, sc.scenario_type, resolved.file_sets.get(f, ())))
    return infos, invalid


def plan_jobs(cfg: RunConfig, scenarios: Sequence[ScenarioInfo], planners: Sequence[str]) -> list[Job]:
    """The full grid, scenario-major so a partial run covers every variant of early scenarios."""
    return [
        Job(s.path, s.id, s.scenario_type, p, llm, enc, mode, s.sets)
        for s in scenarios
        for p in planners
        for llm, enc in cfg.variants()
        for mode in cfg.modes
    ]


# --------------------------------------------------------------------------- one job


def _reasoning_config(cfg: RunConfig, job: Job):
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


def run_job(job: Job, cfg: RunConfig) -> dict[str, str]:
    """Run one job and return its results row (CSV-ready strings). Never raises an Exception."""
    t0 = time.perf_counter()
    row: dict[str, object] = {
        "scenario_id": job.scenario_id, "scenario_type": job.scenario_type, "planner": job.planner,
        "llm": job.llm, "encoder": job.encoder, "mode": job.mode.value, "status": tables.STATUS_OK,
        "failure_reason": "", "score": None, "scenario_file": job.scenario_file,
        set_names.SETS_COLUMN: set_names.join_sets(job.sets),
    }
    planner = None
    try:
        from dualad_cli.metrics.score import score_rollout
        from dualad_cli.planners.base import PlannerContext, build_planner
        from dualad_cli.scenario.io import load_scenario
        from dualad_cli.scenario.map_index import MapIndex
        from dualad_cli.sim.engine import rollout

        scenario = load_scenario(job.scenario_file)
        map_index = MapIndex(scenario.map)
        ctx = PlannerContext(scenario, map_index)
        planner = build_planner(job.planner, ctx)
        if job.llm != NO_LLM:
            from dualad_cli.reasoning.advisor import wrap_planner

            planner = wrap_planner(planner, _reasoning_config(cfg, job), ctx)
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
        row["status"] = tables.STATUS_FAILED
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


# --------------------------------------------------------------------------- results store


class ResultsStore:
    """``results.csv``: one row per job, appended and flushed as each job finishes.

    Rows are kept as the strings in the file, so a summary of a live run and ``dualad report``
    on its folder read the same values. When a row brings a column the header lacks (a new
    statistic), the file is rewritten once with the wider header (atomically, via rename).
    """

    def __init__(self, path: str | Path, first_columns: Sequence[str] = ()):
        self.path = Path(path)
        self.rows: dict[Key, dict[str, str]] = {}
        self.columns: list[str] = list(dict.fromkeys([*BASE_COLUMNS, *first_columns]))
        if self.path.exists():
            self._load()
            self._rewrite()  # drops a torn last line and duplicate keys
        else:
            self.columns.extend(c for c in (*LLM_COLUMNS, *TAIL_COLUMNS) if c not in self.columns)
            self._rewrite()
        self._fh = open(self.path, "a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._fh, fieldnames=self.columns, extrasaction="raise")

    def _load(self) -> None:
        text = self.path.read_text(encoding="utf-8")
        # A row is written with its line ending in one call; a missing final newline means
        # the process was killed mid-row, so the partial row is discarded.
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
        reader = csv.DictReader(text.splitlines())
        if reader.fieldnames is None:
            return
        missing = [c for c in KEY_COLUMNS if c not in reader.fieldnames]
        if missing:
            raise DualadError(f"{self.path}: header: missing column(s) {', '.join(missing)}; "
                              "not a dualad results file")
        self.columns = list(dict.fromkeys([*self.columns, *reader.fieldnames]))
        for i, r in enumerate(reader, start=2):
            if None in r or any(v is None for v in r.values()):
                raise DualadError(f"{self.path}: line {i}: row has the wrong number of fields")
            self.rows[row_key(r)] = {k: r.get(k, "") for k in reader.fieldnames}

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns, restval="")
            w.writeheader()
            for r in self.rows.values():
                w.writerow(r)
        os.replace(tmp, self.path)

    def finished(self) -> set[Key]:
        return set(self.rows)

    def failed(self) -> set[Key]:
        return {k for k, r in self.rows.items() if r.get("status") == tables.STATUS_FAILED}

    def drop(self, keys: set[Key]) -> None:
        """Forget rows (failed jobs to retry); the file is rewritten without them."""
        if keys & set(self.rows):
            for k in keys:
                self.rows.pop(k, None)
            self._reopen(rewrite=True)

    def update_column(self, column: str, cells: Mapping[Key, str]) -> None:
        """Set one column of stored rows (the file is rewritten once when anything changes)."""
        cells = {k: v for k, v in cells.items() if k in self.rows}
        if not cells:
            return
        if column not in self.columns:
            self.columns.append(column)
        for k, v in cells.items():
            self.rows[k][column] = v
        self._reopen(rewrite=True)

    def append(self, row: Mapping[str, str]) -> None:
        new = [c for c in row if c not in self.columns]
        key = row_key(row)
        replaced = key in self.rows
        self.rows[key] = {c: row.get(c, "") for c in dict.fromkeys([*self.columns, *new])}
        if new or replaced:
            self.columns.extend(new)
            self._reopen(rewrite=True)
            return
        self._writer.writerow({c: row.get(c, "") for c in self.columns})
        self._fh.flush()

    def _reopen(self, rewrite: bool) -> None:
        self._fh.close()
        if rewrite:
            self._rewrite()
        self._fh = open(self.path, "a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._fh, fieldnames=self.columns, restval="")

    def all_rows(self) -> list[dict[str, str]]:
        return [{c: r.get(c, "") for c in self.columns} for r in self.rows.values()]

    def close(self) -> None:
        self._fh.close()


def load_results(results_dir: str | Path) -> list[dict[str, str]]:
    """The rows of ``DIR/results.csv`` (read only; a torn last line is ignored)."""
    path = Path(results_dir) / RESULTS_FILE
    if not path.is_file():
        raise DualadError(f"{path}: no such results file (is {results_dir} a run folder?)")
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(text.splitlines())
    if reader.fieldnames is None or any(c not in reader.fieldnames for c in KEY_COLUMNS):
        raise DualadError(f"{path}: header: not a dualad results file (needs {', '.join(KEY_COLUMNS)})")
    rows: dict[Key, dict[str, str]] = {}
    for i, r in enumerate(reader, start=2):
        if None in r or any(v is None for v in r.values()):
            raise DualadError(f"{path}: line {i}: row has the wrong number of fields")
        rows[row_key(r)] = dict(r)
    return list(rows.values())


# --------------------------------------------------------------------------- run.yaml


def _run_record(cfg: RunConfig, out: Path, resolved: ResolvedScenarios, planners: Sequence[str]) -> dict:
    rec = cfg.to_dict()
    rec.update({
        "out": str(out),
        "planners": list(planners),
        "scenarios": list(resolved.sources),
        "scenario_files": [str(f) for f in resolved.files],
        "suite_version": suite_version(),
        "package_version": dualad_cli.__version__,
        "python_version": platform.python_version(),
        "fingerprint": cfg.fingerprint(),
    })
    return rec


def _merge_run_record(old: dict, new: dict) -> dict:
    """A resumed run may widen the grid; run.yaml then lists the union of both."""
    merged = dict(new)
    for k in ("planners", "llms", "encoders", "modes", "scenarios", "scenario_files"):
        merged[k] = list(dict.fromkeys([*(old.get(k) or []), *(new.get(k) or [])]))
    return merged


def _check_resume(out: Path, cfg: RunConfig) -> dict | None:
    path = out / RUN_FILE
    if not path.is_file():
        return None
    try:
        old = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError:
        raise DualadError(f"{path}: not valid YAML; remove it or choose another --out") from None
    stored = dict(old.get("fingerprint") or {})
    now = cfg.fingerprint()
    # A folder written before a setting joined the fingerprint ran with that setting's default.
    for k, v in RunConfig().fingerprint().items():
        stored.setdefault(k, v)
    diffs = [f"{k}: stored {stored.get(k)!r}, now {v!r}" for k, v in now.items() if stored.get(k) != v]
    if diffs:
        raise DualadError(f"{path}: this folder holds a run with other settings ({'; '.join(diffs)}); "
                          "rerun with the stored settings to resume, or choose another --out")
    return old


# --------------------------------------------------------------------------- executors


def _init_worker(parent_pid: int | None = None) -> None:
    """Pool worker start-up (spawn-safe): Ctrl-C is handled by the parent alone, which stops
    handing out jobs and keeps finished rows; the registry is imported once per process.

    The one-thread settings come from the parent's environment (see ``_run_pool``): by the time
    the initializer runs, unpickling it has imported numpy and its BLAS pool already exists.
    They are set here as well for any process a job starts."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update({k: "1" for k in _THREAD_ENV})
    _exit_with_parent(parent_pid)
    from dualad_cli.planners.base import planner_names

    planner_names()


#: How often a pool worker checks that the process that started it is still alive (s).
PARENT_POLL_S = 0.5


def _exit_with_parent(parent_pid: int | None = None) -> None:
    """End this worker soon after its parent dies (SIGKILL, a crash, SIGTERM without a
    handler): a daemon thread polls the parent pid and exits the process when it changes
    (the worker was re-parented). Without it, orphaned workers would run their queued jobs
    into a results file nobody reads, and hold the CPU. ``parent_pid`` comes from the parent
    itself: a worker still starting up when its parent died is re-parented already."""
    import threading

    parent = parent_pid if parent_pid is not None else os.getppid()
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="dualad-parent-watch", daemon=True).start()


@contextlib.contextmanager
def _results_lock(out: Path) -> Iterator[None]:
    """An exclusive lock on the results folder for the whole run (``out/.lock``).

    Two runs into one folder would rewrite results.csv under each other and lose rows; the
    second one is refused instead. The kernel drops the lock when the process dies, so a
    killed run never leaves the folder locked.
    """
    import fcntl

    path = out / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DualadError(f"{out}: another dualad run is writing to this results folder "
                              f"(it holds {path}); wait for it to finish or choose another "
                              "--out") from None
        yield
    finally:
        os.close(fd)


@contextlib.contextmanager
def _single_thread_env() -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in _THREAD_ENV}
    os.environ.update({k: "1" for k in _THREAD_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_serial(jobs: Sequence[Job], cfg: RunConfig, sink: Callable[[dict[str, str]], None]) -> None:
    for job in jobs:
        sink(run_job(job, cfg))


def _run_pool(jobs: Sequence[Job], cfg: RunConfig, workers: int,
              sink: Callable[[dict[str, str]], None], fn: Callable = run_job) -> None:
    """Process pool; at most ``2 * workers`` jobs in flight so Ctrl-C has little to cancel.

    Workers inherit one-thread BLAS/OpenMP settings: a spawned worker imports numpy before any
    code of ours runs in it, and the pool starts (or restarts) workers on demand while jobs are
    submitted, so the parent's environment holds the settings for the whole life of the pool,
    then is restored.
    """
    with _single_thread_env():
        _run_pool_inner(jobs, cfg, workers, sink, fn)


def _run_pool_inner(jobs: Sequence[Job], cfg: RunConfig, workers: int,
                    sink: Callable[[dict[str, str]], None], fn: Callable) -> None:
    pending_jobs = list(reversed(jobs))
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                               initializer=_init_worker, initargs=(os.getpid(),))
    in_flight: set[Future] = set()
    try:
        while pending_jobs or in_flight:
            while pending_jobs and len(in_flight) < 2 * workers:
                in_flight.add(pool.submit(fn, pending_jobs.pop(), cfg))
            done, in_flight = wait(in_flight, return_when=FIRST_COMPLETED)
            for fut in done:
                sink(fut.result())
    except BrokenProcessPool:
        pool.shutdown(wait=False, cancel_futures=True)
        raise DualadError("a worker process died (out of memory or a crash in native code); "
                          "finished rows are kept, rerun with the same --out to resume") from None
    except BaseException:
        # Ctrl-C or any error: stop handing out work, keep the rows of jobs that finish.
        pool.shutdown(wait=True, cancel_futures=True)
        for fut in in_flight:
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                sink(fut.result())
        raise
    pool.shutdown(wait=True)


# --------------------------------------------------------------------------- the run


@dataclass
class RunResult:
    """What a run did. ``rows`` are all rows of results.csv (earlier invocations included)."""

    out_dir: Path
    rows: list[dict[str, str]]
    summary: tables.Summary
    jobs_total: int
    jobs_run: int
    jobs_skipped: int
    invalid: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    interrupted: bool = False
    #: The rows of this run's grid whose status is not ok (resumed rows included).
    failed_rows: list[dict[str, str]] = field(default_factory=list)


ProgressFn = Callable[[int, int, Mapping[str, str]], None]


def default_out_dir() -> Path:
    return Path("results") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def run_experiment(cfg: RunConfig, *, progress: ProgressFn | None = None,
                   on_start: Callable[[int, int], None] | None = None,
                   retry_failed: bool = False, allow_outside_set_paths: bool = False
                   ) -> RunResult:
    """Run the grid of ``cfg``; results go to ``cfg.out`` (see the module docstring).

    ``on_start(total, to_run)`` is called once the grid is known; ``progress(done, to_run, row)``
    after every finished job. Ctrl-C stops the run: finished rows and the summaries are written,
    and the result comes back with ``interrupted=True``.
    """
    from dualad_cli.planners.base import canonical_planner_spec, planner_names

    out = Path(cfg.out) if cfg.out else default_out_dir()
    if out.exists() and not out.is_dir():
        raise DualadError(f"--out {out}: is a file, not a results folder")
    cfg = replace(cfg, out=str(out))
    registered = planner_names()
    planners = cfg.planners or registered
    unknown = [p for p in planners if p.split(":")[0].strip() not in registered]
    if unknown:
        raise DualadError(f"--planners: unknown planner(s) {', '.join(unknown)}; "
                          f"registered: {', '.join(registered)}")
    try:  # planner specs with options (idm:extend_route=true) name their variant canonically
        planners = tuple(dict.fromkeys(canonical_planner_spec(p) for p in planners))
    except DualadError as exc:
        raise DualadError(f"--planners: {exc}") from None
    old = _check_resume(out, cfg)
    check_settings(cfg)
    if cfg.executor == "ray":
        from dualad_cli.experiment.ray_executor import import_ray

        import_ray()  # a missing Ray is reported before anything is written
    resolved = resolve_scenarios(cfg.scenarios, allow_outside=allow_outside_set_paths)
    digests = {n: set_names.members_digest(m) for n, m in resolved.set_members.items()
               if n != set_names.NO_SET}
    set_names.check_resume(old, digests, out / RUN_FILE)
    scenarios, invalid = scan_scenarios(resolved)
    if not scenarios:
        raise DualadError("no valid scenarios to run" + (f" ({len(invalid)} invalid)" if invalid else ""))
    jobs = shards.select(plan_jobs(cfg, scenarios, planners), shards.parse_shard(cfg.shard))
    save = rollout_store.should_save(cfg.save_rollouts, len(jobs))
    if save:
        jobs = [replace(j, rollout_file=str(rollout_store.rollout_path(out, j.key))) for j in jobs]

    out.mkdir(parents=True, exist_ok=True)
    with _results_lock(out):
        return _run_locked(cfg, out, old, resolved, scenarios, digests, jobs, planners, invalid,
                           save, progress, on_start, retry_failed)


def _run_locked(cfg: RunConfig, out: Path, old: dict | None, resolved: ResolvedScenarios,
                scenarios: Sequence[ScenarioInfo], digests: Mapping[str, str], jobs: list[Job],
                planners: Sequence[str], invalid: list[str], save: bool,
                progress: ProgressFn | None, on_start: Callable[[int, int], None] | None,
                retry_failed: bool) -> RunResult:
    """The part of ``run_experiment`` that writes into ``out`` (under its lock)."""
    if old is None and (out / RUN_FILE).is_file():
        old = _check_resume(out, cfg)  # a run that finished while this one waited
    record = _run_record(cfg, out, resolved, planners)
    if old is not None:
        record = _merge_run_record(old, record)
    record = set_names.record_sets(record, old, digests)
    record["rollouts_saved"] = save
    (out / RUN_FILE).write_text(yaml.safe_dump(record, sort_keys=False), encoding="utf-8")

    store = ResultsStore(out / RESULTS_FILE, first_columns=(set_names.SETS_COLUMN, *metric_names()))
    # Rows of earlier invocations gain the sets of this one that hold their scenario.
    store.update_column(set_names.SETS_COLUMN, set_names.relabel(
        store.rows, {s.id: s.sets for s in scenarios}, record["sets"]))
    if retry_failed:
        store.drop(store.failed() & {j.key for j in jobs})
    done_keys = store.finished()
    todo = [j for j in jobs if j.key not in done_keys]
    if on_start is not None:
        on_start(len(jobs), len(todo))

    count = 0

    def sink(row: dict[str, str]) -> None:
        nonlocal count
        store.append(row)
        count += 1
        if progress is not None:
            progress(count, len(todo), row)

    interrupted = False
    workers = min(cfg.resolved_workers, max(1, len(todo)))
    # The embedded model's llama.cpp threads: cores // workers, read by each worker (docs/llm.md).
    configure_workers(workers)
    try:
        if cfg.executor == "ray" and todo:
            from dualad_cli.experiment.ray_executor import run_ray

            run_ray(todo, cfg, sink)
        elif workers == 1:
            _run_serial(todo, cfg, sink)
        else:
            _run_pool(todo, cfg, workers, sink)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        rows = store.all_rows()
        store.close()
        summary = tables.write_summaries(rows, out)
    grid = {j.key for j in jobs}
    failed_rows = [r for r in rows if row_key(r) in grid and is_failed(r)]
    return RunResult(out, rows, summary, len(jobs), count, len(jobs) - len(todo), invalid,
                     list(resolved.missing), interrupted, failed_rows)
