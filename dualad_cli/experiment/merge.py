"""``dualad merge OUT DIR...``: one results folder from several (shards, batch-queue runs).

Every folder must hold a run of the same experiment: its run.yaml's ``fingerprint`` (controller,
model settings, the sets' member digests) equal to the first folder's, else the merge is refused
naming the folder and the settings that differ. Rows are combined by job key (scenario,
planner, llm, encoder, mode): a job found in two folders with the same status and score is kept
once (a resumed shard run twice, an overlapping batch job); with another status or score the
merge is refused, naming both folders, since picking one would hide a difference. ``OUT`` gets
results.csv, run.yaml (the union of the grids, a valid record to resume or replay with
``dualad run --config OUT/run.yaml``), the saved rollouts of the kept rows, and the summaries
rebuilt from the rows, as ``dualad report`` builds them.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import yaml

from dualad_cli.errors import DualadError
from dualad_cli.experiment import rollout_store, tables
from dualad_cli.experiment import runner
from dualad_cli.experiment import sets as set_names
from dualad_cli.experiment.results import results_lock
from dualad_cli.experiment.resume import merge_run_record
from dualad_cli.experiment.shards import parse_shard
from dualad_cli.metrics.score import METRIC_NAMES

#: Columns that must agree for two rows of one job to count as the same result.
SAME_RESULT_COLUMNS = ("status", "score")


@dataclass
class MergeResult:
    """What a merge wrote: every row of ``out_dir/results.csv`` and its summary."""

    out_dir: Path
    rows: list[dict[str, str]]
    summary: tables.Summary
    #: Rows per input folder, in the order given.
    counts: dict[str, int]
    #: Jobs found in more than one folder with the same result (kept once).
    duplicates: int = 0
    warnings: list[str] = field(default_factory=list)


def _read_record(folder: Path) -> dict:
    path = folder / runner.RUN_FILE
    if not folder.is_dir():
        raise DualadError(f"{folder}: no such results folder")
    if not path.is_file():
        raise DualadError(f"{path}: no run record; {folder} is not a dualad results folder")
    try:
        record = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError:
        raise DualadError(f"{path}: not valid YAML") from None
    if not isinstance(record, dict) or not isinstance(record.get("fingerprint"), dict):
        raise DualadError(f"{path}: fingerprint: missing; not a run record of dualad run")
    return record


def _fingerprint_diffs(first: dict, other: dict) -> list[str]:
    keys = dict.fromkeys([*first, *other])
    return [f"{k}: {first.get(k)!r} there, {other.get(k)!r} here" for k in keys
            if first.get(k) != other.get(k)]


def _merged_record(records: Sequence[dict], out: Path, folders: Sequence[Path]) -> dict:
    merged = dict(records[0])
    for rec in records[1:]:
        merged = merge_run_record(merged, rec)
    merged.pop("shard", None)  # the union of the shards is the grid itself
    merged["out"] = str(out)
    merged["merged_from"] = [str(f) for f in folders]
    merged["rollouts_saved"] = any(bool(r.get("rollouts_saved")) for r in records)
    return merged


def _shard_warning(records: Sequence[dict]) -> str | None:
    """A warning when the inputs are shards of one N and some of the N are missing."""
    try:
        shards = [parse_shard(r.get("shard")) for r in records]
    except DualadError:
        return None
    if not shards or any(s is None for s in shards) or len({s.count for s in shards}) != 1:
        return None
    n = shards[0].count
    missing = sorted(set(range(1, n + 1)) - {s.index for s in shards})
    if not missing:
        return None
    return (f"warning: shard(s) {', '.join(f'{i}/{n}' for i in missing)} not among the folders: "
            "the merged grid is incomplete")


def merge_runs(out: str | Path, folders: Sequence[str | Path]) -> MergeResult:
    """Merge the results folders ``folders`` into the new folder ``out`` (module docstring)."""
    out = Path(out)
    dirs = [Path(f) for f in folders]
    if not dirs:
        raise DualadError("merge: name at least one results folder to merge")
    resolved = [d.resolve() for d in dirs]
    if len(set(resolved)) != len(resolved):
        raise DualadError("merge: a folder is named twice")
    if out.exists() and not out.is_dir():
        raise DualadError(f"{out}: is a file, not a results folder")
    if out.resolve() in resolved:
        raise DualadError(f"{out}: is also an input; merge into a new folder")
    if (out / runner.RESULTS_FILE).exists():
        raise DualadError(f"{out / runner.RESULTS_FILE}: exists; merge into a new or empty folder")

    records = [_read_record(d) for d in dirs]
    first_fp = records[0]["fingerprint"]
    for d, rec in zip(dirs[1:], records[1:]):
        diffs = _fingerprint_diffs(first_fp, rec["fingerprint"])
        if diffs:
            raise DualadError(f"{d / runner.RUN_FILE}: fingerprint: another experiment than "
                              f"{dirs[0]} ({'; '.join(diffs)}); only runs of the same settings merge")

    kept: dict[runner.Key, dict[str, str]] = {}
    source: dict[runner.Key, Path] = {}
    counts: dict[str, int] = {}
    duplicates = 0
    for d in dirs:
        rows = runner.load_results(d)
        counts[str(d)] = len(rows)
        for row in rows:
            key = runner.row_key(row)
            if key in kept:
                before = kept[key]
                if any(before.get(c, "") != row.get(c, "") for c in SAME_RESULT_COLUMNS):
                    raise DualadError(
                        f"{d / runner.RESULTS_FILE}: job {', '.join(key)}: also in "
                        f"{source[key]} with another result (status {before.get('status')!r} "
                        f"score {before.get('score')!r} there, {row.get('status')!r} "
                        f"{row.get('score')!r} here); remove one of the rows or rerun the job")
                duplicates += 1
                continue
            kept[key] = row
            source[key] = d

    out.mkdir(parents=True, exist_ok=True)
    with results_lock(out):
        record = _merged_record(records, out, dirs)
        store = runner.ResultsStore(out / runner.RESULTS_FILE,
                                    first_columns=(set_names.SETS_COLUMN, *METRIC_NAMES))
        try:
            for key, row in kept.items():
                store.append(row)
                src = rollout_store.rollout_path(source[key], key)
                if src.is_file():
                    dst = rollout_store.rollout_path(out, key)
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(src, dst)
            rows = store.all_rows()
        finally:
            store.close()
        (out / runner.RUN_FILE).write_text(yaml.safe_dump(record, sort_keys=False),
                                           encoding="utf-8")
        summary = tables.write_summaries(rows, out)
    warning = _shard_warning(records)
    return MergeResult(out, rows, summary, counts, duplicates, [warning] if warning else [])
