"""A worker loads, checks and indexes each scenario file once (``experiment.loaded``): a job
gives the same row whether it runs first in a fresh worker or after others of its scenario,
and no job changes the scenario or the map index it shares with the next one."""

from __future__ import annotations

import hashlib
import os
import shutil
from dataclasses import fields, is_dataclass

import numpy as np
import pytest
import shapely

from dualad_cli.experiment import loaded
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.execute import run_job
from dualad_cli.experiment.grid import plan_jobs, scan_scenarios
from dualad_cli.experiment.scenario_sets import resolve_scenarios
from dualad_cli.planners.base import planner_names
from dualad_cli.reasoning.resources import WorkerResources
from dualad_cli.scenario.io import save_scenario
from dualad_cli.scenario.synth import generate_scenario


def fingerprint(obj, h=None, seen=None):
    """A digest of everything reachable from ``obj``: array bytes, shapely geometries (WKB),
    numbers, strings, containers, dataclass fields and object attributes."""
    h = h or hashlib.sha256()
    seen = seen if seen is not None else set()
    if isinstance(obj, (str, bytes, int, float, bool, type(None))):
        h.update(repr(obj).encode())
        return h
    if id(obj) in seen:
        return h
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            for v in obj.ravel():
                fingerprint(v, h, seen)
        else:
            h.update(str(obj.dtype).encode() + str(obj.shape).encode() + obj.tobytes())
    elif isinstance(obj, shapely.Geometry):
        h.update(shapely.to_wkb(obj))
    elif isinstance(obj, dict):
        for k, v in obj.items():
            fingerprint(k, h, seen)
            fingerprint(v, h, seen)
    elif isinstance(obj, (list, tuple, set, frozenset)):
        for v in (sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj):
            fingerprint(v, h, seen)
    elif is_dataclass(obj):
        for f in fields(obj):
            fingerprint(getattr(obj, f.name), h, seen)
    elif hasattr(obj, "__dict__"):
        # Lazy parts a job may add (cached properties, prepared flags) are functions of the
        # map alone; the fields set when the index was built must not change.
        for k, v in sorted(vars(obj).items()):
            if k not in LAZY:
                fingerprint(v, h, seen)
    else:
        h.update(repr(type(obj)).encode())
    return h


#: MapIndex attributes filled on first use (``functools.cached_property``, preparation flag).
LAZY = {"roadblock_polygons", "drivable_area", "intersection_area", "_lanes_prepared"}


@pytest.fixture(scope="module", params=["lead", pytest.param("junction", marks=pytest.mark.slow)])
def scenes(request, tmp_path_factory, two_scenes):
    """Two scenes in a folder: the lead-car and empty-road scenes (fast), or the lead-car scene
    and a 15 s junction scene of the suite with lights and crossing agents (slow)."""
    d = tmp_path_factory.mktemp("loaded")
    shutil.copyfile(two_scenes / "lead.json", d / "lead.json")
    if request.param == "lead":
        shutil.copyfile(two_scenes / "empty.json", d / "empty.json")
    else:
        save_scenario(generate_scenario("starting_left_turn", seed=0, index=0), d / "turn.json")
    return d


def grid(folder, llms=("none",)):
    cfg = RunConfig(scenarios=(str(folder),), llms=llms, workers=1)
    infos, invalid = scan_scenarios(resolve_scenarios([str(folder)]))
    assert not invalid
    names = [p for p in planner_names() if not p.startswith("test-")]
    return cfg, plan_jobs(cfg, infos, names)


#: Wall-clock columns: the job's and the advisor's time, which differ from run to run.
CLOCK_COLUMNS = {"runtime_s", "llm_latency_s"}


def without_runtime(row):
    return {k: v for k, v in row.items() if k not in CLOCK_COLUMNS}


def test_a_job_gives_the_same_row_first_in_a_fresh_worker_and_after_others(scenes, monkeypatch):
    """Cold: every job in a fresh cache. Warm: the jobs in grid order, sharing what was loaded;
    the scenario and map index each first job loaded are unchanged after all of them."""
    cfg, jobs = grid(scenes)
    jobs += grid(scenes, llms=("rules",))[1][:4]  # the reasoning layer over the first planners
    with WorkerResources() as res:
        cold = []
        for job in jobs:
            loaded.clear()  # as a fresh worker: the file is read, checked and indexed for it
            cold.append(without_runtime(run_job(job, cfg, res)))
        loaded.clear()
        reads: list[str] = []
        real = loaded.load_checked
        monkeypatch.setattr(loaded, "load_checked", lambda p: reads.append(str(p)) or real(p))
        warm, first = [], {}
        for job in jobs:
            if job.scenario_file not in first:
                entry = loaded.loaded(job.scenario_file, job.scenario_id, job.scenario_type)
                first[job.scenario_file] = (entry, fingerprint(entry.scenario).hexdigest(),
                                            fingerprint(entry.map_index).hexdigest())
            warm.append(without_runtime(run_job(job, cfg, res)))
    assert all(r["status"] == "ok" for r in cold), [r["failure_reason"] for r in cold]
    assert warm == cold
    # Each file was read once; every later job of its scenario reused it.
    assert len(reads) == len(first) == 2
    for path, (entry, scenario_digest, index_digest) in first.items():
        assert loaded.loaded(path, entry.scenario.id, entry.scenario.scenario_type) is entry
        assert fingerprint(entry.scenario).hexdigest() == scenario_digest
        assert fingerprint(entry.map_index).hexdigest() == index_digest
    loaded.clear()


def test_a_file_replaced_between_two_jobs_is_read_again(tmp_path, two_scenes):
    f = tmp_path / "s.json"
    shutil.copyfile(two_scenes / "lead.json", f)
    loaded.clear()
    first = loaded.loaded(f, "lead", "following_lane_with_lead")
    assert loaded.loaded(f, "lead", "following_lane_with_lead") is first
    shutil.copyfile(two_scenes / "empty.json", tmp_path / "other.json")
    os.replace(tmp_path / "other.json", f)
    with pytest.raises(Exception, match=r"s\.json: id: the file holds scenario 'empty'"):
        loaded.loaded(f, "lead", "following_lane_with_lead")
    assert loaded.loaded(f, "empty", "on_straight_road").scenario.id == "empty"
    loaded.clear()


def test_the_cache_keeps_only_the_last_files(two_scenes, tmp_path):
    loaded.clear()
    for i in range(loaded.MAX_LOADED + 2):
        shutil.copyfile(two_scenes / "empty.json", tmp_path / f"{i}.json")
        loaded.loaded(tmp_path / f"{i}.json", "empty", "on_straight_road")
    assert list(loaded._LOADED) == [str(tmp_path / f"{i}.json")
                                    for i in range(2, loaded.MAX_LOADED + 2)]
    loaded.clear()
