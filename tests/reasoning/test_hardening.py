"""Model-server faults and credentials: deadlines, accounting, URLs, a vanished cache."""

from __future__ import annotations

import math
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import RunConfig
from dualad_cli.reasoning.advisor import LLMAdvisor, ReasoningConfig, ReasoningPlanner
from dualad_cli.reasoning.cache import ReplyCache
from dualad_cli.reasoning.llm import (
    ChatRequest,
    HttpSettings,
    LLMError,
    OpenAICompatible,
    make_http_model,
)
from tests.reasoning.httpserver import ChatServer, ok
from tests.reasoning.scenes import PARAMS, RecordingPlanner, agent, drive

REQ = ChatRequest(({"role": "user", "content": "speed?"},))
STOPPED_AHEAD = [agent("stopped", 15.0, 0.0)]


class TrickleServer:
    """Sends headers at once, then the body one byte every ``gap`` seconds."""

    def __init__(self, gap: float = 0.5):
        body = ok("8")["body"].encode()

        class H(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_POST(self):
                self.rfile.read(int(self.headers.get("Content-Length", 0)))
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                try:
                    for b in body:
                        self.wfile.write(bytes([b]))
                        self.wfile.flush()
                        time.sleep(gap)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.httpd.daemon_threads = True
        threading.Thread(target=self.httpd.serve_forever, args=(0.02,), daemon=True).start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def test_a_server_trickling_one_byte_every_half_second_is_timed_out_by_the_total_deadline():
    srv = TrickleServer(0.5)
    try:
        c = OpenAICompatible("t", "m", srv.url, None, HttpSettings(timeout_s=1.5, max_retries=0))
        t0 = time.monotonic()
        with pytest.raises(LLMError, match="timed out after 1.5 s") as info:
            c.complete(REQ)
        # Without a total deadline the ~100-byte body takes ~50 s; each read is short.
        assert time.monotonic() - t0 < 5
        assert info.value.attempts == 1
    finally:
        srv.close()


FAULTS = {
    "429": [{"status": 429, "body": "{}", "headers": {"Retry-After": "0"}}],
    "500": [{"status": 500, "body": "oops"}],
    "garbage": [{"status": 200, "body": "<html>"}],
    "empty choices": [{"status": 200, "body": '{"choices": []}'}],
    "hang": [{"status": 200, "body": ok("8")["body"], "delay": 2.0}],
}


def _planner(url, tmp_path, parse):
    cfg = ReasoningConfig(llm=url, cache_dir=tmp_path, parse=parse, max_retries=2,
                          timeout_s=0.5, every_n_steps=10)
    chat = make_http_model(url, None, HttpSettings(timeout_s=0.5, max_retries=2, backoff_s=0.0),
                           None)
    return ReasoningPlanner(RecordingPlanner(), LLMAdvisor(chat, ReplyCache(tmp_path), cfg), cfg,
                            PARAMS)


@pytest.mark.parametrize("parse", ["robust", "faithful"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_every_request_is_counted_whatever_its_fate(fault, parse, tmp_path):
    with ChatServer(FAULTS[fault]) as srv:
        planner = _planner(srv.url, tmp_path, parse)
        try:
            drive(planner, 11, STOPPED_AHEAD)
        except DualadError:
            assert parse == "faithful"  # the job fails, its consultation still counts
        sent = len(srv.requests)
    stats = planner.llm_stats()
    assert sent >= 1
    assert stats["llm_requests"] == sent
    # Each consultation is one call of the client; its repeats are the retries.
    assert stats["llm_retries"] == sent - stats["llm_calls"]
    assert stats["llm_calls"] >= 1 and stats["llm_failures"] == stats["llm_calls"]


def test_retries_are_the_requests_beyond_the_first_of_each_consultation(tmp_path):
    with ChatServer(FAULTS["500"]) as srv:
        planner = _planner(srv.url, tmp_path, "robust")
        drive(planner, 1, STOPPED_AHEAD)
    stats = planner.llm_stats()
    assert (len(srv.requests), stats["llm_requests"], stats["llm_retries"]) == (3, 3, 2)


@pytest.mark.parametrize("url", [
    "http://user:sk-SECRET@127.0.0.1:8080/v1",
    "http://127.0.0.1:8080/v1?api_key=sk-SECRET",
    "http://:sk-SECRET@127.0.0.1:8080/v1",
    "https://127.0.0.1/v1#sk-SECRET",
])
def test_credentials_in_a_base_url_are_refused_naming_the_env_var_without_the_key(url):
    for build in (lambda: RunConfig(llms=(url,)),
                  lambda: make_http_model(url, None, HttpSettings(), None)):
        with pytest.raises(DualadError, match="DUALAD_LLM_API_KEY") as info:
            build()
        assert "SECRET" not in str(info.value)


def test_the_cache_file_deleted_during_a_run_fails_loudly(tmp_path):
    cache = ReplyCache(tmp_path)
    key = "k" * 64
    from dualad_cli.reasoning.llm import ChatReply

    cache.put(key, "p", "m", REQ, ChatReply("8", 0.1), 8.0)
    assert cache.get(key) is not None
    for f in tmp_path.glob("llm-cache.sqlite*"):
        f.unlink()
    with pytest.raises(DualadError, match="deleted or replaced"):
        cache.put(key + "x", "p", "m", REQ, ChatReply("8", 0.1), 8.0)
    with pytest.raises(DualadError, match="deleted or replaced"):
        cache.get(key)
    # A new connection (the rerun) makes a new file and works.
    fresh = ReplyCache(tmp_path)
    fresh.put(key, "p", "m", REQ, ChatReply("8", 0.1), 8.0)
    assert fresh.get(key) is not None


def test_a_cache_file_replaced_by_another_is_detected(tmp_path):
    from dualad_cli.reasoning.llm import ChatReply

    cache = ReplyCache(tmp_path / "a")
    cache.put("k", "p", "m", REQ, ChatReply("8", 0.1), 8.0)
    other = ReplyCache(tmp_path / "b")
    other.put("j", "p", "m", REQ, ChatReply("9", 0.1), 9.0)
    other.close()
    (tmp_path / "b" / "llm-cache.sqlite").replace(tmp_path / "a" / "llm-cache.sqlite")
    with pytest.raises(DualadError, match="deleted or replaced"):
        cache.get("k")


@pytest.mark.parametrize("setting, value", [
    ("temperature", math.nan), ("temperature", math.inf), ("temperature", -1.0),
    ("timeout_s", math.nan), ("max_tokens", -5), ("requests_per_minute", -1.0),
    ("requests_per_minute", math.nan), ("max_retries", -1), ("max_concurrency", 0),
])
def test_numeric_settings_out_of_range_are_refused_naming_the_setting(setting, value):
    with pytest.raises(DualadError, match=f"reasoning setting {setting}="):
        ReasoningConfig(llm="rules", **{setting: value})


# ------------------------------------------------------------------- cache import
def _entry(**kw) -> dict:
    import hashlib
    import json

    req = json.dumps({"v": 1})
    blob = json.dumps(json.loads(req), sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    e = {"key": hashlib.sha256(blob.encode()).hexdigest(), "provider": "p", "model": "m",
         "request": req, "raw": "8", "speed": 8.0, "latency_s": 0.1, "prompt_tokens": 1,
         "completion_tokens": 1, "created": 1.0}
    e.update(kw)
    return e


@pytest.mark.parametrize("line, match", [
    (b"\xff\xfe\x00 garbage", "not UTF-8"),
    (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
    (None, "prompt_tokens must be a whole number"),
    (b"NaN-speed", "speed must be a finite number"),
])
def test_cache_import_refuses_hostile_lines_with_file_and_line(tmp_path, line, match):
    import json

    from typer.testing import CliRunner

    from dualad_cli.cli.main import app

    if line is None:
        line = json.dumps(_entry(prompt_tokens=10**30)).encode()
    elif line == b"NaN-speed":
        line = json.dumps(_entry(speed=float("nan"))).encode()
    f = tmp_path / "in.jsonl"
    f.write_bytes(json.dumps(_entry()).encode() + b"\n" + line + b"\n")
    res = CliRunner().invoke(app, ["cache", "import", str(f), "--cache-dir", str(tmp_path / "c")])
    assert res.exit_code == 1 and isinstance(res.exception, SystemExit)
    assert f"{f}:2: not a cache entry" in res.output or f"{f}:2: not UTF-8" in res.output
    assert match in res.output
    assert ReplyCache(tmp_path / "c").stats()["entries"] == 0  # nothing half-imported

