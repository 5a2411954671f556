"""Scenario sets: what ``--scenarios`` names, and the YAML set files (Hard-55 style).

``--scenarios`` takes scenario files, folders of them (``*.json`` / ``*.json.gz``, sorted) and
set files (``*.yaml``). A set file lists scenario ids with their file paths (relative to the set
file, or else to the built-in suite folder), how the set was chosen and each scenario's score, so
that ``dualad run --scenarios hard55.yaml`` reruns exactly that set. Ids that a set names but no
file provides (nuPlan tokens a user has not imported) are kept under ``missing`` and reported.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import yaml

from dualad_cli.errors import DualadError
from dualad_cli.experiment import sets as set_names
from dualad_cli.experiment.config import read_yaml

#: Format tag and version written at the top of every set file.
SET_FORMAT_KEY = "dualad_scenario_set"
SET_FORMAT_VERSION = 1
SET_SUFFIXES = (".yaml", ".yml")
_SET_KEYS = frozenset({SET_FORMAT_KEY, "name", "description", "suite_version", "seed",
                       "selection", "scenarios", "missing"})
_ENTRY_KEYS = frozenset({"id", "path", "score"})


@dataclass(frozen=True, slots=True)
class SetEntry:
    """One scenario of a set: its id, its file (relative as written), its selection score."""

    id: str
    path: str | None = None
    score: float | None = None


@dataclass(frozen=True, slots=True)
class ScenarioSet:
    """A parsed set file. ``selection`` records the rule (planner, score, count, ...)."""

    name: str
    entries: tuple[SetEntry, ...]
    missing: tuple[str, ...] = ()
    description: str = ""
    suite_version: str | None = None
    seed: int | None = None
    selection: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            SET_FORMAT_KEY: SET_FORMAT_VERSION,
            "name": self.name,
            "description": self.description,
            "suite_version": self.suite_version,
            "seed": self.seed,
            "selection": dict(self.selection),
            "scenarios": [
                {k: v for k, v in (("id", e.id), ("path", e.path), ("score", e.score)) if v is not None}
                for e in self.entries
            ],
            "missing": list(self.missing),
        }


@dataclass(frozen=True, slots=True)
class ResolvedScenarios:
    """The scenario files a run covers, in a stable order.

    ``expected_ids`` maps a file to the id a set file promised for it (checked on load);
    ``missing`` holds set entries that no file provides. ``file_sets`` maps a file to the names
    of the sets it came from (``experiment.sets``), ``set_members`` a set name to its members
    as the set names them (ids of a set file, missing ones included; file names in a folder).
    """

    files: tuple[Path, ...]
    expected_ids: dict[Path, str] = field(default_factory=dict)
    missing: tuple[str, ...] = ()
    sources: tuple[str, ...] = ()
    file_sets: dict[Path, tuple[str, ...]] = field(default_factory=dict)
    set_members: dict[str, tuple[str, ...]] = field(default_factory=dict)


# The generator is imported where it is used: it pulls in scipy, and every pool worker imports
# this module (through the job grid) before its first job.


def default_suite_dir() -> Path:
    """The embedded default suite (generated on demand)."""
    from dualad_cli.scenario import synth

    return Path(synth.ensure_default_suite())


def suite_version() -> str:
    from dualad_cli.scenario import synth

    return str(synth.SUITE_VERSION)


def suite_seed() -> int:
    from dualad_cli.scenario import synth

    return int(synth.SUITE_CFG.default_seed)


def _suite_root() -> Path:
    """The cache folder that holds every generated built-in suite (one sub-folder each)."""
    from dualad_cli.scenario import synth

    return Path(synth.default_suite_dir(0, 1)).parent


def entry_path(target: Path, set_file: Path) -> str:
    """How a set file names a scenario file: relative to the built-in suite folder when the
    file is a generated suite scenario (the cache folder differs between machines), else
    relative to the set file."""
    try:
        parts = target.resolve().relative_to(_suite_root().resolve()).parts
    except ValueError:
        parts = ()
    if len(parts) >= 2:
        return Path(*parts[1:]).as_posix()
    return relative_path(target, set_file)


def scenario_files_in(directory: Path) -> list[Path]:
    """The scenario files of a folder, listed as ``dualad validate`` lists them (sorted)."""
    from dualad_cli.scenario.io import iter_scenario_files

    return iter_scenario_files([directory])


def is_set_file(path: Path) -> bool:
    return path.suffix.lower() in SET_SUFFIXES


def load_set_file(path: str | Path) -> ScenarioSet:
    """Parse and check a set file; every problem names the file and the key."""
    p = Path(path)
    data = read_yaml(p, "scenario set file")
    if not isinstance(data, dict) or SET_FORMAT_KEY not in data:
        raise DualadError(f"{p}: not a scenario set file (the key {SET_FORMAT_KEY!r} is missing)")
    if data[SET_FORMAT_KEY] != SET_FORMAT_VERSION:
        raise DualadError(f"{p}: {SET_FORMAT_KEY}: unsupported version {data[SET_FORMAT_KEY]!r}")
    unknown = sorted(set(data) - _SET_KEYS)
    if unknown:
        raise DualadError(f"{p}: unknown key(s) {', '.join(unknown)}")
    raw = data.get("scenarios") or []
    if not isinstance(raw, list):
        raise DualadError(f"{p}: scenarios: expected a list")
    entries = []
    for i, item in enumerate(raw):
        where = f"{p}: scenarios[{i}]"
        if isinstance(item, str):
            _check_text(item, where)
            entries.append(SetEntry(id=item))
            continue
        if not isinstance(item, dict) or "id" not in item:
            raise DualadError(f"{where}: expected a mapping with an 'id'")
        bad = sorted(set(item) - _ENTRY_KEYS)
        if bad:
            raise DualadError(f"{where}: unknown key(s) {', '.join(bad)}")
        score = item.get("score")
        if score is not None and (isinstance(score, bool) or not isinstance(score, (int, float))
                                  or not math.isfinite(score)):
            raise DualadError(f"{where}.score: expected a finite number, got {_short(score)}")
        _check_text(item["id"], f"{where}.id", allow_int=True)
        if item.get("path") is not None:
            _check_text(item["path"], f"{where}.path")
        entries.append(SetEntry(id=str(item["id"]),
                                path=None if item.get("path") is None else str(item["path"]),
                                score=None if score is None else float(score)))
    missing = data.get("missing") or []
    if not isinstance(missing, list):
        raise DualadError(f"{p}: missing: expected a list of ids")
    selection = data.get("selection") or {}
    if not isinstance(selection, dict):
        raise DualadError(f"{p}: selection: expected a mapping")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise DualadError(f"{p}: seed: expected an integer, got {_short(seed)}")
    for i, m in enumerate(missing):
        _check_text(m, f"{p}: missing[{i}]", allow_int=True)
    for key in ("name", "description", "suite_version"):
        if data.get(key) is not None and not isinstance(data[key], (str, int, float)):
            raise DualadError(f"{p}: {key}: expected text, got {type(data[key]).__name__}")
    return ScenarioSet(
        name=str(data.get("name") or p.stem),
        entries=tuple(entries),
        missing=tuple(str(m) for m in missing),
        description=str(data.get("description") or ""),
        suite_version=None if data.get("suite_version") is None else str(data["suite_version"]),
        seed=None if seed is None else int(seed),
        selection=selection,
    )


def _short(value: Any) -> str:
    """A value for an error message, cut short (never a whole document)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_text(value: Any, where: str, allow_int: bool = False) -> None:
    """An id or path of a set file: a string (or an integer id) of at most 1000 characters."""
    if allow_int and isinstance(value, int) and not isinstance(value, bool):
        return
    if not isinstance(value, str):
        raise DualadError(f"{where}: expected a string, got {type(value).__name__}")
    if len(value) > 1000:
        raise DualadError(f"{where}: longer than 1000 characters")


def write_set_file(scenario_set: ScenarioSet, path: str | Path) -> Path:
    """Write a set file (keys in a fixed order, so the same set gives the same bytes)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(scenario_set.to_dict(), sort_keys=False, allow_unicode=True)
    p.write_text(text, encoding="utf-8")
    return p


def relative_path(target: Path, set_file: Path) -> str:
    """``target`` relative to the set file's folder (POSIX separators, portable)."""
    return Path(os.path.relpath(target.resolve(), set_file.resolve().parent)).as_posix()


def _entry_file(entry: SetEntry, set_file: Path, suite: Path | None, where: str,
                allow_outside: bool = False) -> Path | None:
    """The file an entry names, or None when it does not exist (the id is then missing).

    The rule (docs/scenario-format.md, "Set files"): a path is resolved against the set file's
    folder and must name a scenario file (``*.json`` / ``*.json.gz``) inside that folder (any
    depth) or inside the built-in suite folder. Absolute paths and paths that climb out with
    ``..`` (or a symbolic link) are refused, unless ``allow_outside`` (``dualad run
    --allow-outside-set-paths``, for set files one wrote oneself). A set file from elsewhere
    therefore cannot make dualad open arbitrary files; a refused entry is reported by its index,
    never by anything read from the file it names.
    """
    if entry.path is None:
        return None
    from dualad_cli.scenario.format import SCENARIO_SUFFIXES

    if not entry.path.endswith(SCENARIO_SUFFIXES):
        raise DualadError(f"{where}.path: {entry.path[:200]!r} does not name a scenario file "
                          f"({', '.join('*' + s for s in SCENARIO_SUFFIXES)})")
    base = set_file.parent.resolve()
    candidates = [Path(entry.path)] if os.path.isabs(entry.path) else [base / entry.path]
    roots = [base]
    if suite is not None and not os.path.isabs(entry.path):
        candidates.append(suite / entry.path)
        roots.append(Path(suite).resolve())
    for c in candidates:
        if not c.is_file():
            continue
        f = c.resolve()
        if not allow_outside and not any(f.is_relative_to(r) for r in roots):
            raise DualadError(
                f"{where}.path: {entry.path[:200]!r} lies outside the set file's folder; set "
                "files may only name files below their own folder (or in the built-in suite); "
                "pass --allow-outside-set-paths to dualad run if you trust this set file")
        return f
    return None


def resolve_scenarios(specs: Sequence[str | Path], *, allow_outside: bool = False
                      ) -> ResolvedScenarios:
    """Turn ``--scenarios`` values into files. No specs = the embedded default suite.

    ``allow_outside`` lets set files name files outside their own folder (``_entry_file``).

    Raises DualadError for a path that does not exist or when nothing is left to run.
    """
    sources = tuple(str(s) for s in specs)
    builtin = not specs
    if not specs:
        specs = [default_suite_dir()]
        sources = (f"<default suite {suite_version()}>",)
    files: list[Path] = []
    expected: dict[Path, str] = {}
    missing: list[str] = []
    suite_dir: Path | None = None
    file_sets: dict[Path, list[str]] = {}
    members: dict[str, list[str]] = {}
    named_by: dict[str, Path] = {}

    def add_to_set(name: str, spec: Path, new_files: list[Path], member_names: list[str]) -> None:
        # One name, one set: two different folders or set files of the same name would mix.
        if name != set_names.NO_SET:
            first = named_by.setdefault(name, spec.resolve())
            if first != spec.resolve():
                raise DualadError(f"{spec}: another --scenarios value ({first}) gives a set of the "
                                  f"same name {name!r}; rename one of them")
        for f in new_files:
            file_sets.setdefault(f, [])
            if name not in file_sets[f]:
                file_sets[f].append(name)
        members.setdefault(name, []).extend(member_names)

    for spec in specs:
        p = Path(spec)
        if p.is_dir():
            found = [f.resolve() for f in scenario_files_in(p)]
            files.extend(found)
            root = p.resolve()
            add_to_set(set_names.set_name_of(p, kind="builtin" if builtin else "folder"), p, found,
                       [f.relative_to(root).as_posix() for f in found])
        elif p.is_file() and is_set_file(p):
            sset = load_set_file(p)
            missing.extend(sset.missing)
            needs_suite = any(e.path and not (p.parent / e.path).is_file() for e in sset.entries)
            if needs_suite and suite_dir is None:
                suite_dir = default_suite_dir()
            found = []
            for i, e in enumerate(sset.entries):
                f = _entry_file(e, p, suite_dir, f"{p}: scenarios[{i}]", allow_outside)
                if f is None:
                    missing.append(e.id)
                else:
                    files.append(f)
                    found.append(f)
                    expected[f] = e.id
            add_to_set(set_names.set_name_of(p, kind="set-file"), p, found,
                       [e.id for e in sset.entries] + list(sset.missing))
        elif p.is_file():
            files.append(p.resolve())
            add_to_set(set_names.NO_SET, p, [p.resolve()], [p.resolve().name])
        else:
            raise DualadError(f"{p}: no such scenario file, directory or set file")
    unique: list[Path] = []
    seen: set[Path] = set()
    for f in files:
        if f not in seen:
            seen.add(f)
            unique.append(f)
    return ResolvedScenarios(tuple(unique), expected, tuple(dict.fromkeys(missing)), sources,
                             {f: tuple(v) for f, v in file_sets.items()},
                             {k: tuple(v) for k, v in members.items()})


def read_id_list(path: str | Path) -> list[str]:
    """Ids from a text file: one per line, first whitespace-separated field, ``#`` comments
    and blank lines ignored (the format of the DualAD token lists)."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise DualadError(f"{p}: no such id list") from None
    ids = []
    for line in lines:
        text = line.split("#", 1)[0].strip()
        if text:
            ids.append(text.split()[0])
    if not ids:
        raise DualadError(f"{p}: the id list is empty")
    return list(dict.fromkeys(ids))
