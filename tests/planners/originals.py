"""The original planners' rollouts (nuPlan's IDMPlanner, tuplan_garage's PDMClosedPlanner) and
our planners driven on the same scenarios, side by side.

The rollouts live in ``<repo>/../shared/reference/original-planners/`` (README there): one CSV per
planner and scenario id (t_s, rear-axle x_m, y_m, vx_mps, ax_mps2, heading_rad; S = N - 1 rows).
The ``synth-*`` scenarios ship with them (``suite-seed5/``); the real logs are imported from
``<repo>/../shared/data`` with default options. Neither is part of the repository (licences).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualad_cli.metrics.score import score_rollout
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.io import load_scenario
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Scenario
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import EgoHistory, Mode, Rollout

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
REFERENCE = SHARED / "reference" / "original-planners"
DATA = SHARED / "data"
#: Our planner name -> the folder of the original's rollouts.
FOLDERS = {"idm": "idm", "pdm-closed": "pdm-closed"}
#: (import format, folder under DATA), as tests/importers/conftest.py.
SOURCES = (("av2", "av2"), ("scenarionet", "nuscenes_scenarionet"), ("commonroad", "commonroad_ngsim"))


def reference_ids(planner: str) -> list[str]:
    """Scenario ids with a rollout of the original ``planner`` (empty if the folder is absent)."""
    folder = REFERENCE / FOLDERS[planner]
    return sorted(p.stem for p in folder.glob("*.csv")) if folder.is_dir() else []


def scenario_files(out: Path, real: bool = True) -> dict[str, Path]:
    """Scenario id -> JSON file: the shipped suite, plus (``real``) the real logs imported into
    ``out`` with default options."""
    from dualad_cli.scenario.importers.batch import import_source

    files = {p.stem: p for p in sorted((REFERENCE / "suite-seed5").glob("*.json"))}
    for fmt, folder in (SOURCES if real else ()):
        if (DATA / folder).is_dir():
            report = import_source(fmt, DATA / folder, out / folder)
            files.update({d.scenario.id: d.output for d in report.done})
    return files


def reference_history(planner: str, scenario_id: str) -> EgoHistory:
    """The original's ego over S samples. Yaw rate and yaw acceleration, absent from the CSV,
    are the bicycle model's: heading and yaw-rate differences per step (0 at the start)."""
    data = np.genfromtxt(REFERENCE / FOLDERS[planner] / f"{scenario_id}.csv", delimiter=",", names=True)
    t, h = data["t_s"], data["heading_rad"]
    dt = np.diff(t)
    yaw_rate = np.zeros_like(t)
    yaw_rate[:-1] = np.angle(np.exp(1j * np.diff(h))) / dt
    yaw_rate[-1] = yaw_rate[-2] if len(t) > 1 else 0.0
    yaw_accel = np.zeros_like(t)
    yaw_accel[1:] = np.diff(yaw_rate) / dt
    zeros = np.zeros_like(t)
    return EgoHistory(t=t, x=data["x_m"], y=data["y_m"], heading=h, vx=data["vx_mps"], vy=zeros,
                      ax=data["ax_mps2"], ay=zeros.copy(), steering=zeros.copy(), yaw_rate=yaw_rate,
                      yaw_accel=yaw_accel)


@dataclass(frozen=True, slots=True)
class Comparison:
    """Ours vs the original on one scenario: max rear-axle position difference (m) over the
    samples both have, and the closed-loop scores (non-reactive) of both rollouts."""

    scenario_id: str
    max_position_diff: float
    cls_ours: float
    cls_original: float
    first_diff_step: int  # first sample more than 0.1 m apart (-1 if none)


def compare(planner_spec: str, planner: str, scenario: Scenario) -> Comparison:
    """Drive ``planner_spec`` on ``scenario`` and compare it with the original ``planner``'s rollout.

    The original's CLS is our metrics on its rollout (same agents, lights and map as ours)."""
    mi = MapIndex(scenario.map)
    ours = rollout(scenario, build_planner(planner_spec, PlannerContext(scenario, mi)),
                   mode=Mode.NON_REACTIVE, map_index=mi)
    ref = reference_history(planner, scenario.id)
    # The first sample of both is the log's ego; the CSV's is rounded to the log's precision.
    first = dataclasses.replace(ref, ay=np.where(np.arange(len(ref)) == 0, ours.ego.ay[0], 0.0))
    theirs: Rollout = dataclasses.replace(ours, ego=first, planner=planner + "-original")
    n = min(len(ref), len(ours.ego))
    diff = np.hypot(ours.ego.x[:n] - ref.x[:n], ours.ego.y[:n] - ref.y[:n])
    over = np.flatnonzero(diff > 0.1)
    return Comparison(scenario.id, float(diff.max()), float(score_rollout(ours, mi).score),
                      float(score_rollout(theirs, mi).score), int(over[0]) if over.size else -1)


def load(path: Path) -> Scenario:
    return load_scenario(path)
