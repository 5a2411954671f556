"""A run's worker imports what its jobs run, not the tables or the filters it never calls.

Every pool worker pays its imports once (spawned processes share nothing): pandas (the summary
tables, ~0.6 CPU-s), scipy.signal (~1.8 CPU-s, for one coefficient function) and
scipy.interpolate (~0.4 CPU-s, a fallback of the spline) stay out of a worker that has run the
default planners' jobs.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HEAVY = ("pandas", "scipy.signal", "scipy.interpolate", "scipy.stats")

SCRIPT = """
import json, sys
from dualad_cli.experiment import executors  # what a pool worker unpickles first
from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.execute import run_job
from dualad_cli.experiment.grid import Job
from dualad_cli.planners.base import planner_names
from dualad_cli.reasoning.resources import WorkerResources
from dualad_cli.sim.state import Mode
from tests.factories import straight_road_scenario
from dualad_cli.scenario.io import save_scenario

path = sys.argv[1]
sc = straight_road_scenario(num_lanes=2)
save_scenario(sc, path)
rows = []
with WorkerResources() as res:
    for planner in planner_names():
        for mode in (Mode.NON_REACTIVE, Mode.REACTIVE):
            job = Job(path, sc.id, sc.scenario_type, planner, "none", "none", mode)
            rows.append(run_job(job, RunConfig(scenarios=(path,)), res)["status"])
print(json.dumps({"status": rows, "loaded": [m for m in %r if m in sys.modules]}))
"""


def test_a_worker_that_ran_every_planner_has_not_imported_the_heavy_modules(tmp_path):
    repo = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", SCRIPT % (HEAVY,), str(tmp_path / "s.json")],
                         cwd=repo, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["status"] and set(got["status"]) == {"ok"}, got
    assert got["loaded"] == [], got
