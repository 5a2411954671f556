"""The SQLite answer cache: hit, miss, the four modes, export/import, concurrent writers."""

from __future__ import annotations

import multiprocessing as mp
import sqlite3

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.reasoning.cache import ReplyCache, cache_key
from dualad_cli.reasoning.llm import ChatReply, ChatRequest


def req(text: str = "scene", **kw) -> ChatRequest:
    msgs = ({"role": "system", "content": text}, {"role": "user", "content": "q"})
    return ChatRequest(msgs, **kw)


def store(cache: ReplyCache, r: ChatRequest, raw: str = "8", speed: float | None = 8.0) -> str:
    key = cache_key("openai", "gpt-4o", r)
    cache.put(key, "openai", "gpt-4o", r, ChatReply(raw, 1.25, 40, 2), speed)
    return key


def test_hit_returns_the_stored_reply_latency_and_tokens(tmp_path):
    cache = ReplyCache(tmp_path)
    key = store(cache, req())
    hit = ReplyCache(tmp_path).get(key)  # another connection sees it
    assert (hit.raw, hit.speed, hit.latency_s, hit.prompt_tokens, hit.completion_tokens) == \
        ("8", 8.0, 1.25, 40, 2)


def test_the_key_covers_provider_model_messages_and_decoding_settings():
    base = cache_key("openai", "gpt-4o", req())
    assert cache_key("openai", "gpt-4o", req()) == base
    assert len({base, cache_key("zhipu", "gpt-4o", req()),
                cache_key("openai", "gpt-4o-mini", req()),
                cache_key("openai", "gpt-4o", req("other scene")),
                cache_key("openai", "gpt-4o", req(temperature=1.0)),
                cache_key("openai", "gpt-4o", req(max_tokens=5)),
                cache_key("openai", "gpt-4o", req(seed=1)),
                cache_key("openai", "gpt-4o", req(answer="json"))}) == 8


def test_miss_is_none_and_modes_decide_reads_and_writes(tmp_path):
    assert ReplyCache(tmp_path).get("0" * 64) is None
    off = ReplyCache(tmp_path, "off")
    key = store(off, req())
    assert ReplyCache(tmp_path).get(key) is None  # off never writes
    key = store(ReplyCache(tmp_path, "use"), req())
    assert ReplyCache(tmp_path, "refresh").get(key) is None  # refresh never reads ...
    store(ReplyCache(tmp_path, "refresh"), req(), raw="5", speed=5.0)
    assert ReplyCache(tmp_path, "only").get(key).raw == "5"  # ... but overwrites
    only = ReplyCache(tmp_path, "only")
    store(only, req("new"))
    assert only.get(cache_key("openai", "gpt-4o", req("new"))) is None  # only never writes


def test_unknown_mode_is_a_clean_error(tmp_path):
    with pytest.raises(DualadError, match="--cache-mode 'sometimes'"):
        ReplyCache(tmp_path, "sometimes")


def test_export_import_round_trip_and_bad_lines(tmp_path):
    src = ReplyCache(tmp_path / "a")
    keys = {store(src, req(f"s{i}"), raw=str(i), speed=float(i)) for i in range(3)}
    out = tmp_path / "dump.jsonl"
    assert src.export_jsonl(out) == 3
    dst = ReplyCache(tmp_path / "b")
    assert dst.import_jsonl(out) == 3
    assert {e.key for e in dst.iter_entries()} == keys
    assert dst.stats()["entries"] == 3
    lines = out.read_text().splitlines()
    out.write_text(lines[0] + "\n" + lines[1].replace('"raw"', '"key": "f00", "raw"', 1) + "\n")
    with pytest.raises(DualadError, match=r"dump.jsonl:2: not a cache entry"):
        dst.import_jsonl(out)
    assert dst.clear() == 3 and dst.stats()["entries"] == 0


def _writer(cache_dir: str, worker: int, n: int) -> None:
    cache = ReplyCache(cache_dir)
    for i in range(n):
        store(cache, req(f"w{worker}-{i}"), raw=str(i))
        cache.get(cache_key("openai", "gpt-4o", req(f"w{(worker + 1) % 4}-{i}")))


def test_concurrent_writers_in_several_processes_lose_nothing(tmp_path):
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(str(tmp_path), w, 40)) for w in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    assert ReplyCache(tmp_path).stats()["entries"] == 160
    conn = sqlite3.connect(tmp_path / "llm-cache.sqlite")
    assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
