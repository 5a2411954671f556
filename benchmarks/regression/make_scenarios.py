"""Write the regression job's scenario files (run once; the files are committed).

The scenes come from the built-in generator, cut to their first ``SECONDS`` seconds (a
15 s PDM-Closed job costs seconds of CPU; the job must replay in a few minutes on 2 cores),
under ids of their own. They are committed so that a change to the generator does not move
the regression job; rerun this only to choose other scenes, then ``make baseline``.

    python -m benchmarks.regression.make_scenarios [OUT_DIR] [TYPE ...]
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from dualad_cli.scenario.importers.common import truncate
from dualad_cli.scenario.io import save_scenario
from dualad_cli.scenario.synth import generate_scenario

HERE = Path(__file__).resolve().parent
#: Scene types where the planners and the rule-based advisor score differently (see
#: benchmarks/regression/README.md for the scores that chose them).
TYPES = ("lead_vehicle_hard_braking", "jaywalker")
SEED = 0
SECONDS = 6.0


def write(out_dir: Path, types: tuple[str, ...] = TYPES) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, kind in enumerate(types):
        sc = truncate(generate_scenario(kind, SEED, i), SECONDS)
        sc = replace(sc, id=f"reg-{kind}")
        paths.append(save_scenario(sc, out_dir / f"reg-{kind}.json.gz"))
    return paths


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "scenarios"
    for p in write(out, tuple(sys.argv[2:]) or TYPES):
        print(p)
