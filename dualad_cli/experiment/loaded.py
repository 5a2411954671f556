"""The scenarios a worker has loaded: each file read, fully checked and indexed once per worker.

A job needs its scenario (``scenario.io.load_scenario``: JSON, decoding, every check of
``dualad validate``, the simulator's conditions) and the ``MapIndex`` of its map; on the
built-in suite that is ~20-35 ms of CPU a job, a tenth of a log-replay job. The default grid
has ten jobs per scenario, laid out scenario-major (``grid.plan_jobs``), and the local pool
hands them out in that order, so a worker keeps the last ``MAX_LOADED`` files it loaded and
reuses them while it runs jobs of the same scenario.

Reuse is safe because nothing a job does changes them: the scenario model is frozen
dataclasses whose arrays no planner, reasoning layer, simulator or metric writes to, and the
``MapIndex``'s lazy parts (cached polygons, prepared geometries, the agents' lane cache) are
functions of the map alone (``tests/experiment/test_loaded.py`` checks both, and that a job
gives the same row in a fresh worker and after other jobs). An entry is keyed by the file's
path and stat (size, modification time, inode), so a file replaced or edited between two jobs
is read again.

This is also where a file's full check happens in a run: the scan before the first job reads
only its header (``experiment.scan``), so a file that fails here fails its jobs, each a
``failed`` row whose reason names the file and the JSON path of every problem.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from pathlib import Path
from typing import NamedTuple

from dualad_cli.errors import DualadError
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Scenario

#: Files kept per worker process: the scenario a worker is on, plus the neighbours a second
#: worker may hand over at the boundary between two scenarios of the grid.
MAX_LOADED = 3


class Loaded(NamedTuple):
    """A checked scenario and the index of its map."""

    scenario: Scenario
    map_index: MapIndex


_LOADED: "OrderedDict[str, tuple[tuple[int, ...], Loaded]]" = OrderedDict()


def load_checked(path: str | os.PathLike) -> Scenario:
    """The scenario of a file after every check ``dualad run`` applies (the format's and the
    simulator's); ScenarioFormatError naming the file and each JSON path otherwise."""
    from dualad_cli.scenario.bounds import simulation_problems
    from dualad_cli.scenario.io import ScenarioFormatError, load_scenario

    scenario = load_scenario(path)
    problems = simulation_problems(scenario, str(path))
    if problems:
        raise ScenarioFormatError(problems)
    return scenario


def _stat_key(path: str) -> tuple[int, ...] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_size, st.st_mtime_ns, st.st_ino, st.st_dev)


def loaded(path: str | os.PathLike, scenario_id: str, scenario_type: str) -> Loaded:
    """The checked scenario of ``path`` and its ``MapIndex``, from this worker's cache when the
    file is unchanged. ``scenario_id`` / ``scenario_type`` are what the scan read from the
    file's header: a file that holds another scenario now is an error, not a quiet switch."""
    key = str(path)
    stat = _stat_key(key)
    hit = _LOADED.get(key)
    if hit is not None and stat is not None and hit[0] == stat:
        _LOADED.move_to_end(key)
        entry = hit[1]
    else:
        _LOADED.pop(key, None)
        scenario = load_checked(key)
        entry = Loaded(scenario, MapIndex(scenario.map))
        if stat is not None:
            _LOADED[key] = (stat, entry)
            while len(_LOADED) > MAX_LOADED:
                _LOADED.popitem(last=False)
    sc = entry.scenario
    if (sc.id, sc.scenario_type) != (scenario_id, scenario_type):
        raise DualadError(f"{Path(key)}: id: the file holds scenario {sc.id!r} of type "
                          f"{sc.scenario_type!r}, but the run planned {scenario_id!r} of type "
                          f"{scenario_type!r} (the file changed after the run started)")
    return entry


def clear() -> None:
    """Forget every loaded file (an in-process run does this when it ends)."""
    _LOADED.clear()
