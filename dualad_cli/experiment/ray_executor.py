"""The Ray executor: the jobs of a run as Ray tasks, on this machine or on a cluster.

Each task runs the same job function as the local pool (``execute.run_job``) and returns its
row; ``RayExecutor.run`` yields rows as they arrive (``ray.wait``) and the runner writes each to
results.csv at once, so resume, Ctrl-C and the exit codes are those of the local executor. At most ``2 x`` the cluster's CPUs tasks are in
flight: a Ctrl-C then waits for few jobs, and a killed driver loses no more than those.

- ``ray_address`` None or ``local``: a private Ray instance on this machine with ``workers``
  CPUs, bound to the loopback interface, shut down at the end; ``auto``: the running cluster
  (``ray start --head`` on this node); anything else: that cluster address. A process that
  already called ``ray.init`` keeps its instance.
- Scenario files travel by path: every node must see them at the same path (a shared folder),
  as it must see ``--out`` when rollouts are saved (docs/scale.md).
- One ``BudgetActor`` (``reasoning.budget``) per run holds ``max_concurrency`` and
  ``requests_per_minute`` for every worker on every node and shares the answers of identical
  prompts; it runs on the driver's node and uses no CPU slot. At the end of the run the driver
  writes the fresh answers it collected into its own cache (``store_answers``).

Ray is an optional dependency (``pip install 'dualad[ray]'``), imported only here.
"""

from __future__ import annotations

import atexit

import contextlib
import os
import sys
import uuid
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

from dualad_cli.errors import DualadError
#: One thread per numerical library in the task workers, as in the local pool.
from dualad_cli.experiment.executors import THREAD_ENV

#: Driver-side wait between two checks for finished tasks (s); only bounds Ctrl-C latency.
WAIT_S = 0.5
#: Times Ray re-runs a task whose worker or node died (a job is deterministic, so a rerun
#: gives the same row); after that the run stops with an error and resumes on rerun.
TASK_RETRIES = 2
#: Object store of a private local instance (bytes): it only carries configs and rows.
LOCAL_OBJECT_STORE_BYTES = 128 * 1024 * 1024

MISSING_RAY = ("--executor ray needs Ray, which is not installed: "
               "pip install 'dualad[ray]' (or pip install ray)")


def import_ray():
    """The ``ray`` module, or a DualadError with the one line saying how to install it."""
    try:
        import ray
    except ImportError:
        raise DualadError(MISSING_RAY) from None
    return ray


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def is_local(address: str | None) -> bool:
    return address is None or address.strip().lower() == "local"


@contextlib.contextmanager
def ray_session(address: str | None, workers: int) -> Iterator[object]:
    """Ray connected for the length of the block (see the module docstring); yields ``ray``."""
    if is_local(address):
        # Ray binds a local instance to the machine's network address unless told it is a
        # single-machine instance; a private instance has no reason to listen beyond loopback.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    # Starting an instance takes seconds (about 20 on a loaded 2-core machine): say so, since
    # the progress line's clock is already running.
    where = (f"starting a local Ray instance with {max(1, workers)} CPUs" if is_local(address)
             else f"joining the Ray cluster at {address.strip()}")
    print(f"ray: {where}", file=sys.stderr, flush=True)
    try:
        if is_local(address):
            ray.init(address="local", num_cpus=max(1, workers), include_dashboard=False,
                     object_store_memory=LOCAL_OBJECT_STORE_BYTES, log_to_driver=False,
                     configure_logging=False)
        else:
            ray.init(address=address.strip(), log_to_driver=False, configure_logging=False)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        msg = " ".join(str(exc).split())[:300]
        raise DualadError(f"--ray-address {address or 'local'}: cannot start or join Ray "
                          f"({type(exc).__name__}: {msg})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


#: This Ray worker process's resources for the run its last task belonged to (the budget handle
#: names the run). Tasks of one run that land in the same process share them, so the embedded
#: model loads once per process and run; a task of another run closes them and opens its own;
#: the process's exit closes the last ones (a Ray worker is reused across tasks and runs and is
#: never told that a run ended).
_TASK_RESOURCES = None


def _task_resources(budget_handle):
    """The resources a task of the run named by ``budget_handle`` runs with in this process."""
    global _TASK_RESOURCES
    from dualad_cli.reasoning.resources import WorkerResources

    current = _TASK_RESOURCES
    if current is not None and current.budget == budget_handle:
        return current
    if current is not None:
        current.close()
    else:
        atexit.register(_close_task_resources)
    _TASK_RESOURCES = WorkerResources(budget=budget_handle)
    return _TASK_RESOURCES


def _close_task_resources() -> None:
    if _TASK_RESOURCES is not None:
        _TASK_RESOURCES.close()


def _task(job, cfg, budget_handle, fn):
    """A Ray task: the job with this process's resources of the run (``_task_resources``)."""
    from dualad_cli.reasoning.local import available_cores, configure_workers

    # Ray runs one task per CPU of a node: the embedded model gets one thread per task.
    configure_workers(available_cores())
    return fn(job, cfg, _task_resources(budget_handle))


def start_budget(ray, cfg, namespace: str):
    """The run's ``BudgetActor`` on the driver's node, and the handle workers find it by."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    from dualad_cli.reasoning.budget import ACTOR_NAME, BudgetActor, RayBudget

    rs = cfg.reasoning.resolved()
    timeout = float(rs["timeout_s"])
    lease_s = timeout + 30.0  # a slot is held for one HTTP request
    flight_lease_s = (timeout + 60.0) * (int(rs["max_retries"]) + 1)  # a request with retries
    node = ray.get_runtime_context().get_node_id()
    actor = ray.remote(BudgetActor).options(
        name=ACTOR_NAME, namespace=namespace, num_cpus=0, max_concurrency=1000,
        scheduling_strategy=NodeAffinitySchedulingStrategy(node, soft=True),
    ).remote(int(rs["max_concurrency"]), rs["requests_per_minute"], lease_s, flight_lease_s)
    ray.get(actor.stats.remote())  # started (and named) before the first task asks for it
    return actor, RayBudget(ACTOR_NAME, namespace)


def store_answers(ray, actor, cfg) -> int:
    """Write the run's fresh model answers (asked on any node) into the driver's cache under
    ``--cache-mode use``; returns how many. Each node's workers wrote them into their own
    node's cache already; this makes the driver's cache complete for an offline replay."""
    from pathlib import Path

    from dualad_cli.reasoning.cache import ReplyCache, default_cache_dir

    rs = cfg.reasoning.resolved()
    if rs["cache_mode"] != "use":
        return 0
    entries = ray.get(actor.entries.remote(), timeout=60)
    if not entries:
        return 0
    cache = ReplyCache(Path(rs["cache_dir"]) if rs["cache_dir"] else default_cache_dir(), "use")
    try:
        for key, provider, model, request, reply, speed in entries:
            if cache.get(key) is None:
                cache.put(key, provider, model, request, reply, speed)
    finally:
        cache.close()
    return len(entries)


@dataclass(frozen=True)
class RayExecutor:
    """Jobs as Ray tasks of ``fn`` (``execute.run_job`` unless a test passes another); a
    sibling of ``executors.LocalPool`` with the same ``run``: each row is yielded as its task
    finishes. ``on_budget`` gets the budget actor's counters at the end (for tests and logs).
    """

    address: str | None = None
    workers: int = 1
    fn: Callable | None = None
    on_budget: Callable[[dict], None] | None = None

    def run(self, jobs: Sequence, cfg) -> Iterator[dict[str, str]]:
        fn = self.fn
        if fn is None:
            from dualad_cli.experiment.execute import run_job as fn
        with ray_session(self.address, self.workers) as ray:
            namespace = f"dualad-{uuid.uuid4().hex[:12]}"
            actor, handle = start_budget(ray, cfg, namespace)
            try:
                yield from _stream(ray, jobs, cfg, fn, handle)
            finally:
                with contextlib.suppress(Exception):
                    store_answers(ray, actor, cfg)
                if self.on_budget is not None:
                    with contextlib.suppress(Exception):
                        self.on_budget(ray.get(actor.stats.remote(), timeout=10))
                with contextlib.suppress(Exception):
                    ray.kill(actor)


def _stream(ray, jobs, cfg, fn, handle) -> Iterator[dict[str, str]]:
    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
    task = ray.remote(_task).options(
        num_cpus=1, max_retries=TASK_RETRIES,
        runtime_env={"env_vars": {k: "1" for k in THREAD_ENV}})
    cfg_ref = ray.put(cfg)
    pending = list(reversed(jobs))
    in_flight: list = []
    try:
        while pending or in_flight:
            while pending and len(in_flight) < 2 * cpus:
                in_flight.append(task.remote(pending.pop(), cfg_ref, handle, fn))
            done, in_flight = ray.wait(in_flight, num_returns=1, timeout=WAIT_S)
            for ref in done:
                yield ray.get(ref)
    except ray.exceptions.RayError as exc:
        for ref in in_flight:
            ray.cancel(ref, force=True)
        msg = " ".join(str(exc).split())[:200]
        raise DualadError(f"a Ray worker or node died ({type(exc).__name__}: {msg}); finished "
                          "rows are kept, rerun with the same --out to resume") from None
    except GeneratorExit:
        # The consumer stopped listening: nobody would store more rows.
        for ref in in_flight:
            ray.cancel(ref, force=True)
        raise
    except BaseException:
        # Ctrl-C or any error, as the local pool: no new jobs; the ones handed out finish and
        # their rows are kept (at most 2 per CPU).
        for ref in in_flight:
            try:
                row = ray.get(ref)
            except Exception:  # noqa: BLE001  (a task lost now: rerun on resume)
                continue
            yield row
        raise
