"""Two runs side by side: score cells and jobs matched, differences judged against tolerances.

A side is a results folder (its ``results.csv``: cells and jobs) or a ``summary.csv`` file
(cells only). Cells are matched by (set, planner, llm, encoder, mode, scenario type), with
scores on the 0-100 scale; jobs by (scenario, planner, llm, encoder, mode). The verdict:

- ``grid``: a cell or a job is on one side only (another planner, model, mode, set or scenario
  list): the runs are not comparable, and that is never a pass;
- ``regression``: a cell's score fell by more than ``tol`` points, a job's by more than
  ``tol_scenario`` points, or a job (or a cell's failed count) newly failed; with
  ``any_change`` a rise or a fixed job counts too (a baseline that must be re-recorded on
  purpose, like the repository's regression job);
- ``ok``: everything within tolerance.

Sets as every table reads them (``experiment.sets``): a row counts in each set of its ``sets``
column; a file without the column is one set named "".
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from dualad_cli.errors import DualadError
from dualad_cli.experiment import tables
from dualad_cli.experiment.failures import is_failed
from dualad_cli.experiment.sets import SET_COLUMN
from dualad_cli.experiment.runner import KEY_COLUMNS, RESULTS_FILE, load_results, row_key

#: Exit codes of ``dualad compare``.
EXIT_OK, EXIT_REGRESSION, EXIT_GRID = 0, 1, 2
#: Score differences below this many points are float noise (a mean summed in another order).
NOISE_POINTS = 1e-9
#: (set, planner, llm, encoder, mode, scenario_type), as the run's own summary groups them.
CELL_KEYS = tables.GROUP_KEYS
CACHE_MISS = "LLMCacheMiss"

CellKey = tuple[str, str, str, str, str, str]
JobKey = tuple[str, str, str, str, str]


@dataclass(frozen=True)
class Cell:
    """One summary cell: jobs, failed jobs, score over completed jobs (0-100, NaN = none)."""

    scenarios: int
    failed: int
    score: float


@dataclass(frozen=True)
class JobRow:
    status: str
    score: float  # 0-100; NaN when failed
    failure_reason: str


@dataclass
class Side:
    """What one side of a comparison holds; ``jobs`` is None for a summary.csv."""

    source: str
    cells: dict[CellKey, Cell]
    jobs: dict[JobKey, JobRow] | None


# --------------------------------------------------------------------------- reading


def _num(text: object) -> float:
    try:
        return float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def cells_from_rows(rows: Sequence[Mapping[str, str]]) -> dict[CellKey, Cell]:
    """Cells of results rows, aggregated as the run's own summary (``tables.summarize``)."""
    cells: dict[CellKey, Cell] = {}
    for rec in tables.summarize(rows).long.to_dict("records"):
        key = tuple(str(rec[k]) for k in CELL_KEYS)
        cells[key] = Cell(int(rec["scenarios"]), int(rec["failed"]), _num(rec["score"]))  # type: ignore[index]
    return cells


def _read_summary(path: Path) -> dict[CellKey, Cell]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DualadError(f"{path}: cannot read ({exc.strerror})") from None
    reader = csv.DictReader(text.splitlines())
    # A summary.csv written before the set column existed is one set named "".
    need = (*(k for k in CELL_KEYS if k != SET_COLUMN), "scenarios", "failed", "score")
    if reader.fieldnames is None or any(c not in reader.fieldnames for c in need):
        raise DualadError(f"{path}: header: not a dualad summary.csv (needs {', '.join(need)})")
    cells: dict[CellKey, Cell] = {}
    for i, r in enumerate(reader, start=2):
        try:
            cell = Cell(int(r["scenarios"]), int(r["failed"]), _num(r["score"]))
        except (TypeError, ValueError):
            raise DualadError(f"{path}: line {i}: scenarios and failed must be integers") from None
        key = tuple(str(r.get(k) or "") for k in CELL_KEYS)
        cells[key] = cell  # type: ignore[index]
    return cells


def load_side(path: str | Path) -> Side:
    """A results folder (results.csv, else its summary.csv), a results.csv or a summary.csv."""
    p = Path(path)
    if p.is_dir():
        if (p / RESULTS_FILE).is_file():
            return _side_from_results(p)
        if (p / "summary.csv").is_file():
            return Side(str(p / "summary.csv"), _read_summary(p / "summary.csv"), None)
        raise DualadError(f"{p}: neither {RESULTS_FILE} nor summary.csv in this folder")
    if not p.is_file():
        raise DualadError(f"{p}: no such results folder or file")
    if p.name == RESULTS_FILE:
        return _side_from_results(p.parent)
    return Side(str(p), _read_summary(p), None)


def _side_from_results(folder: Path) -> Side:
    rows = load_results(folder)
    jobs = {row_key(r): JobRow(str(r.get("status", "")),
                               _num(r.get("score")) * tables.PERCENT if not is_failed(r) else math.nan,
                               str(r.get("failure_reason") or "")) for r in rows}
    return Side(str(folder / RESULTS_FILE), cells_from_rows(rows), jobs)


# --------------------------------------------------------------------------- comparing


@dataclass(frozen=True)
class Change:
    """One difference: ``what`` is ``cell`` or ``job``; ``key`` names it (CELL_KEYS or
    KEY_COLUMNS); scores in points (0-100, NaN = no score); ``note`` says what changed."""

    what: str
    key: tuple[str, ...]
    base: float
    new: float
    note: str = ""

    @property
    def delta(self) -> float:
        return self.new - self.base

    def label(self) -> str:
        names = CELL_KEYS if self.what == "cell" else KEY_COLUMNS
        parts = [f"set {v!r}" if n == SET_COLUMN else v for n, v in zip(names, self.key)
                 if not (n == SET_COLUMN and v == "")]
        return " / ".join(parts)


@dataclass
class Comparison:
    """The lists a verdict is made of, and the verdict (``exit_code``)."""

    base: str
    new: str
    tol: float
    tol_scenario: float | None
    any_change: bool = False
    cells_compared: int = 0
    jobs_compared: int = 0
    jobs_judged: bool = False
    regressions: list[Change] = field(default_factory=list)
    improvements: list[Change] = field(default_factory=list)
    new_failures: list[Change] = field(default_factory=list)
    fixed: list[Change] = field(default_factory=list)
    only_base: list[Change] = field(default_factory=list)
    only_new: list[Change] = field(default_factory=list)
    cache_misses: list[Change] = field(default_factory=list)

    @property
    def grid_differs(self) -> bool:
        return bool(self.only_base or self.only_new)

    @property
    def exit_code(self) -> int:
        if self.grid_differs:
            return EXIT_GRID
        if self.regressions or self.new_failures:
            return EXIT_REGRESSION
        if self.any_change and (self.improvements or self.fixed):
            return EXIT_REGRESSION
        return EXIT_OK

    @property
    def verdict(self) -> str:
        if self.exit_code == EXIT_REGRESSION and not (self.regressions or self.new_failures):
            return "changed"
        return {EXIT_OK: "ok", EXIT_REGRESSION: "regression", EXIT_GRID: "grids differ"}[
            self.exit_code]


def _moved(base: float, new: float, tol: float) -> int:
    """-1 fell by more than ``tol``, +1 rose by more, 0 within (NaN = no score: gaining one is
    a rise, losing one a fall)."""
    if math.isnan(base) and math.isnan(new):
        return 0
    if math.isnan(new):
        return -1
    if math.isnan(base):
        return 1
    d = new - base
    if d < -(tol + NOISE_POINTS):
        return -1
    if d > tol + NOISE_POINTS:
        return 1
    return 0


def compare(base: Side, new: Side, tol: float = 0.0, tol_scenario: float | None = None,
            any_change: bool = False) -> Comparison:
    """Match cells and jobs of two sides and sort every difference into the lists of a
    Comparison. ``tol`` and ``tol_scenario`` are score points (0-100); None for
    ``tol_scenario`` means job scores are not judged one by one (cells are)."""
    if tol < 0 or (tol_scenario is not None and tol_scenario < 0):
        raise DualadError("--tol and --tol-scenario: must be >= 0 score points")
    c = Comparison(base.source, new.source, tol, tol_scenario, any_change)
    for key in base.cells.keys() - new.cells.keys():
        c.only_base.append(Change("cell", key, base.cells[key].score, math.nan, "only in base"))
    for key in new.cells.keys() - base.cells.keys():
        c.only_new.append(Change("cell", key, math.nan, new.cells[key].score, "only in new"))
    for key in base.cells.keys() & new.cells.keys():
        b, n = base.cells[key], new.cells[key]
        c.cells_compared += 1
        moved = _moved(b.score, n.score, tol)
        if moved < 0:
            c.regressions.append(Change("cell", key, b.score, n.score, "score fell"))
        elif moved > 0:
            c.improvements.append(Change("cell", key, b.score, n.score, "score rose"))
        if base.jobs is None or new.jobs is None:
            if n.failed > b.failed:
                c.new_failures.append(Change("cell", key, b.score, n.score,
                                             f"failed jobs {b.failed} -> {n.failed}"))
            elif n.failed < b.failed:
                c.fixed.append(Change("cell", key, b.score, n.score,
                                      f"failed jobs {b.failed} -> {n.failed}"))
    if base.jobs is not None and new.jobs is not None:
        c.jobs_judged = True
        _compare_jobs(c, base.jobs, new.jobs, tol_scenario)
    for lst in (c.regressions, c.improvements, c.new_failures, c.fixed, c.only_base, c.only_new,
                c.cache_misses):
        lst.sort(key=lambda ch: (ch.what, ch.key))
    return c


def _compare_jobs(c: Comparison, base: Mapping[JobKey, JobRow], new: Mapping[JobKey, JobRow],
                  tol_scenario: float | None) -> None:
    for key in base.keys() - new.keys():
        c.only_base.append(Change("job", key, base[key].score, math.nan, "only in base"))
    for key in new.keys() - base.keys():
        c.only_new.append(Change("job", key, math.nan, new[key].score, "only in new"))
    for key, n in new.items():
        if n.status != tables.STATUS_OK and n.failure_reason.startswith(CACHE_MISS):
            c.cache_misses.append(Change("job", key, math.nan, math.nan, n.failure_reason))
    for key in base.keys() & new.keys():
        b, n = base[key], new[key]
        c.jobs_compared += 1
        b_ok, n_ok = b.status == tables.STATUS_OK, n.status == tables.STATUS_OK
        if b_ok and not n_ok:
            c.new_failures.append(Change("job", key, b.score, n.score,
                                         n.failure_reason or f"status {n.status!r}"))
        elif n_ok and not b_ok:
            c.fixed.append(Change("job", key, b.score, n.score,
                                  f"was {b.status}: {b.failure_reason}"))
        elif b_ok and n_ok and tol_scenario is not None:
            moved = _moved(b.score, n.score, tol_scenario)
            if moved < 0:
                c.regressions.append(Change("job", key, b.score, n.score, "score fell"))
            elif moved > 0:
                c.improvements.append(Change("job", key, b.score, n.score, "score rose"))


# --------------------------------------------------------------------------- rendering


def _pts(v: float) -> str:
    return "-" if math.isnan(v) else f"{v:.2f}"


def _line(ch: Change) -> str:
    if ch.note in ("score fell", "score rose"):
        delta = ("no score left" if math.isnan(ch.new) else "no score before") \
            if math.isnan(ch.delta) else f"{ch.delta:+.4g}"
        return f"{ch.what} {ch.label()}: {_pts(ch.base)} -> {_pts(ch.new)} ({delta})"
    return f"{ch.what} {ch.label()}: {ch.note}"


def _sections(c: Comparison) -> list[tuple[str, list[Change]]]:
    return [("regressions", c.regressions), ("new failures", c.new_failures),
            ("only in base", c.only_base), ("only in new", c.only_new),
            ("cache misses (new)", c.cache_misses), ("improvements", c.improvements),
            ("fixed (failed in base, ok in new)", c.fixed)]


def _counts(c: Comparison) -> str:
    jobs = f"{c.jobs_compared} jobs" if c.jobs_judged else "jobs not compared (a summary.csv)"
    return (f"{c.cells_compared} cells, {jobs}; {len(c.regressions)} regressions, "
            f"{len(c.new_failures)} new failures, {len(c.only_base)} only in base, "
            f"{len(c.only_new)} only in new, {len(c.cache_misses)} cache misses, "
            f"{len(c.improvements)} improvements, {len(c.fixed)} fixed")


def _tolerances(c: Comparison) -> str:
    per_job = "not judged per job" if c.tol_scenario is None else f"{c.tol_scenario:g} per job"
    either = ", rises count" if c.any_change else ""
    return f"tolerance {c.tol:g} points per cell, {per_job}{either}"


def render_text(c: Comparison, limit: int | None = None) -> str:
    lines = [f"compare {c.base} -> {c.new} ({_tolerances(c)})", _counts(c)]
    for title, items in _sections(c):
        if not items:
            continue
        lines.append(f"{title} ({len(items)}):")
        shown = items if limit is None else items[:limit]
        lines.extend(f"  {_line(ch)}" for ch in shown)
        if len(shown) < len(items):
            lines.append(f"  ... and {len(items) - len(shown)} more")
    lines.append(f"verdict: {c.verdict} (exit {c.exit_code})")
    return "\n".join(lines) + "\n"


def render_markdown(c: Comparison, limit: int = 10) -> str:
    """Short enough for a pull-request comment: the verdict, the counts, the first ``limit``
    items of each list."""
    mark = {EXIT_OK: "pass", EXIT_REGRESSION: "FAIL", EXIT_GRID: "FAIL"}[c.exit_code]
    lines = [f"### dualad compare: {mark}, {c.verdict}", "",
             f"`{c.base}` -> `{c.new}`, {_tolerances(c)}", "", _counts(c) + "."]
    for title, items in _sections(c):
        if not items:
            continue
        lines += ["", f"**{title}** ({len(items)})", ""]
        lines += [f"- {_line(ch)}".replace("|", "\\|") for ch in items[:limit]]
        if len(items) > limit:
            lines.append(f"- ... and {len(items) - limit} more")
    return "\n".join(lines) + "\n"


def _json_change(ch: Change) -> dict[str, Any]:
    names = CELL_KEYS if ch.what == "cell" else KEY_COLUMNS
    d = asdict(ch)
    d["key"] = dict(zip(names, ch.key))
    for k in ("base", "new"):
        d[k] = None if math.isnan(d[k]) else d[k]
    d["delta"] = None if math.isnan(ch.delta) else ch.delta
    return d


def to_json(c: Comparison) -> dict[str, Any]:
    out: dict[str, Any] = {
        "base": c.base, "new": c.new, "tol": c.tol, "tol_scenario": c.tol_scenario,
        "any_change": c.any_change,
        "verdict": c.verdict, "exit_code": c.exit_code, "cells_compared": c.cells_compared,
        "jobs_compared": c.jobs_compared if c.jobs_judged else None,
    }
    for name in ("regressions", "new_failures", "only_base", "only_new", "cache_misses",
                 "improvements", "fixed"):
        out[name] = [_json_change(ch) for ch in getattr(c, name)]
    return out
