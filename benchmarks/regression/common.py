"""Paths and the CLI call shared by ``record`` (make baseline) and ``replay`` (make regression).

Both run the real ``dualad`` command in a subprocess, from the repository root, with the scene
folder given relative to it, so that the committed results name their scenario files by
relative paths, the same on every machine.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
EXPERIMENT = HERE / "experiment.yaml"
SCENARIOS = HERE / "scenarios"
CACHE_EXPORT = HERE / "cache.jsonl"
BASELINE = HERE / "baseline"
#: Columns of results.csv that measure time, not behaviour: blank in the committed baseline
#: (so a re-record with unchanged behaviour gives the same bytes); compare never reads them.
TIMING_COLUMNS = ("runtime_s", "llm_latency_s")


def rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def dualad(*args: object, check: bool = True) -> int:
    """Run ``dualad ARGS`` (the one installed next to this Python) from the repository root."""
    exe = shutil.which("dualad", path=str(Path(sys.executable).parent)) or "dualad"
    cmd = [exe, *map(str, args)]
    print("+ dualad " + " ".join(cmd[1:]), flush=True)
    rc = subprocess.call(cmd, cwd=ROOT)
    if check and rc != 0:
        raise SystemExit(f"dualad {args[0]} exited {rc}")
    return rc


def run_args(out: Path, cache_dir: Path, cache_mode: str) -> list[object]:
    return ["run", "--config", rel(EXPERIMENT), "-s", rel(SCENARIOS), "--cache-mode", cache_mode,
            "--cache-dir", cache_dir, "--out", out]
