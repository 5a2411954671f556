"""Hard-set selection: keep the N scenarios on which a planner scores worst (the Hard-55 rule).

DualAD's Hard-55 are nuPlan scenarios where IDM did badly; Super-Hard-24 those where PDM-Closed
did badly. Here the rule is explicit and reproducible: run the selecting planner without a
language model in one mode (nr-cls or r-cls), sort its scenarios by score, ascending, ties broken
by scenario id, and keep the first N. A failed job counts as score 0: a planner that cannot even
finish a scenario did as badly as it can there.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import NO_LLM, RunConfig, parse_mode
from dualad_cli.experiment.grid import scan_scenarios
from dualad_cli.experiment.results import RESULTS_FILE, load_results
from dualad_cli.experiment.resume import ran_default_suite, read_run_record
from dualad_cli.experiment.scenario_sets import (ScenarioSet, SetEntry, entry_path, read_id_list,
                                                 relative_path, resolve_scenarios, suite_seed,
                                                 suite_version, write_set_file)
from dualad_cli.experiment.tables import STATUS_OK
from dualad_cli.sim.state import Mode

#: Score names accepted by ``--score`` and the mode each one scores.
SCORE_NAMES = {"nr-cls": Mode.NON_REACTIVE, "r-cls": Mode.REACTIVE}
#: The score a failed job contributes to the ranking.
FAILED_SCORE = 0.0


@dataclass(frozen=True, slots=True)
class Scored:
    """One scenario's selection score (in [0, 1]) and where its file is."""

    id: str
    score: float
    file: str | None


def score_mode(score: str) -> Mode:
    key = score.strip().lower()
    if key not in SCORE_NAMES:
        raise DualadError(f"--score: {score!r} is not one of {', '.join(SCORE_NAMES)}")
    return parse_mode(key)


def planner_scores(rows: Sequence[Mapping[str, str]], planner: str, mode: Mode) -> list[Scored]:
    """The bare planner's score per scenario in ``mode``; failed jobs score 0."""
    out = []
    for r in rows:
        if r.get("planner") != planner or r.get("llm", NO_LLM) != NO_LLM or r.get("mode") != mode.value:
            continue
        ok = r.get("status") == STATUS_OK and r.get("score") not in (None, "")
        out.append(Scored(str(r["scenario_id"]), float(r["score"]) if ok else FAILED_SCORE,
                          r.get("scenario_file") or None))
    return out


def select_worst(scored: Sequence[Scored], count: int) -> list[Scored]:
    """The ``count`` lowest scores; equal scores are ordered by scenario id (deterministic)."""
    if count < 1:
        raise DualadError(f"--count: must be >= 1, got {count}")
    return sorted(scored, key=lambda s: (s.score, s.id))[:count]


def hard_set(rows: Sequence[Mapping[str, str]], *, planner: str, score: str, count: int,
             set_path: str | Path, name: str | None = None, suite_version: str | None = None,
             seed: int | None = None, results_dir: str | Path | None = None) -> ScenarioSet:
    """Build the set file content for the ``count`` worst scenarios of ``planner``.

    Raises DualadError when the rows hold no job of that planner (without LLM) in that mode.
    """
    mode = score_mode(score)
    scored = planner_scores(rows, planner, mode)
    if not scored:
        raise DualadError(f"no results of planner {planner!r} without a language model in mode "
                          f"{mode.value!r}; run it first or pass other --results")
    chosen = select_worst(scored, count)
    set_file = Path(set_path)
    entries = tuple(
        SetEntry(s.id, entry_path(Path(s.file), set_file) if s.file else None, s.score)
        for s in chosen
    )
    selection = {
        "rule": f"the {count} lowest {score.lower()} scores of {planner} (no language model); "
                "ties by scenario id; failed jobs score 0",
        "planner": planner,
        "llm": NO_LLM,
        "score": score.lower(),
        "count": count,
        "selected": len(entries),
        "candidates": len(scored),
    }
    if results_dir is not None:
        selection["results"] = relative_path(Path(results_dir), set_file)
    return ScenarioSet(
        name=name or set_file.stem,
        entries=entries,
        description=f"{len(entries)} hardest of {len(scored)} scenarios for {planner} by {score.lower()}",
        suite_version=suite_version,
        seed=seed,
        selection=selection,
    )


def set_from_ids(ids: Sequence[str], available: Mapping[str, str | Path], *, set_path: str | Path,
                 name: str | None = None, source: str | None = None,
                 suite_version: str | None = None, seed: int | None = None) -> ScenarioSet:
    """A set of the given ids, in the given order; ids without a file go under ``missing``."""
    set_file = Path(set_path)
    entries = tuple(SetEntry(i, entry_path(Path(available[i]), set_file)) for i in ids if i in available)
    missing = tuple(i for i in ids if i not in available)
    selection: dict[str, object] = {"rule": "listed ids", "requested": len(ids), "found": len(entries)}
    if source is not None:
        selection["ids_file"] = source
    return ScenarioSet(
        name=name or set_file.stem,
        entries=entries,
        missing=missing,
        description=f"{len(entries)} of {len(ids)} listed scenarios",
        suite_version=suite_version,
        seed=seed,
        selection=selection,
    )


# --------------------------------------------------------------------------- select-hard


@dataclass(frozen=True, slots=True)
class Selection:
    """A written set file: its content and the candidate files skipped as invalid."""

    sset: ScenarioSet
    skipped: tuple[str, ...] = ()
    requested: int | None = None


def _seed(default_suite: bool, given: int | None) -> int | None:
    """The seed of the candidate suite: given, or the built-in suite's when that was used."""
    if given is not None:
        return given
    return suite_seed() if default_suite else None


def select_listed(ids_file: Path, set_out: Path, *, scenarios: Sequence[str] = (),
                  name: str | None = None, seed: int | None = None) -> Selection:
    """``select-hard --from-ids``: a set of the listed ids among the candidate scenarios
    (default: the built-in suite), written to ``set_out``."""
    ids = read_id_list(ids_file)
    infos, invalid = scan_scenarios(resolve_scenarios(list(scenarios)))
    sset = set_from_ids(ids, {s.id: s.path for s in infos}, set_path=set_out, name=name,
                        source=str(ids_file), suite_version=suite_version(),
                        seed=_seed(not scenarios, seed))
    write_set_file(sset, set_out)
    return Selection(sset, tuple(invalid), len(ids))


def select_hardest(set_out: Path, *, planner: str, score: str, count: int,
                   scenarios: Sequence[str] = (), results: Path | None = None,
                   name: str | None = None, seed: int | None = None, controller: str = "lqr",
                   workers: int | None = None, callbacks: Mapping[str, Any] | None = None
                   ) -> Selection:
    """``select-hard``: the ``count`` worst scenarios of ``planner`` as a set file.

    Reuses the rows of ``results`` when it holds a results file and no ``scenarios`` are
    given; otherwise runs the planner (into ``results`` when given, resuming it). Whether the
    candidates are the built-in suite comes from the run's ``run.yaml``.
    """
    from dualad_cli.experiment.runner import run_experiment

    mode = score_mode(score)
    skipped: tuple[str, ...] = ()
    if results is not None and not scenarios and (results / RESULTS_FILE).is_file():
        rows, results_dir = load_results(results), results
        rec = read_run_record(results) or {}
        version = None if rec.get("suite_version") is None else str(rec["suite_version"])
        default_suite = ran_default_suite(rec)
    else:
        if results is not None and not scenarios:
            raise DualadError(f"{results / RESULTS_FILE}: no such results file; pass --scenarios "
                              "to run the selecting planner into that folder")
        cfg = RunConfig(scenarios=tuple(scenarios), planners=(planner,), llms=(NO_LLM,),
                        modes=(mode,), controller=controller, workers=workers,
                        out=None if results is None else str(results))
        result = run_experiment(cfg, **dict(callbacks or {}))
        if result.interrupted:
            raise DualadError(f"interrupted; rerun with --results {result.out_dir} to resume")
        skipped = tuple(result.invalid)
        rows, results_dir, version = result.rows, result.out_dir, suite_version()
        default_suite = not scenarios
    sset = hard_set(rows, planner=planner, score=score, count=count, set_path=set_out, name=name,
                    suite_version=version, seed=_seed(default_suite, seed), results_dir=results_dir)
    write_set_file(sset, set_out)
    return Selection(sset, skipped)
