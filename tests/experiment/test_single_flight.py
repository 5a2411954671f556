"""On one machine too: two worker processes asking the same prompt at the same time send it
once, and the request budget holds across them (a loopback chat server counts)."""

from __future__ import annotations

import json

from dualad_cli.experiment.config import ReasoningSettings, RunConfig
from dualad_cli.experiment.runner import run_experiment
from tests.reasoning.httpserver import ChatServer, ok


def test_a_local_pool_sends_an_identical_prompt_once_within_its_budget(two_scenes, tmp_path):
    with ChatServer([{**ok("8"), "delay": 0.2}]) as server:
        res = run_experiment(RunConfig(
            scenarios=(str(two_scenes),), planners=("idm",), modes=("nr", "r"),
            llms=(server.url,), workers=2, out=str(tmp_path / "out"),
            reasoning=ReasoningSettings(model="m", max_concurrency=1,
                                        cache_dir=str(tmp_path / "cache"))))
    assert res.jobs_run == 4 and not res.failed_rows
    prompts = [json.dumps(body["messages"], sort_keys=True) for _p, _h, body in server.requests]
    assert len(set(prompts)) == len(prompts), "an identical prompt was sent twice"
    assert server.peak == 1
    assert sum(int(r["llm_requests"]) for r in res.rows) == len(prompts)
    assert sum(int(r["llm_cache_hits"]) for r in res.rows) > 0
