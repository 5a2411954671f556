"""`dualad run`: closed-loop jobs over a scenario set, results and score tables into a folder."""

from __future__ import annotations

import contextlib
import inspect
import time
from pathlib import Path
from typing import Iterator, Mapping, Optional

import typer
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, Task,
                           TextColumn, TimeElapsedColumn, TimeRemainingColumn)
from rich.text import Text

from dualad_cli.cli.common import cli_errors, err, print_table
from dualad_cli.cli.options import overrides, setting_parameters
from dualad_cli.experiment.config import RunConfig, load_experiment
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
    *,
    config: Optional[Path] = typer.Option(None, help="Experiment YAML file; flags override its settings."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="On resume, run failed jobs again."),
    allow_outside_set_paths: bool = typer.Option(
        False, "--allow-outside-set-paths",
        help="Let set files name scenario files outside their own folder (absolute or ../ paths); only for set files you trust."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress on stderr (a bar on a terminal, plain lines in a log)."),
    allow_failures: bool = typer.Option(False, "--allow-failures", help="Exit 0 even when jobs failed."),
    **settings: object,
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
    cfg = base.with_overrides(**overrides(settings))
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


# The setting options (``--planners``, ``--llm``, ``--temperature``, ...) come from the settings
# (``cli/options.py``); the options above are about this invocation, not the experiment.
_fixed = list(inspect.signature(run, eval_str=True).parameters.values())
run.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
    [_fixed[0], *setting_parameters(), *_fixed[1:-1]], return_annotation=None)


def register(app: typer.Typer) -> None:
    """Add ``run`` to the app."""
    app.command("run")(cli_errors(run))
