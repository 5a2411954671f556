"""Closed-loop scores of pdm-closed, frenetix and idm on generated and real scenarios (NR-CLS).

The sanity check of the issue: PDM-Closed should score above IDM, as on nuPlan Val14 (93 vs 76
NR-CLS). Generates ``--count`` scenarios of the built-in suite into a temporary folder, imports
every shared real log (``../shared/data``) in memory, and prints the mean score per planner and
source, plus each scenario's scores. Run: ``python -m benchmarks.sanity_pdm_frenetix [count]``.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

from dualad_cli.errors import DualadError
from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode

PLANNERS = ("idm", "pdm-closed", "frenetix")
DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def synthetic(count: int):
    from dualad_cli.scenario.io import load_scenario
    from dualad_cli.scenario.synth import generate_suite

    with tempfile.TemporaryDirectory() as tmp:
        for path in generate_suite(tmp, count, seed=0, workers=1):
            yield load_scenario(path)


def real():
    from dualad_cli.scenario.importers.batch import FORMATS
    from dualad_cli.scenario.importers.common import ImportConfig

    for fmt, folder in (("av2", "av2"), ("scenarionet", "nuscenes_scenarionet"),
                        ("commonroad", "commonroad_ngsim")):
        if not (DATA / folder).is_dir():
            continue
        discover, convert = FORMATS[fmt]
        for item in discover(DATA / folder):
            try:
                yield convert(item, ImportConfig(), None)
            except DualadError as exc:
                print(f"  skipped {item.name}: {exc}")


def score_all(scenarios, label: str) -> None:
    table: dict[str, list[float]] = {p: [] for p in PLANNERS}
    for sc in scenarios:
        mi = MapIndex(sc.map)
        row = []
        for name in PLANNERS:
            r = rollout(sc, build_planner(name, PlannerContext(sc, mi)), mode=Mode.NON_REACTIVE,
                        map_index=mi)
            s = score_rollout(r, mi).score
            table[name].append(s)
            row.append(f"{name} {100 * s:5.1f}")
        print(f"  {sc.id[:48]:<48} " + "  ".join(row), flush=True)
    means = "  ".join(f"{p} {100 * statistics.mean(v):5.1f}" for p, v in table.items() if v)
    print(f"{label}: n={len(table['idm'])}  mean NR-CLS  {means}", flush=True)


def main() -> None:
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 24
    score_all(synthetic(count), "built-in suite")
    score_all(real(), "real logs")


if __name__ == "__main__":
    main()
