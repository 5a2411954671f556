"""``make regression`` (run by .ci/run): replay the regression job offline and compare it with
the committed baseline. Exit 0 only when every job ran and every score is unchanged.

The committed answers are imported into a fresh cache and the job runs with
``--cache-mode only`` (no model is loaded, no request sent), then
``dualad compare baseline NEW --tol 0 --tol-scenario 0 --any-change`` judges it: any moved
score (up or down), new failure, cache miss or change of the grid fails.

    python -m benchmarks.regression.replay [--keep DIR]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from benchmarks.regression.common import BASELINE, CACHE_EXPORT, dualad, rel, run_args


def replay(work: Path) -> int:
    t0 = time.perf_counter()
    cache = work / "cache"
    dualad("cache", "import", rel(CACHE_EXPORT), "--cache-dir", cache)
    run_rc = dualad(*run_args(work / "run", cache, "only"), check=False)
    cmp_rc = dualad("compare", rel(BASELINE), work / "run", "--tol", 0, "--tol-scenario", 0,
                    "--any-change", check=False)
    print(f"regression replay: run exit {run_rc}, compare exit {cmp_rc}, "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    if run_rc == 0 and cmp_rc == 0:
        return 0
    print("the regression job moved: if the change is intended, re-record with `make baseline` "
          "and commit benchmarks/regression/", flush=True)
    return cmp_rc or run_rc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, help="Folder for the replay (kept); default: a temp folder.")
    args = ap.parse_args()
    if args.keep is not None:
        if args.keep.exists():
            shutil.rmtree(args.keep)
        args.keep.mkdir(parents=True)
        raise SystemExit(replay(args.keep.resolve()))
    with tempfile.TemporaryDirectory(prefix="dualad-regression-") as tmp:
        raise SystemExit(replay(Path(tmp)))


if __name__ == "__main__":
    main()
