"""Scenario log speed: save / load / validate a 150-step, 100-agent scenario (target: load < 50 ms),
and the start of a run on many files (``--startup``: target 1,000 files start in <= 5 s).

Run: ``python -m benchmarks.bench_io`` prints median wall times over repeated runs and file
sizes. ``python -m benchmarks.bench_io --startup [--files 1000]`` writes that many copies of
the built-in suite's files (each with its own id) into a temporary folder and times a real
``run_experiment`` on them (log-replay, non-reactive, 2 workers) up to the moment its grid is
known and the first job is handed out (``on_start``), then up to its first finished row; the
run is stopped there. The load average is printed beside the figures.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dualad_cli.scenario.io import load_scenario, save_scenario, validate_file
from dualad_cli.scenario.model import (
    EgoTrack, Lane, LightStatus, MapData, Scenario, Source, Tracks, TrafficLights, VehicleParams,
)

NUM_STEPS = 151  # 15 s at 10 Hz: 150 steps after the first sample
NUM_AGENTS = 100
NUM_LANES = 40
LANE_POINTS = 100
NUM_LIGHTS = 8
REPEATS = 15
TARGET_LOAD_S = 0.050  # the format's load budget for this size


def benchmark_scenario(seed: int = 0) -> Scenario:
    """Random-walk agents (a quarter of them only partly valid) on a map of parallel lanes."""
    rng = np.random.default_rng(seed)
    T, N = NUM_STEPS, NUM_AGENTS
    t = np.arange(T) * 0.1
    heading = np.cumsum(rng.normal(0, 0.01, (T, N)), 0) + rng.uniform(-np.pi, np.pi, N)
    speed = np.abs(rng.normal(8, 3, (T, N)))
    x = rng.uniform(-200, 200, N) + np.cumsum(speed * np.cos(heading) * 0.1, 0)
    y = rng.uniform(-200, 200, N) + np.cumsum(speed * np.sin(heading) * 0.1, 0)
    valid = np.ones((T, N), bool)
    partial = rng.choice(N, N // 4, replace=False)
    for j in partial:
        a, b = sorted(rng.choice(T, 2, replace=False))
        valid[:, j] = False
        valid[a:b + 1, j] = True

    def masked(v: np.ndarray) -> np.ndarray:
        return np.where(valid, v, 0.0)

    agents = Tracks(
        ids=tuple(f"agent-{j:03d}" for j in range(N)), kind=rng.integers(0, 7, N).astype(np.int8),
        x=masked(x), y=masked(y), heading=masked(heading),
        vx=masked(speed * np.cos(heading)), vy=masked(speed * np.sin(heading)),
        length=rng.uniform(0.5, 6, N), width=rng.uniform(0.5, 2.5, N), valid=valid,
    )
    xs = np.linspace(-300, 300, LANE_POINTS)
    lanes = []
    for k in range(NUM_LANES):
        c = np.stack([xs, np.full_like(xs, 3.5 * k) + rng.normal(0, 0.01, LANE_POINTS)], -1)
        lanes.append(Lane(id=f"lane-{k}", centerline=c, left_boundary=c + [0, 1.75],
                          right_boundary=c - [0, 1.75], roadblock_id=f"rb-{k // 2}",
                          is_connector=k < NUM_LIGHTS, speed_limit=13.4112,
                          left_neighbor=f"lane-{k + 1}" if k + 1 < NUM_LANES else None))
    ego = EgoTrack(x=10 * t, y=np.zeros(T), heading=np.zeros(T), vx=np.full(T, 10.0), vy=np.zeros(T),
                   ax=np.zeros(T), ay=np.zeros(T), params=VehicleParams())
    lights = TrafficLights(tuple(f"lane-{k}" for k in range(NUM_LIGHTS)),
                           rng.integers(0, len(LightStatus), (T, NUM_LIGHTS)).astype(np.int8))
    area = np.array([[-300, -2.0], [300, -2.0], [300, 3.5 * NUM_LANES], [-300, 3.5 * NUM_LANES]])
    return Scenario(id="bench", scenario_type="benchmark", timestamps=t, ego=ego, agents=agents,
                    map=MapData(lanes=tuple(lanes), drivable_areas=(area,)),
                    route_roadblock_ids=("rb-0",), traffic_lights=lights,
                    source=Source(dataset="benchmark"))


def median_time(fn, repeats: int = REPEATS) -> tuple[float, float]:
    """Median wall time and median CPU time of this process (s); CPU time is the steadier figure
    on a shared machine."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


STARTUP_FILES = 1000
STARTUP_TARGET_S = 5.0


class _Stop(Exception):
    """Raised from a run's callback to stop it once the figure is taken."""


def write_copies(folder: Path, count: int) -> list[Path]:
    """``count`` copies of the built-in suite's files, each with its own scenario id (the id
    line of the header, where the format's writer puts it, rewritten)."""
    from dualad_cli.experiment.scenario_sets import resolve_scenarios
    from dualad_cli.scenario.synth import ensure_default_suite

    sources = [(f, f.read_bytes()) for f in resolve_scenarios([ensure_default_suite()]).files]
    out = []
    for i in range(count):
        src, data = sources[i % len(sources)]
        head, rest = data[:300], data[300:]
        sid = src.name.removesuffix(".json").encode()
        out.append(folder / f"copy-{i:05d}.json")
        out[-1].write_bytes(head.replace(b'"' + sid + b'"', b'"' + sid + b"-copy%05d" % i + b'"', 1)
                            + rest)
    return out


def startup(count: int, workers: int = 2) -> tuple[float, float, float]:
    """(wall s until the first job is handed out, CPU s of this process until then, wall s
    until the first row) of a log-replay run on ``count`` copies of the suite's files."""
    from dualad_cli.experiment.config import RunConfig
    from dualad_cli.experiment.runner import run_experiment

    marks: dict[str, float] = {}

    def on_start(total: int, to_run: int) -> None:
        marks["start"], marks["cpu"] = time.perf_counter(), time.process_time()

    def progress(done: int, to_run: int, row) -> None:
        marks.setdefault("row", time.perf_counter())
        raise KeyboardInterrupt  # stops the run: finished rows kept, the rest not started

    with tempfile.TemporaryDirectory() as tmp:
        write_copies(Path(tmp), count)
        cfg = RunConfig(scenarios=(tmp,), planners=("log-replay",), modes=("nr",),
                        workers=workers, out=str(Path(tmp) / "out"))
        t0, c0 = time.perf_counter(), time.process_time()
        run_experiment(cfg, on_start=on_start, progress=progress)
    return marks["start"] - t0, marks["cpu"] - c0, marks["row"] - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--startup", action="store_true", help="time the start of a run on many files")
    ap.add_argument("--files", type=int, default=STARTUP_FILES)
    args = ap.parse_args()
    if args.startup:
        load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
        start, cpu, first = startup(args.files)
        print(f"{args.files} files (load {load}): grid known and first job handed out after "
              f"{start:.2f} s wall ({cpu:.2f} CPU-s in this process); first row after {first:.2f} s")
        ok = start * STARTUP_FILES / args.files <= STARTUP_TARGET_S
        print(f"target: 1,000 files start in <= {STARTUP_TARGET_S:g} s: {'met' if ok else 'MISSED'}")
        return 0 if ok else 1
    scenario = benchmark_scenario()
    with tempfile.TemporaryDirectory() as tmp:
        plain, gz = Path(tmp) / "s.json", Path(tmp) / "s.json.gz"
        rows = [
            ("save .json", median_time(lambda: save_scenario(scenario, plain))),
            ("save .json.gz", median_time(lambda: save_scenario(scenario, gz))),
            ("load .json", median_time(lambda: load_scenario(plain))),
            ("load .json.gz", median_time(lambda: load_scenario(gz))),
            ("validate .json", median_time(lambda: validate_file(plain))),
        ]
        sizes = plain.stat().st_size, gz.stat().st_size
    print(f"scenario: {NUM_STEPS} steps, {NUM_AGENTS} agents, {NUM_LANES} lanes x {LANE_POINTS} points, "
          f"{NUM_LIGHTS} lights; median of {REPEATS}")
    print(f"  {'':<15} {'wall':>7}    {'cpu':>7}")
    for name, (wall, cpu) in rows:
        print(f"  {name:<15} {wall * 1e3:7.1f} ms {cpu * 1e3:7.1f} ms")
    print(f"  size .json      {sizes[0] / 1024:7.0f} kB")
    print(f"  size .json.gz   {sizes[1] / 1024:7.0f} kB")
    load = dict(rows)["load .json"][1]
    ok = load < TARGET_LOAD_S
    print(f"load target {TARGET_LOAD_S * 1e3:.0f} ms (cpu): {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
