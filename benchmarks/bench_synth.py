"""Speed of the built-in suite: scenarios generated (and written) per second.

Target (issue "The built-in scenario suite"): 2000 scenarios in under 2 minutes on 2 cores.
Run ``python -m benchmarks.bench_synth [--count N] [--workers W]``.
"""

from __future__ import annotations

import argparse
import collections
import resource
import tempfile
import time

from dualad_cli.scenario.synth import SCENARIO_TYPES, generate_scenario, generate_suite


def per_type(repeats: int) -> None:
    """Mean generation time per type (no file writing), single process."""
    print(f"{'type':56s} {'ms/scenario':>11s}")
    for t in SCENARIO_TYPES:
        t0 = time.perf_counter()
        for i in range(repeats):
            generate_scenario(t, 12345, i)
        print(f"{t:56s} {1e3 * (time.perf_counter() - t0) / repeats:11.1f}")


def _cpu() -> float:
    """User + system CPU seconds of this process and its finished worker processes."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--per-type", type=int, default=0, help="also time each type N times")
    args = ap.parse_args()
    if args.per_type:
        per_type(args.per_type)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        cpu0 = _cpu()
        paths = generate_suite(d, args.count, seed=0, workers=args.workers)
        wall = time.perf_counter() - t0
        cpu = _cpu() - cpu0
        size = sum(p.stat().st_size for p in paths)
    kinds = collections.Counter(p.name.split("-")[1] for p in paths)
    print(f"generated {len(paths)} scenarios ({len(kinds)} types) with {args.workers} workers "
          f"in {wall:.1f} s: {len(paths) / wall:.1f} scenarios/s, "
          f"{size / len(paths) / 1024:.0f} KiB per file, {size / 2**20:.0f} MiB total")
    # Wall time depends on what else runs; CPU time per scenario says what two free cores need.
    print(f"CPU {cpu:.1f} s = {1e3 * cpu / len(paths):.0f} ms per scenario; on {args.workers} free "
          f"cores {args.count} scenarios would take about {cpu / args.workers:.0f} s")


if __name__ == "__main__":
    main()
