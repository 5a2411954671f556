"""Executors: where the jobs of a run execute. Each takes the jobs and yields their rows.

An executor is anything with ``run(jobs, cfg) -> Generator[row]`` (``Executor``): it runs every
job with the one job function (``execute.run_job`` unless a test passes another) and yields
each row as its job finishes, in any order. The runner stores every row it is given at once
(``drain``), so an interrupted run keeps all finished work.

Interruption (Ctrl-C, or an error while a row is stored): ``drain`` throws the exception into
the executor's generator at its ``yield``; an executor that runs jobs elsewhere then stops
handing out work, yields the rows of the jobs that finish meanwhile, and re-raises.

- ``SerialExecutor``: in this process, one job after the other (``workers: 1``).
- ``LocalPool``: a spawn process pool on this machine, at most ``2 * workers`` jobs in flight.

Every worker has one ``WorkerResources`` (``reasoning.resources``: model clients, cache
connections, the embedded model) that it passes to each job and closes when it ends: the serial
executor one per ``run``, a pool process one from its initialiser to its exit.

A new executor (a cluster, say) is a sibling class here or in its own module with the same
``run``; ``local_executor`` is where the runner picks one.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.util import Finalize
from typing import Callable, Generator, Iterator, Protocol, Sequence

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment import loaded
from dualad_cli.experiment.execute import run_job
from dualad_cli.experiment.grid import Job
from dualad_cli.reasoning.resources import WorkerResources

Row = dict[str, str]
#: The job function: ``(job, cfg, resources) -> row``; module-level, so a pool can pickle it.
JobFn = Callable[[Job, RunConfig, WorkerResources], Row]

#: Thread pools of numerical libraries are pinned to one thread in pool workers: N processes
#: on N cores each starting N BLAS threads only thrash.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: How often a pool worker checks that the process that started it is still alive (s).
PARENT_POLL_S = 0.5


class Executor(Protocol):
    def run(self, jobs: Sequence[Job], cfg: RunConfig) -> Generator[Row, None, None]:
        """Run ``jobs``; yield each row as its job finishes (see the module docstring). A
        generator, not any iterator: ``drain`` throws an interruption into it."""
        ...


def drain(rows: Generator[Row, None, None], sink: Callable[[Row], None]) -> None:
    """Hand every row of an executor to ``sink`` as it comes.

    When ``sink`` raises (Ctrl-C lands there now and then), the exception is thrown into the
    executor, which stops handing out work and still yields the rows of jobs that finished;
    those reach ``sink`` too before the exception propagates.
    """
    thrown: BaseException | None = None
    while True:
        try:
            row = next(rows) if thrown is None else rows.throw(thrown)
        except StopIteration:
            return
        thrown = None
        try:
            sink(row)
        except BaseException as exc:  # noqa: BLE001  (re-raised by the executor)
            thrown = exc


@dataclass(frozen=True)
class SerialExecutor:
    """Every job in this process, in order (one worker: no pool to start). Each ``run`` is a
    worker of its own: its resources are opened for it and closed when it ends (finished,
    interrupted or abandoned by the consumer)."""

    fn: JobFn = run_job

    def run(self, jobs: Sequence[Job], cfg: RunConfig) -> Iterator[Row]:
        try:
            with WorkerResources() as resources:
                for job in jobs:
                    yield self.fn(job, cfg, resources)
        finally:
            loaded.clear()  # this process is the worker: its loaded files go with the run


@dataclass(frozen=True)
class LocalPool:
    """A spawn process pool of ``workers`` processes; at most ``2 * workers`` jobs in flight
    so Ctrl-C has little to cancel.

    Workers inherit one-thread BLAS/OpenMP settings: a spawned worker imports numpy before any
    code of ours runs in it, and the pool starts (or restarts) workers on demand while jobs are
    submitted, so the parent's environment holds the settings for the whole life of the pool,
    then is restored.
    """

    workers: int
    fn: JobFn = run_job

    def run(self, jobs: Sequence[Job], cfg: RunConfig) -> Iterator[Row]:
        with single_thread_env():
            yield from self._rows(jobs, cfg)

    def _rows(self, jobs: Sequence[Job], cfg: RunConfig) -> Iterator[Row]:
        pending_jobs = list(reversed(jobs))
        pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"),
                                   initializer=init_worker, initargs=(os.getpid(),))
        in_flight: set[Future] = set()
        try:
            while pending_jobs or in_flight:
                while pending_jobs and len(in_flight) < 2 * self.workers:
                    in_flight.add(pool.submit(_pool_job, self.fn, pending_jobs.pop(), cfg))
                done, in_flight = wait(in_flight, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        except BrokenProcessPool:
            pool.shutdown(wait=False, cancel_futures=True)
            raise DualadError("a worker process died (out of memory or a crash in native code); "
                              "finished rows are kept, rerun with the same --out to resume") from None
        except GeneratorExit:
            # The consumer stopped listening: nobody would store more rows.
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        except BaseException:
            # Ctrl-C or any error: stop handing out work, keep the rows of jobs that finish.
            pool.shutdown(wait=True, cancel_futures=True)
            for fut in in_flight:
                if fut.done() and not fut.cancelled() and fut.exception() is None:
                    yield fut.result()
            raise
        pool.shutdown(wait=True)


def local_executor(workers: int, fn: JobFn = run_job) -> Executor:
    """The executor of a run on this machine: in-process for one worker, else a pool."""
    return SerialExecutor(fn) if workers == 1 else LocalPool(workers, fn)


#: The resources of this pool worker process: opened by ``init_worker``, closed at its exit.
#: A pool hands its processes nothing but pickled calls, so the initialiser leaves them here
#: for ``_pool_job``; None outside a pool worker.
_POOL_RESOURCES: WorkerResources | None = None


def _pool_job(fn: JobFn, job: Job, cfg: RunConfig) -> Row:
    """What a pool process runs for a job: ``fn`` with this process's resources."""
    if _POOL_RESOURCES is None:
        raise RuntimeError("_pool_job runs in a pool worker started by init_worker")
    return fn(job, cfg, _POOL_RESOURCES)


def init_worker(parent_pid: int | None = None) -> None:
    """Pool worker start-up (spawn-safe): Ctrl-C is handled by the parent alone, which stops
    handing out jobs and keeps finished rows; the registry is imported once per process; the
    process's ``WorkerResources`` are opened, and closed when the process exits (the pool ends
    its workers with a normal exit, which runs multiprocessing's exit finalisers).

    The one-thread settings come from the parent's environment (see ``LocalPool``): by the time
    the initializer runs, unpickling it has imported numpy and its BLAS pool already exists.
    They are set here as well for any process a job starts."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update({k: "1" for k in THREAD_ENV})
    exit_with_parent(parent_pid)
    global _POOL_RESOURCES
    _POOL_RESOURCES = WorkerResources()
    Finalize(_POOL_RESOURCES, _POOL_RESOURCES.close, exitpriority=10)
    from dualad_cli.planners.base import planner_names

    planner_names()


def exit_with_parent(parent_pid: int | None = None) -> None:
    """End this worker soon after its parent dies (SIGKILL, a crash, SIGTERM without a
    handler): a daemon thread polls the parent pid and exits the process when it changes
    (the worker was re-parented). Without it, orphaned workers would run their queued jobs
    into a results file nobody reads, and hold the CPU. ``parent_pid`` comes from the parent
    itself: a worker still starting up when its parent died is re-parented already."""
    parent = parent_pid if parent_pid is not None else os.getppid()
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="dualad-parent-watch", daemon=True).start()


@contextlib.contextmanager
def single_thread_env() -> Iterator[None]:
    """``THREAD_ENV`` set to one thread for the duration, then restored."""
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update({k: "1" for k in THREAD_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
