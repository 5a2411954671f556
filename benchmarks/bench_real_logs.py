"""Log replay on the shared real logs, imported with a logged future, per scene.

Every sample under ../shared/data is imported with ``--max-seconds 15`` (so the cut-off rest,
up to 8 s, becomes the logged future) into a temporary folder and loaded back. Per scene:

* ``lqr``: NR-CLS of log replay through nuPlan's two-stage controller (the LQR tracker), the
  future used (the default);
* ``no future``: the same with the future removed (log replay pads the end at constant
  velocity, as before format v2);
* ``perfect``: log replay with perfect tracking, i.e. the recorded drive itself, and the
  metrics it fails: a scene below 85 under ``lqr`` is explained only if the recorded drive
  already fails there, or holds the failing metric's bound with no margin (its least TTC, also
  printed, is 1.0 s: the lowest passing value of nuPlan's 0.1 s grid against its 0.95 s bound);
* ``steer0 cost``: NR-CLS with the simulation started at the log's steering angle
  (atan(wheelbase x yaw rate / v) at step 0) minus the default start at 0 (nuPlan's rule), and
  the largest distance between the two ego paths;
* ``pacifica wb``: largest distance between the ego paths tracked with the scenario's wheelbase
  (ours) and with the Pacifica's 3.089 m (nuPlan's tracker config passes no vehicle).

Run: python -m benchmarks.bench_real_logs [DATA_DIR]
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from dualad_cli.metrics.config import ScoreConfig
from dualad_cli.metrics.context import MetricContext
from dualad_cli.metrics.score import score_rollout
from dualad_cli.metrics.ttc import ttc_series
from dualad_cli.planners.base import PlannerContext, build_planner
from dualad_cli.scenario.importers.batch import FORMATS
from dualad_cli.scenario.importers.common import ImportConfig
from dualad_cli.scenario.io import load_scenario, save_scenario
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Scenario, VehicleParams
from dualad_cli.sim import engine
from dualad_cli.sim.controller import LQRController
from dualad_cli.sim.state import Mode

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
SOURCES = (("av2", "av2"), ("scenarionet", "nuscenes_scenarionet"),
           ("commonroad", "commonroad_ngsim"))
#: nuPlan scenarios last 15 s; what is cut off becomes the future.
MAX_SECONDS = 15.0
#: A scene below this under the LQR tracker must be explained by the recorded drive.
LOW = 85.0


def _log_steering(sc: Scenario) -> float:
    """Tire angle (rad) of the kinematic bicycle that turns at the log's yaw rate at step 0."""
    h = np.unwrap(sc.ego.heading[:3])
    yaw_rate = float((h[1] - h[0]) / (sc.timestamps[1] - sc.timestamps[0]))
    v = float(sc.ego.vx[0])
    return math.atan(sc.ego.params.wheelbase * yaw_rate / v) if abs(v) > 1e-3 else 0.0


def _rollout(sc: Scenario, index: MapIndex, controller, steering: float = 0.0):
    planner = build_planner("log-replay", PlannerContext(sc, index))
    if steering == 0.0:
        return engine.rollout(sc, planner, mode=Mode.NON_REACTIVE, controller=controller, map_index=index)
    # Measurement only: the engine starts at steering 0 (nuPlan's rule); swap its initial state.
    original = engine.initial_ego_state
    engine.initial_ego_state = lambda s: dataclasses.replace(original(s), steering=steering)
    try:
        return engine.rollout(sc, planner, mode=Mode.NON_REACTIVE, controller=controller, map_index=index)
    finally:
        engine.initial_ego_state = original


def _path_gap(a, b) -> float:
    return float(np.max(np.hypot(a.ego.x - b.ego.x, a.ego.y - b.ego.y)))


def _last_second_gap(ro, sc: Scenario) -> float:
    """Largest distance (m) of the tracked ego from its log over the last second of the window."""
    n = ro.ego.x.size
    k = max(0, n - int(round(1.0 / sc.dt)))
    return float(np.max(np.hypot(ro.ego.x[k:] - sc.ego.x[k:n], ro.ego.y[k:] - sc.ego.y[k:n])))


def _least_ttc(ro, index: MapIndex) -> float:
    """The rollout's least time to collision (s), nuPlan's 0.1 s grid; inf without any."""
    return float(np.min(ttc_series(MetricContext.build(ro, index, ScoreConfig()))))


#: A metric "fails" below this score (the progress ratio is rarely exactly 1 for a recorded drive).
FAIL = 0.95


def measure(sc: Scenario) -> dict:
    index = MapIndex(sc.map)
    lqr = _rollout(sc, index, "lqr")
    s_lqr = score_rollout(lqr, index)
    bare = dataclasses.replace(sc, future=None)
    bare_ro = _rollout(bare, index, "lqr")
    s_bare = score_rollout(bare_ro, index)
    perfect_ro = _rollout(sc, index, "perfect")
    perfect = score_rollout(perfect_ro, index)
    steer = _log_steering(sc)
    steered = _rollout(sc, index, "lqr", steer)
    pacifica = dataclasses.replace(sc.ego.params, wheelbase=VehicleParams().wheelbase)
    wb = _rollout(sc, index, LQRController(pacifica))
    return {
        "id": sc.id, "steps": sc.num_steps, "future": sc.future.num_steps if sc.future else 0,
        "lqr": 100 * s_lqr.score, "ttc_lqr": _least_ttc(lqr, index),
        "ttc_perfect": _least_ttc(perfect_ro, index), "no_future": 100 * s_bare.score, "perfect": 100 * perfect.score,
        "perfect_fails": [k for k, v in perfect.metrics.items() if v is not None and v < FAIL],
        "lqr_fails": [k for k, v in s_lqr.metrics.items() if v is not None and v < FAIL],
        "end_gap_m": _last_second_gap(lqr, sc), "end_gap_bare_m": _last_second_gap(bare_ro, sc),
        "wheelbase_cost": 100 * (score_rollout(wb, index).score - s_lqr.score),
        "steer0_rad": steer,
        "steer_cost": 100 * (score_rollout(steered, index).score - s_lqr.score),
        "steer_gap_m": _path_gap(steered, lqr), "wheelbase_gap_m": _path_gap(wb, lqr),
    }


def main(data: Path = DATA) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="dualad-real-") as tmp:
        for fmt, folder in SOURCES:
            discover, convert = FORMATS[fmt]
            for item in discover(data / folder):
                sc = convert(item, ImportConfig(max_seconds=MAX_SECONDS), None)
                sc = load_scenario(save_scenario(sc, Path(tmp) / f"{sc.id}.json"))
                rows.append(measure(sc))
    print("| scenario | steps | future | NR-CLS lqr | without future | last-second gap (m) with / "
          "without future | perfect tracking | perfect fails | steer0 (rad) | log-steering start − 0 | "
          "path gap steer (m) | Pacifica wheelbase − ours | path gap Pacifica wheelbase (m) | "
          "least TTC (s) lqr / perfect |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['id']} | {r['steps']} | {r['future']} | {r['lqr']:.1f} | {r['no_future']:.1f} | "
              f"{r['end_gap_m']:.2f} / {r['end_gap_bare_m']:.2f} | "
              f"{r['perfect']:.1f} | {', '.join(r['perfect_fails']) or '-'} | {r['steer0_rad']:+.3f} | "
              f"{r['steer_cost']:+.2f} | {r['steer_gap_m']:.3f} | {r['wheelbase_cost']:+.2f} | "
              f"{r['wheelbase_gap_m']:.3f} | {r['ttc_lqr']:.1f} / {r['ttc_perfect']:.1f} |")
    mean = lambda k: float(np.mean([r[k] for r in rows]))  # noqa: E731
    print(f"| **mean** | | | **{mean('lqr'):.1f}** | {mean('no_future'):.1f} | | {mean('perfect'):.1f} | | | "
          f"{mean('steer_cost'):+.2f} | | {mean('wheelbase_cost'):+.2f} | |")
    for r in rows:
        if r["lqr"] < LOW:
            if r["perfect_fails"]:
                explained = "the recorded drive fails " + ", ".join(r["perfect_fails"])
            elif r["lqr_fails"] == ["time_to_collision_within_bound"] and r["ttc_perfect"] <= 1.0 + 1e-9:
                explained = (f"the recorded drive holds TTC at {r['ttc_perfect']:.1f} s, the lowest "
                             "passing value: any tracking error fails it")
            else:
                explained = "NOT explained by the recorded drive"
            print(f"below {LOW:.0f}: {r['id']} {r['lqr']:.1f} (lqr fails {', '.join(r['lqr_fails'])}): {explained}")
    return rows


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else DATA)
