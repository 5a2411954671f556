"""The committed regression job (benchmarks/regression): its answers replay offline to exactly
the committed baseline, and a metric constant or a planner parameter changed by hand makes
`dualad compare` fail. A slice of the grid (one scene, Lattice-IDM bare and with an advisor,
NR-CLS; bare, it fails the TTC metric there and scores 68.75, so weights and parameters show)
keeps this fast; `make regression` replays all of it in CI."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.experiment.runner import KEY_COLUMNS, load_results

REGRESSION = Path(__file__).resolve().parents[1] / "benchmarks" / "regression"
SCENE = REGRESSION / "scenarios" / "reg-lead_vehicle_hard_braking.json.gz"
#: The experiment's llms (none, rules, local): the slice runs every one of them.
SLICE_LLMS = tuple(yaml.safe_load((REGRESSION / "experiment.yaml").read_text())["llms"])
PLANNER = "lattice-idm"

pytestmark = pytest.mark.skipif(not (REGRESSION / "baseline" / "results.csv").is_file(),
                                reason="the regression baseline is not recorded")
runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def in_slice(row) -> bool:
    return (row["scenario_id"] == "reg-lead_vehicle_hard_braking" and row["planner"] == PLANNER
            and row["llm"] in SLICE_LLMS and row["mode"] == "nr")


@pytest.fixture(scope="module")
def base_slice(tmp_path_factory):
    """The baseline's rows of the slice, as a results folder."""
    d = tmp_path_factory.mktemp("base")
    rows = [r for r in load_results(REGRESSION / "baseline") if in_slice(r)]
    assert len(rows) == len(SLICE_LLMS)
    with open(d / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return d


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    d = tmp_path_factory.mktemp("cache")
    res = invoke("cache", "import", REGRESSION / "cache.jsonl", "--cache-dir", d)
    assert res.exit_code == 0, res.output
    return d


@pytest.fixture(scope="module")
def slice_scenes(tmp_path_factory):
    """The slice's scene in a folder named as the job's own (``scenarios``), so its rows
    belong to the same set as the baseline's (docs/cli.md: a folder's set is its name)."""
    d = tmp_path_factory.mktemp("slice") / REGRESSION.joinpath("scenarios").name
    d.mkdir()
    (d / SCENE.name).write_bytes(SCENE.read_bytes())
    return d


def replay(out: Path, cache: Path, scenes: Path) -> tuple[int, int]:
    """(exit code of the offline run, exit code of the compare with the baseline slice)."""
    run = invoke("run", "-s", scenes, "--planners", PLANNER, "--llm", ",".join(SLICE_LLMS),
                 "--modes", "nr", "--cache-mode", "only", "--cache-dir", cache, "--workers", 1,
                 "--out", out, "--no-progress")
    compare = invoke("compare", out.parent / "base", out, "--tol", 0, "--tol-scenario", 0,
                     "--any-change")
    return run.exit_code, compare.exit_code


@pytest.fixture
def work(tmp_path, base_slice):
    (tmp_path / "base").symlink_to(base_slice, target_is_directory=True)
    return tmp_path


def test_the_committed_answers_replay_to_the_committed_baseline(work, cache, slice_scenes):
    assert replay(work / "new", cache, slice_scenes) == (0, 0)  # every answer is in the cache
    rows = load_results(work / "new")
    assert {r["llm"] for r in rows} == set(SLICE_LLMS)
    local = next(r for r in rows if r["llm"] == "local")
    # every consultation of the model answered from the committed cache, no request sent
    assert int(local["llm_calls"]) > 0 and local["llm_requests"] == "0"
    assert local["llm_calls"] == local["llm_cache_hits"]


def test_a_changed_metric_constant_fails_the_compare(work, cache, slice_scenes, monkeypatch):
    from dualad_cli.metrics import score

    cfg = score.score_rollout.__defaults__[-1]
    # the TTC weight of nuPlan's weighted average: 5 -> 4
    monkeypatch.setattr(score.score_rollout, "__defaults__",
                        (*score.score_rollout.__defaults__[:-1], replace(cfg, weight_ttc=4.0)))
    # the drive is the same (every answer still in the cache); the scores move
    assert replay(work / "new", cache, slice_scenes) == (0, 1)


def test_a_changed_planner_parameter_fails_the_compare(work, cache, slice_scenes, monkeypatch):
    from dualad_cli.planners import lattice_idm

    original = lattice_idm.LatticeIDMConfig()
    # the IDM headway inside Lattice-IDM: 1.5 s -> 3 s
    monkeypatch.setattr(lattice_idm, "LatticeIDMConfig",
                        lambda: replace(original, idm=replace(original.idm, headway=3.0)))
    # the drive changes: the model sees other scenes (cache misses, the run exits 3) and the
    # scores of the bare planner and the rules advisor move (compare exits 1)
    assert replay(work / "new", cache, slice_scenes) == (3, 1)


def test_the_baseline_covers_every_planner_model_and_mode_of_the_experiment():
    rows = load_results(REGRESSION / "baseline")
    from dualad_cli.planners.base import planner_names

    assert {r["planner"] for r in rows} == set(planner_names())
    assert {r["llm"] for r in rows} == set(SLICE_LLMS)
    assert {r["mode"] for r in rows} == {"nr", "r"}
    assert all(r["status"] == "ok" for r in rows)
    assert len({tuple(r[k] for k in KEY_COLUMNS) for r in rows}) == len(rows)
    # the scenes were chosen so that the planners and the advisors do not all score alike
    by_variant: dict[tuple[str, str], list[str]] = {}
    for r in sorted(rows, key=lambda r: (r["scenario_id"], r["mode"])):
        by_variant.setdefault((r["planner"], r["llm"]), []).append(r["score"])
    assert len({tuple(v) for v in by_variant.values()}) > len(planner_names())
