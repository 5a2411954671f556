"""A worker's resources (model clients, cache connections) are closed when the worker ends,
and two runs in one process share none of them (loopback chat server, real SQLite)."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest

from dualad_cli.experiment import executors
from dualad_cli.experiment.config import ReasoningSettings, RunConfig
from dualad_cli.experiment.executors import LocalPool
from dualad_cli.experiment.grid import Job
from dualad_cli.experiment.runner import run_experiment
from dualad_cli.reasoning.cache import DB_NAME, ReplyCache
from dualad_cli.reasoning.llm import OpenAICompatible
from dualad_cli.reasoning.resources import WorkerResources
from dualad_cli.sim.state import Mode
from tests.reasoning.httpserver import ChatServer, ok


class Recording(WorkerResources):
    """WorkerResources that remember, at ``close``, what they held and its connections."""

    made: list["Recording"] = []

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.held: list[object] = []
        self.conns: list[sqlite3.Connection] = []
        self.clients: list[object] = []
        Recording.made.append(self)

    def close(self) -> None:
        self.held += list(self._held.values())
        self.conns += [o._conn for o in self.held if isinstance(o, ReplyCache) and o._conn]
        self.clients += [o._client for o in self.held if isinstance(o, OpenAICompatible)]
        super().close()


@pytest.fixture
def recording(monkeypatch):
    Recording.made = []
    monkeypatch.setattr(executors, "WorkerResources", Recording)
    return Recording.made


def _serial_run(scene: Path, url: str, out: Path, cache: Path):
    return run_experiment(RunConfig(
        scenarios=(str(scene),), planners=("idm",), modes=("nr",), llms=(url,), workers=1,
        out=str(out), reasoning=ReasoningSettings(model="m", cache_dir=str(cache))))


def _closed(conn: sqlite3.Connection) -> bool:
    try:
        conn.execute("SELECT 1")
    except sqlite3.ProgrammingError:
        return True
    return False


def test_a_serial_run_closes_its_cache_connection_and_http_client(two_scenes, tmp_path, recording):
    with ChatServer([ok("8")]) as server:
        res = _serial_run(two_scenes / "lead.json", server.url, tmp_path / "o", tmp_path / "c")
    assert res.jobs_run == 1 and not res.failed_rows and server.requests
    (resources,) = recording
    assert len(resources.conns) == 1 and len(resources.clients) == 1
    assert _closed(resources.conns[0]) and resources.clients[0].is_closed
    assert len(resources) == 0
    # The last connection to a WAL database removes its log when it closes.
    assert (tmp_path / "c" / DB_NAME).is_file()
    assert not (tmp_path / "c" / f"{DB_NAME}-wal").exists()


def test_two_runs_in_one_process_share_no_resources(two_scenes, tmp_path, recording):
    with ChatServer([ok("8")]) as server:
        first = _serial_run(two_scenes / "lead.json", server.url, tmp_path / "a", tmp_path / "c")
        asked = len(server.requests)
        second = _serial_run(two_scenes / "lead.json", server.url, tmp_path / "b", tmp_path / "c")
    assert asked > 0 and len(server.requests) == asked  # the second run's answers: the cache
    assert not first.failed_rows and not second.failed_rows
    assert int(second.rows[0]["llm_cache_hits"]) > 0 and int(second.rows[0]["llm_requests"]) == 0
    a, b = recording
    assert a is not b and a.held and b.held
    assert not {id(o) for o in a.held} & {id(o) for o in b.held}
    assert all(_closed(c) for c in a.conns + b.conns)
    assert all(c.is_closed for c in a.clients + b.clients)


class Marker:
    """Held in a pool worker's resources; its ``close`` leaves a file named after the process.
    (A real connection cannot show it: the spawned interpreter's own shutdown closes those.)"""

    def __init__(self, folder: str):
        self.folder = Path(folder)

    def close(self) -> None:
        (self.folder / f"closed-{os.getpid()}").write_text("closed")


def marker_job(job, cfg, resources):
    """A pool job: put a Marker into the worker's resources and say which process ran it."""
    resources.get(("marker",), lambda: Marker(job.scenario_file))
    return {"scenario_id": job.scenario_id, "planner": job.planner, "llm": job.llm,
            "encoder": job.encoder, "mode": job.mode.value, "status": "ok",
            "pid": str(os.getpid()), "closed": str(any(Path(job.scenario_file).iterdir()))}


def test_a_pool_worker_closes_its_resources_when_it_exits(tmp_path):
    jobs = [Job(str(tmp_path), f"s{i}", "t", "idm", "none", "none", Mode.NON_REACTIVE)
            for i in range(4)]
    rows = list(LocalPool(2, fn=marker_job).run(jobs, RunConfig()))
    assert [r["closed"] for r in rows] == ["False"] * 4  # held open while the workers ran
    pids = {r["pid"] for r in rows}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"closed-{p}" for p in pids)


def test_closing_closes_what_is_held_and_later_use_builds_anew(tmp_path):
    resources = WorkerResources()
    first = resources.get(("cache",), lambda: ReplyCache(tmp_path))
    conn = first.conn
    assert resources.get(("cache",), lambda: ReplyCache(tmp_path)) is first
    resources.close()
    assert _closed(conn) and len(resources) == 0
    again = resources.get(("cache",), lambda: ReplyCache(tmp_path))
    assert again is not first
    resources.close()


class _Closable:
    closed = False

    def close(self) -> None:
        self.closed = True


def test_ray_tasks_of_one_run_share_their_process_resources_and_another_run_gets_new_ones(
        monkeypatch):
    # The per-process choice of the Ray task function, without Ray: the budget handle names the
    # run (a frozen dataclass, equal for every task of one run).
    from dualad_cli.experiment import ray_executor
    from dualad_cli.reasoning.budget import RayBudget

    monkeypatch.setattr(ray_executor, "_TASK_RESOURCES", None)
    monkeypatch.setattr(ray_executor.atexit, "register", lambda fn: fn)
    run_a, run_b = RayBudget("budget", "run-a"), RayBudget("budget", "run-b")
    first = ray_executor._task_resources(run_a)
    model = first.get("model", _Closable)
    assert ray_executor._task_resources(RayBudget("budget", "run-a")) is first
    assert first.get("model", _Closable) is model and not model.closed
    second = ray_executor._task_resources(run_b)
    assert second is not first and second.budget == run_b and len(second) == 0
    assert model.closed
