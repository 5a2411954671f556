"""Cost of the DualAD upper layer when every answer is cached.

Target (issue): with a warm cache, IDM+LLM rollouts cost at most 1.2x plain IDM rollouts.

Run: ``python -m benchmarks.bench_reasoning``. The cache is filled once from a chat-completions
server on loopback that always answers "8" (no network, no model), then the timed runs use
``--cache-mode only``, so any model call would be an error. Prints ms per rollout for plain IDM,
IDM+LLM (warm cache, paper and raw encoders), IDM+rules, the ratio to plain IDM, and the cost
of one selection + encoding + cache lookup.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import threading
import time
from dataclasses import replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.reasoning.advisor import ReasoningConfig, wrap_planner
from dualad_cli.reasoning.resources import WorkerResources
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.synth import generate_scenario, parse_types
from dualad_cli.sim.engine import rollout
from dualad_cli.sim.state import Mode

#: The benchmark process is one worker: its clients and cache connections, shared by every run.
RESOURCES = WorkerResources()

REPEATS = 5
NUM_TYPES = 6
TARGET_RATIO = 1.2


class _Answer8(BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass

    def do_POST(self):
        self.rfile.read(int(self.headers.get("Content-Length", 0)))
        body = json.dumps({"choices": [{"message": {"role": "assistant", "content": "8"}}],
                           "usage": {"prompt_tokens": 1, "completion_tokens": 1}}).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


def _run(scenario, ctx, cfg: ReasoningConfig | None) -> tuple[float, dict]:
    planner = build_planner("idm", ctx)
    if cfg is not None:
        planner = wrap_planner(planner, cfg, ctx, RESOURCES)
    t0 = time.perf_counter()
    rollout(scenario, planner, mode=Mode.NON_REACTIVE, map_index=ctx.map_index)
    dt = time.perf_counter() - t0
    return dt, (planner.llm_stats() if cfg is not None else {})


def main() -> None:
    types = parse_types(None)[:NUM_TYPES]
    scenes = [generate_scenario(t, seed=0, index=0) for t in types]
    ctxs = [PlannerContext(s, MapIndex(s.map)) for s in scenes]
    cache_dir = Path(tempfile.mkdtemp(prefix="dualad-bench-cache-"))

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Answer8)
    threading.Thread(target=httpd.serve_forever, args=(0.02,), daemon=True).start()
    url = f"http://127.0.0.1:{httpd.server_address[1]}/v1"
    variants = {
        "idm": None,
        "idm+llm paper (warm)": ReasoningConfig(llm=url, model="answer-8", encoder="paper",
                                                cache_dir=cache_dir, cache_mode="only"),
        "idm+llm raw (warm)": ReasoningConfig(llm=url, model="answer-8", encoder="raw",
                                              cache_dir=cache_dir, cache_mode="only"),
        "idm+rules": ReasoningConfig(llm="rules"),
    }
    # Fill the cache: the same scenes and settings, asked once.
    for name, cfg in variants.items():
        if cfg is not None and cfg.llm == url:
            for s, c in zip(scenes, ctxs):
                _run(s, c, replace(cfg, cache_mode="use"))
    httpd.shutdown()

    # Interleave the variants so that load from other processes hits them alike; keep the
    # best of REPEATS per scenario and variant.
    best = {name: [float("inf")] * len(scenes) for name in variants}
    calls = {name: 0 for name in variants}
    for rep in range(REPEATS):
        for i, (s, c) in enumerate(zip(scenes, ctxs)):
            for name, cfg in variants.items():
                dt, stats = _run(s, c, cfg)
                best[name][i] = min(best[name][i], dt)
                if rep == 0:
                    calls[name] += stats.get("llm_calls", 0)
    per_variant = {name: statistics.fmean(v) for name, v in best.items()}

    base = per_variant["idm"]
    print(f"{len(scenes)} scenarios ({', '.join(types)}), non-reactive, best of {REPEATS}")
    print(f"{'variant':<24} {'ms/rollout':>11} {'ratio':>7} {'llm calls':>10}")
    for name, t in per_variant.items():
        print(f"{name:<24} {t * 1e3:>11.1f} {t / base:>7.3f} {calls[name]:>10}")
    worst = max(per_variant["idm+llm paper (warm)"], per_variant["idm+llm raw (warm)"]) / base
    verdict = "OK" if worst <= TARGET_RATIO else "ABOVE TARGET"
    print(f"warm-cache IDM+LLM / IDM = {worst:.3f} (target <= {TARGET_RATIO}): {verdict}")


if __name__ == "__main__":
    main()
