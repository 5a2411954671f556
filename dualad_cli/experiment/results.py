"""``results.csv``: the columns of a results row, the store a run appends to, and the reader.

A row is written with its line ending in one call and flushed, so a file whose last line has no
newline was cut by a killed process: that torn row is dropped (``read_rows``, the one place that
knows this), and the job it belonged to runs again on resume. Rows are keyed by
``KEY_COLUMNS``; a later row with the same key replaces an earlier one.

The results folder is written by one run at a time (``results_lock``).
"""

from __future__ import annotations

import contextlib
import csv
import os
from pathlib import Path
from typing import Callable, Iterator, Mapping, Sequence

from dualad_cli.errors import DualadError
from dualad_cli.experiment.failures import STATUS_FAILED

RESULTS_FILE = "results.csv"
#: The identity of a job; resume skips rows with the same key.
KEY_COLUMNS = ("scenario_id", "planner", "llm", "encoder", "mode")
BASE_COLUMNS = ("scenario_id", "scenario_type", "planner", "llm", "encoder", "mode", "status",
                "failure_reason", "score")
#: Every statistic of ``ReasoningPlanner.llm_stats()`` (advisor.STATS_KEYS), in this order:
#: consultations, cache hits, failures (no usable speed), of them format failures, seconds
#: waiting for answers, prompt / completion / total tokens, requests sent, retries, calls saved
#: by the danger trigger. Empty for bare planners.
LLM_COLUMNS = ("llm_calls", "llm_cache_hits", "llm_failures", "llm_format_failures",
               "llm_latency_s", "llm_prompt_tokens", "llm_completion_tokens", "llm_tokens",
               "llm_requests", "llm_retries", "llm_calls_saved")
TAIL_COLUMNS = ("runtime_s", "scenario_file")

Key = tuple[str, str, str, str, str]


def row_key(row: Mapping[str, object]) -> Key:
    return tuple(str(row.get(k, "")) for k in KEY_COLUMNS)  # type: ignore[return-value]


def read_rows(path: Path, check_header: Callable[[list[str] | None], None]
              ) -> tuple[list[str] | None, list[dict[str, str]]]:
    """The header and the rows of a results file, a torn last line dropped.

    ``check_header`` sees the header (None for an empty file) before any row is read and raises
    when it is not a results header. Returns ``(None, [])`` for an empty file. A row with the
    wrong number of fields is an error naming its line: only the last line can be torn by a
    kill, anything else is damage.
    """
    text = path.read_text(encoding="utf-8")
    # A row is written with its line ending in one call; a missing final newline means
    # the process was killed mid-row, so the partial row is discarded.
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(text.splitlines())
    header = None if reader.fieldnames is None else list(reader.fieldnames)
    check_header(header)
    if header is None:
        return None, []
    rows: list[dict[str, str]] = []
    for i, r in enumerate(reader, start=2):
        if None in r or any(v is None for v in r.values()):
            raise DualadError(f"{path}: line {i}: row has the wrong number of fields")
        rows.append(r)
    return header, rows


class ResultsStore:
    """``results.csv``: one row per job, appended and flushed as each job finishes.

    Rows are kept as the strings in the file, so a summary of a live run and ``dualad report``
    on its folder read the same values. When a row brings a column the header lacks (a new
    statistic), the file is rewritten once with the wider header (atomically, via rename).
    """

    def __init__(self, path: str | Path, first_columns: Sequence[str] = ()):
        self.path = Path(path)
        self.rows: dict[Key, dict[str, str]] = {}
        self.columns: list[str] = list(dict.fromkeys([*BASE_COLUMNS, *first_columns]))
        if self.path.exists():
            self._load()
            self._rewrite()  # drops a torn last line and duplicate keys
        else:
            self.columns.extend(c for c in (*LLM_COLUMNS, *TAIL_COLUMNS) if c not in self.columns)
            self._rewrite()
        self._fh = open(self.path, "a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._fh, fieldnames=self.columns, extrasaction="raise")

    def _load(self) -> None:
        header, rows = read_rows(self.path, self._check_header)
        if header is None:
            return
        self.columns = list(dict.fromkeys([*self.columns, *header]))
        for r in rows:
            self.rows[row_key(r)] = {k: r.get(k, "") for k in header}

    def _check_header(self, header: list[str] | None) -> None:
        missing = [c for c in KEY_COLUMNS if header is not None and c not in header]
        if missing:
            raise DualadError(f"{self.path}: header: missing column(s) {', '.join(missing)}; "
                              "not a dualad results file")

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns, restval="")
            w.writeheader()
            for r in self.rows.values():
                w.writerow(r)
        os.replace(tmp, self.path)

    def finished(self) -> set[Key]:
        return set(self.rows)

    def failed(self) -> set[Key]:
        return {k for k, r in self.rows.items() if r.get("status") == STATUS_FAILED}

    def drop(self, keys: set[Key]) -> None:
        """Forget rows (failed jobs to retry); the file is rewritten without them."""
        if keys & set(self.rows):
            for k in keys:
                self.rows.pop(k, None)
            self._reopen(rewrite=True)

    def update_column(self, column: str, cells: Mapping[Key, str]) -> None:
        """Set one column of stored rows (the file is rewritten once when anything changes)."""
        cells = {k: v for k, v in cells.items() if k in self.rows}
        if not cells:
            return
        if column not in self.columns:
            self.columns.append(column)
        for k, v in cells.items():
            self.rows[k][column] = v
        self._reopen(rewrite=True)

    def append(self, row: Mapping[str, str]) -> None:
        new = [c for c in row if c not in self.columns]
        key = row_key(row)
        replaced = key in self.rows
        self.rows[key] = {c: row.get(c, "") for c in dict.fromkeys([*self.columns, *new])}
        if new or replaced:
            self.columns.extend(new)
            self._reopen(rewrite=True)
            return
        self._writer.writerow({c: row.get(c, "") for c in self.columns})
        self._fh.flush()

    def _reopen(self, rewrite: bool) -> None:
        self._fh.close()
        if rewrite:
            self._rewrite()
        self._fh = open(self.path, "a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._fh, fieldnames=self.columns, restval="")

    def all_rows(self) -> list[dict[str, str]]:
        return [{c: r.get(c, "") for c in self.columns} for r in self.rows.values()]

    def close(self) -> None:
        self._fh.close()


def load_results(results_dir: str | Path) -> list[dict[str, str]]:
    """The rows of ``DIR/results.csv`` (read only; a torn last line is ignored)."""
    path = Path(results_dir) / RESULTS_FILE
    if not path.is_file():
        raise DualadError(f"{path}: no such results file (is {results_dir} a run folder?)")

    def check_header(header: list[str] | None) -> None:
        if header is None or any(c not in header for c in KEY_COLUMNS):
            raise DualadError(f"{path}: header: not a dualad results file "
                              f"(needs {', '.join(KEY_COLUMNS)})")

    _, rows = read_rows(path, check_header)
    by_key: dict[Key, dict[str, str]] = {}
    for r in rows:
        by_key[row_key(r)] = dict(r)
    return list(by_key.values())


@contextlib.contextmanager
def results_lock(out: Path) -> Iterator[None]:
    """An exclusive lock on the results folder for the whole run (``out/.lock``).

    Two runs into one folder would rewrite results.csv under each other and lose rows; the
    second one is refused instead. The kernel drops the lock when the process dies, so a
    killed run never leaves the folder locked.
    """
    import fcntl

    path = out / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DualadError(f"{out}: another dualad run is writing to this results folder "
                              f"(it holds {path}); wait for it to finish or choose another "
                              "--out") from None
        yield
    finally:
        os.close(fd)
