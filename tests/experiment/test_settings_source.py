"""One source per setting: each setting's metadata reaches the experiment keys, the
``dualad run`` options, run.yaml, the fingerprint, and says truly whether it is in the cache key."""

from __future__ import annotations

from dataclasses import replace

import pytest
import typer

from dualad_cli.cli.main import app
from dualad_cli.experiment.config import ALLOWED_KEYS, SETTINGS, ReasoningSettings, RunConfig
from dualad_cli.experiment.settings import settings_of
from dualad_cli.reasoning.advisor import LLMAdvisor, ReasoningConfig, _identity
from dualad_cli.reasoning.cache import cache_key
from dualad_cli.reasoning.prompt import build_messages

#: A value other than the default for every model setting.
OTHER = {"model": "other-model", "parse": "faithful", "prompt": "structured", "trigger": "danger",
         "temperature": 0.5, "max_tokens": 7, "seed": 3, "every_n_steps": 5, "cache_mode": "refresh",
         "cache_dir": "/elsewhere", "timeout_s": 5.0, "max_concurrency": 1,
         "requests_per_minute": 10.0, "max_retries": 0}


def test_every_setting_is_an_experiment_key_and_a_run_yaml_key():
    keys = [e.key for e in SETTINGS]
    assert len(keys) == len(set(keys))
    assert set(keys) == ALLOWED_KEYS == set(RunConfig().to_dict())


def test_every_setting_with_an_option_is_an_option_of_dualad_run():
    run = typer.main.get_command(app).commands["run"]  # type: ignore[attr-defined]
    options = {o for p in run.params for o in (*p.opts, *p.secondary_opts)}
    for e in SETTINGS:
        wanted = {f for decl in e.flags for f in decl.split("/")}
        assert (wanted <= options) if e.meta.cli else not (wanted & options), e.key
    assert "--description" not in options  # cli=False: experiment files only
    timeout = next(p for p in run.params if "--timeout" in p.opts)
    assert timeout.help.endswith("(default: 60)")  # the upper layer's own default (ReasoningConfig)


def test_the_fingerprint_holds_exactly_the_settings_marked_for_it():
    marked = {e.key for e in SETTINGS if e.meta.fingerprint}
    assert set(RunConfig().fingerprint()) == marked
    for e in settings_of(ReasoningSettings):
        if e.name in OTHER:
            other = RunConfig(reasoning=replace(ReasoningSettings(), **{e.name: OTHER[e.name]}))
            assert (other.fingerprint() != RunConfig().fingerprint()) == e.meta.fingerprint, e.key


def _request_key(settings: ReasoningSettings) -> str:
    kw = settings.resolved()
    kw["cache_dir"] = None
    cfg = ReasoningConfig("openai", **kw)
    provider, model = _identity(cfg.llm, cfg.model)
    req = LLMAdvisor(None, None, cfg)._request(build_messages("a scene", cfg.prompt))  # type: ignore[arg-type]
    return cache_key(provider, model, req)


@pytest.mark.parametrize("entry", [e for e in settings_of(ReasoningSettings) if e.name in OTHER],
                         ids=lambda e: e.key)
def test_cache_key_membership_is_what_the_cached_request_holds(entry):
    """``paper`` is left out: it is a preset whose effect is in parse, temperature and seed."""
    other = replace(ReasoningSettings(), **{entry.name: OTHER[entry.name]})
    assert (_request_key(other) != _request_key(ReasoningSettings())) == entry.meta.cache_key
