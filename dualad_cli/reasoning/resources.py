"""What one worker shares between the jobs it runs: ``WorkerResources``.

A worker (the process of a serial run, a local pool process, a Ray task) creates one, hands it
to every job it runs (``execute.run_job(job, cfg, resources)`` -> ``wrap_planner`` ->
``build_advisor``), and closes it when it ends. Nothing of it is process-wide: two runs in one
process get two objects, and state of one never reaches the other.
"""

from __future__ import annotations

from typing import Callable, Hashable, TypeVar

T = TypeVar("T")


class WorkerResources:
    """The expensive or stateful objects of one worker, built on first use, closed together.

    Holds (by key, see ``reasoning.advisor.build_advisor``):
    - ``ReplyCache`` instances, one SQLite connection per (cache folder, cache mode);
    - HTTP chat clients (``OpenAICompatible``, one ``httpx.Client`` each) per provider, model,
      transport settings and budget;
    - the embedded model (``LocalModel``: the llama.cpp instance is loaded once per worker);
    - ``budget``: the run's Ray budget handle when the jobs run as Ray tasks (None on one
      machine: lock files under the cache folder).

    Lifetime: from the worker's start to its end. The serial executor opens one per run; a
    local pool process opens one in its initialiser and closes it when the process exits; a
    Ray worker process holds one per run for the run's tasks it gets, closed when a task of
    another run arrives or the process exits (``ray_executor._task_resources``). ``close``
    closes every SQLite connection and HTTP client and releases the model; the object can
    still be used afterwards (what it builds then is closed by the next ``close``).
    """

    def __init__(self, budget: object | None = None):
        self.budget = budget
        self._held: dict[Hashable, object] = {}

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        """The object held under ``key``; ``build()`` makes it the first time."""
        if key not in self._held:
            self._held[key] = build()
        return self._held[key]  # type: ignore[return-value]

    def close(self) -> None:
        """Close everything held (each object's ``close``), newest first; forget it all."""
        held, self._held = list(self._held.values()), {}
        errors = []
        for obj in reversed(held):
            close = getattr(obj, "close", None)
            if callable(close):
                try:
                    close()
                except Exception as exc:  # noqa: BLE001  (close the rest, then report)
                    errors.append(exc)
        if errors:
            raise errors[0]

    def __len__(self) -> int:
        return len(self._held)

    def __enter__(self) -> "WorkerResources":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
