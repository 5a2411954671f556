"""The job grid: the scenarios of a run (ids and types read before the first job), and the jobs
built from them.

One job = (scenario file, planner, llm, encoder, mode). ``plan_jobs`` lays the grid out
scenario-major, so a partial run covers every variant of the early scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.results import Key
from dualad_cli.experiment.scenario_sets import ResolvedScenarios
from dualad_cli.sim.state import Mode


@dataclass(frozen=True, slots=True)
class ScenarioInfo:
    """A scenario file of the run, with the id and type read from it (its header, or a full
    check when the header did not read)."""

    path: str
    id: str
    scenario_type: str
    #: The sets this file came from (``experiment.sets``).
    sets: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Job:
    """One closed-loop job; picklable, so it can be shipped to a worker process."""

    scenario_file: str
    scenario_id: str
    scenario_type: str
    planner: str
    llm: str
    encoder: str
    mode: Mode
    #: The sets the scenario belongs to (the row's ``sets`` column; not part of the key).
    sets: tuple[str, ...] = ()
    #: Where to save the rollout (``rollout_store``); None = not saved.
    rollout_file: str | None = None

    @property
    def key(self) -> Key:
        return (self.scenario_id, self.planner, self.llm, self.encoder, self.mode.value)


def scan_scenarios(resolved: ResolvedScenarios, workers: int = 1, memo=None
                   ) -> tuple[list[ScenarioInfo], list[str]]:
    """Read every file's id and type; returns the scenarios and the problems of the files
    skipped. Headers are read here; a file whose header does not read is checked in full, many
    such files in ``workers`` processes (``experiment.scan``), in file order; files an
    ``experiment.scan.ScanMemo`` holds unchanged are not read again. The full check of the
    others runs in their first job (``experiment.loaded``).

    Two files holding the same scenario id are an error: results are keyed by id.
    """
    from dualad_cli.experiment.scan import check_files

    infos: list[ScenarioInfo] = []
    invalid: list[str] = []
    by_id: dict[str, str] = {}
    for f, check in zip(resolved.files, check_files(resolved.files, workers, memo)):
        if check.problems:
            invalid.extend(check.problems)
            continue
        expected = resolved.expected_ids.get(f)
        if expected is not None and expected != check.id:
            invalid.append(f"{f}: id: the set file names this file {expected!r} but it holds {check.id!r}")
            continue
        if check.id in by_id:
            raise DualadError(f"{f}: id: scenario id {check.id!r} is also used by {by_id[check.id]}; "
                              "results are keyed by id, so ids must be unique in a run")
        by_id[check.id] = str(f)
        infos.append(ScenarioInfo(str(f), check.id, check.scenario_type, resolved.file_sets.get(f, ())))
    return infos, invalid


def plan_jobs(cfg: RunConfig, scenarios: Sequence[ScenarioInfo], planners: Sequence[str]) -> list[Job]:
    """The full grid, scenario-major so a partial run covers every variant of early scenarios."""
    return [
        Job(s.path, s.id, s.scenario_type, p, llm, enc, mode, s.sets)
        for s in scenarios
        for p in planners
        for llm, enc in cfg.variants()
        for mode in cfg.modes
    ]
