"""Locations of the shared real logs (never copied into the repository: share-alike licences)."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"

#: (format, folder under DATA)
SOURCES = (("av2", "av2"), ("scenarionet", "nuscenes_scenarionet"),
           ("commonroad", "commonroad_ngsim"))


def require(folder: str) -> Path:
    path = DATA / folder
    if not path.is_dir():
        pytest.skip(f"shared real data (../shared/data/{folder}) not found at {path.resolve()} "
                    "(CI puts shared/ beside the repository)")
    return path


def real_inputs() -> list[tuple[str, Path]]:
    """Every importable input of the shared data, as (format, path); empty if data is absent."""
    from dualad_cli.scenario.importers.batch import FORMATS

    out = []
    for fmt, folder in SOURCES:
        if (DATA / folder).is_dir():
            out += [(fmt, p) for p in FORMATS[fmt][0](DATA / folder)]
    return out
