"""Our `idm` / `pdm-closed` side by side with the originals (nuPlan's IDMPlanner, tuplan_garage's
PDMClosedPlanner): max rear-axle position difference and CLS (non-reactive), per scenario.

``python -m benchmarks.compare_originals [--planner idm|pdm-closed|SPEC] [--only SUBSTRING ...]``

The originals' rollouts and the shipped suite come from ``../shared/reference/original-planners``
beside the repository, the real logs from ``../shared/data`` (imported into a temporary folder
with default options). ``--planner`` accepts a planner spec (``idm:extend_route=true``) to compare
one of our options against the original. Prints a Markdown table and the count of scenarios
within 0.1 m / 0.01 CLS. PDM-Closed takes seconds per scenario: use ``--only`` while iterating.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

try:
    from dualad_cli.planners.base import parse_planner_spec
except ImportError:  # a tree from before planner specs (to print the "before" table)
    def parse_planner_spec(spec):
        return spec, None
from tests.planners.originals import REFERENCE, compare, load, reference_ids, scenario_files


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", action="append", help="idm, pdm-closed or a spec of either")
    ap.add_argument("--only", action="append", default=[], help="keep ids containing this")
    args = ap.parse_args(argv)
    if not REFERENCE.is_dir():
        print(f"no reference rollouts at {REFERENCE.resolve()}", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        real = not args.only or any(not "synth-".startswith(o) and not o.startswith("synth")
                                    for o in args.only)
        files = scenario_files(Path(tmp), real=real)
        for spec in args.planner or ["idm", "pdm-closed"]:
            name, _ = parse_planner_spec(spec)
            ids = [i for i in reference_ids(name) if not args.only or any(s in i for s in args.only)]
            print(f"\n{spec} vs the original ({len(ids)} scenarios)\n")
            print("| scenario | max position diff (m) | CLS ours | CLS original |")
            print("|---|---|---|---|")
            pos_ok = cls_ok = 0
            t0 = time.process_time()
            for sid in ids:
                if sid not in files:
                    print(f"| {sid} | (scenario not found) | | |")
                    continue
                c = compare(spec, name, load(files[sid]))
                pos_ok += c.max_position_diff < 0.1
                cls_ok += abs(c.cls_ours - c.cls_original) <= 0.01
                flag = "" if abs(c.cls_ours - c.cls_original) <= 0.01 else " **"
                print(f"| {sid} | {c.max_position_diff:.3f} | {c.cls_ours:.3f}{flag} | "
                      f"{c.cls_original:.3f} |", flush=True)
            print(f"\nwithin 0.1 m: {pos_ok}/{len(ids)}; CLS within 0.01: {cls_ok}/{len(ids)}; "
                  f"CPU {time.process_time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
