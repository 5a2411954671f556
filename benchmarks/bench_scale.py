"""Scale-out: jobs per second of the local pool and of Ray with the same workers, Ray's cost
per job, and the scan of many scenario files (serial and in parallel).

Run: ``python -m benchmarks.bench_scale [--scenarios N] [--planners log-replay] [--workers 2]
[--scan-files 200]``. Prints, with the load average beside each figure:

- ``local`` and ``ray``: wall time, jobs/s and mean ``runtime_s`` of the same grid (every job
  run, no resume), Ray's instance start-up apart, cold (new worker processes) and warm;
- per-job cost of each executor with a no-op job function: (T(400 jobs) - T(40 jobs)) / 360,
  start-up excluded; Ray's overhead per job = Ray's cost - the local pool's;
- ``scan``: ``experiment.scan.check_files`` over ``--scan-files`` copies of suite files, in
  this process and in a pool of ``--workers`` (CPU time per file for the serial scan).

The scaling model for N nodes of C cores (docs/scale.md) follows from these: a grid of J jobs
of mean CPU time t takes about J * (t + o) / (N * C) + s, where o is Ray's per-job overhead and
s the one-time start-up (instance or cluster join, worker processes, imports); the driver stores
rows at thousands per second, so it is not the limit below some 100 nodes.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # a loopback-only instance


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def _grid_run(files, planners, workers, executor, out):
    from dualad_cli.experiment.config import RunConfig
    from dualad_cli.experiment.runner import run_experiment

    cfg = RunConfig(scenarios=tuple(str(f) for f in files), planners=planners, workers=workers,
                    out=str(out), executor=executor, save_rollouts=False)
    t0 = time.perf_counter()
    res = run_experiment(cfg)
    wall = time.perf_counter() - t0
    runtimes = [float(r["runtime_s"]) for r in res.rows]
    return res, wall, sum(runtimes) / max(1, len(runtimes))


def noop_job(job, cfg, resources) -> dict[str, str]:
    """A job function that does nothing: what remains is the executor's own cost per job."""
    return {"scenario_id": job.scenario_id, "planner": job.planner, "llm": job.llm,
            "encoder": job.encoder, "mode": job.mode.value, "status": "ok"}


def _per_job_cost(make_executor, workers: int, small: int = 40, large: int = 400) -> float:
    """Seconds per job of an executor beyond its start-up: (T(large) - T(small)) / (large - small)
    no-op jobs, each run on a fresh executor."""
    from dualad_cli.experiment.config import RunConfig
    from dualad_cli.experiment.grid import Job
    from dualad_cli.sim.state import Mode

    cfg = RunConfig(workers=workers)
    times = []
    for n in (small, large):
        jobs = [Job("x.json", f"s{i}", "t", "idm", "none", "none", Mode.REACTIVE) for i in range(n)]
        t0 = time.perf_counter()
        rows = list(make_executor().run(jobs, cfg))
        times.append(time.perf_counter() - t0)
        assert len(rows) == n
    return (times[1] - times[0]) / (large - small)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=12)
    ap.add_argument("--planners", default="log-replay,idm")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scan-files", type=int, default=200)
    args = ap.parse_args()

    from dualad_cli.experiment.scan import check_files
    from dualad_cli.experiment.scenario_sets import resolve_scenarios
    from dualad_cli.scenario.synth import ensure_default_suite

    suite = ensure_default_suite()
    files = resolve_scenarios([suite]).files[: args.scenarios]
    planners = tuple(p for p in args.planners.split(",") if p)

    with tempfile.TemporaryDirectory() as tmp:
        # Scan: copies of the suite's files (ids repeat; check_files does not mind).
        src = resolve_scenarios([suite]).files
        scan_dir = Path(tmp) / "scan"
        scan_dir.mkdir()
        copies = []
        for i in range(args.scan_files):
            f = Path(src[i % len(src)])
            dst = scan_dir / f"{i:05d}-{f.name}"
            shutil.copyfile(f, dst)
            copies.append(dst)
        if copies:  # --scan-files 0 leaves the scan out
            t0, c0 = time.perf_counter(), time.process_time()
            check_files(copies, 1)
            serial, serial_cpu = time.perf_counter() - t0, time.process_time() - c0
            print(f"scan serial: {len(copies)} files in {serial:.2f} s "
                  f"({serial_cpu * 1000 / len(copies):.1f} ms CPU per file); {_load()}", flush=True)
            t0 = time.perf_counter()
            check_files(copies, args.workers)
            par = time.perf_counter() - t0
            print(f"scan in {args.workers} processes: {par:.2f} s ({serial / par:.2f}x); "
                  f"1,000 files ~ {par / len(copies) * 1000:.0f} s; {_load()}", flush=True)

        local, local_wall, local_job = _grid_run(files, planners, args.workers, "local",
                                                 Path(tmp) / "local")
        print(f"local pool, {args.workers} workers: {local.jobs_run} jobs in {local_wall:.1f} s = "
              f"{local.jobs_run / local_wall:.2f} jobs/s; mean job {local_job:.3f} s; {_load()}",
              flush=True)

        from dualad_cli.experiment.executors import LocalPool

        pool_cost = _per_job_cost(lambda: LocalPool(args.workers, noop_job), args.workers)
        print(f"local pool per-job cost (no-op jobs): {pool_cost * 1000:.2f} ms; {_load()}",
              flush=True)

        import ray

        from dualad_cli.experiment.ray_executor import RayExecutor

        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers need no path
        t0 = time.perf_counter()
        ray.init(address="local", num_cpus=args.workers, include_dashboard=False,
                 object_store_memory=128 * 1024 * 1024, log_to_driver=False)
        start = time.perf_counter() - t0
        try:
            res, wall, job = _grid_run(files, planners, args.workers, "ray", Path(tmp) / "ray")
            # A second grid on the warm instance: worker processes exist and have imported us.
            res2, wall2, job2 = _grid_run(files, planners, args.workers, "ray", Path(tmp) / "ray2")
            ray_cost = _per_job_cost(lambda: RayExecutor(None, args.workers, noop_job), args.workers)
        finally:
            ray.shutdown()
        print(f"ray start-up (local instance, {args.workers} CPUs): {start:.1f} s; {_load()}")
        print(f"ray, {args.workers} workers, cold: {res.jobs_run} jobs in {wall:.1f} s = "
              f"{res.jobs_run / wall:.2f} jobs/s; mean job {job:.3f} s; {_load()}")
        print(f"ray, {args.workers} workers, warm: {res2.jobs_run} jobs in {wall2:.1f} s = "
              f"{res2.jobs_run / wall2:.2f} jobs/s; mean job {job2:.3f} s; {_load()}")
        print(f"ray per-job cost (no-op jobs, warm instance): {ray_cost * 1000:.2f} ms; Ray's "
              f"overhead beyond the local pool: {(ray_cost - pool_cost) * 1000:.2f} ms per job; "
              f"{_load()}")


if __name__ == "__main__":
    main()
