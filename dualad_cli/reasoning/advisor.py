"""The DualAD wrapper: any planner, plus a language model that caps its speed.

Every ``every_n_steps`` planning steps (10 = 1 Hz, starting at the first step, as the reference)
the scene is selected and encoded, the advisor (a model, or the rules) suggests a speed, and that
cap is held until the next call (30 m/s before the first answer, DualAD's DESIRED_SPEED). The cap
acts inside the wrapped planner's speed profile, v = max(0, min(v_planner, v_llm)), through
``plan(obs, speed_cap)``.

With ``trigger="danger"`` a scheduled call is made only when an agent in the kite region is in
potential conflict with the ego's path (``rules.conflict_mask``); otherwise the call is saved and
the cap is released to its initial value, since no danger means no reason to intervene.

Failures: under ``parse="faithful"`` an unreadable reply raises LLMFormatError and a failed
request raises LLMError, so the job fails as in the reference; under ``"robust"`` the reply is
extracted tolerantly and clamped, retried once, and the previous cap is kept otherwise.
``--cache-mode only`` with a missing answer always raises LLMCacheMiss. A job in which no
consultation gave a usable speed is never a model row: the runner fails it with LLMNoAnswer
(``ReasoningPlanner.no_answer_reason``), since it drove as the bare planner.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal, Protocol

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.planners.base import Planner, PlannerContext
from dualad_cli.reasoning.cache import (
    CACHE_MODES,
    LLMCacheMiss,
    ReplyCache,
    cache_key,
    default_cache_dir,
)
from dualad_cli.reasoning.encoder import (
    ENCODERS, EncoderConfig, ReferenceMemo, SelectedAgents, select_agents)
from dualad_cli.reasoning.llm import (
    Advice,
    ChatModel,
    ChatRequest,
    HttpSettings,
    LLMError,
    make_http_model,
    public_url,
    split_spec,
)
from dualad_cli.reasoning.parse import LLMFormatError, parse_reply
from dualad_cli.reasoning.prompt import build_messages, retry_messages
from dualad_cli.reasoning import budget
from dualad_cli.reasoning.resources import WorkerResources
from dualad_cli.reasoning.rules import RulesAdvisor, conflict_mask
from dualad_cli.scenario.model import VehicleParams
from dualad_cli.sim.state import Observation, Trajectory

__all__ = ["ReasoningConfig", "wrap_planner", "ReasoningPlanner", "LLMFormatError", "LLMError",
           "LLMCacheMiss", "LLMNoAnswer", "reasoning_configs", "STATS_KEYS"]

#: DualAD: DESIRED_SPEED's class default, the cap before the first answer (m/s).
INITIAL_CAP = 30.0
#: DualAD: the model is asked every 10th planning iteration (1 Hz at 0.1 s steps).
EVERY_N_STEPS = 10



class LLMNoAnswer(DualadError):
    """A job with a language model in which no consultation gave a usable speed."""


STATS_KEYS = ("llm_calls", "llm_cache_hits", "llm_failures", "llm_format_failures",
              "llm_latency_s", "llm_prompt_tokens", "llm_completion_tokens", "llm_tokens",
              "llm_requests", "llm_retries", "llm_calls_saved")


@dataclass(frozen=True, slots=True)
class ReasoningConfig:
    """The upper layer of one run. ``llm``: none | local | rules | openai:<model> |
    zhipu:<model> | http(s)://host:port/v1 (with ``model``). Decoding settings set to None are
    left to the provider (the reference sets none); all of them enter the cache key."""

    llm: str = "local"
    model: str | None = None
    encoder: Literal["paper", "raw"] = "paper"
    parse: Literal["faithful", "robust"] = "robust"
    cache_mode: Literal["use", "refresh", "off", "only"] = "use"
    cache_dir: Path | None = None
    every_n_steps: int = EVERY_N_STEPS
    trigger: Literal["always", "danger"] = "always"
    temperature: float | None = 0.0
    max_tokens: int | None = None
    seed: int | None = 0
    prompt: Literal["faithful", "structured"] = "faithful"
    timeout_s: float = 60.0
    max_concurrency: int = 4
    requests_per_minute: float | None = None
    max_retries: int = 3
    initial_cap: float = INITIAL_CAP
    #: Encoder improvements (off = the reference): wrapped orientation, path extended back (m).
    wrap_orientation: bool = False
    extend_back: float = 0.0

    def __post_init__(self) -> None:
        choices = {"encoder": ENCODERS, "parse": ("faithful", "robust"), "cache_mode": CACHE_MODES,
                   "trigger": ("always", "danger"), "prompt": ("faithful", "structured")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise DualadError(f"reasoning setting {name}={getattr(self, name)!r}: use one of "
                                  f"{', '.join(allowed)}")
        if not self.llm:
            raise DualadError("reasoning setting llm is empty: use none, local, rules, "
                              "openai:<model>, zhipu:<model> or a base URL")
        if self.every_n_steps < 1:
            raise DualadError(f"reasoning setting every_n_steps={self.every_n_steps}: must be >= 1")
        if self.max_concurrency < 1:
            raise DualadError(f"reasoning setting max_concurrency={self.max_concurrency}: "
                              f"must be >= 1")
        if self.timeout_s <= 0:
            raise DualadError(f"reasoning setting timeout_s={self.timeout_s}: must be > 0")
        _check_ranges(self)

    @property
    def enabled(self) -> bool:
        return self.llm != "none"

    @property
    def label(self) -> str:
        """The results' ``llm`` column: none, local, rules, openai:gpt-4o, http://h:p/v1#model."""
        if self.llm in ("none", "local", "rules"):
            return self.llm
        name, model = split_spec(self.llm, self.model)
        if name.startswith(("http://", "https://")):
            return f"{public_url(name)}#{model or 'default'}"
        return f"{name}:{model}" if model else name

    def resolved_cache_dir(self) -> Path:
        return Path(self.cache_dir) if self.cache_dir is not None else default_cache_dir()

    def encoder_config(self) -> EncoderConfig:
        return EncoderConfig(wrap_orientation=self.wrap_orientation, extend_back=self.extend_back)

    @staticmethod
    def paper(llm: str, **overrides) -> "ReasoningConfig":
        """The settings of the paper's tables: faithful parsing, provider-default sampling."""
        base = dict(llm=llm, parse="faithful", temperature=None, seed=None)
        return ReasoningConfig(**{**base, **overrides})


#: Value ranges of the numeric settings: (lowest, highest, lowest allowed itself).
#: Temperatures above 2 are outside every provider's range; a request per minute below one
#: is a typo; the timeout is per request, at most a day.
_RANGES: dict[str, tuple[float, float, bool]] = {
    "temperature": (0.0, 2.0, True), "timeout_s": (0.0, 86400.0, False),
    "requests_per_minute": (0.0, 1e6, False), "max_retries": (0, 100, True),
    "max_tokens": (1, 1_000_000, True), "max_concurrency": (1, 1024, True),
    "every_n_steps": (1, 1_000_000, True), "seed": (-2**63, 2**63 - 1, True),
    "initial_cap": (0.0, 1000.0, True), "extend_back": (0.0, 1000.0, True),
}


def _check_ranges(cfg: "ReasoningConfig") -> None:
    """Every numeric setting finite and in range (NaN, inf, negative retries are refused
    here, before a job starts, instead of failing every job or reaching the server)."""
    for name, (lo, hi, closed) in _RANGES.items():
        v = getattr(cfg, name)
        if v is None:
            continue
        ok = (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
              and (v >= lo if closed else v > lo) and v <= hi)
        if not ok:
            bound = f"{'>=' if closed else '>'} {lo:g} and <= {hi:g}"
            raise DualadError(f"reasoning setting {name}={v!r}: must be a finite number {bound}")


def reasoning_configs(llms: str | list[str], **common) -> list[ReasoningConfig]:
    """One config per ``--llm`` entry ("none,local,rules" or a list), sharing the rest."""
    items = llms.split(",") if isinstance(llms, str) else list(llms)
    names = [s.strip() for s in items if s.strip()]
    if not names:
        raise DualadError("--llm lists no model")
    known = {f.name for f in fields(ReasoningConfig)}
    unknown = set(common) - known
    if unknown:
        raise DualadError(f"unknown reasoning settings: {', '.join(sorted(unknown))}")
    return [ReasoningConfig(llm=n, **common) for n in names]


# ------------------------------------------------------------------------------------ advisors
class SpeedAdvisor(Protocol):
    def advise(self, agents: SelectedAgents) -> Advice: ...


@dataclass
class LLMAdvisor:
    """Encoder -> prompt -> cache or model -> parse policy, for one chat model."""

    chat: ChatModel
    cache: ReplyCache
    cfg: ReasoningConfig
    #: The run's single flight (``budget.for_run``); None = every miss is asked.
    flight: object | None = None

    def _request(self, messages) -> ChatRequest:
        return ChatRequest(messages, self.cfg.temperature, self.cfg.max_tokens, self.cfg.seed,
                           "json" if self.cfg.prompt == "structured" else "number")

    def _ask(self, req: ChatRequest):
        """(reply, from_cache, key); raises LLMCacheMiss in ``only`` mode, LLMError on failure.

        A fresh reply is stored in the cache here. Under ``use`` the request goes through the
        run's single flight (``budget``): a prompt another job is asking right now is waited
        for and taken from its answer (a cache hit) instead of being sent twice."""
        key = cache_key(self.chat.provider, self.chat.model, req)
        hit = self.cache.get(key)
        if hit is not None:
            return hit.reply(), True, key
        if self.cache.mode == "only":
            raise LLMCacheMiss(
                f"--cache-mode only: no cached answer of {self.chat.provider} model "
                f"{self.chat.model!r} for this prompt (cache {self.cache.path}); run once with "
                f"--cache-mode use to fill it")
        if self.flight is None or self.cache.mode != "use":
            reply = self.chat.complete(req)
            self._store(key, req, reply)
            return reply, False, key
        shared, handle = self.flight.begin(key)
        if shared is not None:
            return shared, True, key
        reply, entry = None, None
        try:
            hit = self.cache.get(key)  # answered while this job waited for the prompt
            if hit is not None:
                return hit.reply(), True, key
            reply = self.chat.complete(req)
            speed = self._store(key, req, reply)
            entry = (self.chat.provider, self.chat.model, req, speed)
            return reply, False, key
        finally:
            self.flight.end(key, handle, reply, entry)

    def _store(self, key: str, req: ChatRequest, reply) -> float | None:
        """Cache a fresh reply with the speed parsed from it (None when it holds none);
        returns that speed."""
        try:
            speed = parse_reply(reply.text, self.cfg.parse, self.cfg.prompt == "structured").speed
        except LLMFormatError:
            speed = None
        self.cache.put(key, self.chat.provider, self.chat.model, req, reply, speed)
        return speed

    def advise(self, agents: SelectedAgents) -> Advice:
        text = ENCODERS[self.cfg.encoder](agents, self.cfg.encoder_config())
        messages = build_messages(text, self.cfg.prompt)
        structured = self.cfg.prompt == "structured"
        acc = dict(latency_s=0.0, prompt_tokens=0, completion_tokens=0, requests=0, cache_hits=0,
                   retries=0)
        raw = ""
        for attempt in range(2 if self.cfg.parse == "robust" else 1):
            req = self._request(messages)
            t0 = time.perf_counter()
            try:
                reply, hit, key = self._ask(req)
            except LLMError as exc:
                # Every request sent counts, whatever its fate (llm_requests, llm_retries).
                sent = getattr(exc, "attempts", 0)
                acc["requests"] += sent
                acc["retries"] += max(0, sent - 1)
                acc["latency_s"] += time.perf_counter() - t0
                error = f"{type(exc).__name__}: {exc}"
                if self.cfg.parse == "faithful":
                    exc.advice = Advice(None, raw, failure="transport", error=error, **acc)
                    raise
                return Advice(None, raw, failure="transport", error=error, **acc)
            acc["latency_s"] += time.perf_counter() - t0
            acc["requests"] += 0 if hit else 1 + reply.retries
            acc["retries"] += reply.retries
            acc["cache_hits"] += int(hit)
            acc["prompt_tokens"] += reply.prompt_tokens
            acc["completion_tokens"] += reply.completion_tokens
            raw = reply.text
            try:
                parsed = parse_reply(raw, self.cfg.parse, structured)
            except LLMFormatError as exc:
                exc.advice = Advice(None, raw, failure="format", **acc)
                raise
            if parsed.speed is not None:
                return Advice(parsed.speed, raw, **acc)
            messages = retry_messages(messages, raw, self.cfg.prompt)
        return Advice(None, raw, failure="format",
                      error=f"LLMFormatError: no speed in the reply {raw[:80]!r}", **acc)


# ------------------------------------------------------------------------------------ wrapper
@dataclass
class LLMStats:
    """Per-job accounting; ``as_dict`` gives the results' llm_* columns."""

    calls: int = 0
    cache_hits: int = 0
    failures: int = 0
    format_failures: int = 0
    latency_s: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    requests: int = 0
    retries: int = 0
    calls_saved: int = 0
    #: The message of the first consultation without a usable answer (not a results column).
    first_error: str = ""

    def add(self, a: Advice) -> None:
        if a.speed is None and not self.first_error:
            self.first_error = " ".join((a.error or f"{a.failure or 'no'} failure").split())
        self.calls += 1
        self.cache_hits += a.cache_hits
        self.failures += int(a.speed is None)
        self.format_failures += int(a.failure == "format")
        self.latency_s += a.latency_s
        self.prompt_tokens += a.prompt_tokens
        self.completion_tokens += a.completion_tokens
        self.requests += a.requests
        self.retries += a.retries

    def as_dict(self) -> dict[str, float | int]:
        return {
            "llm_calls": self.calls, "llm_cache_hits": self.cache_hits,
            "llm_failures": self.failures, "llm_format_failures": self.format_failures,
            "llm_latency_s": round(self.latency_s, 6), "llm_prompt_tokens": self.prompt_tokens,
            "llm_completion_tokens": self.completion_tokens,
            "llm_tokens": self.prompt_tokens + self.completion_tokens,
            "llm_requests": self.requests, "llm_retries": self.retries,
            "llm_calls_saved": self.calls_saved,
        }


class ReasoningPlanner:
    """A planner whose speed is capped by an advisor (None = ``--llm none``: a pass-through).

    ``name`` is the wrapped planner's, so that results group "with and without the LLM" by
    planner; the ``llm`` column (``cfg.label``) tells the variants apart. ``last_info`` holds
    the wrapped planner's own diagnostics plus ``llm_cap`` (m/s) and ``llm_called`` (0/1).
    """

    def __init__(self, inner: Planner, advisor: SpeedAdvisor | None, cfg: ReasoningConfig,
                 params: VehicleParams):
        self.inner = inner
        self.name = inner.name
        self.advisor = advisor
        self.cfg = cfg
        self.llm_label = cfg.label
        self.params = params
        self._encoder_cfg = cfg.encoder_config()
        self._references = ReferenceMemo()  # the encoder's prepared path, for this job only
        self._cap = cfg.initial_cap if advisor is not None else math.inf
        self._timer = 0  # planning iterations so far (the reference's LOCAL_TIMER)
        self._stats = LLMStats()
        self.last_info: dict[str, float] = {}
        #: Every consultation: (planning step, speed in m/s or NaN without a usable answer,
        #: the model's raw reply), in order; saved with the rollout.
        self.answers: list[tuple[int, float, str]] = []

    def reference_path(self) -> np.ndarray | None:
        return self.inner.reference_path()

    def llm_stats(self) -> dict[str, float | int]:
        return self._stats.as_dict()

    def no_answer_reason(self) -> str | None:
        """Why this job must not count as a model row, or None when it may.

        The rule (docs/llm.md, "Jobs without a model answer"): a job whose advisor was
        consulted and never gave a usable speed drove as the bare planner under the initial
        cap, so it is ``failed`` with this reason. Single failed consultations under
        ``parse="robust"`` keep the job ok; they are counted in ``llm_failures``. A job that
        never consulted (``trigger="danger"`` saw no conflict) asked for nothing and is ok.
        """
        s = self._stats
        if self.advisor is None or s.calls == 0 or s.failures < s.calls:
            return None
        return (f"no model answer: {s.failures} of {s.calls} consultations failed; "
                f"first: {s.first_error}")

    @property
    def cap(self) -> float:
        """The cap currently held (m/s)."""
        return self._cap

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        called = False
        if self.advisor is not None and self._timer % self.cfg.every_n_steps == 0:
            called = self._consult(obs, speed_cap)
        self._timer += 1
        traj = self.inner.plan(obs, min(speed_cap, self._cap))
        info = dict(getattr(self.inner, "last_info", None) or {})
        info["llm_cap"] = float(self._cap)
        info["llm_called"] = float(called)
        self.last_info = info
        return traj

    def _consult(self, obs: Observation, speed_cap: float) -> bool:
        path = self.inner.reference_path()
        if path is None:
            # A planner that builds its path while planning (a lattice) has none before its
            # first step; plan once with the held cap so the encoder sees the current path.
            self.inner.plan(obs, min(speed_cap, self._cap))
            path = self.inner.reference_path()
        agents = select_agents(obs, path, self.params, self._encoder_cfg, self._references)
        if self.cfg.trigger == "danger" and not conflict_mask(agents).any():
            self._stats.calls_saved += 1
            self._cap = self.cfg.initial_cap
            return False
        try:
            advice = self.advisor.advise(agents)
        except Exception as exc:
            # A consultation that fails the job still counts, with the requests it sent
            # (the advisor attaches what it spent to the error).
            self._stats.add(getattr(exc, "advice", None) or Advice(None, failure="transport"))
            raise
        self._stats.add(advice)
        self.answers.append((int(obs.step), math.nan if advice.speed is None else float(advice.speed),
                             str(advice.raw)))
        if advice.speed is not None:
            self._cap = advice.speed
        return True


# ------------------------------------------------------------------------------------ building
# The model clients and cache connections a job uses are the worker's (``WorkerResources``):
# shared by the jobs it runs (the embedded model is expensive to load), closed when it ends.
def build_advisor(cfg: ReasoningConfig, resources: WorkerResources) -> SpeedAdvisor | None:
    """The advisor for a config (None for ``none``); checks keys and packages up front.
    Clients and cache connections come from (and stay with) ``resources``."""
    if not cfg.enabled:
        return None
    if cfg.llm == "rules":
        return RulesAdvisor()
    cache_dir = cfg.resolved_cache_dir()
    cache = resources.get(("cache", str(cache_dir), cfg.cache_mode),
                          lambda: ReplyCache(cache_dir, cfg.cache_mode))
    limiter, flight = budget.for_run(cache_dir, cfg.max_concurrency, cfg.requests_per_minute,
                                     resources.budget)
    if cfg.llm == "local":
        from dualad_cli.reasoning.local import LocalModel, gguf_path

        if cfg.cache_mode != "only":
            gguf_path()  # a missing package is reported before the first job starts
        chat: ChatModel = resources.get(("local",), LocalModel)
    else:
        settings = HttpSettings(timeout_s=cfg.timeout_s, max_retries=cfg.max_retries)
        if cfg.cache_mode == "only":
            chat = _OfflineModel(*_identity(cfg.llm, cfg.model))
        else:
            chat = resources.get(("http", cfg.llm, cfg.model, settings, limiter),
                                 lambda: make_http_model(cfg.llm, cfg.model, settings, limiter))
    return LLMAdvisor(chat, cache, cfg, flight)


def _identity(spec: str, model: str | None) -> tuple[str, str]:
    """(provider, model) as the cache key names them, without building a client."""
    from dualad_cli.reasoning.llm import ENDPOINTS

    name, model = split_spec(spec, model)
    if name.startswith(("http://", "https://")):
        return public_url(name), model or "default"
    if name not in ENDPOINTS:
        make_http_model(spec, model, HttpSettings(), None)  # raises the unknown-provider error
    return name, model or ENDPOINTS[name].default_model


@dataclass
class _OfflineModel:
    """Stands in for a provider under ``--cache-mode only``: no key needed, never called."""

    provider: str
    model: str

    def complete(self, request: ChatRequest):
        raise LLMCacheMiss(f"--cache-mode only: {self.provider} model {self.model!r} not cached")


def wrap_planner(planner: Planner, cfg: ReasoningConfig, ctx: PlannerContext,
                 resources: WorkerResources) -> ReasoningPlanner:
    """Wrap a freshly built planner for one job with the upper layer described by ``cfg``;
    its model client and cache connection are the worker's ``resources``."""
    return ReasoningPlanner(planner, build_advisor(cfg, resources), cfg, ctx.scenario.ego.params)
