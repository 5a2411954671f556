"""Limits on model requests for a whole run: concurrent requests and requests per minute.

A run fans jobs out over worker processes, so the limits must hold across processes, not only
across threads. Both use files under one state directory and ``fcntl.flock``:

- concurrency: ``max_concurrency`` slot files; a request holds an exclusive lock on one of them;
- rate: a sliding 60 s window of request start times in a locked JSON file.

Locks are released by the kernel when a process dies, so a crashed worker never leaks a slot.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

#: Length of the requests-per-minute window (s).
WINDOW_S = 60.0
#: How long to sleep between attempts to take a busy slot (s).
POLL_S = 0.02


@dataclass(frozen=True, slots=True)
class RateLimiter:
    """``max_concurrency`` requests at once and ``requests_per_minute`` (None = unlimited)."""

    state_dir: Path
    max_concurrency: int = 4
    requests_per_minute: float | None = None
    #: The rate window (s); requests_per_minute applies per window of this length.
    window_s: float = WINDOW_S

    @contextlib.contextmanager
    def slot(self) -> Iterator[None]:
        """Hold one request slot for the duration of the block (waits for rate and slot)."""
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self._wait_for_rate()
        fd = self._take_slot()
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def _take_slot(self) -> int:
        paths = [self.state_dir / f"slot-{i}.lock" for i in range(max(1, self.max_concurrency))]
        while True:
            for p in paths:
                fd = os.open(p, os.O_RDWR | os.O_CREAT, 0o600)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    return fd
                except BlockingIOError:
                    os.close(fd)
            time.sleep(POLL_S)

    def _wait_for_rate(self) -> None:
        if not self.requests_per_minute:
            return
        limit = max(1, int(self.requests_per_minute))
        path = self.state_dir / "rate.json"
        while True:
            with open(os.open(path, os.O_RDWR | os.O_CREAT, 0o600), "r+") as f:
                fcntl.flock(f, fcntl.LOCK_EX)
                try:
                    starts = json.loads(f.read() or "[]")
                except json.JSONDecodeError:
                    starts = []
                now = time.time()
                starts = [t for t in starts if now - t < self.window_s]
                if len(starts) < limit:
                    starts.append(now)
                    f.seek(0)
                    f.truncate()
                    f.write(json.dumps(starts))
                    return
                wait = self.window_s - (now - min(starts))
            time.sleep(min(max(wait, POLL_S), 1.0))
