"""Reading and checking the scenario files of a run before its first job, in parallel.

Each file is loaded and validated once (``scenario.io.load_scenario`` and
``scenario.bounds.simulation_problems``: 20-60 ms of CPU per file, mostly JSON decoding and
array building) so that invalid files are skipped and listed before any job starts and every
job key (which holds the scenario id) is known for resume. Above ``PARALLEL_MIN_FILES`` files
the checks run in a spawn process pool of the run's worker count on this machine (under Ray
too: starting a second Ray session would cost more than the scan), each worker with one
numerical thread; results come back in file order, so the outcome is that of a serial scan.

A results folder keeps the checks of its run (``ScanMemo``, ``DIR/scan-checks.json``): a rerun
into it (resume after Ctrl-C or a kill, a grid grown by a planner) checks again only the files
whose size, modification time or inode changed, or all of them when the checking code changed
(the memo is tied to a digest of the package version and the validating modules). A job loads
and validates its file again anyway, so a file edited behind an unchanged stat fails its job
rather than being scored unchecked.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import NamedTuple, Sequence

#: The memo of a results folder.
MEMO_FILE = "scan-checks.json"
#: The modules whose code decides a check (``scenario/``): a change to any renews the memo.
_CHECKER_FILES = ("io.py", "bounds.py", "format.py", "decode.py", "schema.json")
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


def _checker_digest() -> str:
    import dualad_cli
    from dualad_cli import scenario

    h = hashlib.sha256(dualad_cli.__version__.encode())
    base = Path(scenario.__file__).parent
    for name in _CHECKER_FILES:
        p = base / name
        h.update(name.encode() + (p.read_bytes() if p.is_file() else b""))
    return h.hexdigest()[:16]


def _stat_key(path: str | Path) -> list[int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns, st.st_ino]


class ScanMemo:
    """The checks of a results folder's files, keyed by path and stat (module docstring).

    Read when present and written atomically (rename); an unreadable or foreign memo is
    ignored: it only saves time, it never decides an outcome a check would not."""

    def __init__(self, path: Path | None):
        self.path = path
        self.checker = _checker_digest()
        self.entries: dict[str, list] = {}
        self.changed = False
        if path is not None and path.is_file():
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
                if isinstance(data, dict) and data.get("checker") == self.checker \
                        and isinstance(data.get("files"), dict):
                    self.entries = data["files"]
            except (OSError, ValueError):
                self.entries = {}

    def get(self, path: str | Path) -> FileCheck | None:
        entry = self.entries.get(str(path))
        stat = _stat_key(path)
        if not isinstance(entry, list) or len(entry) != 4 or stat is None or entry[0] != stat:
            return None
        ident, kind, problems = entry[1:]
        return FileCheck(ident, kind, tuple(problems))

    def put(self, path: str | Path, check: FileCheck) -> None:
        stat = _stat_key(path)
        if stat is not None:
            self.entries[str(path)] = [stat, check.id, check.scenario_type, list(check.problems)]
            self.changed = True

    def save(self) -> None:
        """Write the memo when it changed and its folder exists."""
        if self.path is None or not self.changed or not self.path.parent.is_dir():
            return
        tmp = self.path.with_suffix(".json.tmp")
        try:
            tmp.write_text(json.dumps({"checker": self.checker, "files": self.entries}),
                           encoding="utf-8")
            os.replace(tmp, self.path)
        except OSError:
            pass  # a read-only folder: the next run checks again, nothing else changes
        self.changed = False


def check_files(files: Sequence[str | Path], workers: int = 1,
                memo: ScanMemo | None = None) -> list[FileCheck]:
    """``check_file`` of every file, in order; in a pool of ``workers`` processes when at
    least ``PARALLEL_MIN_FILES`` files need a check. Files the memo holds unchanged are not
    checked again; new checks go into the memo."""
    if memo is None:
        return _check_all(files, workers)
    known = [memo.get(f) for f in files]
    todo = [f for f, k in zip(files, known) if k is None]
    fresh = iter(_check_all(todo, workers))
    out = []
    for f, k in zip(files, known):
        if k is None:
            k = next(fresh)
            memo.put(f, k)
        out.append(k)
    return out


def _check_all(files: Sequence[str | Path], workers: int) -> list[FileCheck]:
    workers = max(1, min(int(workers), os.cpu_count() or 1))
    if workers == 1 or len(files) < PARALLEL_MIN_FILES:
        return [check_file(f) for f in files]
    from dualad_cli.experiment.executors import init_worker, single_thread_env

    chunk = max(1, math.ceil(len(files) / (workers * 4)))
    with single_thread_env(), ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context("spawn"), initializer=init_worker,
            initargs=(os.getpid(),)) as pool:
        return list(pool.map(check_file, [str(f) for f in files], chunksize=chunk))
