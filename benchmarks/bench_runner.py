"""Runner throughput: jobs per second with 1 and 2 worker processes on the default suite.

Target (project): a job (rollout + metrics, IDM-class planner) well under a second on one core,
and 2 workers close to twice the rate of 1 (jobs are independent; the pool's start-up, spawn
and import, is paid once per worker).

Run: ``python -m benchmarks.bench_runner [--scenarios N] [--planners idm,log-replay]``. Prints the
scan time (what a run reads of every file before its first job: the header, ``experiment.scan``),
jobs/s and the mean runtime_s of a job per worker count.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.runner import run_experiment, scan_scenarios
from dualad_cli.experiment.scenario_sets import resolve_scenarios
from dualad_cli.scenario.synth import ensure_default_suite

#: First N scenarios of the suite: enough jobs to amortise the pool start-up, short enough for
#: a shared machine.
DEFAULT_SCENARIOS = 12


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=DEFAULT_SCENARIOS)
    ap.add_argument("--planners", default="idm,log-replay")
    ap.add_argument("--workers", default="1,2")
    args = ap.parse_args()

    suite = ensure_default_suite()
    files = resolve_scenarios([suite]).files[: args.scenarios]
    t0 = time.perf_counter()
    infos, invalid = scan_scenarios(resolve_scenarios([str(f) for f in files]))
    scan = time.perf_counter() - t0
    print(f"suite {suite}: {len(infos)} scenarios, {len(invalid)} invalid; "
          f"scan {scan * 1000 / max(1, len(infos)):.1f} ms per file")
    planners = tuple(p for p in args.planners.split(",") if p)
    for workers in (int(w) for w in args.workers.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = RunConfig(scenarios=tuple(str(f) for f in files), planners=planners,
                            workers=workers, out=str(Path(tmp) / "run"))
            t0 = time.perf_counter()
            res = run_experiment(cfg)
            wall = time.perf_counter() - t0
        runtimes = [float(r["runtime_s"]) for r in res.rows]
        failed = sum(r["status"] != "ok" for r in res.rows)
        print(f"workers={workers}: {res.jobs_run} jobs in {wall:.1f} s = {res.jobs_run / wall:.2f} jobs/s; "
              f"mean job runtime {sum(runtimes) / len(runtimes):.3f} s; failed {failed}")


if __name__ == "__main__":
    main()
