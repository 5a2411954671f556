"""``make baseline``: re-record the regression job on purpose, in one command, offline.

From an empty answer cache, with the embedded local model: run the job, export the model
answers to ``cache.jsonl`` and store the results as ``baseline/`` (results.csv sorted by job
with the timing columns blank, and its summaries). Every job must succeed. Entries of the
export are sorted by key with their timing fields (``created``, ``latency_s``) set to 0, so a
re-record whose behaviour did not change rewrites the same bytes.

    python -m benchmarks.regression.record
"""

from __future__ import annotations

import csv
import json
import shutil
import tempfile
import time
from pathlib import Path

from benchmarks.regression.common import (BASELINE, CACHE_EXPORT, ROOT, TIMING_COLUMNS, dualad,
                                          rel, run_args)
from dualad_cli.experiment.runner import KEY_COLUMNS, RESULTS_FILE, load_results


def _normalised_export(raw: Path, dest: Path) -> int:
    entries = [json.loads(line) for line in raw.read_text(encoding="utf-8").splitlines() if line]
    for e in entries:
        e["created"], e["latency_s"] = 0.0, 0.0
    entries.sort(key=lambda e: e["key"])
    dest.write_text("".join(json.dumps(e, ensure_ascii=False, sort_keys=True) + "\n"
                            for e in entries), encoding="utf-8")
    return len(entries)


def _portable(row: dict[str, str]) -> dict[str, str]:
    """A baseline row: timing columns blank, the scenario file relative to the repository."""
    out = {**row, **{c: "" for c in TIMING_COLUMNS if c in row}}
    f = Path(out.get("scenario_file", ""))
    if f.is_absolute() and f.is_relative_to(ROOT):
        out["scenario_file"] = str(f.relative_to(ROOT))
    return out


def store_baseline(run_dir: Path, dest: Path) -> int:
    """Write ``dest/results.csv`` (rows sorted by job, ``_portable``) and its summaries."""
    rows = load_results(run_dir)
    with open(run_dir / RESULTS_FILE, encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    rows.sort(key=lambda r: tuple(r[k] for k in KEY_COLUMNS))
    tmp = dest.with_name(dest.name + ".new")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    with open(tmp / RESULTS_FILE, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=header, restval="")
        w.writeheader()
        w.writerows(_portable(r) for r in rows)
    if dest.exists():
        shutil.rmtree(dest)
    tmp.rename(dest)
    dualad("report", rel(dest))  # summary.csv and summary.md from the stored rows
    return len(rows)


def main() -> None:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="dualad-baseline-") as tmp:
        tmp_path = Path(tmp)
        cache = tmp_path / "cache"  # empty: every answer is asked again
        dualad(*run_args(tmp_path / "run", cache, "use"))
        dualad("cache", "export", tmp_path / "cache.jsonl", "--cache-dir", cache)
        n_answers = _normalised_export(tmp_path / "cache.jsonl", CACHE_EXPORT)
        n_rows = store_baseline(tmp_path / "run", BASELINE)
    print(f"recorded {n_rows} jobs and {n_answers} model answers in "
          f"{time.perf_counter() - t0:.0f} s: {BASELINE}, {CACHE_EXPORT}")


if __name__ == "__main__":
    main()
