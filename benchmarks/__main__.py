"""Run every ``benchmarks/bench_*.py`` in turn, each in its own interpreter (clean timings)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def main() -> int:
    here = Path(__file__).resolve().parent
    failed = []
    for path in sorted(here.glob("bench_*.py")):
        print(f"\n== {path.stem} ==", flush=True)
        rc = subprocess.call([sys.executable, "-m", f"benchmarks.{path.stem}"], cwd=here.parent)
        if rc != 0:
            failed.append(path.stem)
    if failed:
        print(f"\nfailed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
