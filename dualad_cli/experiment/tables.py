"""Score tables from results rows: summary.csv, summary.md and a rich table, like the paper's.

Scores are on the paper's 0-100 scale (nuPlan's final score x 100). nuPlan's aggregate is the
plain mean of the scenario scores (reference A.4: the per-type weighting cancels out), and
nuPlan drops failed simulations from that mean. We report that number over completed jobs, the
count of failed jobs beside it, and a second score that counts every failed job as 0, so a
planner cannot look better by failing on its hardest scenarios.

Every table groups by scenario set (``experiment.sets``): a row of results.csv counts once in
each set its ``sets`` column names. summary.csv is long form, one row per (set, planner, llm,
encoder, mode, scenario_type), with ``scenario_type = "all"`` for the whole set. summary.md shows the wide tables: per planner the bare
row, then one row per (llm, encoder), NR-CLS and R-CLS side by side, each with its delta to the
bare planner (the improvement the paper reports); then the same per scenario type.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import pandas as pd
from rich.table import Table

# The row statuses live in ``failures`` (a run's workers import it; this module imports pandas).
from dualad_cli.experiment.failures import STATUS_FAILED as STATUS_FAILED
from dualad_cli.experiment.failures import STATUS_OK as STATUS_OK
from dualad_cli.experiment.sets import NO_SET, SET_COLUMN, SETS_COLUMN, expand_sets
from dualad_cli.sim.state import Mode

#: Papers print nuPlan scores (in [0, 1]) on a 0-100 scale.
PERCENT = 100.0
#: The scenario_type value of the rows that cover the whole set.
ALL_TYPES = "all"
#: Decimals in the Markdown and rich tables (the paper prints two).
DECIMALS = 2
#: The llm (and encoder) value of a bare planner's rows.
NO_LLM = "none"
VARIANT_KEYS = ("planner", "llm", "encoder")
#: The scenario set of an expanded row (``experiment.sets.expand_sets``).
SET_KEY = SET_COLUMN
GROUP_KEYS = (SET_KEY,) + VARIANT_KEYS + ("mode", "scenario_type")
#: ``llm_failures``: consultations without a usable model answer in the cell's ok jobs (under
#: ``--parse robust`` a job keeps its previous cap then); a job with no usable answer at all is
#: failed instead (docs/llm.md).
SUMMARY_COLUMNS = GROUP_KEYS + ("scenarios", "completed", "failed", "score", "score_failed_as_0",
                                "llm_failures")
MODE_LABEL = {Mode.NON_REACTIVE.value: "NR-CLS", Mode.REACTIVE.value: "R-CLS"}


@dataclass(frozen=True)
class Summary:
    """``long``: the summary.csv frame; ``wide`` / ``by_type``: the two Markdown tables."""

    long: pd.DataFrame
    wide: pd.DataFrame
    by_type: pd.DataFrame


def _frame(rows: Sequence[Mapping[str, object]]) -> pd.DataFrame:
    """The rows as a frame, one row per (job, set): a scenario in two sets counts in both."""
    cols = ["scenario_id", "scenario_type", *VARIANT_KEYS, "mode", "status", "score",
            "llm_failures", SETS_COLUMN]
    df = pd.DataFrame([{c: r.get(c, "") for c in cols} for r in rows], columns=cols)
    for c in cols:
        if c not in ("score", "llm_failures"):
            df[c] = df[c].fillna("").astype(str)
    df["score"] = pd.to_numeric(df["score"], errors="coerce")
    df["llm_failures"] = pd.to_numeric(df["llm_failures"], errors="coerce").fillna(0).astype(int)
    df["ok"] = df["status"] == STATUS_OK
    return expand_sets(df)


#: The frame every table reads: one row per (job, set), ``ok`` and numeric ``score`` added.
results_frame = _frame


def _aggregate(df: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Per group: job count, completed, failed, mean over completed, mean with failures = 0."""
    ok_score = df["score"].where(df["ok"])
    work = df.assign(ok_score=ok_score, zero_score=ok_score.fillna(0.0),
                     ok_llm_failures=df["llm_failures"].where(df["ok"], 0))
    g = work.groupby(keys, sort=False, dropna=False)
    out = pd.DataFrame({
        "scenarios": g.size(),
        "completed": g["ok"].sum().astype(int),
        "score": g["ok_score"].mean() * PERCENT,
        "score_failed_as_0": g["zero_score"].mean() * PERCENT,
        "llm_failures": g["ok_llm_failures"].sum().astype(int),
    }).reset_index()
    out["failed"] = out["scenarios"] - out["completed"]
    return out


def summarize(rows: Sequence[Mapping[str, object]]) -> Summary:
    """Aggregate results rows (as read from results.csv) into the summary tables."""
    df = _frame(rows)
    base = [SET_KEY, *VARIANT_KEYS, "mode"]
    overall = _aggregate(df, base).assign(scenario_type=ALL_TYPES)
    per_type = _aggregate(df, base + ["scenario_type"])
    long = pd.concat([overall, per_type], ignore_index=True)[list(SUMMARY_COLUMNS)] if len(df) else \
        pd.DataFrame(columns=list(SUMMARY_COLUMNS))
    return Summary(long=long, wide=_widen(overall, [SET_KEY, *VARIANT_KEYS]),
                   by_type=_widen(per_type, [SET_KEY, *VARIANT_KEYS, "scenario_type"]))


def _is_bare(llm: object) -> bool:
    return str(llm) in ("", NO_LLM)


def _variant_order(keys: list[tuple], index: list[str]) -> list[tuple]:
    """Planners in first-seen order; under each, the bare planner first, then its (llm,
    encoder) variants in first-seen order (a resumed or merged run may have mixed them)."""
    pi, li = index.index("planner"), index.index("llm")
    planners = list(dict.fromkeys(k[pi] for k in keys))
    si = index.index(SET_KEY) if SET_KEY in index else None
    sets = list(dict.fromkeys(k[si] for k in keys)) if si is not None else []
    return sorted(keys, key=lambda k: (sets.index(k[si]) if si is not None else 0,
                                       planners.index(k[pi]), not _is_bare(k[li])))


def _widen(agg: pd.DataFrame, index: list[str]) -> pd.DataFrame:
    """One row per index tuple; per mode: CLS, its delta to the bare planner, CLS with
    failures as 0, jobs, failed.

    ``delta`` is the variant's CLS minus that of the same planner without a language model
    (on the same scenario type in the per-type table), the improvement the paper's tables
    report; it is empty for the bare planner itself or when the bare planner was not run.
    """
    if agg.empty:
        return pd.DataFrame(columns=index)
    order = _variant_order(list(dict.fromkeys(
        map(tuple, agg[index].itertuples(index=False, name=None)))), index)
    modes = [m for m in MODE_LABEL if m in set(agg["mode"])]
    lookup = {(*k, m): (float(s), float(z), int(n), int(f), int(lf)) for k, m, s, z, n, f, lf in zip(
        agg[index].itertuples(index=False, name=None), agg["mode"], agg["score"],
        agg["score_failed_as_0"], agg["scenarios"], agg["failed"], agg["llm_failures"])}
    li = index.index("llm")
    records = []
    for key in order:
        rec: dict[str, object] = dict(zip(index, key))
        # The bare planner's key: same planner (and scenario type), llm and encoder "none".
        bare = tuple(NO_LLM if k in ("llm", "encoder") else v for k, v in zip(index, key))
        for m in modes:
            label = MODE_LABEL[m]
            score, zero, n, failed, llm_failed = lookup.get((*key, m), (math.nan, math.nan, 0, 0, 0))
            base = lookup.get((*bare, m), (math.nan,))[0]
            rec[label] = score
            rec[f"{label} delta"] = math.nan if _is_bare(key[li]) else score - base
            rec[f"{label} (fail=0)"] = zero
            rec[f"{label} n"] = n
            rec[f"{label} failed"] = failed
            rec[f"{label} llm failures"] = llm_failed
        records.append(rec)
    return pd.DataFrame.from_records(records)


def _cell(value: object, signed: bool = False) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        return f"{value:+.{DECIMALS}f}" if signed else f"{value:.{DECIMALS}f}"
    return str(value)


def markdown_table(df: pd.DataFrame) -> str:
    """A GitHub Markdown table (no extra dependency); NaN prints as '-'."""
    if df.empty:
        return "_no results_\n"
    cols = list(df.columns)
    numeric = [pd.api.types.is_numeric_dtype(df[c]) for c in cols]
    lines = ["| " + " | ".join(cols) + " |",
             "|" + "|".join("---:" if n else "---" for n in numeric) + "|"]
    signed = [c.endswith(" delta") for c in cols]
    for rec in df.itertuples(index=False, name=None):
        lines.append("| " + " | ".join(_cell(v, sg) for v, sg in zip(rec, signed)) + " |")
    return "\n".join(lines) + "\n"


def _without_zero_llm_failures(df: pd.DataFrame) -> pd.DataFrame:
    """The wide table without its ``llm failures`` columns when no consultation failed (a
    run of bare planners, or models that always answered): they would only hold zeros."""
    cols = [c for c in df.columns if c.endswith(" llm failures")]
    if cols and not df[cols].fillna(0).to_numpy().any():
        return df.drop(columns=cols)
    return df


def _one_set(df: pd.DataFrame) -> bool:
    return SET_KEY not in df.columns or df[SET_KEY].nunique() <= 1


def _without_single_set(df: pd.DataFrame) -> pd.DataFrame:
    """A table of one set leaves the set column out (the title line names the set)."""
    return df.drop(columns=[SET_KEY]) if SET_KEY in df.columns and _one_set(df) else df


def set_line(summary: Summary) -> str:
    """``Set: hard55`` above the tables of a one-set run ('' for an unnamed set or several)."""
    df = summary.wide
    if SET_KEY not in df.columns or df.empty or not _one_set(df) or df[SET_KEY].iloc[0] == NO_SET:
        return ""
    return f"Set: `{df[SET_KEY].iloc[0]}`.\n\n"


def summary_markdown(summary: Summary, title: str = "Closed-loop scores") -> str:
    line = set_line(summary)
    summary = Summary(summary.long, _without_single_set(_without_zero_llm_failures(summary.wide)),
                      _without_single_set(_without_zero_llm_failures(summary.by_type)))
    return (
        f"# {title}\n\n"
        f"{line}"
        "Scores on the 0-100 scale (nuPlan CLS x 100), mean over completed jobs as nuPlan "
        "aggregates; `delta` is the change against the same planner without a language model "
        "(`llm` none); `(fail=0)` counts every failed job as 0; `n` is the number of jobs "
        "(scenarios), `failed` how many of them failed (a model job without any usable model answer "
        "is failed); `llm failures` counts the consultations of completed jobs that got no "
        "usable answer (the previous speed cap was kept).\n\n"
        f"{markdown_table(summary.wide)}\n"
        "## Per scenario type\n\n"
        f"{markdown_table(summary.by_type)}"
    )


def write_summaries(rows: Sequence[Mapping[str, object]], out_dir: str | Path) -> Summary:
    """Write ``summary.csv`` and ``summary.md`` into ``out_dir``; returns the summary.

    Both also carry the paired statistics (``experiment.paired``: wins / losses / ties and the
    bootstrap interval, as extra summary.csv columns); summary.md adds the paper and metric
    layouts (``experiment.layouts``), also written as ``paper_table*.csv`` and ``metrics.csv``,
    and links the pictures of ``dualad plot``.
    """
    from dualad_cli.experiment import layouts, paired

    out = Path(out_dir)
    summary = summarize(rows)
    extras = layouts.build_extras(rows, summary, out)
    long = summary.long.merge(extras.paired, on=list(GROUP_KEYS), how="left") \
        if len(extras.paired) else summary.long.reindex(
            columns=[*SUMMARY_COLUMNS, *paired.PAIRED_COLUMNS])
    for c in paired.COUNT_COLUMNS:  # bare rows have none: keep the counts integers
        long[c] = long[c].astype("Int64")
    with open(out / "summary.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([*SUMMARY_COLUMNS, *paired.PAIRED_COLUMNS])
        for rec in long[[*SUMMARY_COLUMNS, *paired.PAIRED_COLUMNS]].itertuples(index=False, name=None):
            w.writerow(["" if _missing(v) else v for v in rec])
    (out / "summary.md").write_text(summary_markdown(summary) + extras.markdown(), encoding="utf-8")
    extras.write_csvs(out)
    return summary


def _missing(v: object) -> bool:
    return v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v))


def variant_label(planner: str, llm: str, encoder: str) -> str:
    """``idm`` for a bare planner, ``idm + rules (raw)`` with an upper layer."""
    if llm in ("", "none"):
        return planner
    return f"{planner} + {llm}" + (f" ({encoder})" if encoder not in ("", "none") else "")


def rich_table(summary: Summary, title: str = "Closed-loop scores (0-100)") -> Table:
    """The main table for the terminal: one variant column, then per mode the score, its delta
    to the bare planner, the score with failures as 0, and jobs/failed.

    Columns that would say nothing are left out so the table fits a narrow terminal: the delta
    when no planner runs with a language model, the failed-as-0 score when nothing failed.
    The Markdown and CSV summaries always keep every column.
    """
    table = Table(title=title)
    df = summary.wide
    with_set = not _one_set(df)
    if with_set:
        table.add_column("set", no_wrap=True)
    table.add_column("planner", no_wrap=True)
    labels = [m for m in MODE_LABEL.values() if m in df.columns]
    with_llm = bool((df["llm"].astype(str) != "none").any()) if len(df) else False
    any_failed = any(int(v) > 0 for lb in labels for v in df[f"{lb} failed"].fillna(0))
    any_llm_failed = any(int(v) > 0 for lb in labels
                         for v in df.get(f"{lb} llm failures", pd.Series(dtype=int)).fillna(0))
    for label in labels:
        table.add_column(label, justify="right", no_wrap=True)
        if with_llm:
            table.add_column("delta", justify="right", no_wrap=True)
        if any_failed:
            table.add_column("fail=0", justify="right", no_wrap=True)
        table.add_column("n/failed", justify="right", no_wrap=True)
        if any_llm_failed:
            table.add_column("llm fail", justify="right", no_wrap=True)
    for rec in df.to_dict("records"):
        cells = [variant_label(str(rec["planner"]), str(rec["llm"]), str(rec["encoder"]))]
        if with_set:
            cells.insert(0, str(rec[SET_KEY]))
        for label in labels:
            cells.append(_cell(rec[label]))
            if with_llm:
                cells.append(_cell(rec[f"{label} delta"], signed=True))
            if any_failed:
                cells.append(_cell(rec[f"{label} (fail=0)"]))
            cells.append(f"{rec[f'{label} n']}/{rec[f'{label} failed']}")
            if any_llm_failed:
                cells.append(str(rec[f"{label} llm failures"]))
        table.add_row(*cells)
    return table
