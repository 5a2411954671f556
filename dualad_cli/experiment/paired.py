"""Paired statistics: each model variant against its bare planner, scenario by scenario.

A mean hides the story: a model can lift a planner's average while making many scenarios
worse. For every (set, planner, llm, encoder, mode) with a language model, and the bare planner
of the same set and mode, the scenarios where both jobs completed are paired and the delta
``variant - bare`` (0-100 scale) is counted as a win (> 0), a loss (< 0) or a tie (equal within
``TIE_TOLERANCE``), with a percentile bootstrap 95 % interval of the mean delta.

Failed jobs are not paired (no score to compare) but counted: ``unpaired`` is the number of the
variant's scenarios without a completed pair (the variant or the bare job failed, or the bare
planner did not run there). The per-variant failure counts stay in the score tables.

The bootstrap is deterministic: each group draws from its own generator seeded by ``seed`` and a
CRC of the group's key, so a group's interval does not change when other groups are added.
"""

from __future__ import annotations

import zlib
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from dualad_cli.experiment.tables import (ALL_TYPES, GROUP_KEYS, NO_LLM, PERCENT, SET_KEY,
                                          VARIANT_KEYS, results_frame)

#: Resamples of the bootstrap and its seed (fixed: the same rows give the same interval).
RESAMPLES = 10_000
SEED = 0
#: Two-sided level of the interval.
LEVEL = 0.95
#: |delta| at most this (on the [0, 1] score scale) is a tie: equal up to float noise.
TIE_TOLERANCE = 1e-9
COUNT_COLUMNS = ("pairs", "wins", "losses", "ties", "unpaired")
PAIRED_COLUMNS = ("pairs", "wins", "losses", "ties", "unpaired", "mean_delta", "delta_ci_low",
                  "delta_ci_high")


def bootstrap_ci(deltas: np.ndarray, *, seed: int | Sequence[int] = SEED,
                 resamples: int = RESAMPLES, level: float = LEVEL) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``deltas`` (shape (n,)).

    ``resamples`` samples of n indices drawn with replacement by ``np.random.default_rng(seed)``
    (one ``integers(0, n, size=(resamples, n))`` call); the interval is the ``(1 - level) / 2``
    and ``(1 + level) / 2`` quantiles (numpy's default linear rule) of the resampled means.
    NaN for no deltas.
    """
    d = np.asarray(deltas, dtype=float)
    if d.size == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, d.size, size=(resamples, d.size))
    means = d[idx].mean(axis=1)
    lo, hi = np.quantile(means, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return (float(lo), float(hi))


def group_seed(key: Sequence[object], seed: int = SEED) -> list[int]:
    """The generator seed of one group: the run seed and a CRC32 of its key (stable across
    processes and Python versions, unlike ``hash``)."""
    return [int(seed), zlib.crc32("\x1f".join(map(str, key)).encode("utf-8"))]


def paired_counts(deltas: np.ndarray, tol: float = TIE_TOLERANCE) -> tuple[int, int, int]:
    """(wins, losses, ties) of deltas on the [0, 1] scale."""
    d = np.asarray(deltas, dtype=float)
    return (int((d > tol).sum()), int((d < -tol).sum()), int((np.abs(d) <= tol).sum()))


def paired_stats(rows: Sequence[Mapping[str, object]], *, seed: int = SEED,
                 resamples: int = RESAMPLES) -> pd.DataFrame:
    """One row per (set, planner, llm, encoder, mode, scenario_type) of a model variant
    (``scenario_type = all`` for the whole set), with ``PAIRED_COLUMNS``; deltas x 100."""
    df = results_frame(rows)
    cols = list(GROUP_KEYS) + list(PAIRED_COLUMNS)
    if df.empty:
        return pd.DataFrame(columns=cols)
    bare = df[df["llm"].isin(["", NO_LLM])]
    bare_ok = {(s, p, m, sid): sc for s, p, m, sid, sc, ok in zip(
        bare[SET_KEY], bare["planner"], bare["mode"], bare["scenario_id"], bare["score"], bare["ok"])
        if ok}
    variants = df[~df["llm"].isin(["", NO_LLM])]
    records = []
    keys = [SET_KEY, *VARIANT_KEYS, "mode"]
    for key, grp in variants.groupby(keys, sort=False):
        s, p, _llm, _enc, m = key
        base = np.array([bare_ok.get((s, p, m, sid), np.nan) for sid in grp["scenario_id"]])
        paired = grp["ok"].to_numpy() & ~np.isnan(base)
        delta = (grp["score"].to_numpy() - base)
        types = grp["scenario_type"].to_numpy()
        for stype in [ALL_TYPES, *dict.fromkeys(types)]:
            sel = np.ones(len(grp), bool) if stype == ALL_TYPES else types == stype
            d = delta[sel & paired]
            wins, losses, ties = paired_counts(d)
            lo, hi = bootstrap_ci(d * PERCENT, seed=group_seed((*key, stype), seed),
                                  resamples=resamples)
            records.append({**dict(zip(keys, key)), "scenario_type": stype, "pairs": int(d.size),
                            "wins": wins, "losses": losses, "ties": ties,
                            "unpaired": int((sel & ~paired).sum()),
                            "mean_delta": float(d.mean() * PERCENT) if d.size else float("nan"),
                            "delta_ci_low": lo, "delta_ci_high": hi})
    out = pd.DataFrame.from_records(records, columns=cols)
    # Set by set (in the run's order), then the variants in the order the grid lists them.
    rank = {n: i for i, n in enumerate(dict.fromkeys(df[SET_KEY]))}
    out["_rank"] = out[SET_KEY].map(rank)
    return out.sort_values("_rank", kind="stable").drop(columns="_rank").reset_index(drop=True)


__all__ = ["RESAMPLES", "SEED", "LEVEL", "TIE_TOLERANCE", "PAIRED_COLUMNS", "bootstrap_ci",
           "group_seed", "paired_counts", "paired_stats"]
