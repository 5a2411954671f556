"""The run's config carries every model setting: experiment keys, resolution, fingerprint."""

from __future__ import annotations

from dataclasses import fields, replace

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import (FINGERPRINT_REASONING_KEYS, ReasoningSettings, RunConfig,
                                          load_experiment)
from dualad_cli.experiment.execute import reasoning_config
from dualad_cli.experiment.grid import Job
from dualad_cli.reasoning.advisor import ReasoningConfig
from dualad_cli.sim.state import Mode


def write(tmp_path, text):
    p = tmp_path / "exp.yaml"
    p.write_text(text)
    return p


def job(llm="rules", encoder="raw"):
    return Job("/x.json", "x", "t", "idm", llm, encoder, Mode.REACTIVE)


def test_every_model_setting_of_the_file_reaches_the_jobs_reasoning_config(tmp_path):
    p = write(tmp_path, "llm_model: qwen\nparse: faithful\nprompt: structured\ntrigger: danger\n"
                        "temperature: 0.7\nmax_tokens: 32\nseed: 11\nevery_n_steps: 5\n"
                        "timeout_s: 12.5\nmax_concurrency: 2\nrequests_per_minute: 30\n"
                        "max_retries: 1\ncache_mode: only\ncache_dir: cache\n")
    rc = reasoning_config(load_experiment(p), job())
    assert (rc.llm, rc.encoder, rc.model, rc.parse, rc.prompt, rc.trigger) == (
        "rules", "raw", "qwen", "faithful", "structured", "danger")
    assert (rc.temperature, rc.max_tokens, rc.seed, rc.every_n_steps) == (0.7, 32, 11, 5)
    assert (rc.timeout_s, rc.max_concurrency, rc.requests_per_minute, rc.max_retries) == (
        12.5, 2, 30.0, 1)
    assert rc.cache_mode == "only" and rc.cache_dir == (tmp_path / "cache").resolve()


def test_unset_settings_are_the_upper_layers_defaults():
    rc = reasoning_config(RunConfig(), job("openai:gpt-4o", "paper"))
    default = ReasoningConfig(llm="openai:gpt-4o", encoder="paper")
    assert rc == default


def test_paper_preset_is_faithful_parsing_and_provider_default_sampling(tmp_path):
    cfg = load_experiment(write(tmp_path, "paper_settings: true\n"))
    rc = reasoning_config(cfg, job("zhipu:glm-4-flash", "paper"))
    assert rc == ReasoningConfig.paper("zhipu:glm-4-flash", encoder="paper")
    assert (rc.parse, rc.temperature, rc.seed) == ("faithful", None, None)
    # Explicit settings win over the preset.
    cfg = load_experiment(write(tmp_path, "paper_settings: true\ntemperature: 0.2\n"))
    assert reasoning_config(cfg, job()).temperature == 0.2


def test_null_or_provider_sends_no_decoding_setting(tmp_path):
    cfg = load_experiment(write(tmp_path, "temperature: null\nseed: provider\n"))
    rc = reasoning_config(cfg, job())
    assert rc.temperature is None and rc.seed is None
    assert cfg.to_dict()["temperature"] is None


@pytest.mark.parametrize("text, match", [
    ("temperature: hot\n", "temperature: expected a number or provider"),
    ("max_tokens: 2.5\n", "max_tokens: expected an integer or provider"),
    ("paper_settings: yes please\n", "paper_settings: expected true or false"),
    ("trigger: sometimes\n", "trigger='sometimes'"),
    ("prompt: chatty\n", "prompt='chatty'"),
    ("timeout_s: 0\n", "timeout_s=0.0: must be > 0"),
    ("temprature: 0\n", r"unknown key\(s\) temprature"),
])
def test_bad_model_settings_name_the_file(tmp_path, text, match):
    with pytest.raises(DualadError, match=match) as exc:
        load_experiment(write(tmp_path, text))
    assert "exp.yaml" in str(exc.value)


@pytest.mark.parametrize("setting, value", [
    ("model", "other"), ("parse", "faithful"), ("prompt", "structured"), ("trigger", "danger"),
    ("temperature", 0.5), ("max_tokens", 64), ("seed", 3), ("every_n_steps", 20), ("paper", True),
])
def test_settings_that_change_what_a_job_computes_change_the_fingerprint(setting, value):
    base = RunConfig()
    other = replace(base, reasoning=replace(base.reasoning, **{setting: value}))
    assert other.fingerprint() != base.fingerprint()


@pytest.mark.parametrize("setting, value", [
    ("timeout_s", 5.0), ("max_concurrency", 1), ("requests_per_minute", 10.0),
    ("max_retries", 0), ("cache_dir", "/elsewhere"), ("cache_mode", "refresh"),
])
def test_transport_and_cache_settings_do_not_change_the_fingerprint(setting, value):
    base = RunConfig()
    other = replace(base, reasoning=replace(base.reasoning, **{setting: value}))
    assert other.fingerprint() == base.fingerprint()


def test_fingerprint_and_run_record_name_the_decoding_settings():
    assert {"temperature", "max_tokens", "seed", "prompt", "trigger"} <= set(FINGERPRINT_REASONING_KEYS)
    rec = RunConfig(reasoning=ReasoningSettings(temperature=0.3, max_tokens=9, seed=4)).to_dict()
    assert (rec["temperature"], rec["max_tokens"], rec["seed"]) == (0.3, 9, 4)


def test_every_user_setting_of_the_upper_layer_has_a_config_key():
    # Grid axes live on the job; the encoder improvements and the initial cap are fixed by the
    # reference and not run settings.
    not_run_settings = {"llm", "encoder", "initial_cap", "wrap_orientation", "extend_back"}
    wanted = {f.name for f in fields(ReasoningConfig)} - not_run_settings
    assert wanted <= {f.name for f in fields(ReasoningSettings)}


EXPERIMENTS = __import__("pathlib").Path(__file__).resolve().parents[2] / "benchmarks" / "experiments"


@pytest.mark.parametrize("name, llms, encoders", [
    ("paper_table1", {"none", "zhipu:glm-4-flash"}, {"paper"}),
    ("paper_superhard24", {"none", "zhipu:glm-4-flash"}, {"paper"}),
    ("paper_models", {"none", "openai:gpt-4o-2024-08-06", "zhipu:glm-4-flash"}, {"paper"}),
    ("paper_encoder_ablation", {"none", "openai:gpt-4o-2024-08-06"}, {"paper", "raw"}),
])
def test_paper_experiments_use_the_papers_set_up(name, llms, encoders):
    cfg = load_experiment(EXPERIMENTS / f"{name}.yaml")
    rs = cfg.reasoning.resolved()
    assert llms <= set(cfg.llms) and set(cfg.encoders) == encoders
    assert cfg.modes == (Mode.REACTIVE,)  # the paper's tables report R-CLS
    assert (rs["parse"], rs["temperature"], rs["seed"], rs["every_n_steps"]) == (
        "faithful", None, None, 10)
