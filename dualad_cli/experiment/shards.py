"""``--shard I/N``: a deterministic 1/N of a job grid, for spreading a grid over CI runners or a
batch queue without a cluster (the folders are combined afterwards with ``dualad merge``).

A job belongs to shard ``I`` (1-based) when the SHA-256 of its key (scenario id, planner, llm,
encoder, mode), read as an integer, is ``I - 1`` modulo ``N``. The choice depends on the key
alone, never on the order or the size of the grid, so a shard is stable under resume, when the
grid grows (a new planner's jobs spread over every shard), and across machines and Python
versions (no ``hash()`` salt). Shards of one ``N`` are disjoint and together cover the grid.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Iterable, Sequence, TypeVar

from dualad_cli.errors import DualadError

#: Separator of the key fields in the hashed text (cannot occur in a CSV cell we write).
_SEP = "\x1f"

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Shard:
    """Shard ``index`` (1-based) of ``count``."""

    index: int
    count: int

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"

    def holds(self, key: Sequence[str]) -> bool:
        """Whether the job with this key belongs to this shard."""
        return shard_of(key, self.count) == self.index


def shard_of(key: Sequence[str], count: int) -> int:
    """The 1-based shard of a job key among ``count`` shards."""
    digest = hashlib.sha256(_SEP.join(str(k) for k in key).encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") % count + 1


def parse_shard(text: str | None, where: str = "--shard") -> Shard | None:
    """``"2/3"`` -> Shard(2, 3); None stays None. Errors name ``where``."""
    if text is None:
        return None
    raw = str(text).strip()
    parts = raw.split("/")
    try:
        index, count = (int(p) for p in parts) if len(parts) == 2 else (0, 0)
    except ValueError:
        index, count = 0, 0
    if count < 1 or not 1 <= index <= count:
        raise DualadError(f"{where}: {raw!r} is not a shard I/N with 1 <= I <= N (e.g. 2/3)")
    return Shard(index, count)


def select(items: Iterable[T], shard: Shard | None, key=lambda item: item.key) -> list[T]:
    """The items of ``shard`` (all of them for None), in their order."""
    if shard is None:
        return list(items)
    return [it for it in items if shard.holds(key(it))]
