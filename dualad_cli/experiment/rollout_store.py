"""Saved rollouts: one compressed ``.npz`` file per job under ``DIR/rollouts/``, and its loader.

What a picture or an analysis needs that results.csv does not hold: the simulated ego, the
agents as they were driven (log replay in NR-CLS, IDM in R-CLS), the speed cap the language
model set, every model answer with its step, and the planner's per-step diagnostics.

File format (an ``.npz`` archive as ``numpy.savez_compressed`` writes, deflate level 1, readable with ``np.load(path, allow_pickle=False)``;
version ``FORMAT_VERSION``). S = rollout samples (log steps - 1), N = agents, K = answers:

=====================  ===========  ================================================================
key                    shape        content
=====================  ===========  ================================================================
``format``             ()           the string ``dualad_rollout``
``version``            ()           int, the format version
``meta``               ()           JSON: the job (scenario_id, scenario_type, scenario_file, planner,
                                    llm, encoder, mode, sets, score), ``rollout_planner`` (the
                                    planner's own name), ``agent_ids`` (N), ``red_connectors`` (S
                                    lists of lane connector ids), ``info_keys``, package version
``ego``                (S, 11)      EgoHistory columns t (s), x, y (m, rear axle), heading (rad),
                                    vx, vy (m/s), ax, ay (m/s^2), steering (rad), yaw_rate (rad/s),
                                    yaw_accel (rad/s^2), in this order (``meta.ego_fields``)
``agents``             (5, S, N)    x, y (m, box centre), heading (rad), vx, vy (m/s, map frame)
``agents_valid``       (S, N)       bool
``agents_kind``        (N,)         AgentKind codes; ``agents_size`` (N, 2): length, width (m)
``info``               (K_i, S)     planner diagnostics, one row per key of ``meta.info_keys``;
                                    with a model: ``llm_cap`` (m/s, the cap held at each step)
                                    and ``llm_called`` (0/1)
``answers_step``       (K,)         planning step of each consultation of the model
``answers_speed``      (K,)         its speed in m/s, NaN when it gave no usable answer
``answers_raw``        (K,)         the reply text
=====================  ===========  ================================================================

The files are written atomically (temporary name, then rename) and only ever read by
``dualad plot`` and users: resuming a run reads results.csv alone, and a job that is run again
overwrites its file (a job that fails removes it).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

import dualad_cli
from dualad_cli.errors import DualadError
from dualad_cli.scenario.model import Scenario, Tracks
from dualad_cli.sim.state import EgoHistory, Mode, Rollout

FORMAT = "dualad_rollout"
FORMAT_VERSION = 1
#: The folder inside a results folder.
ROLLOUT_DIR = "rollouts"
#: ``--save-rollouts`` unset: save when the grid has at most this many jobs (a few hundred
#: files of some 30-150 kB each); a larger grid saves only when asked.
AUTO_MAX_JOBS = 300
_EGO_FIELDS = tuple(f.name for f in fields(EgoHistory))
_AGENT_STEP_FIELDS = ("x", "y", "heading", "vx", "vy")
#: zlib level of the archive members (1 = fastest).
COMPRESS_LEVEL = 1
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def should_save(flag: bool | None, jobs: int) -> bool:
    """``--save-rollouts`` / ``--no-save-rollouts``, or the size rule when neither is given."""
    return bool(flag) if flag is not None else jobs <= AUTO_MAX_JOBS


def rollout_path(out_dir: str | Path, key: Sequence[str]) -> Path:
    """``DIR/rollouts/<scenario>__<planner>__<llm>__<encoder>__<mode>-<hash>.npz``.

    Each key part is reduced to ``[A-Za-z0-9._-]`` (no separators, no leading dot, so a file
    never lands outside the folder) and a hash of the exact key keeps two keys that reduce
    to the same text apart.
    """
    parts = [_UNSAFE.sub("-", str(p)).strip(".-")[:60] or "x" for p in key]
    digest = hashlib.sha256("\x00".join(map(str, key)).encode("utf-8")).hexdigest()[:10]
    return Path(out_dir) / ROLLOUT_DIR / f"{'__'.join(parts)}-{digest}.npz"


def save_rollout(path: str | Path, rollout: Rollout, planner: object = None,
                 job: Mapping[str, object] | None = None) -> Path:
    """Write ``rollout`` (and the model answers of ``planner``, if it kept any) to ``path``."""
    path = Path(path)
    answers = list(getattr(planner, "answers", None) or [])
    info_keys = list(rollout.planner_info)
    meta = {
        **dict(job or {}),
        "rollout_planner": rollout.planner,
        "mode": rollout.mode.value,
        "agent_ids": list(rollout.agents.ids),
        "red_connectors": [list(r) for r in rollout.red_connectors],
        "info_keys": info_keys,
        "ego_fields": list(_EGO_FIELDS),
        "package_version": dualad_cli.__version__,
    }
    arrays: dict[str, np.ndarray] = {
        "format": np.array(FORMAT), "version": np.array(FORMAT_VERSION),
        "meta": np.array(json.dumps(meta, default=str)),
    }
    # Few archive members: each costs a header and a compressor of its own.
    ag = rollout.agents
    arrays["ego"] = np.stack([np.asarray(getattr(rollout.ego, f), dtype=float) for f in _EGO_FIELDS], 1)
    arrays["agents"] = np.stack([np.asarray(getattr(ag, f), dtype=float) for f in _AGENT_STEP_FIELDS])
    arrays["agents_valid"] = np.asarray(ag.valid)
    arrays["agents_kind"] = np.asarray(ag.kind)
    arrays["agents_size"] = np.stack([np.asarray(ag.length, dtype=float),
                                      np.asarray(ag.width, dtype=float)], 1)
    s_count = len(rollout.ego)
    arrays["info"] = (np.stack([np.asarray(rollout.planner_info[k], dtype=float) for k in info_keys])
                      if info_keys else np.zeros((0, s_count)))
    arrays["answers_step"] = np.array([a[0] for a in answers], dtype=np.int64)
    arrays["answers_speed"] = np.array([a[1] for a in answers], dtype=float)
    arrays["answers_raw"] = np.array([a[2] for a in answers], dtype=str)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(_npz_bytes(arrays))
    os.replace(tmp, path)
    return path


def _npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """An ``.npz`` archive as ``np.savez_compressed`` writes it, but deflated at level 1: a
    third of the CPU time for files some 20 % larger (saving must stay a small part of a job)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=COMPRESS_LEVEL) as zf:
        for name, arr in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


def discard(path: str | Path) -> None:
    """Remove a job's rollout file (a rerun that failed must not leave an earlier one)."""
    Path(path).unlink(missing_ok=True)


@dataclass(frozen=True)
class SavedRollout:
    """A rollout file as loaded: the job's ``meta``, the arrays (shapes in the module doc)."""

    meta: dict
    ego: EgoHistory
    agents: Tracks
    red_connectors: tuple[tuple[str, ...], ...]
    planner_info: dict[str, np.ndarray]
    answer_steps: np.ndarray
    answer_speeds: np.ndarray
    answer_texts: tuple[str, ...]

    @property
    def mode(self) -> Mode:
        return Mode(self.meta["mode"])

    def to_rollout(self, scenario: Scenario) -> Rollout:
        """The ``Rollout`` the metrics and pictures read, on the scenario it was driven on."""
        if scenario.id != self.meta.get("scenario_id", scenario.id):
            raise DualadError(f"rollout of scenario {self.meta.get('scenario_id')!r} given "
                              f"scenario {scenario.id!r}")
        return Rollout(scenario=scenario, planner=str(self.meta["rollout_planner"]),
                       mode=self.mode, ego=self.ego, agents=self.agents,
                       red_connectors=self.red_connectors, planner_info=dict(self.planner_info))


def load_rollout(path: str | Path) -> SavedRollout:
    """Read a rollout file; a file that is not one is a DualadError naming it."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise DualadError(f"{path}: no such rollout file") from None
    except (OSError, ValueError) as exc:
        raise DualadError(f"{path}: not a rollout file ({exc})") from None
    if str(data.get("format", "")) != FORMAT:
        raise DualadError(f"{path}: not a dualad rollout file (no 'format' = {FORMAT!r})")
    version = int(data["version"])
    if version != FORMAT_VERSION:
        raise DualadError(f"{path}: rollout format version {version} is not supported "
                          f"(this version reads {FORMAT_VERSION})")
    try:
        meta = json.loads(str(data["meta"]))
        ego_cols = data["ego"]
        ego = EgoHistory(*(np.ascontiguousarray(ego_cols[:, i]) for i in range(len(_EGO_FIELDS))))
        ag = data["agents"]
        agents = Tracks(ids=tuple(meta["agent_ids"]), kind=data["agents_kind"],
                        **{f: np.ascontiguousarray(ag[i]) for i, f in enumerate(_AGENT_STEP_FIELDS)},
                        length=np.ascontiguousarray(data["agents_size"][:, 0]),
                        width=np.ascontiguousarray(data["agents_size"][:, 1]),
                        valid=data["agents_valid"])
        info = {k: np.ascontiguousarray(data["info"][i]) for i, k in enumerate(meta["info_keys"])}
        red = tuple(tuple(r) for r in meta["red_connectors"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DualadError(f"{path}: damaged rollout file (missing or bad {exc})") from None
    return SavedRollout(meta, ego, agents, red, info, data["answers_step"],
                        data["answers_speed"], tuple(str(t) for t in data["answers_raw"]))


__all__ = ["FORMAT", "FORMAT_VERSION", "ROLLOUT_DIR", "AUTO_MAX_JOBS", "should_save",
           "rollout_path", "save_rollout", "discard", "SavedRollout", "load_rollout"]
