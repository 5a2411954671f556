"""Failed jobs grouped by reason, so that one cause repeated over a whole grid reads as one line.

Reasons of the same cause differ only in numbers (a consultation count, a port, a line) and in
the job's own scenario id or file; those are masked to build the group key, and each group keeps
its first reason verbatim as the example to print.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterable, Mapping

#: A row status that is a success; every other status (failed, or one a later version adds)
#: counts as not ok.
STATUS_OK = "ok"
#: The status of a job that raised (``execute.run_job``).
STATUS_FAILED = "failed"

_NUMBER = re.compile(r"\d+(?:\.\d+)?")


@dataclass
class FailureGroup:
    """Failed jobs sharing one cause: ``count`` jobs, ``example`` the first reason as written,
    ``variants`` how many distinct reason texts the group holds, ``jobs`` the first few job
    labels (scenario / planner / llm / mode)."""

    example: str
    count: int = 0
    variants: int = 0
    jobs: list[str] = field(default_factory=list)
    _texts: set[str] = field(default_factory=set, repr=False)


def is_failed(row: Mapping[str, object]) -> bool:
    """Every status but ``ok`` counts as a failed job (an unknown status is never taken as ok)."""
    return str(row.get("status", "")) != STATUS_OK


def job_label(row: Mapping[str, object]) -> str:
    return " / ".join(str(row.get(k, "")) for k in ("scenario_id", "planner", "llm", "mode"))


def _group_key(row: Mapping[str, object]) -> str:
    reason = str(row.get("failure_reason") or f"status {row.get('status', '')!r}")
    for own in (row.get("scenario_file"), row.get("scenario_id")):
        if own:
            reason = reason.replace(str(own), "<scenario>")
    return _NUMBER.sub("#", reason)


def group_failures(rows: Iterable[Mapping[str, object]], keep_jobs: int = 3) -> list[FailureGroup]:
    """The failed rows grouped by cause, largest group first (ties in first-seen order)."""
    groups: dict[str, FailureGroup] = {}
    for r in rows:
        if not is_failed(r):
            continue
        reason = str(r.get("failure_reason") or f"status {r.get('status', '')!r}")
        g = groups.setdefault(_group_key(r), FailureGroup(example=reason))
        g.count += 1
        g._texts.add(reason)
        g.variants = len(g._texts)
        if len(g.jobs) < keep_jobs:
            g.jobs.append(job_label(r))
    return sorted(groups.values(), key=lambda g: -g.count)  # stable: ties stay first-seen


def failure_lines(rows: Iterable[Mapping[str, object]], total: int | None = None) -> list[str]:
    """The lines a command prints about failed jobs: a heading, then one line per cause with
    its count and the first jobs it hit. Empty when nothing failed."""
    groups = group_failures(rows)
    n = sum(g.count for g in groups)
    if not n:
        return []
    of = f" of {total}" if total is not None else ""
    lines = [f"{n}{of} jobs failed, {len(groups)} distinct reason{'s' if len(groups) != 1 else ''}:"]
    for g in groups:
        similar = f" (and {g.variants - 1} similar)" if g.variants > 1 else ""
        more = ", ..." if g.count > len(g.jobs) else ""
        lines.append(f"  {g.count} x {g.example}{similar}")
        lines.append(f"      e.g. {'; '.join(g.jobs)}{more}")
    return lines
