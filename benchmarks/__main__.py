"""Run every ``benchmarks/bench_*.py`` in turn, each in its own interpreter (clean timings)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


#: Benchmarks that take minutes (they run a whole grid): started on their own, never here.
RUN_ALONE = ("bench_default_run",)


def main(argv: list[str]) -> int:
    """``python -m benchmarks`` runs every benchmark, the targets table (bench_targets) last;
    ``python -m benchmarks targets`` only the table."""
    here = Path(__file__).resolve().parent
    failed = []
    paths = sorted((p for p in here.glob("bench_*.py") if p.stem not in RUN_ALONE),
                   key=lambda p: (p.stem == "bench_targets", p.stem))
    if argv[:1] == ["targets"]:
        paths = [here / "bench_targets.py"]
    for path in paths:
        print(f"\n== {path.stem} ==", flush=True)
        rc = subprocess.call([sys.executable, "-m", f"benchmarks.{path.stem}"], cwd=here.parent)
        if rc != 0:
            failed.append(path.stem)
    if failed:
        print(f"\nfailed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
