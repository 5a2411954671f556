"""The DualAD wrapper: cadence, hold, cap, trigger, parse policies, cache and accounting."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.planners.base import PlannerContext
from dualad_cli.reasoning.advisor import (
    INITIAL_CAP,
    STATS_KEYS,
    LLMAdvisor,
    ReasoningConfig,
    ReasoningPlanner,
    reasoning_configs,
    wrap_planner,
)
from dualad_cli.reasoning.cache import LLMCacheMiss, ReplyCache
from dualad_cli.reasoning.llm import ChatReply, LLMError
from dualad_cli.reasoning.resources import WorkerResources
from dualad_cli.reasoning.rules import RulesAdvisor
from dualad_cli.reasoning.parse import LLMFormatError
from dualad_cli.scenario.map_index import MapIndex
from tests.factories import straight_road_scenario
from tests.reasoning.httpserver import ChatServer, ok
from tests.reasoning.scenes import PARAMS, RecordingPlanner, agent, drive, observation

STOPPED_AHEAD = [agent("stopped", 15.0, 0.0)]


@dataclass
class ScriptedModel:
    """A chat model answering from a list (the last answer repeats); an Exception is raised."""

    answers: list
    provider: str = "scripted"
    model: str = "m"
    seen: list = field(default_factory=list)

    def complete(self, request):
        self.seen.append(request)
        a = self.answers.pop(0) if len(self.answers) > 1 else self.answers[0]
        if isinstance(a, Exception):
            raise a
        return ChatReply(a, 0.5, 100, 2)


def wrapped(answers, tmp_path, **cfg):
    cfg = ReasoningConfig(llm="http://127.0.0.1:9/v1", cache_dir=tmp_path, **cfg)
    model = ScriptedModel(list(answers))
    inner = RecordingPlanner()
    adv = LLMAdvisor(model, ReplyCache(tmp_path, cfg.cache_mode), cfg)
    return ReasoningPlanner(inner, adv, cfg, PARAMS), inner, model


def test_called_every_10_steps_from_the_first_and_the_cap_is_held(tmp_path):
    planner, inner, model = wrapped(["7", "3", "12"], tmp_path, cache_mode="off")
    drive(planner, 25)
    assert len(model.seen) == 3  # steps 0, 10, 20
    assert inner.caps == [7.0] * 10 + [3.0] * 10 + [12.0] * 5
    stats = planner.llm_stats()
    assert set(STATS_KEYS) <= set(stats)
    assert (stats["llm_calls"], stats["llm_cache_hits"], stats["llm_failures"]) == (3, 0, 0)
    assert stats["llm_prompt_tokens"] == 300 and stats["llm_tokens"] == 306
    assert planner.last_info == {"lead_gap": 5.0, "llm_cap": 12.0, "llm_called": 0.0}


def test_the_cap_never_raises_the_runners_own_cap(tmp_path):
    planner, inner, _ = wrapped(["12"], tmp_path, cache_mode="off")
    for k in range(3):
        planner.plan(observation([], step=k), speed_cap=5.0)
    assert inner.caps == [5.0, 5.0, 5.0]


def test_30_mps_is_held_until_the_first_usable_answer(tmp_path):
    planner, inner, _ = wrapped(["no idea", "no idea", "6"], tmp_path, cache_mode="off")
    drive(planner, 12)
    assert inner.caps == [INITIAL_CAP] * 10 + [6.0] * 2
    s = planner.llm_stats()
    assert (s["llm_calls"], s["llm_failures"], s["llm_format_failures"], s["llm_requests"]) == \
        (2, 1, 1, 3)  # one retry after the bad answer, then the cap was held


def test_robust_policy_clamps_and_the_retry_asks_again(tmp_path):
    planner, inner, model = wrapped(["What speed? Fast.", "40 m/s"], tmp_path, cache_mode="off")
    drive(planner, 1)
    assert inner.caps == [15.0]
    retry = model.seen[1].messages
    assert [m["role"] for m in retry] == ["system", "user", "assistant", "user"]
    assert retry[2]["content"] == "What speed? Fast."


def test_faithful_policy_fails_the_job_on_a_format_failure(tmp_path):
    planner, _, model = wrapped(["10 m/s"], tmp_path, parse="faithful", cache_mode="off")
    with pytest.raises(LLMFormatError, match="10 m/s"):
        drive(planner, 1)
    assert len(model.seen) == 1  # no retry in faithful mode


def test_faithful_accepts_out_of_range_numbers_as_the_reference(tmp_path):
    planner, inner, _ = wrapped(["20"], tmp_path, parse="faithful", cache_mode="off")
    drive(planner, 2)
    assert inner.caps == [20.0, 20.0]


def test_transport_failure_holds_the_cap_under_robust_and_fails_under_faithful(tmp_path):
    planner, inner, _ = wrapped(["5", LLMError("HTTP 503"), "9"], tmp_path, cache_mode="off")
    drive(planner, 21)
    assert inner.caps == [5.0] * 20 + [9.0]
    assert planner.llm_stats()["llm_failures"] == 1
    planner, _, _ = wrapped([LLMError("HTTP 503")], tmp_path, parse="faithful", cache_mode="off")
    with pytest.raises(LLMError):
        drive(planner, 1)


def test_warm_cache_answers_without_the_model_and_only_mode_fails_on_a_miss(tmp_path):
    first, _, m1 = wrapped(["7"], tmp_path)
    drive(first, 30, STOPPED_AHEAD)
    second, inner, m2 = wrapped(["1"], tmp_path)
    drive(second, 30, STOPPED_AHEAD)
    assert m2.seen == [] and inner.caps == [7.0] * 30
    s = second.llm_stats()
    assert s["llm_cache_hits"] == s["llm_calls"] == 3 and s["llm_requests"] == 0
    assert s["llm_prompt_tokens"] == 300  # tokens of the answers used, cached or not
    only, _, m3 = wrapped(["1"], tmp_path, cache_mode="only")
    drive(only, 10, STOPPED_AHEAD)  # the cached scene is fine
    with pytest.raises(LLMCacheMiss, match="--cache-mode only"):
        drive(only, 11, [agent("new", 20.0, 0.0)])
    assert m3.seen == []


def test_refresh_asks_again_and_overwrites(tmp_path):
    first, _, _ = wrapped(["7"], tmp_path)
    drive(first, 1)
    fresh, inner, model = wrapped(["4"], tmp_path, cache_mode="refresh")
    drive(fresh, 1)
    assert len(model.seen) == 1 and inner.caps == [4.0]
    again, inner, _ = wrapped(["1"], tmp_path)
    drive(again, 1)
    assert inner.caps == [4.0]


def test_danger_trigger_saves_calls_on_a_clear_road_and_calls_with_a_conflict(tmp_path):
    planner, inner, model = wrapped(["6"], tmp_path, trigger="danger", cache_mode="off")
    drive(planner, 30, [agent("side", 10.0, 7.0, speed=10.0)])  # two lanes away, parallel
    assert model.seen == [] and inner.caps == [INITIAL_CAP] * 30
    assert planner.llm_stats()["llm_calls_saved"] == 3
    planner, inner, model = wrapped(["6"], tmp_path, trigger="danger", cache_mode="off")
    drive(planner, 30, STOPPED_AHEAD)
    assert len(model.seen) == 3 and planner.llm_stats()["llm_calls_saved"] == 0


def test_cadence_setting_changes_the_call_rate(tmp_path):
    planner, _, model = wrapped(["6"], tmp_path, every_n_steps=5, cache_mode="off")
    drive(planner, 20)
    assert len(model.seen) == 4


def scenario_ctx():
    sc = straight_road_scenario()
    return PlannerContext(sc, MapIndex(sc.map))


def test_rules_go_through_the_same_cadence_and_accounting():
    planner = wrap_planner(RecordingPlanner(), ReasoningConfig(llm="rules"), scenario_ctx(), WorkerResources())
    drive(planner, 20, STOPPED_AHEAD)
    assert planner.cap < 5.0
    clear = wrap_planner(RecordingPlanner(), ReasoningConfig(llm="rules"), scenario_ctx(), WorkerResources())
    drive(clear, 20)
    assert clear.cap == 15.0
    s = planner.llm_stats()
    assert (s["llm_calls"], s["llm_cache_hits"], s["llm_tokens"]) == (2, 0, 0)


def test_none_is_a_pass_through_with_zero_stats():
    inner = RecordingPlanner()
    planner = wrap_planner(inner, ReasoningConfig(llm="none"), scenario_ctx(), WorkerResources())
    drive(planner, 3, STOPPED_AHEAD)
    assert inner.caps == [math.inf] * 3 and planner.llm_stats()["llm_calls"] == 0
    assert planner.name == "recorder" and planner.reference_path() is inner.path


def test_a_provisional_plan_gives_the_encoder_a_path_when_the_planner_has_none_yet():
    class LatePath(RecordingPlanner):
        def reference_path(self):
            return self.path if self.caps else None

    cfg = ReasoningConfig(llm="rules")
    planner = ReasoningPlanner(LatePath(), RulesAdvisor(), cfg, PARAMS)
    drive(planner, 2, STOPPED_AHEAD)
    assert planner.inner.caps[0] == INITIAL_CAP and planner.inner.caps[1] < 5.0


def test_end_to_end_over_http_with_the_key_kept_out_of_cache_and_stats(tmp_path, monkeypatch):
    monkeypatch.setenv("DUALAD_LLM_API_KEY", "sk-SECRET-987")
    with ChatServer([ok("6.5")]) as srv, WorkerResources() as resources:
        cfg = ReasoningConfig(llm=srv.url, model="qwen", cache_dir=tmp_path, max_retries=0)
        planner = wrap_planner(RecordingPlanner(), cfg, scenario_ctx(), resources)
        drive(planner, 11, STOPPED_AHEAD)
    # The scene at step 10 is the same text as at step 0: asked once, then a cache hit.
    assert planner.inner.caps == [6.5] * 11 and len(srv.requests) == 1
    assert planner.llm_stats()["llm_cache_hits"] == 1
    assert cfg.label == f"{srv.url}#qwen"
    blob = b"".join(p.read_bytes() for p in tmp_path.rglob("*") if p.is_file())
    assert b"SECRET" not in blob and b"6.5" in blob
    assert "SECRET" not in repr(planner.llm_stats())


def test_config_validation_labels_and_lists():
    assert ReasoningConfig(llm="openai:gpt-4o").label == "openai:gpt-4o"
    assert ReasoningConfig(llm="zhipu", model="glm-4-flash").label == "zhipu:glm-4-flash"
    assert ReasoningConfig().llm == "local"
    paper = ReasoningConfig.paper("zhipu:glm-4-flash")
    assert (paper.parse, paper.temperature, paper.seed) == ("faithful", None, None)
    assert [c.label for c in reasoning_configs("none, local,rules", encoder="raw")] == \
        ["none", "local", "rules"]
    for bad in (dict(encoder="words"), dict(parse="lenient"), dict(trigger="never"),
                dict(every_n_steps=0), dict(cache_mode="maybe")):
        with pytest.raises(DualadError):
            ReasoningConfig(**bad)
    with pytest.raises(DualadError, match="unknown reasoning settings: colour"):
        reasoning_configs("local", colour="red")
