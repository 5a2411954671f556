"""`dualad run`: closed-loop jobs over a scenario set, results and score tables into a folder."""

from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import Iterator, Mapping, Optional

import typer
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, Task,
                           TextColumn, TimeElapsedColumn, TimeRemainingColumn)
from rich.text import Text

from dualad_cli.cli.common import cli_errors, err, print_table
from dualad_cli.experiment.config import (PROVIDER_DEFAULT, RunConfig, coerce_setting,
                                          load_experiment, split_list)
from dualad_cli.experiment.failures import failure_lines
from dualad_cli.experiment.runner import RunResult, run_experiment
from dualad_cli.experiment.tables import rich_table

#: Exit code of a run that finished with failed jobs (a job without a model answer is one);
#: ``--allow-failures`` gives 0 instead.
EXIT_JOBS_FAILED = 3
#: Exit code of a run stopped with Ctrl-C (128 + SIGINT, the shell convention).
EXIT_INTERRUPTED = 130
#: Seconds between two plain progress lines when stderr is not a terminal (a CI log).
PLAIN_PROGRESS_INTERVAL_S = 15.0


class RateColumn(ProgressColumn):
    """Finished jobs per second."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        return Text("- jobs/s" if speed is None else f"{speed:.2f} jobs/s", style="progress.data.speed")


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class PlainProgress:
    """Progress as plain lines for a log (stderr is not a terminal): jobs done/total, rate,
    elapsed time and ETA, at most one line per ``interval_s`` plus the last job's line."""

    def __init__(self, interval_s: float = PLAIN_PROGRESS_INTERVAL_S,
                 clock=time.monotonic, emit=None):
        self.interval_s = interval_s
        self.clock = clock
        self.emit = emit or (lambda line: err.print(line, markup=False, highlight=False,
                                                    soft_wrap=True))
        self._t0 = 0.0
        self._last = -float("inf")

    def on_start(self, total: int, to_run: int) -> None:
        if total != to_run:
            self.emit(f"resuming: {total - to_run} of {total} jobs already done")
        self.emit(f"running {to_run} jobs")
        self._t0 = self.clock()
        self._last = self._t0

    def progress(self, done: int, to_run: int, row: Mapping[str, str]) -> None:
        now = self.clock()
        if done < to_run and now - self._last < self.interval_s:
            return
        self._last = now
        elapsed = now - self._t0
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = _clock((to_run - done) / rate) if rate > 0 else "-"
        pct = 100.0 * done / to_run if to_run else 100.0
        self.emit(f"jobs {done}/{to_run} ({pct:.0f}%), {rate:.2f} jobs/s, "
                  f"elapsed {_clock(elapsed)}, ETA {eta}")


@contextlib.contextmanager
def job_progress(enabled: bool = True) -> Iterator[dict]:
    """Progress on stderr: a rich bar on a terminal, plain lines in a log; yields the
    ``on_start`` / ``progress`` callbacks."""
    if not enabled:
        yield {}
        return
    if not err.is_terminal:
        plain = PlainProgress()
        yield {"on_start": plain.on_start, "progress": plain.progress}
        return
    bar = Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                   MofNCompleteColumn(), RateColumn(), TimeElapsedColumn(), TextColumn("left"),
                   TimeRemainingColumn(), console=err, transient=False)
    state: dict[str, object] = {}

    def on_start(total: int, to_run: int) -> None:
        if total != to_run:
            err.print(f"resuming: {total - to_run} of {total} jobs already done", highlight=False)
        state["task"] = bar.add_task("jobs", total=to_run)

    def progress(done: int, to_run: int, row: Mapping[str, str]) -> None:
        bar.update(state["task"], completed=done)  # type: ignore[arg-type]

    with bar:
        yield {"on_start": on_start, "progress": progress}


def report_run(result: RunResult) -> None:
    """Print the score table (stdout) and what went wrong (stderr); failed jobs come last,
    grouped by reason, so the end of a CI log says why."""
    print_table(rich_table(result.summary))
    if result.invalid:
        err.print(f"skipped invalid scenario files ({len(result.invalid)} problems):", highlight=False)
        for msg in result.invalid:
            err.print(f"  {msg}", markup=False, highlight=False, soft_wrap=True)
    if result.missing:
        err.print(f"warning: {len(result.missing)} scenario ids of the set have no file: "
                  + ", ".join(result.missing), markup=False, highlight=False, soft_wrap=True)
    err.print(f"{result.jobs_run} jobs run, {result.jobs_skipped} already done; "
              f"results in {result.out_dir}", markup=False, highlight=False, soft_wrap=True)
    for line in failure_lines(result.failed_rows, total=result.jobs_total):
        err.print(line, markup=False, highlight=False, soft_wrap=True)


def describe(base: RunConfig, cfg: RunConfig, from_file: bool) -> RunConfig:
    """``cfg`` with a description that follows the grid that runs: when flags changed the
    experiment file's planners, models, encoders or modes, the file's description no longer
    says what ran, so the changes are appended to it."""
    if not from_file or not base.description:
        return cfg
    changed = [f"{key} {', '.join(str(getattr(v, 'value', v)) for v in getattr(cfg, key)) or 'all'}"
               for key in ("planners", "llms", "encoders", "modes")
               if getattr(cfg, key) != getattr(base, key)]
    if not changed:
        return cfg
    note = f" (run with {'; '.join(changed)})"
    return cfg.with_overrides(description=base.description + note)


def run(
    scenarios: Optional[list[str]] = typer.Option(
        None, "--scenarios", "-s",
        help="Scenario file, folder or set file (*.yaml); repeat for several. Default: the built-in suite."),
    planners: Optional[str] = typer.Option(
        None, help="Comma list of planners or planner specs such as idm:extend_route=true "
                   "(docs/planners.md; default: all registered)."),
    modes: Optional[str] = typer.Option(None, help="Comma list of modes: nr (NR-CLS), r (R-CLS). Default: nr,r."),
    controller: Optional[str] = typer.Option(None, help="Ego controller: lqr (nuPlan's two-stage) or perfect."),
    workers: Optional[int] = typer.Option(None, help="Worker processes (default: one per CPU); with --executor ray and a local instance, its CPUs."),
    executor: Optional[str] = typer.Option(None, help="Where jobs run: local (a process pool) or ray (docs/scale.md)."),
    ray_address: Optional[str] = typer.Option(None, help="With --executor ray: local (default, a private instance), auto (the running cluster) or host:port."),
    shard: Optional[str] = typer.Option(None, help="Run only shard I of N of the grid (I/N, e.g. 2/3); combine the folders with dualad merge."),
    out_dir: Optional[Path] = typer.Option(None, "--out", help="Results folder (default: results/<timestamp>); an existing one is resumed."),
    config: Optional[Path] = typer.Option(None, help="Experiment YAML file; flags override its settings."),
    llm: Optional[str] = typer.Option(None, help="Comma list of language models: none, local, rules, openai:<m>, zhipu:<m>, http://host:port/v1."),
    llm_model: Optional[str] = typer.Option(None, help="Model name passed to the provider."),
    encoder: Optional[str] = typer.Option(None, help="Comma list of scene encoders: paper, raw (ablation)."),
    parse: Optional[str] = typer.Option(None, help="Answer parser: faithful (DualAD's float()) or robust."),
    cache_mode: Optional[str] = typer.Option(None, help="LLM answer cache: use, refresh, off, only."),
    cache_dir: Optional[Path] = typer.Option(None, help="LLM answer cache folder."),
    prompt: Optional[str] = typer.Option(None, help="Question to the model: faithful (a bare number) or structured (JSON with a reason)."),
    trigger: Optional[str] = typer.Option(None, help="When to ask: always (every --every-n-steps) or danger (only with an agent in conflict)."),
    every_n_steps: Optional[int] = typer.Option(None, help="Ask the model every N planning steps (default 10 = 1 Hz)."),
    temperature: Optional[str] = typer.Option(None, help=f"Sampling temperature, or '{PROVIDER_DEFAULT}' to send none (default 0)."),
    max_tokens: Optional[str] = typer.Option(None, help=f"Answer length limit in tokens, or '{PROVIDER_DEFAULT}' (default: none sent)."),
    seed: Optional[str] = typer.Option(None, help=f"Sampling seed, or '{PROVIDER_DEFAULT}' to send none (default 0)."),
    paper_settings: Optional[bool] = typer.Option(None, "--paper-settings/--no-paper-settings", help="The paper's set-up: faithful parsing, provider-default temperature and seed (explicit flags still win)."),
    timeout_s: Optional[float] = typer.Option(None, "--timeout", help="Seconds per model request (default 60)."),
    max_concurrency: Optional[int] = typer.Option(None, help="Model requests in flight at once, across workers (default 4)."),
    requests_per_minute: Optional[float] = typer.Option(None, help="Model requests per minute, across workers (default unlimited)."),
    max_retries: Optional[int] = typer.Option(None, help="Retries of a failed model request (default 3)."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="On resume, run failed jobs again."),
    allow_outside_set_paths: bool = typer.Option(
        False, "--allow-outside-set-paths",
        help="Let set files name scenario files outside their own folder (absolute or ../ paths); only for set files you trust."),
    save_rollouts: Optional[bool] = typer.Option(
        None, "--save-rollouts/--no-save-rollouts",
        help="Save each job's rollout under DIR/rollouts (for `dualad plot`). Default: on for "
             "grids of at most 300 jobs, off beyond."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress on stderr (a bar on a terminal, plain lines in a log)."),
    allow_failures: bool = typer.Option(False, "--allow-failures", help="Exit 0 even when jobs failed."),
) -> None:
    """Run closed-loop jobs (scenario x planner x llm x mode) and write the score tables.

    Writes DIR/results.csv as jobs finish, then DIR/summary.csv, DIR/summary.md and
    DIR/run.yaml; rerunning with the same --out resumes, and --config DIR/run.yaml replays
    a recorded run.

    Exit codes: 0 every job ok; 1 bad input or settings (nothing ran, or the run could not
    go on); 2 usage error; 3 some jobs failed, a model row without any model answer
    included (0 with --allow-failures); 130 interrupted (finished rows kept).
    """
    base = load_experiment(config) if config is not None else RunConfig()
    for flag, text in (("--planners", planners), ("--modes", modes), ("--llm", llm),
                       ("--encoder", encoder)):
        if text is not None and not split_list(text):
            raise typer.BadParameter("names nothing (leave the option out for the default)",
                                     param_hint=flag)

    def decoding(flag: str, text: Optional[str], kind: str):
        return None if text is None else coerce_setting(flag.replace("-", "_"), text, kind, f"--{flag}")

    cfg = base.with_overrides(
        scenarios=scenarios or None, planners=split_list(planners), modes=split_list(modes),
        controller=controller, workers=workers, executor=executor, ray_address=ray_address,
        shard=shard, out=None if out_dir is None else str(out_dir),
        llms=split_list(llm), llm_model=llm_model, encoders=split_list(encoder), parse=parse,
        cache_mode=cache_mode, cache_dir=None if cache_dir is None else str(cache_dir),
        prompt=prompt, trigger=trigger, every_n_steps=every_n_steps,
        temperature=decoding("temperature", temperature, "decoding-float"),
        max_tokens=decoding("max-tokens", max_tokens, "decoding-int"),
        seed=decoding("seed", seed, "decoding-int"),
        paper_settings=paper_settings, timeout_s=timeout_s, max_concurrency=max_concurrency,
        requests_per_minute=requests_per_minute, max_retries=max_retries,
        save_rollouts=save_rollouts,
    )
    cfg = describe(base, cfg, from_file=config is not None)
    with job_progress(progress) as callbacks:
        result = run_experiment(cfg, retry_failed=retry_failed,
                                allow_outside_set_paths=allow_outside_set_paths, **callbacks)
    report_run(result)
    if result.interrupted:
        err.print(f"interrupted: finished rows kept; rerun with --out {result.out_dir} to resume",
                  markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(EXIT_INTERRUPTED)
    if result.failed_rows and not allow_failures:
        err.print(f"exit {EXIT_JOBS_FAILED}: {len(result.failed_rows)} of {result.jobs_total} "
                  "jobs failed (--allow-failures exits 0)", markup=False, highlight=False,
                  soft_wrap=True)
        raise typer.Exit(EXIT_JOBS_FAILED)


def register(app: typer.Typer) -> None:
    """Add ``run`` to the app."""
    app.command("run")(cli_errors(run))
