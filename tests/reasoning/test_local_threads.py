"""llama.cpp threads per worker: cores // workers, at least 1, set once per process."""

from __future__ import annotations

import subprocess
import sys

from dualad_cli.reasoning.local import (
    WORKERS_ENV,
    LocalSettings,
    available_cores,
    configure_workers,
    threads_per_worker,
)


def test_threads_split_the_cores_between_the_workers():
    assert threads_per_worker(workers=1, cores=2) == 2
    assert threads_per_worker(workers=2, cores=2) == 1
    assert threads_per_worker(workers=2, cores=8) == 4
    assert threads_per_worker(workers=3, cores=8) == 2


def test_at_least_one_thread_when_workers_outnumber_cores():
    assert threads_per_worker(workers=4, cores=2) == 1
    assert threads_per_worker(workers=1, cores=1) == 1


def test_a_process_told_nothing_is_the_only_worker(monkeypatch):
    monkeypatch.delenv(WORKERS_ENV, raising=False)
    assert threads_per_worker() == available_cores()
    monkeypatch.setenv(WORKERS_ENV, "not-a-number")
    assert threads_per_worker() == available_cores()


def test_the_worker_count_reaches_processes_started_afterwards(monkeypatch):
    monkeypatch.delenv(WORKERS_ENV, raising=False)
    configure_workers(2 * available_cores())
    code = "from dualad_cli.reasoning.local import threads_per_worker; print(threads_per_worker())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1"


def test_the_default_settings_leave_the_thread_count_to_the_worker_split():
    assert LocalSettings().n_threads is None
