"""Saved rollouts: a file per job, loaded back equal to the in-memory rollout; resume ignores
them."""

from __future__ import annotations

import numpy as np
import pytest

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.rollout_store import (AUTO_MAX_JOBS, load_rollout, rollout_path,
                                                 save_rollout, should_save)
from dualad_cli.experiment.runner import load_results, row_key, run_experiment
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.reasoning.advisor import ReasoningConfig, wrap_planner
from dualad_cli.reasoning.resources import WorkerResources
from dualad_cli.scenario.io import load_scenario
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode


def assert_rollouts_equal(a, b):
    assert (a.planner, a.mode, a.red_connectors) == (b.planner, b.mode, b.red_connectors)
    for f in a.ego.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a.ego, f), getattr(b.ego, f))
    assert a.agents.ids == b.agents.ids
    for f in ("kind", "x", "y", "heading", "vx", "vy", "length", "width", "valid"):
        x, y = getattr(a.agents, f), getattr(b.agents, f)
        np.testing.assert_array_equal(x, y)
        assert x.dtype == y.dtype
    assert list(a.planner_info) == list(b.planner_info)
    for k in a.planner_info:
        np.testing.assert_array_equal(a.planner_info[k], b.planner_info[k])


@pytest.mark.parametrize("mode", [Mode.NON_REACTIVE, Mode.REACTIVE])
def test_a_saved_rollout_loads_back_equal_to_the_one_in_memory(two_scenes, tmp_path, mode):
    sc = load_scenario(two_scenes / "lead.json")
    index = MapIndex(sc.map)
    ctx = PlannerContext(sc, index)
    planner = wrap_planner(build_planner("idm", ctx), ReasoningConfig(llm="rules"), ctx, WorkerResources())
    ro = rollout(sc, planner, mode=mode, map_index=index)
    assert "llm_cap" in ro.planner_info and planner.answers
    path = save_rollout(tmp_path / "r.npz", ro, planner, {"scenario_id": sc.id, "llm": "rules"})
    saved = load_rollout(path)
    assert_rollouts_equal(saved.to_rollout(sc), ro)
    steps, speeds, texts = zip(*planner.answers)
    assert list(saved.answer_steps) == list(steps) == list(range(0, len(ro.ego), 10))
    np.testing.assert_array_equal(saved.answer_speeds, speeds)
    assert saved.answer_texts == texts
    assert saved.meta["llm"] == "rules" and saved.meta["scenario_id"] == sc.id


def test_a_file_that_is_not_a_rollout_is_a_clean_error(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(DualadError, match="x.npz: not a rollout file"):
        load_rollout(bad)
    np.savez(tmp_path / "y.npz", a=np.zeros(2))
    with pytest.raises(DualadError, match="not a dualad rollout file"):
        load_rollout(tmp_path / "y.npz")


def test_file_names_stay_inside_the_folder_and_keep_keys_apart(tmp_path):
    a = rollout_path(tmp_path, ("../../etc", "idm", "http://h:1/v1#m", "paper", "nr"))
    b = rollout_path(tmp_path, ("../../etc", "idm", "http://h:1/v1#n", "paper", "nr"))
    assert a.parent == tmp_path / "rollouts" and b.parent == a.parent and a != b
    assert "/" not in a.name and not a.name.startswith(".")


def test_the_default_saves_small_grids_only():
    assert should_save(None, AUTO_MAX_JOBS) and not should_save(None, AUTO_MAX_JOBS + 1)
    assert should_save(True, 10**6) and not should_save(False, 1)


def test_a_run_saves_one_file_per_job_and_resume_ignores_them(two_scenes, tmp_path):
    out = tmp_path / "o"
    cfg = RunConfig(scenarios=(str(two_scenes),), planners=("idm",), llms=("none", "rules"),
                    modes=("nr",), workers=1, out=str(out))
    first = run_experiment(cfg)
    rows = load_results(out)
    paths = {rollout_path(out, row_key(r)) for r in rows}
    assert len(paths) == 4 and all(p.is_file() for p in paths)
    assert sorted((out / "rollouts").iterdir()) == sorted(paths)
    for r in rows:
        saved = load_rollout(rollout_path(out, row_key(r)))
        assert saved.meta["sets"] == [two_scenes.name]
        assert repr(saved.meta["score"]) == r["score"]  # the row's exact value
    # A stray or damaged file in rollouts/ does not disturb a resume.
    (out / "rollouts" / "stray.npz").write_bytes(b"junk")
    next(iter(paths)).write_bytes(b"junk")
    again = run_experiment(cfg)
    assert (again.jobs_run, again.jobs_skipped) == (0, 4)
    assert load_results(out) == rows == first.rows


def test_no_save_rollouts_writes_none(two_scenes, tmp_path):
    run_experiment(RunConfig(scenarios=(str(two_scenes / "empty.json"),), planners=("log-replay",),
                             modes=("nr",), workers=1, out=str(tmp_path / "o"), save_rollouts=False))
    assert not (tmp_path / "o" / "rollouts").exists()
