"""Language-model providers speaking the OpenAI chat-completions protocol over httpx.

``openai:<model>`` (key from OPENAI_API_KEY), ``zhipu:<model>`` (key from ZHIPUAI_API_KEY, Zhipu's
OpenAI-compatible endpoint) and any OpenAI-compatible base URL (Ollama, vLLM, a llama.cpp server;
optional key from DUALAD_LLM_API_KEY). The embedded model lives in ``local.py``.

Requests time out, are retried with exponential backoff on 429, 5xx, timeouts and connection
errors (honouring Retry-After), and go through the run-wide ``RateLimiter``. API keys are read
from the environment at call time, sent only in the Authorization header and never put into a
message, a cache entry, a result or a log line.
"""

from __future__ import annotations

import email.utils
import json
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol
from urllib.parse import urlsplit, urlunsplit

import httpx

from dualad_cli.errors import DualadError
from dualad_cli.reasoning.providers import ENDPOINTS, provider_choices
from dualad_cli.reasoning.ratelimit import RateLimiter


class LLMError(DualadError):
    """A model call that failed after its retries (transport, HTTP status, malformed body).

    ``attempts`` is the number of HTTP requests sent for it (the first one and the retries),
    so that a failed call is counted in ``llm_requests`` / ``llm_retries`` like a good one.
    """

    def __init__(self, message: str, attempts: int = 0):
        super().__init__(message)
        self.attempts = attempts


class _Deadline(Exception):
    """The total time of one request ran out (raised between two chunks of the body)."""


@dataclass(frozen=True, slots=True)
class ChatRequest:
    """One chat completion. ``answer`` says what shape is expected ("number" | "json"); the
    embedded model turns it into a grammar, HTTP providers ignore it. None settings are left
    to the provider's defaults (the reference sets none)."""

    messages: tuple[dict[str, str], ...]
    temperature: float | None = 0.0
    max_tokens: int | None = None
    seed: int | None = None
    answer: str = "number"


@dataclass(frozen=True, slots=True)
class ChatReply:
    """The reply text and its cost: latency (s) and token counts (0 when not reported)."""

    text: str
    latency_s: float
    prompt_tokens: int = 0
    completion_tokens: int = 0
    retries: int = 0


@dataclass(frozen=True, slots=True)
class Advice:
    """What one consultation of an advisor (a model or the rules) gave: a speed (m/s) or None
    (no usable answer: hold the cap), and its cost for the per-job accounting."""

    speed: float | None
    raw: str = ""
    latency_s: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    #: Model requests sent (0 = answered from the cache); a retry adds one.
    requests: int = 0
    cache_hits: int = 0
    retries: int = 0
    #: Why there is no speed: "format" (no number), "transport" (request failed), or "".
    failure: str = ""
    #: The failure's message (one line), for the job's failure_reason when no answer was usable.
    error: str = ""


class ChatModel(Protocol):
    provider: str  # identity for the cache key: "openai", "zhipu", "http://host:port/v1", "local"
    model: str

    def complete(self, request: ChatRequest) -> ChatReply: ...


@dataclass(frozen=True, slots=True)
class HttpSettings:
    """Transport settings of a run. Backoff doubles from ``backoff_s`` up to ``max_backoff_s``;
    a server's Retry-After is honoured up to ``max_backoff_s``."""

    timeout_s: float = 60.0
    max_retries: int = 3
    backoff_s: float = 1.0
    max_backoff_s: float = 60.0


#: Optional key for a self-hosted OpenAI-compatible server.
CUSTOM_KEY_ENV = "DUALAD_LLM_API_KEY"
RETRY_STATUS = frozenset({408, 409, 429}) | frozenset(range(500, 600))


def check_base_url(spec: str) -> None:
    """Refuse a base URL that carries credentials or a query (DualadError).

    ``http://user:KEY@host/v1?api_key=KEY`` would put the key into every recorded form of the
    run (results, summaries, run.yaml, the terminal) and would not even reach the server as a
    key (user info is sent as Basic auth, the query ends up in the middle of the path). The
    message shows the URL without them and names the environment variable to use instead.
    Specs that are not URLs pass.
    """
    if not spec.startswith(("http://", "https://")):
        return
    p = urlsplit(spec)
    if p.username is not None or p.password is not None or "@" in p.netloc or p.query \
            or p.fragment:
        raise DualadError(
            f"--llm {public_url(spec)}: the URL holds user info, a query or a fragment; "
            f"credentials do not belong in the URL (they would be recorded in the results): "
            f"pass the key in the environment variable {CUSTOM_KEY_ENV} (sent as a Bearer "
            f"token) and give the plain base URL")


def public_url(url: str) -> str:
    """A base URL without user info, query or fragment: safe for labels, caches and logs."""
    p = urlsplit(url)
    host = p.hostname or ""
    try:
        port = p.port
    except ValueError:  # a port that is not a number: shown without it
        port = None
    netloc = f"{host}:{port}" if port else host
    return urlunsplit((p.scheme, netloc, p.path.rstrip("/"), "", ""))


@dataclass
class OpenAICompatible:
    """A chat-completions client for one base URL and model (one httpx.Client per instance)."""

    provider: str
    model: str
    base_url: str
    key_env: str | None = None
    settings: HttpSettings = field(default_factory=HttpSettings)
    limiter: RateLimiter | None = None
    #: Zhipu accepts temperature only in (0, 1] and asks for ``do_sample: false`` for greedy
    #: decoding (its API reference); temperature 0 is sent that way.
    greedy_as_do_sample: bool = False
    sleep: Callable[[float], None] = time.sleep  # injectable for tests

    def __post_init__(self) -> None:
        self._client = httpx.Client(timeout=httpx.Timeout(self.settings.timeout_s))

    def close(self) -> None:
        self._client.close()

    def _headers(self) -> dict[str, str]:
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(self.key_env) if self.key_env else None
        if key:
            headers["Authorization"] = f"Bearer {key}"
        return headers

    def _body(self, req: ChatRequest) -> dict:
        body: dict = {"model": self.model, "messages": [dict(m) for m in req.messages]}
        if req.temperature is not None:
            if req.temperature <= 0 and self.greedy_as_do_sample:
                body["do_sample"] = False
            else:
                body["temperature"] = req.temperature
        if req.max_tokens is not None:
            body["max_tokens"] = req.max_tokens
        if req.seed is not None:
            body["seed"] = req.seed
        return body

    def _post(self, url: str, body: dict) -> tuple[httpx.Response, bytes]:
        """One request with a total deadline of ``timeout_s`` seconds.

        httpx's timeout bounds each read, so a server sending one byte every half second
        would hold a request forever; the body is read in chunks and the request given up
        (``_Deadline``) once ``timeout_s`` has passed since it was sent, each read waiting at
        most for the time that is left.
        """
        deadline = time.monotonic() + self.settings.timeout_s
        req = self._client.build_request("POST", url, json=body, headers=self._headers())
        resp = self._client.send(req, stream=True)
        try:
            chunks = []
            timeouts = req.extensions.get("timeout")
            for chunk in resp.iter_raw():
                chunks.append(chunk)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise _Deadline()
                if isinstance(timeouts, dict):  # read per chunk by the transport
                    timeouts["read"] = left
            if time.monotonic() > deadline:
                raise _Deadline()
            raw = b"".join(chunks)
        finally:
            resp.close()
        return resp, raw

    def complete(self, request: ChatRequest) -> ChatReply:
        url = f"{self.base_url.rstrip('/')}/chat/completions"
        where = f"{self.provider} model {self.model!r} at {public_url(self.base_url)}"
        body = self._body(request)
        last = "no attempt"
        t0 = time.perf_counter()
        attempts = 0
        for attempt in range(self.settings.max_retries + 1):
            wait = min(self.settings.backoff_s * 2 ** attempt, self.settings.max_backoff_s)
            attempts += 1
            try:
                if self.limiter is not None:
                    with self.limiter.slot():
                        resp, raw = self._post(url, body)
                else:
                    resp, raw = self._post(url, body)
            except (httpx.TimeoutException, _Deadline):
                last = f"timed out after {self.settings.timeout_s:g} s"
            except httpx.TransportError as exc:
                last = f"connection failed ({exc.__class__.__name__})"
            else:
                resp = httpx.Response(resp.status_code, headers=resp.headers, content=raw,
                                      request=resp.request)
                if resp.status_code == 200:
                    try:
                        return _read_reply(resp, where, time.perf_counter() - t0, attempt)
                    except LLMError as exc:
                        raise LLMError(str(exc), attempts) from None
                last = f"HTTP {resp.status_code}"
                if resp.status_code not in RETRY_STATUS:
                    raise LLMError(f"{where}: {last}: {_error_text(resp)}", attempts)
                after = retry_after(resp.headers.get("Retry-After"))
                if after is not None:
                    wait = min(after, self.settings.max_backoff_s)
            if attempt < self.settings.max_retries:
                self.sleep(wait)
        raise LLMError(f"{where}: {last} (after {self.settings.max_retries + 1} attempts)",
                       attempts)


def retry_after(value: str | None, now: float | None = None) -> float | None:
    """Seconds to wait from a Retry-After header (delta-seconds or an HTTP date), or None."""
    if not value:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value).timestamp()
    except (TypeError, ValueError, IndexError, OverflowError):
        return None
    return max(0.0, when - (time.time() if now is None else now))


def _error_text(resp: httpx.Response, limit: int = 200) -> str:
    """The server's error message, shortened (bodies can be large HTML pages)."""
    try:
        obj = resp.json()
        msg = obj.get("error", obj) if isinstance(obj, dict) else obj
        msg = msg.get("message", msg) if isinstance(msg, dict) else msg
        text = str(msg)
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError):
        text = resp.text
    return text[:limit]


def _read_reply(resp: httpx.Response, where: str, latency: float, retries: int) -> ChatReply:
    """``choices[0].message.content`` and ``usage``; a malformed body is an LLMError."""
    try:
        obj = resp.json()
        content = obj["choices"][0]["message"]["content"]
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError):
        raise LLMError(f"{where}: malformed reply (not JSON): {resp.text[:80]!r}") from None
    except (KeyError, IndexError, TypeError):
        raise LLMError(f"{where}: malformed reply (no choices[0].message.content)") from None
    if not isinstance(content, str):
        raise LLMError(f"{where}: malformed reply (content is {type(content).__name__})")
    usage = obj.get("usage") if isinstance(obj.get("usage"), dict) else {}
    return ChatReply(content, latency, _int(usage.get("prompt_tokens")),
                     _int(usage.get("completion_tokens")), retries)


def _int(v) -> int:
    return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else 0


def split_spec(spec: str, model: str | None) -> tuple[str, str | None]:
    """``openai:gpt-4o`` -> ("openai", "gpt-4o"); URLs and bare names keep ``model``."""
    if spec.startswith(("http://", "https://")):
        return spec, model
    name, _, inline = spec.partition(":")
    return name, (model or inline or None)


def make_http_model(spec: str, model: str | None, settings: HttpSettings,
                    limiter: RateLimiter | None) -> OpenAICompatible:
    """Build the client for ``openai:<m>``, ``zhipu:<m>`` or a base URL; checks the key exists."""
    name, model = split_spec(spec, model)
    if name.startswith(("http://", "https://")):
        check_base_url(name)
        if not urlsplit(name).hostname:
            raise DualadError(f"--llm {public_url(spec)!r}: not a valid base URL")
        return OpenAICompatible(public_url(name), model or "default", name, CUSTOM_KEY_ENV,
                                settings, limiter)
    if name not in ENDPOINTS:
        raise DualadError(f"--llm {spec!r}: unknown provider {name!r}; use {provider_choices()}")
    ep = ENDPOINTS[name]
    if ep.key_required and not os.environ.get(ep.key_env or ""):
        raise DualadError(f"--llm {spec!r} needs an API key in the environment variable "
                          f"{ep.key_env}")
    return OpenAICompatible(name, model or ep.default_model, ep.base_url, ep.key_env, settings,
                            limiter, greedy_as_do_sample=ep.greedy_as_do_sample)
