"""What saving rollouts costs a run: CPU time of jobs with and without ``--save-rollouts``.

Target (issue): saving adds at most 10 % to a default run's time. A default run is every
registered planner on the built-in suite in both modes; here the first N scenarios of that suite,
idm and log-replay (the fastest planners, so the largest relative cost), with and without the
rules advisor, both modes. Each job is run twice through the runner's own job function, once
saving its rollout and once not, alternating, and timed in process CPU time (``time.process_time``),
which a busy shared machine disturbs less than wall time (it still does: the CPU time of the
saves alone is printed too); which of the two runs goes first
alternates. Also prints the mean file size.

Run: ``python -m benchmarks.bench_rollout_store [--scenarios N] [--planners idm,log-replay]``.
"""

from __future__ import annotations

import os

# As in the runner's pool workers: one BLAS thread per process. With the default thread pool,
# idle BLAS threads spinning after a call are billed to the process's CPU time and made the
# saving runs look 40 % dearer than they are (the saves themselves cost 2 %). Set before numpy
# loads its BLAS.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from dualad_cli.experiment import rollout_store
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.rollout_store import rollout_path
from dualad_cli.experiment.runner import plan_jobs, run_job, scan_scenarios
from dualad_cli.reasoning.resources import WorkerResources
from dualad_cli.experiment.scenario_sets import resolve_scenarios
from dualad_cli.scenario.synth import ensure_default_suite

DEFAULT_SCENARIOS = 4
TARGET = 0.10


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=DEFAULT_SCENARIOS)
    ap.add_argument("--planners", default="idm,log-replay")
    args = ap.parse_args()
    files = resolve_scenarios([ensure_default_suite()]).files[: args.scenarios]
    infos, _ = scan_scenarios(resolve_scenarios([str(f) for f in files]))
    cfg = RunConfig(planners=tuple(args.planners.split(",")), llms=("none", "rules"), workers=1)
    jobs = plan_jobs(cfg, infos, cfg.planners)
    plain = saving = 0.0
    sizes = []
    # The save itself, timed inside the saving runs: robust where whole-job A/B is noisy.
    save_cpu = [0.0]
    real_save = rollout_store.save_rollout

    def timed_save(*a, **kw):
        t = time.process_time()
        try:
            return real_save(*a, **kw)
        finally:
            save_cpu[0] += time.process_time() - t

    rollout_store.save_rollout = timed_save
    with tempfile.TemporaryDirectory() as tmp, WorkerResources() as resources:
        run_job(jobs[0], cfg, resources)  # imports and caches out of the timing
        for i, job in enumerate(jobs):
            path = rollout_path(tmp, job.key)
            # Alternate which run goes first, so warm caches favour neither.
            order = (False, True) if i % 2 == 0 else (True, False)
            for save in order:
                t0 = time.process_time()
                row = run_job(replace(job, rollout_file=str(path)) if save else job, cfg, resources)
                dt = time.process_time() - t0
                assert row["status"] == "ok", row["failure_reason"]
                if save:
                    saving += dt
                    sizes.append(Path(path).stat().st_size)
                else:
                    plain += dt
    extra = saving / plain - 1.0
    print(f"{len(jobs)} jobs ({args.planners}; none, rules; nr, r): CPU {plain:.2f} s without "
          f"saving, {saving:.2f} s saving = {100 * extra:+.1f} % (target <= {100 * TARGET:.0f} %); "
          f"mean file {sum(sizes) / len(sizes) / 1024:.1f} kB; the saves alone: {save_cpu[0]:.2f} s "
          f"= {100 * save_cpu[0] / plain:.1f} % of the jobs' CPU")


if __name__ == "__main__":
    main()
