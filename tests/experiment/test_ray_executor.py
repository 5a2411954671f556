"""The Ray executor on a real local Ray instance bound to loopback: the same rows as the local
executor, a killed run resumes, and one request budget holds across the workers.

One Ray instance serves the whole module (starting one costs seconds on a small machine). The
module is skipped where Ray is not installed; ``make install`` installs it (the ``ray`` extra),
so CI runs it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

# A single-machine instance: Ray then binds loopback, not the machine's network address.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'dualad[ray]')")
# Starts a Ray instance (seconds): slow (make test runs it), and one xdist worker runs the
# whole module, so the instance starts once (make test uses --dist loadgroup).
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

from dualad_cli import paths  # noqa: E402
from dualad_cli.experiment import ray_executor  # noqa: E402
from dualad_cli.experiment.config import ReasoningSettings, RunConfig  # noqa: E402
from dualad_cli.experiment.runner import (RESULTS_FILE, load_results, plan_jobs, row_key,  # noqa: E402
                                          run_experiment, scan_scenarios)
from dualad_cli.experiment.scenario_sets import resolve_scenarios  # noqa: E402
from dualad_cli.reasoning.cache import ReplyCache  # noqa: E402
from tests.reasoning.httpserver import ChatServer, ok  # noqa: E402

#: Wall times differ between two runs of one job.
TIMING = ("runtime_s", "llm_latency_s")


def _by_key(rows):
    return {row_key(r): {k: v for k, v in r.items() if k not in TIMING} for r in rows}


@pytest.fixture(scope="module")
def worker_cache(tmp_path_factory):
    """The default model-answer cache of the Ray workers: set before the instance starts, so
    the workers' processes have it, while a test's driver may use another (two "nodes")."""
    return tmp_path_factory.mktemp("worker-cache")


@pytest.fixture(scope="module")
def cluster(worker_cache):
    """A Ray instance with 2 CPUs on 127.0.0.1; yields its address for other drivers."""
    saved = os.environ.get("DUALAD_CACHE_DIR")
    os.environ["DUALAD_CACHE_DIR"] = str(worker_cache)
    ray.init(address="local", num_cpus=2, include_dashboard=False,
             object_store_memory=ray_executor.LOCAL_OBJECT_STORE_BYTES, log_to_driver=False)
    if saved is None:
        os.environ.pop("DUALAD_CACHE_DIR")
    else:
        os.environ["DUALAD_CACHE_DIR"] = saved
    address = ray.get_runtime_context().gcs_address
    assert address.startswith("127.0.0.1:"), address
    yield address
    ray.shutdown()


def _grid(scenes, out, **kw):
    kw = {"workers": 1, **kw}
    return RunConfig(scenarios=(str(scenes),), planners=("idm", "log-replay"), modes=("nr", "r"),
                     llms=("none", "rules"), out=str(out), **kw)


@pytest.fixture(scope="module")
def local_rows(two_scenes, tmp_path_factory):
    """The grid's rows from the local executor (in-process)."""
    res = run_experiment(_grid(two_scenes, tmp_path_factory.mktemp("local")))
    assert res.jobs_total == 16 and not res.failed_rows
    return _by_key(res.rows)


def test_ray_gives_the_rows_and_scores_of_the_local_executor(cluster, two_scenes, tmp_path,
                                                             local_rows):
    res = run_experiment(_grid(two_scenes, tmp_path, executor="ray", workers=2))
    assert (res.jobs_run, res.interrupted, res.failed_rows) == (16, False, [])
    assert _by_key(load_results(tmp_path)) == local_rows


def test_a_killed_ray_run_resumes_under_ray(cluster, two_scenes, tmp_path, local_rows):
    """The driver (another process, joining the cluster) is killed once rows are written;
    a rerun with the same --out keeps them and runs the rest."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "from dualad_cli.cli.main import app; app()", "run",
           "-s", str(two_scenes), "--planners", "idm,log-replay", "--modes", "nr,r",
           "--llm", "none,rules", "--executor", "ray", "--ray-address", cluster,
           "--out", str(out), "--no-progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None:
            path = out / RESULTS_FILE
            if path.is_file() and path.read_text().count("\n") >= 2:  # header + one row
                break
            time.sleep(0.02)
        assert p.poll() is None, "the run ended before it could be killed"
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    kept = len(load_results(out))
    assert 1 <= kept < 16
    res = run_experiment(_grid(two_scenes, out, executor="ray", ray_address=cluster, workers=2))
    assert res.jobs_skipped == kept and res.jobs_run == 16 - kept
    assert _by_key(load_results(out)) == local_rows


def test_one_request_budget_holds_across_ray_workers_and_a_prompt_is_asked_once(
        cluster, worker_cache, two_scenes, tmp_path, monkeypatch):
    """Two workers, max_concurrency 1: a loopback chat server never sees two requests at once,
    every request went through the run's budget actor, and the NR and R jobs of a scenario,
    which start together and share their first prompt, send it once. The workers cache the
    answers in their own folder; the driver's, another one, gets every answer too."""
    driver_cache = tmp_path / "driver-cache"
    monkeypatch.setenv("DUALAD_CACHE_DIR", str(driver_cache))
    with ChatServer([{**ok("8"), "delay": 0.2}]) as server:
        cfg = RunConfig(scenarios=(str(two_scenes),), planners=("idm",), modes=("nr", "r"),
                        llms=(server.url,), workers=2, executor="ray", out=str(tmp_path),
                        reasoning=ReasoningSettings(model="m", max_concurrency=1))
        infos, _ = scan_scenarios(resolve_scenarios(cfg.scenarios))
        jobs = plan_jobs(cfg, infos, cfg.planners)
        budget: dict = {}
        rows = list(ray_executor.RayExecutor(workers=2, on_budget=budget.update).run(jobs, cfg))
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows), rows
    sent = len(server.requests)
    assert server.peak == 1
    assert budget["granted"] == sent and budget["peak"] == 1
    prompts = [json.dumps(body["messages"], sort_keys=True) for _p, _h, body in server.requests]
    assert len(set(prompts)) == len(prompts), "an identical prompt was sent twice"
    asked = sum(int(r["llm_calls"]) for r in rows)
    assert sum(int(r["llm_requests"]) for r in rows) == sent
    assert sum(int(r["llm_cache_hits"]) for r in rows) == asked - sent > 0
    for root in (worker_cache, driver_cache):  # each the DUALAD_CACHE_DIR of its side
        monkeypatch.setenv(paths.CACHE_ENV, str(root))
        assert ReplyCache(paths.llm_cache_dir()).stats()["entries"] == sent, root


def test_ctrl_c_under_ray_keeps_finished_rows_and_exits_130(cluster, two_scenes, tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "from dualad_cli.cli.main import app; app()", "run",
           "-s", str(two_scenes), "--planners", "idm,log-replay", "--modes", "nr,r",
           "--llm", "none,rules", "--executor", "ray", "--ray-address", cluster,
           "--out", str(out), "--no-progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None:
            path = out / RESULTS_FILE
            if path.is_file() and path.read_text().count("\n") >= 2:
                break
            time.sleep(0.02)
        assert p.poll() is None, "the run ended before it could be interrupted"
        p.send_signal(signal.SIGINT)
        _, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, stderr
    assert "interrupted: finished rows kept" in stderr
    kept = load_results(out)
    assert 1 <= len(kept) < 16 and all(r["status"] == "ok" for r in kept)
    assert (out / "summary.csv").is_file()
