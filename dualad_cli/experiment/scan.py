"""Reading the scenario files of a run before its first job: their ids and types, in seconds.

What a run needs before its first job is every file's scenario id and type: the job keys
(resume), the set checks and the unique-id rule are built from them. ``read_header`` reads
just those from the top of a file, where the format's writer puts them (``format_version``,
``id``, ``scenario_type``: the first few hundred bytes), with the same checks the full
validation applies to them: a fraction of a millisecond a file instead of the 20-60 ms of a
full load. The full check (``scenario.io.load_scenario`` and the simulator's conditions) then
runs where the file is loaded anyway, in the worker that runs its first job
(``experiment.loaded``), and a file that fails it fails its jobs: each is a ``failed`` row
whose reason names the file and the JSON path of every problem (docs/cli.md).

A file whose header does not read so (not JSON, another key first, a missing or wrong id,
type or version, a compressed stream that does not open) gets the full check here instead,
before any job, and is skipped and listed with the problems ``dualad validate`` prints. Above
``PARALLEL_MIN_FILES`` such files the checks run in a spawn process pool of the run's worker
count on this machine (under Ray too: starting a second Ray session would cost more than the
scan), each worker with one numerical thread; results come back in file order, so the outcome
is that of a serial scan.

A results folder keeps the checks of its run (``ScanMemo``, ``DIR/scan-checks.json``): a rerun
into it (resume after Ctrl-C or a kill, a grid grown by a planner) checks again only the files
whose size, modification time or inode changed, or all of them when the checking code changed
(the memo is tied to a digest of the package version and the validating modules).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import os
import re
import stat as stat_mode
import zlib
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


#: How much of a file ``read_header`` reads (decompressed): the header keys with the longest
#: id and type the format allows fit many times over.
HEADER_BYTES = 16384
#: The keys of a header, in the order the format's writer puts them first.
HEADER_KEYS = ("format_version", "id", "scenario_type")
_WS = re.compile(r"[ \t\n\r]*")


def _header_text(path: str | Path) -> str | None:
    """The first ``HEADER_BYTES`` of a regular file within the size bound, as text; None when
    it cannot be read so (the full check then says why)."""
    from dualad_cli.scenario.bounds import FILE

    try:
        st = os.stat(path)
        if not stat_mode.S_ISREG(st.st_mode) or st.st_size > FILE.max_bytes:
            return None
        with open(path, "rb") as fh:
            raw = (gzip.GzipFile(fileobj=fh).read(HEADER_BYTES) if str(path).endswith(".gz")
                   else fh.read(HEADER_BYTES))
    except (OSError, EOFError, zlib.error):
        return None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        if len(raw) < HEADER_BYTES or exc.start < len(raw) - 3:  # a bad byte, not a cut
            return None
        return raw[:exc.start].decode("utf-8")


def _leading_keys(text: str, keys: tuple[str, ...]) -> dict | None:
    """The values of ``keys`` when they are the first keys of the top-level object of
    ``text`` (in any order, each once), else None. Values are parsed by Python's json, with
    NaN / Infinity kept apart as the validator keeps them."""
    from dualad_cli.scenario.format import NonFinite

    decoder = json.JSONDecoder(parse_constant=NonFinite)
    i = _WS.match(text).end()
    if text[i:i + 1] != "{":
        return None
    found: dict = {}
    i += 1
    try:
        while len(found) < len(keys):
            i = _WS.match(text, i).end()
            if text[i:i + 1] != '"':
                return None
            key, i = json.decoder.scanstring(text, i + 1)
            i = _WS.match(text, i).end()
            if key not in keys or key in found or text[i:i + 1] != ":":
                return None
            found[key], i = decoder.raw_decode(text, _WS.match(text, i + 1).end())
            i = _WS.match(text, i).end()
            if text[i:i + 1] != ",":
                return None
            i += 1
    except (ValueError, RecursionError):  # JSONDecodeError, or a value cut by the prefix
        return None
    return found


def read_header(path: str | Path) -> FileCheck | None:
    """The id and type of a scenario file from its header (module docstring), checked as the
    full validation checks them; None when the header does not read so."""
    from dualad_cli.scenario.bounds import FILE, _text_problem
    from dualad_cli.scenario.format import READABLE_VERSIONS

    text = _header_text(path)
    head = None if text is None else _leading_keys(text, HEADER_KEYS)
    if head is None:
        return None
    version, ident, kind = (head[k] for k in HEADER_KEYS)
    if type(version) is not int or version not in READABLE_VERSIONS \
            or type(ident) is not str or type(kind) is not str \
            or _text_problem(ident, "", True, FILE) or _text_problem(kind, "", False, FILE):
        return None
    return FileCheck(ident, kind, ())


def check_file(path: str | Path) -> FileCheck:
    """One file's check before the run: its header, or the full check when the header does
    not read (``read_header``, ``full_check``)."""
    return read_header(path) or full_check(path)


def full_check(path: str | Path) -> FileCheck:
    """Load and check one scenario file completely (picklable, for pool workers)."""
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
    h.update(Path(__file__).read_bytes())  # the header read decides outcomes too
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
    heads = [read_header(f) for f in files]
    todo = [str(f) for f, h in zip(files, heads) if h is None]
    if len(todo) < PARALLEL_MIN_FILES:
        full = iter([full_check(f) for f in todo])
    else:
        from dualad_cli.experiment.executors import init_worker, single_thread_env

        chunk = max(1, math.ceil(len(todo) / (workers * 4)))
        with single_thread_env(), ProcessPoolExecutor(
                max_workers=workers, mp_context=get_context("spawn"), initializer=init_worker,
                initargs=(os.getpid(),)) as pool:
            full = iter(list(pool.map(full_check, todo, chunksize=chunk)))
    return [h if h is not None else next(full) for h in heads]
