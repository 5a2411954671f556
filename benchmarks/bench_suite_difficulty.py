"""How hard the built-in suite is in each mode: the share of scenarios below 50, per planner.

Generates a suite (default 132 scenarios, seed 0) into a temporary folder, runs every planner in
NR-CLS and R-CLS, and prints per planner and mode the mean score and the share of scenarios
scoring below 50, then the same per scenario type. Targets (issue: a suite that stays hard in
R-CLS): IDM below 50 on 20-40 % of the suite in both modes, PDM-Closed above IDM in both, log
replay >= 95 NR-CLS.

PDM-Closed costs seconds per job: on a shared 2-core machine run it once, or on a subset
(``--planners idm,log-replay`` to tune, ``--limit N`` for the first N scenarios).

Run: python -m benchmarks.bench_suite_difficulty [--count 132] [--seed 0]
     [--planners idm,pdm-closed,log-replay] [--types T1,T2] [--limit N] [--csv FILE]
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.io import load_scenario
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import SUITE_VERSION, generate_suite
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode

#: The paper's hard-scenario threshold (Hard-55 selects by IDM's R-CLS below it).
HARD = 50.0
MODES = (Mode.NON_REACTIVE, Mode.REACTIVE)


def score_all(files: list[Path], planners: list[str], modes=MODES, log=print) -> list[dict]:
    """One row per (scenario, planner, mode): type, score (0-100), runtime (s)."""
    rows = []
    for f in files:
        sc = load_scenario(f)
        index = MapIndex(sc.map)
        for planner in planners:
            for mode in modes:
                if planner == "log-replay" and mode is Mode.REACTIVE:
                    continue  # the expert's reactive score is not a target
                t0 = time.perf_counter()
                p = build_planner(planner, PlannerContext(sc, index))
                ro = rollout(sc, p, mode=mode, controller="lqr", map_index=index)
                s = score_rollout(ro, index)
                rows.append({"scenario": sc.id, "type": sc.scenario_type, "planner": planner,
                             "mode": mode.value, "score": 100 * s.score,
                             "runtime_s": time.perf_counter() - t0})
        log(f"{sc.id}: " + " ".join(f"{r['planner']}/{r['mode']}={r['score']:.0f}"
                                    for r in rows if r["scenario"] == sc.id))
    return rows


def summary(rows: list[dict]) -> str:
    """Markdown: per planner and mode, mean and share below 50; then IDM per type."""
    by = defaultdict(list)
    for r in rows:
        by[(r["planner"], r["mode"])].append(r["score"])
    out = ["| planner | mode | scenarios | mean | share below 50 |", "|---|---|---|---|---|"]
    for (planner, mode), v in sorted(by.items()):
        v = np.array(v)
        out.append(f"| {planner} | {'NR-CLS' if mode == 'nr' else 'R-CLS'} | {len(v)} | {v.mean():.1f} | "
                   f"{np.mean(v < HARD):.0%} |")
    types = sorted({r["type"] for r in rows})
    planners = sorted({r["planner"] for r in rows if r["planner"] != "log-replay"})
    out += ["", "| type | " + " | ".join(f"{p} NR | {p} R" for p in planners) + " |",
            "|---|" + "---|---|" * len(planners)]
    for t in types:
        cells = []
        for p in planners:
            for m in ("nr", "r"):
                v = [r["score"] for r in rows if r["type"] == t and r["planner"] == p and r["mode"] == m]
                cells.append(f"{np.mean(v):.0f}" if v else "")
        out.append(f"| {t} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=132)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planners", default="idm,pdm-closed,log-replay")
    ap.add_argument("--types", default=None)
    ap.add_argument("--limit", type=int, default=None, help="score only the first N scenarios")
    ap.add_argument("--csv", default=None, help="also write the rows to this CSV file")
    ap.add_argument("--suite", default=None,
                    help="keep the generated suite in this folder (reused when it holds the files)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="dualad-suite-") as tmp:
        folder = Path(args.suite or tmp)
        t0 = time.perf_counter()
        files = sorted(folder.glob("synth-*.json")) if args.suite else []
        if len(files) != args.count:
            files = generate_suite(folder, args.count, args.seed, args.types, workers=1)
        print(f"suite {SUITE_VERSION}, seed {args.seed}: {len(files)} scenarios ready in "
              f"{time.perf_counter() - t0:.0f} s")
        files = sorted(files, key=lambda f: f.stem.rsplit("-", 1)[1])  # index order
        rows = score_all(files[: args.limit], [p for p in args.planners.split(",") if p])
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print(summary(rows))


if __name__ == "__main__":
    main()
