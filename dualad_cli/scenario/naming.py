"""File names from scenario ids: one rule for every importer and ``dualad generate``.

Scenario ids come from the data (a ScenarioNet pickle's ``id``, a CommonRoad ``benchmarkID``)
and may hold anything: ``/``, ``..``, control characters, thousands of characters. A file name
made from such an id could point outside the output folder. The rule:

* characters other than ASCII letters, digits, ``.``, ``_``, ``-`` become ``_``; leading dots
  are dropped (no hidden files, no ``..``); the name is at most ``MAX_STEM`` characters;
* a name that had to be changed gets ``-`` and the first 8 hex digits of the SHA-256 of the id,
  so two ids that differ only in replaced characters do not overwrite each other;
* the path is checked to lie directly inside the output folder (``scenario_path``).

The id itself is kept unchanged inside the file; only the file name is rewritten.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

from dualad_cli.errors import DualadError

#: Longest file-name stem (characters); file systems allow 255 bytes per name.
MAX_STEM = 120
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def safe_stem(scenario_id: str) -> str:
    """A file-name stem for ``scenario_id`` that names a plain file in one folder."""
    stem = _UNSAFE.sub("_", scenario_id).lstrip(".")
    stem = re.sub(r"\.{2,}", ".", stem)[:MAX_STEM]
    if stem != scenario_id or not stem:
        digest = hashlib.sha256(scenario_id.encode("utf-8", "surrogatepass")).hexdigest()[:8]
        stem = f"{stem[:MAX_STEM - 9]}-{digest}" if stem else digest
    return stem


def scenario_path(out_dir: str | os.PathLike, scenario_id: str, suffix: str = ".json") -> Path:
    """``out_dir/<safe stem><suffix>``; refuses (DualadError) a path that would leave out_dir."""
    out = Path(out_dir)
    path = out / f"{safe_stem(scenario_id)}{suffix}"
    if path.resolve().parent != out.resolve():
        raise DualadError(f"{out}: the file name for scenario id {scenario_id[:80]!r} would "
                          "leave the output folder")
    return path


__all__ = ["MAX_STEM", "safe_stem", "scenario_path"]
