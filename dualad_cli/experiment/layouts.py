"""Report layouts beyond the long summary: the paper's tables and the per-metric table.

``paper``: DualAD's Table I (scenario sets as column groups, NR-CLS and R-CLS under each; one
row per planner and per planner + model), and, when the grid holds them, Table II (models x
planners) and Table III (the text encoder against the raw state). A cell is the score over
completed jobs (0-100, nuPlan's rule), the best of a column in bold, and for a model row its
delta to the bare planner in parentheses. A cell with failed jobs carries a footnote marker (the
paper marks the share of failed simulations the same way), and the footnote gives the count,
the share and the score with failures as 0. ``log-replay`` is the logged expert, printed as
the reference it is and never bold: the bold marks the best planner.

``metrics``: per (set, variant, mode) the means over completed jobs of every nuPlan metric, on
the 0-100 scale (for the pass / fail metrics: the share of jobs that pass), and the at-fault
collision rate (share of jobs with an at-fault collision), so one sees why a score moved.

Every layout is a ``Layout``: a frame for CSV (numbers unrounded) and its Markdown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import pandas as pd

from dualad_cli.experiment.sets import set_label
from dualad_cli.experiment.tables import (DECIMALS, MODE_LABEL, NO_LLM, PERCENT, SET_KEY,
                                          Summary, markdown_table, results_frame, variant_label)

#: Footnote markers, in the order cells need them (then doubled: ††, ‡‡, ...).
MARKERS = ("†", "‡", "§", "¶", "‖")
#: The logged expert: a reference row, never the bold "best".
REFERENCE_PLANNERS = ("log-replay",)
#: The text encoder of the paper (Table I uses it when the grid has several).
PAPER_ENCODER = "paper"
LAYOUTS = ("long", "paper", "metrics")


@dataclass(frozen=True)
class Layout:
    """One rendered table: its CSV frame, Markdown text and the file stem it is written to."""

    name: str
    title: str
    frame: pd.DataFrame
    markdown: str


@dataclass
class _Cell:
    score: float
    delta: float
    jobs: int
    failed: int
    zero: float


def _marker(i: int) -> str:
    return MARKERS[i % len(MARKERS)] * (i // len(MARKERS) + 1)


def _fmt(v: float, signed: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:+.{DECIMALS}f}" if signed else f"{v:.{DECIMALS}f}"


def _lookup(wide: pd.DataFrame) -> dict[tuple, _Cell]:
    """(set, planner, llm, encoder, mode) -> the wide summary's numbers of that cell."""
    out: dict[tuple, _Cell] = {}
    for rec in wide.to_dict("records"):
        for mode, label in MODE_LABEL.items():
            if label not in rec or not rec.get(f"{label} n"):
                continue
            out[(rec[SET_KEY], rec["planner"], rec["llm"], rec["encoder"], mode)] = _Cell(
                float(rec[label]), float(rec[f"{label} delta"]), int(rec[f"{label} n"]),
                int(rec[f"{label} failed"]), float(rec[f"{label} (fail=0)"]))
    return out


def _grid(name: str, title: str, caption: str, rows: Sequence[tuple[str, dict]],
          cols: Sequence[tuple[str, dict]], cells: Mapping[tuple, _Cell],
          row_header: str = "planner") -> Layout:
    """A table of ``rows`` x ``cols``; each row and column is a label and a partial cell key
    (set, planner, llm, encoder, mode) whose union is the cell's key."""
    keys = ("set", "planner", "llm", "encoder", "mode")

    def cell_of(r: dict, c: dict) -> _Cell | None:
        k = {**r, **c}
        return cells.get(tuple(k[x] for x in keys))

    def competes(r: dict, c: dict) -> bool:
        return {**r, **c}["planner"] not in REFERENCE_PLANNERS

    # Best per column on the printed (rounded) value, so equal-looking cells are both bold.
    best: dict[str, float] = {}
    for clabel, c in cols:
        vals = [round(x.score, DECIMALS) for _, r in rows if (x := cell_of(r, c)) is not None
                and competes(r, c) and not math.isnan(x.score)]
        if vals:
            best[clabel] = max(vals)
    notes: list[str] = []
    md_rows, csv_rows = [], []
    for rlabel, r in rows:
        md = [rlabel]
        rec: dict[str, object] = {"row": rlabel, **{k: v for k, v in r.items() if k != "set"}}
        for clabel, c in cols:
            x = cell_of(r, c)
            if x is None:
                md.append("-")
                rec.update({f"{clabel}": math.nan, f"{clabel} delta": math.nan,
                            f"{clabel} jobs": 0, f"{clabel} failed": 0})
                continue
            text = _fmt(x.score)
            if clabel in best and not math.isnan(x.score) and competes(r, c) \
                    and round(x.score, DECIMALS) == best[clabel]:
                text = f"**{text}**"
            if not math.isnan(x.delta):
                text += f" ({_fmt(x.delta, signed=True)})"
            if x.failed:
                mark = _marker(len(notes))
                share = 100.0 * x.failed / x.jobs
                notes.append(f"{mark} {rlabel}, {clabel}: {x.failed} of {x.jobs} simulations "
                             f"failed ({share:.1f} %); the score is the mean over the "
                             f"{x.jobs - x.failed} that finished, {_fmt(x.zero)} with failures "
                             "counted as 0.")
                text += mark
            md.append(text)
            rec.update({clabel: x.score, f"{clabel} delta": x.delta, f"{clabel} jobs": x.jobs,
                        f"{clabel} failed": x.failed})
        md_rows.append(md)
        csv_rows.append(rec)
    header = [row_header, *[c for c, _ in cols]]
    lines = [f"### {title}", "", caption, "",
             "| " + " | ".join(header) + " |",
             "|---|" + "|".join("---:" for _ in cols) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in md_rows]
    if notes:
        lines += [""] + [f"{n}  " for n in notes]
    return Layout(name, title, pd.DataFrame.from_records(csv_rows), "\n".join(lines) + "\n")


def _variants(wide: pd.DataFrame) -> list[tuple[str, str, str]]:
    """(planner, llm, encoder) in the summary's order (planner first-seen, bare first)."""
    return list(dict.fromkeys(zip(wide["planner"], wide["llm"], wide["encoder"])))


def _columns(wide: pd.DataFrame, sets: Sequence[str], modes: Sequence[str]) -> list[tuple[str, dict]]:
    many = len(sets) > 1 or sets[0] != ""
    return [(f"{set_label(s)} {MODE_LABEL[m]}" if many else MODE_LABEL[m], {"set": s, "mode": m})
            for s in sets for m in modes]


def _row(p: str, llm: str, enc: str, show_encoder: bool) -> tuple[str, dict]:
    label = variant_label(p, llm, enc if show_encoder else "none")
    return label, {"planner": p, "llm": llm, "encoder": enc}


def paper_tables(summary: Summary) -> list[Layout]:
    """Table I always (when there are results); Table II with two or more models; Table III
    when some planner + model ran with both encoders."""
    wide = summary.wide
    if wide.empty:
        return []
    cells = _lookup(wide)
    sets = list(dict.fromkeys(wide[SET_KEY]))
    modes = [m for m in MODE_LABEL if any(k[4] == m for k in cells)]
    variants = _variants(wide)
    cols = _columns(wide, sets, modes)
    encoders_of: dict[tuple[str, str], list[str]] = {}
    for p, llm, enc in variants:
        if llm != NO_LLM:
            encoders_of.setdefault((p, llm), []).append(enc)
    # Table I: the bare planners and each model with the paper's encoder (or the one it ran).
    primary = {k: (PAPER_ENCODER if PAPER_ENCODER in v else v[0]) for k, v in encoders_of.items()}
    t1_rows = [_row(p, llm, enc, False) for p, llm, enc in variants
               if llm == NO_LLM or primary[(p, llm)] == enc]
    out = [_grid("paper_table1", "Table I: planners with and without the model",
                 "Closed-loop score (0-100) per scenario set, mean over completed jobs; the "
                 "best planner of each column in **bold**, a model's change against the bare "
                 "planner in parentheses; markers point to failed simulations.",
                 t1_rows, cols, cells)]
    models = list(dict.fromkeys(llm for p, llm, _ in variants if llm != NO_LLM))
    if len(models) >= 2:
        # Table II: a row per model (and the bare planners), a column group per planner; a
        # cell is that planner with that model and its Table I encoder.
        planners = list(dict.fromkeys(p for p, _ in encoders_of))
        t2_cols = [(f"{p} {label}", {**c, "planner": p}) for p in planners for label, c in cols]
        t2_cells = {(s, p, llm, "*", m): x for (s, p, llm, enc, m), x in cells.items()
                    if llm == NO_LLM or primary.get((p, llm)) == enc}
        t2_rows = [("no model" if llm == NO_LLM else llm, {"llm": llm, "encoder": "*"})
                   for llm in [NO_LLM, *models]]
        out.append(_grid("paper_table2", "Table II: models x planners",
                         "Closed-loop score (0-100) of each planner with each model and without "
                         "one, per set and mode; the best of each column in **bold**, the change "
                         "against the bare planner in parentheses; markers point to failed "
                         "simulations.", t2_rows, t2_cols, t2_cells, row_header="model"))
    both = [(p, llm) for (p, llm), encs in encoders_of.items() if len(set(encs)) >= 2]
    if both:
        rows = []
        for p, llm in both:
            rows.append(_row(p, NO_LLM, "none", False))
            for enc in encoders_of[(p, llm)]:
                label = variant_label(p, llm, "none") + (" (text encoder)" if enc == PAPER_ENCODER
                                                         else f" ({enc} state)")
                rows.append((label, {"planner": p, "llm": llm, "encoder": enc}))
        out.append(_grid("paper_table3", "Table III: the text encoder against the raw state",
                         "As Table I; each model once with the paper's text encoder and once "
                         "with the raw ego-frame state (the ablation).",
                         list({lab: (lab, r) for lab, r in rows}.values()), cols, cells))
    return out


# --------------------------------------------------------------------------- metrics

#: results.csv metric column -> (table header, how it is aggregated).
METRIC_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("no_ego_at_fault_collisions", "at-fault collisions %", "rate_below_1"),
    ("drivable_area_compliance", "drivable", "mean"),
    ("driving_direction_compliance", "direction", "mean"),
    ("ego_is_making_progress", "making progress", "mean"),
    ("ego_progress_along_expert_route", "progress", "mean"),
    ("time_to_collision_within_bound", "TTC", "mean"),
    ("speed_limit_compliance", "speed limit", "mean"),
    ("ego_is_comfortable", "comfort", "mean"),
)


def metrics_table(rows: Sequence[Mapping[str, object]]) -> Layout:
    """Per (set, planner, llm, encoder, mode): completed jobs, the at-fault collision rate and
    every metric's mean over completed jobs where it applies (x 100)."""
    df = results_frame(rows)
    names = [m for m, _, _ in METRIC_COLUMNS]
    raw = pd.DataFrame([{m: r.get(m, "") for m in names} for r in rows])
    if df.empty:
        return Layout("metrics", "Per-metric means", pd.DataFrame(), "_no results_\n")
    # results_frame expanded rows into sets: repeat each row's metrics the same way.
    from dualad_cli.experiment.sets import SETS_COLUMN, split_sets

    reps = [len(split_sets(r.get(SETS_COLUMN, ""))) for r in rows]
    raw = raw.loc[raw.index.repeat(reps)].reset_index(drop=True)
    for m in names:
        df[m] = pd.to_numeric(raw[m], errors="coerce").where(df["ok"])
    keys = [SET_KEY, "planner", "llm", "encoder", "mode"]
    records = []
    for key, g in df.groupby(keys, sort=False):
        rec: dict[str, object] = dict(zip(keys, key))
        rec["jobs"] = int(len(g))
        rec["completed"] = int(g["ok"].sum())
        for m, header, how in METRIC_COLUMNS:
            v = g[m].dropna()
            if how == "rate_below_1":
                rec[header] = float((v < 1.0).mean() * PERCENT) if len(v) else math.nan
            else:
                rec[header] = float(v.mean() * PERCENT) if len(v) else math.nan
        records.append(rec)
    frame = pd.DataFrame.from_records(records)
    # Set by set, in the run's order; within a set the grid's order (groupby kept it).
    rank = {n: i for i, n in enumerate(dict.fromkeys(df[SET_KEY]))}
    frame = frame.sort_values(SET_KEY, key=lambda c: c.map(rank), kind="stable")
    frame = frame.reset_index(drop=True)
    show = frame.copy()
    show.insert(0, "variant", [variant_label(p, l, e) for p, l, e in
                               zip(frame["planner"], frame["llm"], frame["encoder"])])
    show["mode"] = show["mode"].map(lambda m: MODE_LABEL.get(m, m))
    show[SET_KEY] = show[SET_KEY].map(set_label)
    show = show.drop(columns=["planner", "llm", "encoder"])
    show = show[[SET_KEY, "variant", "mode", *[c for c in show.columns
                                               if c not in (SET_KEY, "variant", "mode")]]]
    md = ("## Per-metric means\n\n"
          "Over completed jobs, 0-100: `at-fault collisions %` is the share of jobs with an "
          "at-fault collision (metric below 1); every other column is the metric's mean x 100 "
          "(for pass / fail metrics: the share of jobs that pass), over the jobs where it "
          "applies.\n\n" + markdown_table(show))
    return Layout("metrics", "Per-metric means", frame, md)


# --------------------------------------------------------------------------- paired


def paired_markdown(paired: pd.DataFrame) -> str:
    """The whole-set rows of ``paired.paired_stats`` as a Markdown table."""
    from dualad_cli.experiment.paired import LEVEL, RESAMPLES, SEED

    head = ("## Paired comparison with the bare planner\n\n"
            "Per scenario, the variant's score minus the bare planner's (0-100) on the scenarios "
            "where both jobs completed: wins, losses and ties, the mean delta and its "
            f"{LEVEL:.0%} percentile bootstrap interval ({RESAMPLES} resamples, seed {SEED}); "
            "`unpaired` counts the variant's scenarios without a completed pair (failed jobs).\n\n")
    if paired.empty:
        return head + "_no model variants_\n"
    p = paired[paired["scenario_type"] == "all"]
    show = pd.DataFrame({
        SET_KEY: p[SET_KEY].map(set_label),
        "variant": [variant_label(a, b, c) for a, b, c in zip(p["planner"], p["llm"], p["encoder"])],
        "mode": p["mode"].map(lambda m: MODE_LABEL.get(m, m)),
        "pairs": p["pairs"], "wins": p["wins"], "losses": p["losses"], "ties": p["ties"],
        "unpaired": p["unpaired"], "mean delta": p["mean_delta"],
        "95% CI": [f"[{_fmt(lo, True)}, {_fmt(hi, True)}]" for lo, hi in
                   zip(p["delta_ci_low"], p["delta_ci_high"])],
    })
    return head + markdown_table(show.reset_index(drop=True))


# --------------------------------------------------------------------------- figures


def figures_markdown(out_dir: str | Path) -> str:
    """Links to the PNGs ``dualad plot`` wrote under DIR/plots ('' when there are none)."""
    d = Path(out_dir) / "plots"
    pngs = sorted(d.glob("*.png")) if d.is_dir() else []
    if not pngs:
        return ""
    lines = ["## Figures", ""]
    lines += [f"- [{p.stem}](plots/{p.name})" for p in pngs]
    return "\n".join(lines) + "\n"


@dataclass
class Extras:
    """The layouts and statistics summary.md and summary.csv add to the long summary."""

    paper: list[Layout] = field(default_factory=list)
    metrics: Layout | None = None
    paired: pd.DataFrame = field(default_factory=pd.DataFrame)
    figures: str = ""

    def markdown(self) -> str:
        parts = []
        if self.paper:
            parts.append("## Paper layout\n\n" + "\n".join(t.markdown for t in self.paper))
        parts.append(paired_markdown(self.paired))
        if self.metrics is not None:
            parts.append(self.metrics.markdown)
        if self.figures:
            parts.append(self.figures)
        return "\n" + "\n".join(parts)

    def write_csvs(self, out_dir: str | Path) -> list[Path]:
        """``paper_table1.csv`` (and 2, 3 when present), ``metrics.csv``; returns the paths."""
        out = Path(out_dir)
        written = []
        for t in [*self.paper, *([self.metrics] if self.metrics is not None else [])]:
            path = out / f"{t.name}.csv"
            t.frame.to_csv(path, index=False)
            written.append(path)
        return written


def build_extras(rows: Sequence[Mapping[str, object]], summary: Summary,
                 out_dir: str | Path | None = None) -> Extras:
    from dualad_cli.experiment.paired import paired_stats

    return Extras(paper=paper_tables(summary), metrics=metrics_table(rows),
                  paired=paired_stats(rows),
                  figures=figures_markdown(out_dir) if out_dir is not None else "")


__all__ = ["LAYOUTS", "Layout", "paper_tables", "metrics_table", "paired_markdown",
           "figures_markdown", "Extras", "build_extras"]
