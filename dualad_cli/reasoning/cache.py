"""The on-disk answer cache (SQLite): a run with a warm cache makes no model call at all.

Key = SHA-256 of the canonical JSON of provider, model, messages and decoding settings
(temperature, max tokens, seed, answer shape). A row stores the raw reply, the speed parsed from
it, the latency and the token counts. Secrets never enter it: a key is built only from those
fields, and the provider of a custom server is its base URL without user info or query.

Several worker processes may read and write at once: the database runs in WAL mode with a busy
timeout, and writes are single ``INSERT OR REPLACE`` statements.

Modes: ``use`` (read and write), ``refresh`` (write only: re-ask and overwrite), ``off`` (neither),
``only`` (read only; a miss is an error, for offline and CI runs).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sqlite3
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterator, Literal

from dualad_cli.errors import DualadError
from dualad_cli.paths import llm_cache_dir
from dualad_cli.reasoning.llm import ChatReply, ChatRequest

CacheMode = Literal["use", "refresh", "off", "only"]
CACHE_MODES = ("use", "refresh", "off", "only")
DB_NAME = "llm-cache.sqlite"
#: Bumped when the key recipe changes, so that old rows are never misread.
KEY_VERSION = 1
#: Longest line ``cache import`` reads (characters): a reply with its prompt is a few kB.
MAX_ENTRY_CHARS = 10_000_000
#: How long a writer waits for another process's lock (ms).
BUSY_TIMEOUT_MS = 30_000

_SCHEMA = """
CREATE TABLE IF NOT EXISTS replies (
    key TEXT PRIMARY KEY,
    provider TEXT NOT NULL,
    model TEXT NOT NULL,
    request TEXT NOT NULL,
    raw TEXT NOT NULL,
    speed REAL,
    latency_s REAL NOT NULL,
    prompt_tokens INTEGER NOT NULL,
    completion_tokens INTEGER NOT NULL,
    created REAL NOT NULL
)
"""
_COLUMNS = ("key", "provider", "model", "request", "raw", "speed", "latency_s", "prompt_tokens",
            "completion_tokens", "created")


class LLMCacheMiss(DualadError):
    """``--cache-mode only`` and the answer is not cached."""


def default_cache_dir() -> Path:
    """The default answer folder: ``llm/`` under the cache root (``dualad_cli.paths``)."""
    return llm_cache_dir()


def request_payload(provider: str, model: str, req: ChatRequest) -> dict:
    """Everything that determines an answer, and nothing else (no keys, no timeouts)."""
    return {"v": KEY_VERSION, "provider": provider, "model": model,
            "messages": [dict(m) for m in req.messages], "temperature": req.temperature,
            "max_tokens": req.max_tokens, "seed": req.seed, "answer": req.answer}


def cache_key(provider: str, model: str, req: ChatRequest) -> str:
    blob = json.dumps(request_payload(provider, model, req), sort_keys=True, ensure_ascii=False,
                      separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


@dataclass(frozen=True, slots=True)
class CachedReply:
    """One stored answer."""

    key: str
    provider: str
    model: str
    request: str
    raw: str
    speed: float | None
    latency_s: float
    prompt_tokens: int
    completion_tokens: int
    created: float

    def reply(self) -> ChatReply:
        return ChatReply(self.raw, self.latency_s, self.prompt_tokens, self.completion_tokens)


class ReplyCache:
    """The SQLite file ``<cache_dir>/llm-cache.sqlite``; one connection per instance/process."""

    def __init__(self, cache_dir: Path, mode: CacheMode = "use"):
        if mode not in CACHE_MODES:
            raise DualadError(f"--cache-mode {mode!r}: use one of {', '.join(CACHE_MODES)}")
        self.mode = mode
        self.path = Path(cache_dir) / DB_NAME
        self._conn: sqlite3.Connection | None = None
        self._identity: tuple[int, int] | None = None

    @property
    def conn(self) -> sqlite3.Connection:
        if self._conn is None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                conn = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_MS / 1000,
                                       isolation_level=None)
                conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
                conn.execute("PRAGMA journal_mode=WAL")
                conn.execute("PRAGMA synchronous=NORMAL")
                conn.execute(_SCHEMA)
                st = os.stat(self.path)
            except (OSError, sqlite3.Error) as exc:
                raise DualadError(f"LLM cache {self.path}: cannot open ({exc})") from None
            self._conn = conn
            self._identity = (st.st_dev, st.st_ino)
        else:
            self._check_same_file()
        return self._conn

    def _check_same_file(self) -> None:
        """Fail loudly when the cache file was deleted or replaced under an open connection.

        SQLite keeps writing to the unlinked file, so a run would go on asking the model and
        keep none of the answers (a later ``--cache-mode only`` replay then misses them all).
        """
        try:
            st = os.stat(self.path)
            same = (st.st_dev, st.st_ino) == self._identity
        except OSError:
            same = False
        if not same:
            raise DualadError(
                f"LLM cache {self.path}: the file was deleted or replaced while this run used "
                "it; answers would be lost. Rerun with the same --out to resume (the cache is "
                "recreated)")

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    # --------------------------------------------------------------------------- lookups
    def get(self, key: str) -> CachedReply | None:
        """The stored answer for ``key`` when the mode reads the cache (use, only)."""
        if self.mode not in ("use", "only"):
            return None
        row = self._query("SELECT * FROM replies WHERE key = ?", (key,)).fetchone()
        return CachedReply(*row) if row else None

    def put(self, key: str, provider: str, model: str, req: ChatRequest, reply: ChatReply,
            speed: float | None) -> None:
        """Store an answer when the mode writes the cache (use, refresh)."""
        if self.mode not in ("use", "refresh"):
            return
        request = json.dumps(request_payload(provider, model, req), sort_keys=True,
                             ensure_ascii=False)
        self._write([CachedReply(key, provider, model, request, reply.text, speed,
                                 reply.latency_s, reply.prompt_tokens, reply.completion_tokens,
                                 time.time())])

    # --------------------------------------------------------------------------- management
    def stats(self) -> dict[str, object]:
        """Entries in total and per provider/model, stored latency and tokens, file size."""
        rows = self._query(
            "SELECT provider, model, COUNT(*), SUM(latency_s), SUM(prompt_tokens), "
            "SUM(completion_tokens), SUM(speed IS NULL) FROM replies GROUP BY provider, model "
            "ORDER BY provider, model").fetchall()
        size = sum(p.stat().st_size for p in self.path.parent.glob(DB_NAME + "*") if p.is_file())
        return {"path": str(self.path), "entries": sum(r[2] for r in rows), "bytes": size,
                "models": [{"provider": r[0], "model": r[1], "entries": r[2],
                            "latency_s": r[3] or 0.0, "prompt_tokens": r[4] or 0,
                            "completion_tokens": r[5] or 0, "unparsed": r[6] or 0}
                           for r in rows]}

    def iter_entries(self) -> Iterator[CachedReply]:
        for row in self._query("SELECT * FROM replies ORDER BY created, key"):
            yield CachedReply(*row)

    def export_jsonl(self, path: Path) -> int:
        """Write every entry as one JSON object per line; returns the count."""
        n = 0
        try:
            with open(path, "w", encoding="utf-8") as f:
                for e in self.iter_entries():
                    f.write(json.dumps(asdict(e), ensure_ascii=False, sort_keys=True) + "\n")
                    n += 1
        except OSError as exc:
            raise DualadError(f"{path}: cannot write ({exc.strerror})") from None
        return n

    def import_jsonl(self, path: Path) -> int:
        """Merge entries from an export (same key = replaced); a bad line names its number."""
        entries = []
        try:
            lines = Path(path).read_bytes().splitlines()
        except OSError as exc:
            raise DualadError(f"{path}: cannot read ({exc.strerror})") from None
        for no, raw in enumerate(lines, 1):
            if not raw.strip():
                continue
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise DualadError(f"{path}:{no}: not UTF-8 text (byte {exc.start})") from None
            if len(line) > MAX_ENTRY_CHARS:
                raise DualadError(f"{path}:{no}: line longer than {MAX_ENTRY_CHARS} characters")
            try:
                obj = json.loads(line)
                entries.append(_entry_from_dict(obj))
            except RecursionError:
                raise DualadError(f"{path}:{no}: not a cache entry (nested too deeply)") from None
            except (json.JSONDecodeError, KeyError, TypeError, ValueError, OverflowError) as exc:
                msg = " ".join(str(exc).split())[:120]
                raise DualadError(f"{path}:{no}: not a cache entry ({msg})") from None
        self._write(entries, force=True)
        return len(entries)

    def clear(self) -> int:
        n = self._query("SELECT COUNT(*) FROM replies").fetchone()[0]
        self._query("DELETE FROM replies")
        return int(n)

    # --------------------------------------------------------------------------- internals
    def _query(self, sql: str, args: tuple = ()) -> sqlite3.Cursor:
        try:
            return self.conn.execute(sql, args)
        except sqlite3.Error as exc:
            raise DualadError(f"LLM cache {self.path}: {exc}") from None

    def _write(self, entries: list[CachedReply], force: bool = False) -> None:
        if not entries or (not force and self.mode not in ("use", "refresh")):
            return
        sql = (f"INSERT OR REPLACE INTO replies ({', '.join(_COLUMNS)}) "
               f"VALUES ({', '.join('?' * len(_COLUMNS))})")
        try:
            with self.conn:  # one transaction
                self.conn.execute("BEGIN IMMEDIATE")
                self.conn.executemany(sql, [tuple(getattr(e, c) for c in _COLUMNS)
                                            for e in entries])
        except sqlite3.Error as exc:
            raise DualadError(f"LLM cache {self.path}: cannot write ({exc})") from None


def _entry_from_dict(obj: dict) -> CachedReply:
    if not isinstance(obj, dict):
        raise TypeError("expected a JSON object")
    speed = obj["speed"]
    for k in ("key", "provider", "model", "request", "raw"):
        if not isinstance(obj[k], str):
            raise TypeError(f"{k} must be a string")
    for k in ("prompt_tokens", "completion_tokens"):
        v = obj[k]
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**62:
            raise ValueError(f"{k} must be a whole number from 0 to 2^62")
    for k in ("latency_s", "created", "speed"):
        v = obj[k]
        if k == "speed" and v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or not 0 <= v < 1e12:
            raise ValueError(f"{k} must be a finite number >= 0")
    payload = json.loads(obj["request"])
    blob = json.dumps(payload, sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    if hashlib.sha256(blob.encode()).hexdigest() != obj["key"]:
        raise ValueError("key does not match the stored request")
    return CachedReply(
        key=str(obj["key"]), provider=str(obj["provider"]), model=str(obj["model"]),
        request=str(obj["request"]), raw=str(obj["raw"]),
        speed=None if speed is None else float(speed), latency_s=float(obj["latency_s"]),
        prompt_tokens=int(obj["prompt_tokens"]), completion_tokens=int(obj["completion_tokens"]),
        created=float(obj["created"]))
