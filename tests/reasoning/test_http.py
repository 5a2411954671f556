"""The OpenAI-compatible client against a real loopback server: 200, 429 + Retry-After, 5xx,
a hang past the timeout, malformed bodies, and keys that never leave the request header."""

from __future__ import annotations

import json
import threading
import time

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.reasoning.llm import (
    ChatRequest,
    HttpSettings,
    LLMError,
    OpenAICompatible,
    make_http_model,
    retry_after,
)
from dualad_cli.reasoning.ratelimit import RateLimiter
from tests.reasoning.httpserver import ChatServer, ok

REQ = ChatRequest(({"role": "system", "content": "scene"}, {"role": "user", "content": "speed?"}),
                  temperature=0.0, max_tokens=8, seed=3)


def client(url, sleeps=None, **settings):
    s = HttpSettings(**{"timeout_s": 2.0, "max_retries": 2, "backoff_s": 0.01, **settings})
    c = OpenAICompatible("test", "m1", url, "DUALAD_LLM_API_KEY", s)
    if sleeps is not None:
        c.sleep = sleeps.append
    return c


def test_200_returns_content_tokens_and_sends_the_decoding_settings():
    with ChatServer([ok("7.5", 61, 3)]) as srv:
        reply = client(srv.url).complete(REQ)
    assert (reply.text, reply.prompt_tokens, reply.completion_tokens) == ("7.5", 61, 3)
    path, _, body = srv.requests[0]
    assert path == "/v1/chat/completions"
    assert body == {"model": "m1", "messages": list(REQ.messages), "temperature": 0.0,
                    "max_tokens": 8, "seed": 3}


def test_provider_defaults_are_left_alone_when_settings_are_none():
    with ChatServer([ok()]) as srv:
        client(srv.url).complete(ChatRequest(REQ.messages, None, None, None))
    assert set(srv.requests[0][2]) == {"model", "messages"}


def test_greedy_decoding_is_sent_as_do_sample_false_where_zero_is_refused():
    with ChatServer([ok()]) as srv:
        c = client(srv.url)
        c.greedy_as_do_sample = True
        c.complete(REQ)
        c.complete(ChatRequest(REQ.messages, temperature=0.7))
    assert srv.requests[0][2]["do_sample"] is False and "temperature" not in srv.requests[0][2]
    assert srv.requests[1][2]["temperature"] == 0.7 and "do_sample" not in srv.requests[1][2]


def test_429_is_retried_after_the_servers_retry_after():
    sleeps: list[float] = []
    too_many = {"status": 429, "headers": {"Retry-After": "0.3"}, "body": "{}"}
    with ChatServer([too_many, ok("9")]) as srv:
        reply = client(srv.url, sleeps).complete(REQ)
    assert reply.text == "9" and reply.retries == 1
    assert sleeps == [0.3]
    assert len(srv.requests) == 2


def test_retry_after_as_an_http_date():
    assert retry_after("Wed, 21 Oct 2015 07:28:05 GMT", now=1445412480.0) == pytest.approx(5.0)
    assert retry_after("soon") is None


def test_500_is_retried_with_exponential_backoff_then_fails():
    sleeps: list[float] = []
    with ChatServer([{"status": 500, "body": '{"error": {"message": "boom"}}'}]) as srv:
        with pytest.raises(LLMError, match="HTTP 500.*after 3 attempts"):
            client(srv.url, sleeps).complete(REQ)
    assert len(srv.requests) == 3
    assert sleeps == [0.01, 0.02]


def test_500_then_200_succeeds():
    with ChatServer([{"status": 503, "body": ""}, ok("4")]) as srv:
        assert client(srv.url, []).complete(REQ).text == "4"


def test_400_is_not_retried_and_names_the_servers_message():
    with ChatServer([{"status": 400, "body": '{"error": {"message": "bad model"}}'}]) as srv:
        with pytest.raises(LLMError, match="HTTP 400: bad model"):
            client(srv.url, []).complete(REQ)
    assert len(srv.requests) == 1


def test_a_hang_past_the_timeout_fails_cleanly():
    with ChatServer([{"delay": 1.5, **ok()}]) as srv:
        t0 = time.perf_counter()
        with pytest.raises(LLMError, match="timed out after 0.3 s"):
            client(srv.url, [], timeout_s=0.3, max_retries=0).complete(REQ)
        assert time.perf_counter() - t0 < 1.2


@pytest.mark.parametrize("body, what", [
    ("<html>oops</html>", "not JSON"),
    ('{"choices": []}', "no choices"),
    ('{"result": "8"}', "no choices"),
    ('{"choices": [{"message": {"content": null}}]}', "content is NoneType"),
])
def test_malformed_bodies_are_llm_errors(body, what):
    with ChatServer([{"status": 200, "body": body}]) as srv:
        with pytest.raises(LLMError, match=what):
            client(srv.url, []).complete(REQ)


def test_the_key_goes_only_into_the_authorization_header(monkeypatch):
    monkeypatch.setenv("DUALAD_LLM_API_KEY", "sk-test-SECRET-123")
    with ChatServer([{"status": 401, "body": '{"error": "unauthorized"}'}]) as srv:
        with pytest.raises(LLMError) as info:
            client(srv.url).complete(REQ)
    _, headers, body = srv.requests[0]
    assert headers["Authorization"] == "Bearer sk-test-SECRET-123"
    assert "SECRET" not in json.dumps(body) and "SECRET" not in str(info.value)


def test_named_providers_need_their_key_and_urls_drop_user_info(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(DualadError, match="OPENAI_API_KEY"):
        make_http_model("openai:gpt-4o", None, HttpSettings(), None)
    monkeypatch.setenv("ZHIPUAI_API_KEY", "k")
    z = make_http_model("zhipu:glm-4-flash", None, HttpSettings(), None)
    assert (z.provider, z.model, z.base_url) == ("zhipu", "glm-4-flash",
                                                 "https://open.bigmodel.cn/api/paas/v4")
    assert z.greedy_as_do_sample
    c = make_http_model("http://127.0.0.1:8080/v1/", "qwen", HttpSettings(), None)
    assert c.provider == "http://127.0.0.1:8080/v1"
    with pytest.raises(DualadError, match="DUALAD_LLM_API_KEY"):  # credentials in the URL
        make_http_model("http://user:pw@127.0.0.1:8080/v1/?token=x", "qwen", HttpSettings(), None)
    with pytest.raises(DualadError, match="unknown provider 'gemini'"):
        make_http_model("gemini:pro", None, HttpSettings(), None)


def test_concurrency_limit_holds_across_threads(tmp_path):
    limiter = RateLimiter(tmp_path, max_concurrency=2)
    active, peak, lock = [0], [0], threading.Lock()

    def work():
        with limiter.slot():
            with lock:
                active[0] += 1
                peak[0] = max(peak[0], active[0])
            time.sleep(0.05)
            with lock:
                active[0] -= 1

    threads = [threading.Thread(target=work) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert peak[0] == 2


def test_requests_per_window_are_limited(tmp_path):
    limiter = RateLimiter(tmp_path, max_concurrency=4, requests_per_minute=2, window_s=0.4)
    t0 = time.perf_counter()
    for _ in range(3):
        with limiter.slot():
            pass
    assert time.perf_counter() - t0 >= 0.35  # the third waits for the window to roll over
