"""The default run (``make run``: every planner x both modes x the built-in suite, 2 workers):
wall time, CPU time and each planner's share of the job time.

It is the figure behind the "default run <= 60 s wall" target of ``bench_targets`` and the one
docs/scenarios.md quotes. The grid is run for real into a temporary folder (minutes on a
shared 2-core machine), so it is not part of ``python -m benchmarks``: run it on its own,
quietly, with ``nice``. Job times are the ``runtime_s`` column of ``results.csv`` (wall time per
job inside its worker); CPU time is this process plus its reaped workers. The load average is
printed before and after: on a loaded machine the figures are upper bounds, the shares solid.

Run: ``python -m benchmarks.bench_default_run [--workers 2] [--csv PATH] [--planners a,b]``
(``--planners``: a slice of the grid, e.g. ``log-replay,idm`` for the per-job cost outside the
heavy planners; the 60 s target is for the whole grid).
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

WORKERS = 2
TARGET_S = 60.0


def load() -> str:
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def cpu_seconds() -> float:
    """CPU seconds (user + system) of this process and of its reaped children."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def shares(rows: list[dict[str, str]]) -> dict[str, tuple[int, float, float, float]]:
    """Planner -> (jobs, total job s, median job s, share of all job time)."""
    per: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        per[r["planner"]].append(float(r["runtime_s"]))
    total = sum(sum(v) for v in per.values()) or 1.0
    return {p: (len(v), sum(v), statistics.median(v), sum(v) / total)
            for p, v in sorted(per.items(), key=lambda kv: -sum(kv[1]))}


def run_default_grid(workers: int = WORKERS, keep_csv: Path | None = None,
                     planners: tuple[str, ...] = ()
                     ) -> tuple[float, float, list[dict[str, str]], bool]:
    """Run the default grid (or its ``planners`` only) into a temporary folder: (wall s,
    CPU s, result rows, interrupted)."""
    from benchmarks.bench_targets import default_suite_files
    from dualad_cli.experiment.config import RunConfig
    from dualad_cli.experiment.runner import RESULTS_FILE, run_experiment

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        # The defaults of `dualad run` on the built-in suite (every planner, both modes, no llm).
        cfg = RunConfig(scenarios=tuple(str(f) for f in default_suite_files()),
                        planners=planners, workers=workers, out=str(out))
        c0, t0 = cpu_seconds(), time.perf_counter()
        result = run_experiment(cfg)
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        text = (out / RESULTS_FILE).read_text(encoding="utf-8")
    if keep_csv:
        keep_csv.write_text(text, encoding="utf-8")
    return wall, cpu, list(csv.DictReader(text.splitlines())), bool(getattr(result, "interrupted", False))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=WORKERS)
    ap.add_argument("--csv", type=Path, help="also keep the run's results.csv here")
    ap.add_argument("--planners", default="", help="comma list: run only these planners")
    args = ap.parse_args()
    planners = tuple(p for p in args.planners.split(",") if p)
    from dualad_cli.experiment import tables

    print(f"load average (1, 5, 15 min) before: {load()}", flush=True)
    wall, cpu, rows, interrupted = run_default_grid(args.workers, args.csv, planners)
    failed = [r for r in rows if r.get("status") != tables.STATUS_OK]
    print(f"load average (1, 5, 15 min) after:  {load()}")
    verdict = f"; target <= {TARGET_S:g} s wall: {'OK' if wall <= TARGET_S else 'MISS'}"
    print(f"\n{len(rows)} jobs ({len(failed)} failed), {args.workers} workers: {wall:.1f} s wall, "
          f"{cpu:.1f} CPU-s" + ("" if planners else verdict))
    print(f"\n{'planner':<14} {'jobs':>5} {'job s':>8} {'median s':>9} {'share':>6}")
    for planner, (n, tot, med, share) in shares(rows).items():
        print(f"{planner:<14} {n:>5} {tot:>8.1f} {med:>9.2f} {100 * share:>5.1f}%")
    return 1 if interrupted or failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
