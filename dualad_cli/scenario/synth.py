"""The built-in scenario suite: types, determinism, writing suites, and the default suite's cache.

Every scenario is drawn from its own random stream, ``SeedSequence([seed, index])``, so scenario
``index`` of a suite does not depend on how many others are generated or in which process.
Scenario ``index`` has type ``types[index % len(types)]``. A draw whose expert finds no safe plan,
or whose defining event does not happen, is redrawn from the same stream (deterministically).

Types: nuPlan's 14 challenge types plus critical types where reasoning about other road users
matters (docs/scenarios.md describes each). This module is the suite's public interface; the
pieces are ``synth_scene.py`` (constants, helpers), ``synth_corridor.py``, ``synth_junction.py``,
``synth_reactive.py`` (the types), ``synth_checks.py`` (acceptance checks) and ``synth_types.py``
(registry, one scenario).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable, Iterable

from dualad_cli.errors import DualadError
from dualad_cli.paths import suite_cache_dir
from dualad_cli.scenario.synth_scene import SUITE_CFG, SUITE_VERSION, SuiteConfig
from dualad_cli.scenario.synth_types import (
    BUILDERS, CHALLENGE_TYPES, CRITICAL_TYPES, REACTIVE_TYPES, SCENARIO_TYPES, generate_scenario,
    parse_types, scenario_id,
)

__all__ = [
    "BUILDERS", "CHALLENGE_TYPES", "CRITICAL_TYPES", "REACTIVE_TYPES", "SCENARIO_TYPES", "SUITE_CFG",
    "SUITE_VERSION", "SuiteConfig", "default_suite_dir", "ensure_default_suite", "generate_scenario",
    "generate_suite", "parse_types", "scenario_id",
]


def _job(args: tuple[str, int, int, str]) -> str:
    from dualad_cli.scenario.io import save_scenario
    from dualad_cli.scenario.naming import scenario_path

    scenario_type, seed, index, out_dir = args
    scen = generate_scenario(scenario_type, seed, index)
    save_scenario(scen, scenario_path(out_dir, scen.id))
    return scen.id


def generate_suite(out_dir: str | os.PathLike, count: int, seed: int = 0,
                   types: Iterable[str] | str | None = None, *, workers: int | None = None,
                   progress: Callable[[str], None] | None = None) -> list[Path]:
    """Write ``count`` scenarios as ``<id>.json`` into ``out_dir``; returns their paths in index
    order. Scenario i has type ``types[i % len(types)]``. ``workers`` processes (default: CPUs)."""
    if count < 1:
        raise DualadError(f"--count must be at least 1, got {count}")
    kinds = parse_types(types)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(kinds[i % len(kinds)], int(seed), i, str(out)) for i in range(count)]
    workers = workers or min(os.cpu_count() or 1, count)
    ids: list[str] = []
    if workers <= 1:
        for j in jobs:
            ids.append(_job(j))
            if progress:
                progress(ids[-1])
    else:
        with ProcessPoolExecutor(workers) as pool:
            for sid in pool.map(_job, jobs, chunksize=max(1, min(8, count // (4 * workers) or 1))):
                ids.append(sid)
                if progress:
                    progress(sid)
    from dualad_cli.scenario.naming import scenario_path

    return [scenario_path(out, sid) for sid in ids]


def default_suite_dir(seed: int, count: int) -> Path:
    return suite_cache_dir() / f"{SUITE_VERSION}-{seed}-{count}"


def ensure_default_suite(seed: int = SUITE_CFG.default_seed, count: int | None = None,
                         workers: int | None = None) -> Path:
    """The embedded default scenario set of ``dualad run``, generated on first use.

    It is built in a temporary sibling folder and renamed into place, so a concurrent process
    either sees the finished folder or builds its own and loses the rename race harmlessly.
    """
    count = count or SUITE_CFG.default_per_type * len(SCENARIO_TYPES)
    target = default_suite_dir(seed, count)
    if target.is_dir():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        generate_suite(tmp, count, seed, workers=workers)
        try:
            os.rename(tmp, target)
        except OSError:
            if not target.is_dir():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target
