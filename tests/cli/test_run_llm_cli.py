"""`dualad run` with a real provider on loopback: model settings from flags reach the request,
the cache key and run.yaml; a cache-only replay is the offline regression path."""

from __future__ import annotations

import pytest
import yaml
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.experiment.runner import LLM_COLUMNS, load_results
from tests.reasoning.httpserver import ChatServer, ok

runner = CliRunner()
PROMPT_TOKENS, COMPLETION_TOKENS = 50, 2


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def run_args(scene, out, cache, llm, *extra):
    return ("run", "-s", scene, "--planners", "idm", "--modes", "nr", "--workers", 1,
            "--llm", llm, "--llm-model", "qwen", "--cache-dir", cache, "--out", out,
            "--no-progress", "--max-retries", 0, *extra)


@pytest.fixture
def scene(two_scenes):
    return two_scenes / "lead.json"


def test_decoding_flags_reach_the_request_run_yaml_and_the_stats(scene, tmp_path):
    with ChatServer([ok("7", PROMPT_TOKENS, COMPLETION_TOKENS)]) as srv:
        res = invoke(*run_args(scene, tmp_path / "o", tmp_path / "cache", srv.url,
                               "--temperature", "0.3", "--max-tokens", 7, "--seed", 5,
                               "--prompt", "faithful", "--parse", "faithful"))
        assert res.exit_code == 0, res.output
        bodies = [body for _path, _headers, body in srv.requests]
    assert bodies and all((b["temperature"], b["max_tokens"], b["seed"]) == (0.3, 7, 5)
                          for b in bodies)
    (row,) = load_results(tmp_path / "o")
    assert row["status"] == "ok", row["failure_reason"]
    calls = int(row["llm_calls"])
    assert calls > 0 and int(row["llm_requests"]) == len(bodies)
    assert int(row["llm_cache_hits"]) == calls - len(bodies)
    assert int(row["llm_prompt_tokens"]) == PROMPT_TOKENS * calls
    assert int(row["llm_completion_tokens"]) == COMPLETION_TOKENS * calls
    assert int(row["llm_tokens"]) == (PROMPT_TOKENS + COMPLETION_TOKENS) * calls
    assert all(row[c] != "" for c in LLM_COLUMNS)
    rec = yaml.safe_load((tmp_path / "o" / "run.yaml").read_text())
    assert (rec["temperature"], rec["max_tokens"], rec["seed"]) == (0.3, 7, 5)
    assert rec["fingerprint"]["temperature"] == 0.3


def test_paper_settings_send_no_temperature_and_no_seed(scene, tmp_path):
    with ChatServer([ok("7")]) as srv:
        res = invoke(*run_args(scene, tmp_path / "o", tmp_path / "cache", srv.url, "--paper-settings"))
        assert res.exit_code == 0, res.output
        bodies = [body for _path, _headers, body in srv.requests]
    assert bodies and not any("temperature" in b or "seed" in b for b in bodies)
    rec = yaml.safe_load((tmp_path / "o" / "run.yaml").read_text())
    assert (rec["parse"], rec["temperature"], rec["seed"], rec["paper_settings"]) == (
        "faithful", None, None, True)


def test_cache_only_replay_needs_no_server_and_other_settings_miss_the_cache(scene, tmp_path):
    cache = tmp_path / "cache"
    with ChatServer([ok("7")]) as srv:
        url = srv.url
        first = invoke(*run_args(scene, tmp_path / "fill", cache, url, "--temperature", "0.3"))
        assert first.exit_code == 0, first.output
    # The server is gone: the replay reads the cache only.
    replay = invoke(*run_args(scene, tmp_path / "replay", cache, url, "--temperature", "0.3",
                              "--cache-mode", "only"))
    assert replay.exit_code == 0, replay.output
    (filled,), (replayed,) = load_results(tmp_path / "fill"), load_results(tmp_path / "replay")
    assert replayed["status"] == "ok" and replayed["score"] == filled["score"]
    assert replayed["llm_cache_hits"] == replayed["llm_calls"] and replayed["llm_requests"] == "0"
    # The temperature is part of the cache key: another value has no cached answer.
    other = invoke(*run_args(scene, tmp_path / "other", cache, url, "--temperature", "0.5",
                             "--cache-mode", "only"))
    assert other.exit_code == 3, other.output  # a failed job: a strict run says so
    (missed,) = load_results(tmp_path / "other")
    assert missed["status"] == "failed" and "LLMCacheMiss" in missed["failure_reason"]


def test_resume_refuses_other_model_settings_but_not_other_limits(scene, tmp_path):
    out = tmp_path / "o"
    first = invoke(*run_args(scene, out, tmp_path / "cache", "rules", "--seed", 1))
    assert first.exit_code == 0, first.output
    limits = invoke(*run_args(scene, out, tmp_path / "cache", "rules", "--seed", 1,
                              "--timeout", 5, "--max-concurrency", 1, "--requests-per-minute", 10))
    assert limits.exit_code == 0, limits.output
    assert "0 jobs run, 1 already done" in limits.stderr
    for flags, diff in ((("--seed", 2), "seed: stored 1, now 2"),
                        (("--seed", 1, "--trigger", "danger"), "trigger: stored 'always', now 'danger'"),
                        (("--seed", 1, "--max-tokens", 9), "max_tokens: stored None, now 9")):
        res = invoke(*run_args(scene, out, tmp_path / "cache", "rules", *flags))
        assert res.exit_code == 1 and diff in res.stderr, res.output
        assert "Traceback" not in res.output


def test_a_bad_decoding_flag_is_a_clean_error(scene, tmp_path):
    res = invoke(*run_args(scene, tmp_path / "o", tmp_path / "cache", "rules", "--temperature", "warm"))
    assert res.exit_code == 1
    assert "--temperature" in res.stderr and "expected a number or provider" in res.stderr
    assert "Traceback" not in res.output


def test_summary_shows_the_bare_planner_and_each_llm_and_encoder_with_the_delta(two_scenes, tmp_path):
    res = invoke("run", "-s", two_scenes, "--planners", "idm", "--modes", "nr", "--workers", 1,
                 "--llm", "none,rules", "--encoder", "paper,raw", "--out", tmp_path / "o",
                 "--no-progress")
    assert res.exit_code == 0, res.output
    rows = load_results(tmp_path / "o")
    assert {(r["llm"], r["encoder"]) for r in rows} == {("none", "none"), ("rules", "paper"),
                                                         ("rules", "raw")}
    mean = {}
    for llm, enc in (("none", "none"), ("rules", "paper"), ("rules", "raw")):
        scores = [float(r["score"]) for r in rows if (r["llm"], r["encoder"]) == (llm, enc)]
        mean[llm, enc] = 100 * sum(scores) / len(scores)
    md = (tmp_path / "o" / "summary.md").read_text()
    lines = [l for l in md.split("## Per scenario type")[0].splitlines() if l.startswith("| idm |")]
    assert [l.split(" | ")[1:3] for l in lines] == [["none", "none"], ["rules", "paper"], ["rules", "raw"]]
    for line, (llm, enc) in zip(lines[1:], (("rules", "paper"), ("rules", "raw"))):
        delta = f"{mean[llm, enc] - mean['none', 'none']:+.2f}"
        assert line.split(" | ")[3:5] == [f"{mean[llm, enc]:.2f}", delta]
    assert "delta" in res.stdout and "idm + rules (raw)" in res.stdout
