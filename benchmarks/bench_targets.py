"""Every target of the issue "Speed, round 2" with its figure and OK / MISS.

Figures are process CPU times (best of a few repeats), the machine being shared: the load
average is printed before and after, and on a loaded machine every figure is an upper bound.

* per planning step (``plan`` alone, median over a closed-loop rollout of the 4-lane, 50-agent
  scene of ``bench_planners``): PDM-Closed <= 10 ms, Frenetix-style <= 3 ms (810 samples),
  Lattice-IDM <= 2 ms;
* scoring one 150-sample rollout (``bench_metrics``'s 50-agent rollout) <= 20 ms, with the
  scenario's MapIndex warm as a worker keeps it for its jobs of the scenario;
* an IDM job, planner set-up + rollout (LQR, non-reactive) + score, on the 50-agent scene of
  the step targets <= 50 ms, with the scenario's MapIndex shared as a worker shares it (the
  figure also shows the rollout and the score apart, and the first job of a scenario in a
  worker, which builds the MapIndex: its map polygons and the expert's route);
* the embedded model: threads per worker = cores // workers (at least 1) (``bench_local_model``
  measures answers per second);
* scanning (load + validate) 1,000 scenario files "in seconds" (here: <= 5 s), extrapolated from
  the first files of the default suite;
* the default run (``make run``: every planner x 2 modes x the default suite, 2 workers) <= 60 s
  wall. Estimated from one non-reactive job per planner on each of a few suite scenarios:
  jobs x mean CPU per job / 2 workers (``--default-run`` runs the real thing, ~10 min here).

Run: ``python -m benchmarks.bench_targets [--default-run]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from benchmarks.bench_planners import Timed, busy_road
from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.base import PlannerContext, build_planner, planner_names
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode

CLOCK = time.process_time
#: Planner -> (target ms per step, rollouts to take the best of).
STEP_TARGETS = {"pdm-closed": (10.0, 1), "frenetix": (3.0, 2), "lattice-idm": (2.0, 3)}
SCORE_TARGET_MS = 20.0
IDM_JOB_TARGET_MS = 50.0
SCAN_TARGET_S = 5.0
DEFAULT_RUN_TARGET_S = 60.0
DEFAULT_RUN_WORKERS = 2
#: Suite scenarios per planner behind the default-run estimate.
ESTIMATE_SCENARIOS = 3


def load() -> str:
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def verdict(ok: bool) -> str:
    return "OK" if ok else "MISS"


def step_ms(name: str, scene, mi: MapIndex, repeats: int) -> float:
    """Median CPU ms of one ``plan`` call after the first (set-up) one; best of ``repeats``."""
    best = float("inf")
    for _ in range(repeats):
        timed = Timed(build_planner(name, PlannerContext(scene, mi)))
        rollout(scene, timed, mode=Mode.NON_REACTIVE, map_index=mi)
        best = min(best, 1e3 * statistics.median(timed.calls[1:]))
    return best


def best_cpu_ms(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        c0 = CLOCK()
        fn()
        best = min(best, 1e3 * (CLOCK() - c0))
    return best


def default_suite_files() -> list[Path]:
    from dualad_cli.experiment.scenario_sets import resolve_scenarios
    from dualad_cli.scenario.synth import ensure_default_suite

    return list(resolve_scenarios([ensure_default_suite()]).files)


def scan_seconds_per_1000(files: list[Path]) -> float:
    from dualad_cli.experiment.runner import scan_scenarios
    from dualad_cli.experiment.scenario_sets import resolve_scenarios

    some = files[:8]
    c0 = time.perf_counter()
    scan_scenarios(resolve_scenarios([str(f) for f in some]))
    return (time.perf_counter() - c0) / len(some) * 1000


def default_run_estimate(files: list[Path], count: int) -> tuple[float, int]:
    """Estimated wall s of the default run on DEFAULT_RUN_WORKERS free cores, and its job count."""
    from dualad_cli.scenario.io import load_scenario

    names = planner_names()
    per_job = []
    for path in files[:max(1, count)]:
        sc = load_scenario(path)
        mi = MapIndex(sc.map)
        for name in names:
            c0 = CLOCK()
            r = rollout(sc, build_planner(name, PlannerContext(sc, mi)), mode=Mode.NON_REACTIVE,
                        map_index=mi)
            score_rollout(r, mi)
            per_job.append(CLOCK() - c0)
    jobs = len(files) * len(names) * 2
    return jobs * statistics.fmean(per_job) / DEFAULT_RUN_WORKERS, jobs


def default_run_wall() -> float:
    """Wall s of the real default run (``bench_default_run``, which also gives the shares)."""
    from benchmarks.bench_default_run import run_default_grid

    return run_default_grid(DEFAULT_RUN_WORKERS)[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--default-run", action="store_true", help="run the default grid (slow)")
    ap.add_argument("--estimate-scenarios", type=int, default=ESTIMATE_SCENARIOS,
                    help="suite scenarios behind the default-run estimate")
    args = ap.parse_args()
    print(f"load average (1, 5, 15 min): {load()}")
    rows: list[tuple[str, str, str, bool]] = []

    class Rows(list):
        """Prints each row as it is measured (a long run shows progress), the table at the end."""

        def append(self, row):
            super().append(row)
            print(f"  {row[0]}: {row[1]} ({row[2]}) {verdict(row[3])}", flush=True)

    rows = Rows()
    scene = busy_road()
    mi = MapIndex(scene.map)
    for name, (target, repeats) in STEP_TARGETS.items():
        ms = step_ms(name, scene, mi, repeats)
        rows.append((f"{name} per planning step (50 agents)", f"{ms:.2f} ms", f"<= {target:g} ms",
                     ms <= target))

    from benchmarks.bench_metrics import bench_rollout

    r = bench_rollout()
    rmi = MapIndex(r.scenario.map)
    score_rollout(r, rmi)  # warm-up: the worker's MapIndex (map polygons, the expert's progress)
    ms = best_cpu_ms(lambda: score_rollout(r, rmi), 5)
    rows.append(("scoring per job (150 samples, 50 agents)", f"{ms:.1f} ms",
                 f"<= {SCORE_TARGET_MS:g} ms", ms <= SCORE_TARGET_MS))

    # The IDM job as a run's worker does it: the scenario's MapIndex (its map polygons, the
    # expert's route and progress) is loaded once per worker and shared by its jobs of the
    # scenario (experiment/loaded.py), so the job pays the planner's set-up, the rollout and the
    # score. The first job of a scenario in a worker also pays the MapIndex: shown apart.
    shared = MapIndex(scene.map)

    def idm_rollout(jmi):
        return rollout(scene, build_planner("idm", PlannerContext(scene, jmi)),
                       mode=Mode.NON_REACTIVE, map_index=jmi)

    def idm_job(jmi):
        score_rollout(idm_rollout(jmi), jmi)

    idm_job(shared)  # warm-up (imports, numba kernels, the scenario's shared MapIndex)
    ms = best_cpu_ms(lambda: idm_job(shared), 3)
    cold_ms = best_cpu_ms(lambda: idm_job(MapIndex(scene.map)), 3)
    roll_ms = best_cpu_ms(lambda: idm_rollout(shared), 3)
    ro = idm_rollout(shared)
    score_ms = best_cpu_ms(lambda: score_rollout(ro, shared), 3)
    rows.append(("IDM job: rollout + score (50 agents, the worker's MapIndex)",
                 f"{ms:.1f} ms ({roll_ms:.0f} + {score_ms:.0f}; first of a scenario {cold_ms:.0f})",
                 f"<= {IDM_JOB_TARGET_MS:g} ms", ms <= IDM_JOB_TARGET_MS))

    from dualad_cli.reasoning.local import LocalSettings, available_cores, threads_per_worker

    cores = available_cores()
    split = [threads_per_worker(w, cores) for w in (1, 2)]
    ok = LocalSettings().n_threads is None and all(
        t == max(1, cores // w) for t, w in zip(split, (1, 2)))
    rows.append(("local model threads per worker, 1 / 2 workers", f"{split[0]} / {split[1]}",
                 f"cores // workers ({cores} cores)", ok))

    files = default_suite_files()
    s = scan_seconds_per_1000(files)
    rows.append(("scan 1,000 scenario files before the first job", f"{s:.1f} s (extrapolated)",
                 f"<= {SCAN_TARGET_S:g} s", s <= SCAN_TARGET_S))
    if args.default_run:
        wall = default_run_wall()
        rows.append((f"default run, {DEFAULT_RUN_WORKERS} workers", f"{wall:.0f} s wall",
                     f"<= {DEFAULT_RUN_TARGET_S:g} s", wall <= DEFAULT_RUN_TARGET_S))
    else:
        est, jobs = default_run_estimate(files, args.estimate_scenarios)
        rows.append((f"default run, {jobs} jobs, {DEFAULT_RUN_WORKERS} workers",
                     f"{est:.0f} s (estimate)", f"<= {DEFAULT_RUN_TARGET_S:g} s",
                     est <= DEFAULT_RUN_TARGET_S))

    width = max(len(r[0]) for r in rows)
    print(f"\n{'target':<{width}}  {'figure':>22}  {'bound':<26} verdict")
    for label, figure, bound, ok in rows:
        print(f"{label:<{width}}  {figure:>22}  {bound:<26} {verdict(ok)}")
    print(f"\nload average (1, 5, 15 min): {load()} (CPU times; upper bounds on a loaded machine)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
