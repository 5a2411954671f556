"""Which scenario sets a job belongs to: the ``sets`` column of results.csv and its readers.

A run may cover several sets (``--scenarios hard55.yaml --scenarios superhard24.yaml``, or a
``scenarios:`` list in an experiment file). A set is named after where it came from: a set file
by its file name without the extension (``hard55.yaml`` -> ``hard55``), a folder by its name, the
built-in suite ``builtin``; a scenario file named on its own belongs to no named set (``""``).

results.csv stays one row per job (the job key does not change): a scenario in two sets runs
once, and its rows name both sets in the ``sets`` column, separated by ``;``. Every reader
(tables, pictures, comparisons) expands a row into one row per set with ``expand_sets`` and
groups by the ``set`` column it adds, so such a scenario counts in both. A results.csv without
the column (written before it existed) is one set named ``""``.

Resuming a folder: a set name stands for the same scenarios in every invocation. run.yaml
records, per set, how many members it names and a digest of them (part of the run fingerprint);
resuming with a set of the same name that names other members is refused, since the rows
already labelled with that name would then count in a set they are not in. New sets may be
added on resume; rows of earlier invocations are then relabelled with every set that now holds
their scenario.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Mapping, Sequence

from dualad_cli.errors import DualadError

if TYPE_CHECKING:  # a run's workers use the names here, not the tables: no pandas import
    import pandas as pd

#: The results.csv column: the names of a job's sets, joined by SET_SEPARATOR.
SETS_COLUMN = "sets"
SET_SEPARATOR = ";"
#: The column ``expand_sets`` adds: one set name per expanded row.
SET_COLUMN = "set"
#: The name of the set of scenario files given on their own (and of rows without a sets column).
NO_SET = ""
#: The set name of the built-in generated suite (its cache folder name says nothing).
BUILTIN_SET = "builtin"
#: Key of the set digests inside run.yaml's ``fingerprint`` mapping.
FINGERPRINT_KEY = "sets"


def set_name_of(spec: str | Path, *, kind: str) -> str:
    """The set name of one ``--scenarios`` value; ``kind`` is ``set-file``, ``folder``, ``file``
    or ``builtin``. Raises DualadError for a name holding the separator."""
    if kind == "builtin":
        return BUILTIN_SET
    if kind == "file":
        return NO_SET
    p = Path(spec)
    name = p.stem if kind == "set-file" else (p.resolve().name or str(p))
    if SET_SEPARATOR in name:
        raise DualadError(f"{p}: a set name may not contain {SET_SEPARATOR!r} (it separates the "
                          f"names in the {SETS_COLUMN} column); rename the "
                          f"{'file' if kind == 'set-file' else 'folder'}")
    return name


def members_digest(members: Iterable[str]) -> str:
    """``"<count>:<sha256 prefix>"`` of a set's member names (order-free)."""
    names = sorted(set(members))
    h = hashlib.sha256("\n".join(names).encode("utf-8")).hexdigest()[:16]
    return f"{len(names)}:{h}"


def join_sets(names: Iterable[str]) -> str:
    """The ``sets`` cell of a row: names in the given order, duplicates dropped."""
    return SET_SEPARATOR.join(dict.fromkeys(n for n in names if n != NO_SET))


def split_sets(cell: object) -> list[str]:
    """The set names of a ``sets`` cell; an empty or missing cell is the one set ``""``."""
    if cell is None or (isinstance(cell, float) and cell != cell):
        return [NO_SET]
    names = [n for n in str(cell).split(SET_SEPARATOR) if n != ""]
    return list(dict.fromkeys(names)) or [NO_SET]


def expand_sets(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (results row, set): the rows of ``df`` with a ``set`` column added.

    A row whose ``sets`` cell names two sets appears twice, once per set, so it counts in
    both; a frame without the ``sets`` column (or an empty cell) gives set ``""``. The order of
    the rows is kept; the index is reset.
    """
    if SETS_COLUMN not in df.columns:
        return df.assign(**{SET_COLUMN: NO_SET}).reset_index(drop=True)
    names = df[SETS_COLUMN].map(split_sets)
    out = df.assign(**{SET_COLUMN: names}).explode(SET_COLUMN, ignore_index=True)
    out[SET_COLUMN] = out[SET_COLUMN].fillna(NO_SET).astype(str)
    return out


def set_order(values: Iterable[str]) -> list[str]:
    """Set names in first-seen order (the order the run listed them)."""
    return list(dict.fromkeys(values))


def set_label(name: str) -> str:
    """How tables print a set name (the unnamed set of loose scenario files: ``scenarios``)."""
    return name if name != NO_SET else "scenarios"


# --------------------------------------------------------------------------- resume


def check_resume(old_record: Mapping | None, digests: Mapping[str, str], where: Path) -> None:
    """Refuse to resume when a set of the same name now names other members.

    ``digests`` are this invocation's ``members_digest`` per set name; ``old_record`` the
    stored run.yaml (None for a new folder)."""
    if not old_record:
        return
    stored = dict((old_record.get("fingerprint") or {}).get(FINGERPRINT_KEY) or {})
    diffs = [f"{name!r}: stored {stored[name]}, now {d}" for name, d in digests.items()
             if name in stored and stored[name] != d]
    if diffs:
        raise DualadError(
            f"{where}: a set of the same name holds other scenarios than in this folder's run "
            f"({'; '.join(diffs)}; members:digest); its rows would count in the wrong set. "
            "Rerun with the stored set, rename the set, or choose another --out")


def record_sets(record: dict, old_record: Mapping | None, digests: Mapping[str, str]) -> dict:
    """Put the set names (stored first, then new ones) and their digests into run.yaml's
    record; returns the record."""
    old_fp = dict((old_record or {}).get("fingerprint") or {})
    merged = {**dict(old_fp.get(FINGERPRINT_KEY) or {}), **dict(digests)}
    fp = dict(record.get("fingerprint") or {})
    fp[FINGERPRINT_KEY] = merged
    record["fingerprint"] = fp
    record["sets"] = list(merged)
    return record


def relabel(rows: Mapping[tuple, Mapping[str, str]], scenario_sets: Mapping[str, Sequence[str]],
            order: Sequence[str]) -> dict[tuple, str]:
    """New ``sets`` cells for stored rows whose scenario is in this run.

    ``rows``: job key -> row (as stored); ``scenario_sets``: scenario id -> the sets that hold
    it in this invocation; ``order``: every set name of the folder, in run.yaml order. A row
    keeps the stored names of sets this invocation does not list and gains every listed set
    that holds its scenario. Returns only the cells that change.
    """
    current = {n for names in scenario_sets.values() for n in names}
    rank = {n: i for i, n in enumerate(order)}
    changed: dict[tuple, str] = {}
    for key, row in rows.items():
        sid = str(row.get("scenario_id", ""))
        if sid not in scenario_sets:
            continue
        stored = [n for n in split_sets(row.get(SETS_COLUMN)) if n != NO_SET and n not in current]
        names = sorted({*stored, *scenario_sets[sid]} - {NO_SET},
                       key=lambda n: (rank.get(n, len(rank)), n))
        cell = join_sets(names)
        if cell != (row.get(SETS_COLUMN) or ""):
            changed[key] = cell
    return changed


__all__ = ["SETS_COLUMN", "SET_SEPARATOR", "SET_COLUMN", "NO_SET", "BUILTIN_SET",
           "set_name_of", "members_digest", "join_sets", "split_sets", "expand_sets",
           "set_order", "set_label", "check_resume", "record_sets", "relabel"]
