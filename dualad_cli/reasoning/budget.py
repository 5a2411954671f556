"""One model request budget for a whole run, and identical prompts asked once.

Two pieces, each with a one-machine form and a cluster form:

- the **budget** (``slot()``: ``max_concurrency`` requests at once, ``requests_per_minute``):
  on one machine ``ratelimit.RateLimiter``, lock files under the cache folder shared by every
  worker process; under Ray one ``BudgetActor`` that every worker on every node asks
  (``RayBudget``), so the limits hold across the cluster;
- the **single flight** (``begin(key)`` / ``end(key, reply)``): two jobs asking the same prompt
  at the same time (the NR and R jobs of one scenario share their first prompt) send one
  request. On one machine (``FileFlight``) the first asker holds a lock on the prompt's stripe
  while it asks and stores the answer in the cache; the second waits for the lock and then finds
  the answer there. Under Ray the actor hands the first asker's reply to the others (the nodes'
  cache folders need not be shared), and at the end of the run the driver writes every fresh
  answer into its own cache, so a later offline replay there finds them all. A prompt answered by another job counts as a cache hit of
  the job that waited (``llm_cache_hits``, no ``llm_requests``). Only ``--cache-mode use``
  shares answers: ``off`` and ``refresh`` ask every time, as they always did.

A worker that dies while holding a slot or a prompt gives it up after a lease (``lease_s``):
the kernel drops a dead process's file locks at once; the actor reclaims a slot after the
longest time a request may take.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import os
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from dualad_cli.reasoning.ratelimit import WINDOW_S, RateLimiter

#: Stripes of the one-machine single flight: prompts whose keys share their first two hex
#: digits share a lock file (256 files, however many prompts a run asks).
STRIPE_CHARS = 2
#: How often the actor re-checks a busy slot, rate window or prompt (s).
POLL_S = 0.01
#: Name of the budget actor in the run's Ray namespace.
ACTOR_NAME = "dualad-request-budget"


@dataclass(frozen=True, slots=True)
class FileFlight:
    """Single flight on one machine: a lock per prompt stripe under ``state_dir``."""

    state_dir: Path

    def begin(self, key: str):
        """Wait until no other process asks a prompt of this stripe; returns None (the caller
        then looks in the cache again) and a handle for ``end``."""
        self.state_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.state_dir / f"prompt-{key[:STRIPE_CHARS]}.lock", os.O_RDWR | os.O_CREAT,
                     0o600)
        fcntl.flock(fd, fcntl.LOCK_EX)
        return None, fd

    def end(self, key: str, handle, reply, entry=None) -> None:
        """Release the stripe (the answer is in this machine's cache already)."""
        fcntl.flock(handle, fcntl.LOCK_UN)
        os.close(handle)


class BudgetActor:
    """The run's budget and single flight under Ray (made a remote actor by the Ray executor).

    Async methods, so one actor serves every waiting worker at once. ``lease_s``: how long a
    slot may be held (one HTTP request, ``timeout_s`` plus a margin) and ``flight_lease_s`` how
    long one asker may hold a prompt (a request with all its retries) before others take over.
    """

    def __init__(self, max_concurrency: int, requests_per_minute: float | None,
                 lease_s: float, flight_lease_s: float, window_s: float = WINDOW_S):
        self.max_concurrency = max(1, int(max_concurrency))
        self.limit = max(1, int(requests_per_minute)) if requests_per_minute else None
        self.lease_s = float(lease_s)
        self.flight_lease_s = float(flight_lease_s)
        self.window_s = float(window_s)
        self._held: dict[int, float] = {}
        self._starts: deque[float] = deque()
        self._next = 0
        self._replies: dict[str, object] = {}
        #: key -> (provider, model, request, reply, speed): the run's fresh answers, for the
        #: driver's cache.
        self._entries: dict[str, tuple] = {}
        self._asking: dict[str, float] = {}
        self.peak = 0
        self.granted = 0
        self.shared = 0

    async def acquire(self) -> int:
        """Wait for a free slot within the rate window; returns the slot's token."""
        while True:
            now = time.monotonic()
            for token, until in list(self._held.items()):
                if until < now:  # its worker died holding it
                    del self._held[token]
            while self._starts and now - self._starts[0] >= self.window_s:
                self._starts.popleft()
            rate_ok = self.limit is None or len(self._starts) < self.limit
            if rate_ok and len(self._held) < self.max_concurrency:
                self._next += 1
                self._held[self._next] = now + self.lease_s
                if self.limit is not None:
                    self._starts.append(now)
                self.granted += 1
                self.peak = max(self.peak, len(self._held))
                return self._next
            await asyncio.sleep(POLL_S)

    async def release(self, token: int) -> None:
        self._held.pop(token, None)

    async def begin(self, key: str):
        """The reply another worker got for this prompt in this run, or None: then the caller
        asks, and must call ``end``. Waits while another worker is asking it."""
        while True:
            if key in self._replies:
                self.shared += 1
                return self._replies[key]
            now = time.monotonic()
            until = self._asking.get(key)
            if until is None or until < now:
                self._asking[key] = now + self.flight_lease_s
                return None
            await asyncio.sleep(POLL_S)

    async def end(self, key: str, reply, entry=None) -> None:
        self._asking.pop(key, None)
        if reply is not None:
            self._replies[key] = reply
            if entry is not None:
                provider, model, request, speed = entry
                self._entries[key] = (provider, model, request, reply, speed)

    async def entries(self) -> list[tuple]:
        """Every fresh answer of the run: (key, provider, model, request, reply, speed)."""
        return [(k, *v) for k, v in self._entries.items()]

    async def stats(self) -> dict[str, int]:
        """Slots granted, the most held at once, prompts answered from another worker's reply."""
        return {"granted": self.granted, "peak": self.peak, "shared": self.shared}


#: Actor handles by (name, namespace): a lookup memo (``ray.get_actor`` is a round trip to
#: the cluster), not run state: a handle only names the actor, and each run has its own name
#: space, so a handle of one run can never serve another.
_HANDLES: dict[tuple[str, str], object] = {}


def _actor(name: str, namespace: str):
    import ray

    handle = _HANDLES.get((name, namespace))
    if handle is None:
        handle = ray.get_actor(name, namespace=namespace)
        _HANDLES[(name, namespace)] = handle
    return handle


@dataclass(frozen=True, slots=True)
class RayBudget:
    """A worker's view of the run's ``BudgetActor`` (found by name); budget and single flight."""

    name: str
    namespace: str

    @contextlib.contextmanager
    def slot(self) -> Iterator[None]:
        import ray

        actor = _actor(self.name, self.namespace)
        token = ray.get(actor.acquire.remote())
        try:
            yield
        finally:
            ray.get(actor.release.remote(token))

    def begin(self, key: str):
        import ray

        return ray.get(_actor(self.name, self.namespace).begin.remote(key)), None

    def end(self, key: str, handle, reply, entry=None) -> None:
        import ray

        ray.get(_actor(self.name, self.namespace).end.remote(key, reply, entry))


def for_run(cache_dir: Path, max_concurrency: int, requests_per_minute: float | None,
            ray_budget: RayBudget | None = None):
    """(budget, single flight) of a worker: the run's Ray actor when the worker is a Ray task
    (``ray_budget``, held by its ``WorkerResources``), else the lock files under
    ``cache_dir/ratelimit``."""
    if ray_budget is not None:
        return ray_budget, ray_budget
    state = Path(cache_dir) / "ratelimit"
    return (RateLimiter(state, max_concurrency, requests_per_minute),
            FileFlight(state / "inflight"))
