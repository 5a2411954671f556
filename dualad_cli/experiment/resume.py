"""``run.yaml`` and resuming: what a run records about itself, and whether a folder can resume.

Running again into the same folder resumes: finished jobs are skipped (``results.csv``), and a
run whose job-defining settings (``RunConfig.fingerprint``) differ from the stored ``run.yaml``
is refused rather than mixed into the same table. A resumed run may widen the grid; run.yaml
then lists the union of both.
"""

from __future__ import annotations

import platform
from pathlib import Path
from typing import Mapping, Sequence

import dualad_cli
from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import DEFAULT_SUITE_SOURCE, RunConfig, read_yaml
from dualad_cli.experiment.scenario_sets import ResolvedScenarios, suite_version

RUN_FILE = "run.yaml"


def run_record(cfg: RunConfig, out: Path, resolved: ResolvedScenarios, planners: Sequence[str]) -> dict:
    """The run.yaml of this invocation (before merging with a stored one)."""
    rec = cfg.to_dict()
    rec.update({
        "out": str(out),
        "planners": list(planners),
        "scenarios": list(resolved.sources),
        "scenario_files": [str(f) for f in resolved.files],
        "suite_version": suite_version(),
        "package_version": dualad_cli.__version__,
        "python_version": platform.python_version(),
        "fingerprint": cfg.fingerprint(),
        # Recorded, not recognised later from the source label: the candidates of
        # ``select-hard`` and a replay need to know whether the built-in suite ran.
        "default_suite": not cfg.scenarios,
    })
    return rec


def merge_run_record(old: dict, new: dict) -> dict:
    """A resumed run may widen the grid; run.yaml then lists the union of both."""
    merged = dict(new)
    merged["default_suite"] = ran_default_suite(old) or bool(new.get("default_suite"))
    for k in ("planners", "llms", "encoders", "modes", "scenarios", "scenario_files"):
        merged[k] = list(dict.fromkeys([*(old.get(k) or []), *(new.get(k) or [])]))
    return merged


def read_run_record(out: Path) -> dict | None:
    """``out/run.yaml`` as a mapping, None when the folder has none (the one reader of a
    stored run record; ``config.load_experiment`` replays one given as ``--config``).

    A file that is not a YAML mapping is a DualadError naming it."""
    path = out / RUN_FILE
    if not path.is_file():
        return None
    try:
        rec = read_yaml(path, "run record")
    except DualadError as exc:
        raise DualadError(f"{exc}; remove it or choose another --out") from None
    if rec is None:
        return {}
    if not isinstance(rec, dict):
        raise DualadError(f"{path}: top level: expected a mapping; remove it or choose another --out")
    return rec


def ran_default_suite(record: Mapping[str, object]) -> bool:
    """Whether the recorded run ran the built-in suite (its ``default_suite``; folders
    written before that key was recorded name the suite among their scenario sources)."""
    if "default_suite" in record:
        return bool(record["default_suite"])
    sources = record.get("scenarios") or []
    return isinstance(sources, list) and any(str(s).startswith(DEFAULT_SUITE_SOURCE) for s in sources)


def check_resume(out: Path, cfg: RunConfig) -> dict | None:
    """The stored run.yaml of ``out`` (None when there is none), after checking that ``cfg``
    may resume it: a differing fingerprint is a DualadError naming every differing setting."""
    path = out / RUN_FILE
    old = read_run_record(out)
    if old is None:
        return None
    stored = dict(old.get("fingerprint") or {})
    now = cfg.fingerprint()
    # A folder written before a setting joined the fingerprint ran with that setting's default.
    for k, v in RunConfig().fingerprint().items():
        stored.setdefault(k, v)
    diffs = [f"{k}: stored {stored.get(k)!r}, now {v!r}" for k, v in now.items() if stored.get(k) != v]
    if diffs:
        raise DualadError(f"{path}: this folder holds a run with other settings ({'; '.join(diffs)}); "
                          "rerun with the stored settings to resume, or choose another --out")
    return old
