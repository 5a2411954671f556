"""Answers per second of the embedded model with 1 and 2 worker processes.

Target (issue "Speed, round 2"): threads per worker = cores / workers (at least 1), so that two
workers on two cores run two llama.cpp threads in total instead of four. Each worker process
records the worker count with ``configure_workers``, loads the model once (not timed) and then
answers ANSWERS number prompts; the figure is the answers of all workers divided by the wall
time from the first to the last answer. With ``--threads 2`` every worker uses 2 threads (the
old fixed setting) for comparison. The load average is printed: on a shared machine the figures
are lower bounds.

Run: ``python -m benchmarks.bench_local_model [--answers N] [--threads T]``; skipped (exit 0)
without llama-cpp-python or the GGUF package.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

ANSWERS = 6
SCENES = ("The road ahead is empty.", "A car stops 20 m ahead in your lane.",
          "A pedestrian waits at the crossing 15 m ahead.")


def _worker(workers: int, threads: int | None, answers: int, start, out) -> None:
    from dualad_cli.reasoning.llm import ChatRequest
    from dualad_cli.reasoning.local import LocalModel, LocalSettings, configure_workers, threads_per_worker
    from dualad_cli.reasoning.prompt import build_messages

    configure_workers(workers)
    model = LocalModel(LocalSettings(n_threads=threads))
    model.complete(ChatRequest(build_messages(SCENES[0]), max_tokens=8))  # load + warm up
    start.wait()
    t0 = time.perf_counter()
    for i in range(answers):
        model.complete(ChatRequest(build_messages(SCENES[i % len(SCENES)]), max_tokens=8))
    out.put((t0, time.perf_counter(), threads or threads_per_worker()))


def answers_per_second(workers: int, threads: int | None, answers: int) -> tuple[float, int]:
    ctx = mp.get_context("spawn")
    start, out = ctx.Barrier(workers + 1), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(workers, threads, answers, start, out))
             for _ in range(workers)]
    for p in procs:
        p.start()
    start.wait()
    res = [out.get() for _ in procs]
    for p in procs:
        p.join()
    wall = max(r[1] for r in res) - min(r[0] for r in res)
    return workers * answers / wall, res[0][2]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--answers", type=int, default=ANSWERS)
    ap.add_argument("--threads", type=int, default=None, help="fixed threads per worker")
    args = ap.parse_args()
    try:
        import llama_cpp  # noqa: F401

        from dualad_cli.reasoning.local import available_cores, gguf_path

        gguf_path()
    except Exception as exc:  # noqa: BLE001 - a benchmark without the model reports and skips
        print(f"skipped: embedded model unavailable ({exc})")
        return 0
    print("load average (1, 5, 15 min): " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    print(f"cores available: {available_cores()}")
    for workers in (1, 2):
        rate, threads = answers_per_second(workers, args.threads, args.answers)
        print(f"workers={workers}: {threads} llama.cpp threads each, {rate:.2f} answers/s "
              f"({workers * args.answers} answers)")
    print("load average (1, 5, 15 min): " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
