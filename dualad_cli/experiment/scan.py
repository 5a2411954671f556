"""Reading and checking the scenario files of a run before its first job, in parallel.

Each file is loaded and validated once (``scenario.io.load_scenario`` and
``scenario.bounds.simulation_problems``: 20-60 ms of CPU per file, mostly JSON decoding and
array building) so that invalid files are skipped and listed before any job starts and every
job key (which holds the scenario id) is known for resume. Above ``PARALLEL_MIN_FILES`` files
the checks run in a spawn process pool of the run's worker count on this machine (under Ray
too: starting a second Ray session would cost more than the scan), each worker with one
numerical thread; results come back in file order, so the outcome is that of a serial scan.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import NamedTuple, Sequence

#: Fewer files than this are checked in this process: a pool's start-up (about a second)
#: would cost more than it saves.
PARALLEL_MIN_FILES = 32


class FileCheck(NamedTuple):
    """The outcome of one file: its id and type when valid, else its problems (lines as
    ``dualad validate`` prints them: FILE: JSON_PATH: message)."""

    id: str | None
    scenario_type: str | None
    problems: tuple[str, ...]


def check_file(path: str | Path) -> FileCheck:
    """Load and check one scenario file (picklable, for pool workers)."""
    from dualad_cli.scenario.bounds import simulation_problems
    from dualad_cli.scenario.io import ScenarioFormatError, load_scenario

    try:
        sc = load_scenario(path)
    except ScenarioFormatError as exc:
        return FileCheck(None, None, tuple(str(p) for p in exc.problems))
    unsteppable = simulation_problems(sc, str(path))
    if unsteppable:
        return FileCheck(None, None, tuple(str(p) for p in unsteppable))
    return FileCheck(sc.id, sc.scenario_type, ())


def check_files(files: Sequence[str | Path], workers: int = 1) -> list[FileCheck]:
    """``check_file`` of every file, in order; in a pool of ``workers`` processes when there
    are at least ``PARALLEL_MIN_FILES`` files."""
    workers = max(1, min(int(workers), os.cpu_count() or 1))
    if workers == 1 or len(files) < PARALLEL_MIN_FILES:
        return [check_file(f) for f in files]
    from dualad_cli.experiment.executors import init_worker, single_thread_env

    chunk = max(1, math.ceil(len(files) / (workers * 4)))
    with single_thread_env(), ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context("spawn"), initializer=init_worker,
            initargs=(os.getpid(),)) as pool:
        return list(pool.map(check_file, [str(f) for f in files], chunksize=chunk))
