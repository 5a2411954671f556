"""Run configuration: frozen dataclasses, loaded from experiment YAML files and CLI flags.

An experiment file lists the job grid (planners x llms x encoders x modes over a scenario set)
and the settings every job shares (controller, and the upper layer's model, parser, prompt,
trigger, decoding and transport settings, or the paper preset). Unknown keys are errors: a
misspelt key would otherwise silently run the wrong experiment. Command-line flags override
the file, key by key.

Paths in an experiment file are relative to that file, so an experiment can be run from any
directory.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import yaml

from dualad_cli.errors import DualadError
from dualad_cli.sim.state import Mode

#: Ego controllers the simulator offers (nuPlan's two_stage_controller = "lqr").
CONTROLLERS = ("lqr", "perfect")
#: Where the jobs of a run execute (docs/scale.md).
EXECUTORS = ("local", "ray")
#: Text encoders of the DualAD upper layer: the paper's Frenet/phrase encoder, or raw state (ablation).
ENCODERS = ("paper", "raw")
#: Answer parsers: "faithful" = DualAD's bare float(), "robust" = regex + clamp.
PARSERS = ("faithful", "robust")
#: Language-model answer cache modes.
CACHE_MODES = ("use", "refresh", "off", "only")
#: The llm value meaning "the bare planner, no upper layer".
NO_LLM = "none"
#: The encoder column of a job without a language model (no encoder runs).
NO_ENCODER = "none"

_MODE_ALIASES = {"nr": Mode.NON_REACTIVE, "r": Mode.REACTIVE,
                 "nr-cls": Mode.NON_REACTIVE, "r-cls": Mode.REACTIVE}


def parse_mode(text: str, where: str = "--modes") -> Mode:
    """``nr`` / ``r`` (or ``nr-cls`` / ``r-cls``) -> Mode."""
    try:
        return _MODE_ALIASES[text.strip().lower()]
    except KeyError:
        raise DualadError(f"{where}: unknown mode {text!r}; expected one of nr, r") from None


def split_list(text: str | None) -> tuple[str, ...] | None:
    """``"idm, log-replay"`` -> ``("idm", "log-replay")``; None stays None (flag not given)."""
    if text is None:
        return None
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    return items


#: The value of a decoding setting (temperature, max_tokens, seed) that sends nothing, leaving it
#: to the provider, as the reference does (YAML ``null`` means the same).
PROVIDER_DEFAULT = "provider"


@dataclass(frozen=True, slots=True)
class ReasoningSettings:
    """Settings of the DualAD upper layer shared by every job with a language model.

    They are passed into ``dualad_cli.reasoning.advisor.ReasoningConfig``; the llm and encoder
    of a job are grid axes and live on the job, not here. None means "not given": the upper
    layer's own default applies (or the paper preset's, with ``paper``), and ``resolved()``
    gives the values a job actually uses, as run.yaml records them. Decoding settings may also
    be ``PROVIDER_DEFAULT`` (send nothing).
    """

    model: str | None = None
    parse: str | None = None
    prompt: str | None = None
    trigger: str | None = None
    temperature: float | str | None = None
    max_tokens: int | str | None = None
    seed: int | str | None = None
    #: DualAD: the language model is asked once per second = every 10 steps of 0.1 s.
    every_n_steps: int = 10
    #: ``ReasoningConfig.paper``: faithful parsing, provider-default sampling; explicit
    #: settings still win over the preset.
    paper: bool = False
    cache_mode: str = "use"
    cache_dir: str | None = None
    timeout_s: float | None = None
    max_concurrency: int | None = None
    requests_per_minute: float | None = None
    max_retries: int | None = None

    def resolved(self) -> dict[str, Any]:
        """The ``ReasoningConfig`` keyword arguments (all but llm and encoder) a job uses.

        Raises DualadError naming the setting when a value is out of range.
        """
        from dualad_cli.reasoning.advisor import ReasoningConfig

        given = {f: getattr(self, f) for f in _CONFIG_FIELDS if getattr(self, f) is not None}
        given["every_n_steps"] = self.every_n_steps
        given["cache_mode"] = self.cache_mode
        for k in _DECODING_FIELDS:
            if given.get(k) == PROVIDER_DEFAULT:
                given[k] = None
        # llm "rules" builds no client: constructing the config only validates the values.
        rc = ReasoningConfig.paper("rules", **given) if self.paper else ReasoningConfig("rules", **given)
        out = {f: getattr(rc, f) for f in _CONFIG_FIELDS}
        out["cache_dir"] = self.cache_dir  # None = the upper layer's default folder
        out.update(every_n_steps=rc.every_n_steps, cache_mode=rc.cache_mode)
        return out


#: ReasoningSettings fields passed to ReasoningConfig under the same name.
_CONFIG_FIELDS = ("model", "parse", "prompt", "trigger", "temperature", "max_tokens", "seed",
                  "timeout_s", "max_concurrency", "requests_per_minute", "max_retries")
_DECODING_FIELDS = ("temperature", "max_tokens", "seed")


@dataclass(frozen=True, slots=True)
class RunConfig:
    """Everything ``run_experiment`` needs. Empty ``scenarios`` = the embedded default suite;
    empty ``planners`` = every registered planner.

    ``out`` None means ``results/<timestamp>``; ``workers`` None means one per CPU.
    """

    scenarios: tuple[str, ...] = ()
    planners: tuple[str, ...] = ()
    llms: tuple[str, ...] = (NO_LLM,)
    encoders: tuple[str, ...] = ("paper",)
    modes: tuple[Mode, ...] = (Mode.NON_REACTIVE, Mode.REACTIVE)
    controller: str = "lqr"
    workers: int | None = None
    out: str | None = None
    reasoning: ReasoningSettings = field(default_factory=ReasoningSettings)
    #: Free text copied into run.yaml (what the experiment reproduces).
    description: str = ""
    #: Save every job's rollout under ``out/rollouts`` (``rollout_store``); None = only when the
    #: grid has at most ``rollout_store.AUTO_MAX_JOBS`` jobs. Never changes a score.
    save_rollouts: bool | None = None
    #: Where jobs run: ``local`` (in-process or a process pool) or ``ray`` (docs/scale.md).
    executor: str = "local"
    #: With ``executor="ray"``: None or ``local`` = start a private Ray instance on this
    #: machine, ``auto`` = join the running cluster, else a cluster address (``host:port``).
    ray_address: str | None = None
    #: ``I/N``: run only the jobs of shard I of N (``experiment.shards``); None = the grid.
    shard: str | None = None

    def __post_init__(self) -> None:
        # Accept lists and mode strings from callers; store tuples of Mode (hashable, frozen).
        for name in ("scenarios", "planners", "llms", "encoders"):
            object.__setattr__(self, name, tuple(str(v) for v in getattr(self, name)))
        object.__setattr__(self, "modes", tuple(
            m if isinstance(m, Mode) else parse_mode(str(m)) for m in self.modes))
        check_choice(self.controller, CONTROLLERS, "controller")
        check_choice(self.executor, EXECUTORS, "executor")
        if self.ray_address is not None and not self.ray_address.strip():
            raise DualadError("ray_address: empty; use local, auto or host:port")
        if self.shard is not None:
            from dualad_cli.experiment.shards import parse_shard

            object.__setattr__(self, "shard", str(parse_shard(self.shard, "shard")))
        for e in self.encoders:
            check_choice(e, ENCODERS, "encoder")
        if self.reasoning.parse is not None:
            check_choice(self.reasoning.parse, PARSERS, "parse")
        check_choice(self.reasoning.cache_mode, CACHE_MODES, "cache_mode")
        if self.workers is not None and self.workers < 1:
            raise DualadError(f"workers: must be >= 1, got {self.workers}")
        if not self.llms:
            raise DualadError("llms: the list is empty; use 'none' for the bare planners")
        # Hardening: credentials in a URL are refused before anything is recorded, and a
        # grid axis naming a value twice would run jobs twice into one row.
        from dualad_cli.reasoning.llm import check_base_url

        for spec in self.llms:
            check_base_url(spec)
        for name in ("planners", "llms", "encoders", "modes"):
            values = getattr(self, name)
            twice = sorted({str(getattr(v, "value", v)) for v in values if values.count(v) > 1})
            if twice:
                raise DualadError(f"{name}: {', '.join(twice)} listed more than once")
        if not self.modes:
            raise DualadError("modes: the list is empty; use nr, r or both")
        if self.reasoning.every_n_steps < 1:
            raise DualadError(f"every_n_steps: must be >= 1, got {self.reasoning.every_n_steps}")
        self.reasoning.resolved()  # every other reasoning value is checked where it is defined

    @property
    def resolved_workers(self) -> int:
        return self.workers if self.workers is not None else max(1, os.cpu_count() or 1)

    def variants(self) -> tuple[tuple[str, str], ...]:
        """The (llm, encoder) pairs of the grid. The bare planner has no encoder, so "none"
        appears once whatever the encoder list is."""
        out: list[tuple[str, str]] = []
        for llm in self.llms:
            pairs = [(NO_LLM, NO_ENCODER)] if llm == NO_LLM else [(llm, e) for e in self.encoders]
            for p in pairs:
                if p not in out:
                    out.append(p)
        return tuple(out)

    def fingerprint(self) -> dict[str, Any]:
        """The settings that change what a job computes. A resumed run must agree on these;
        the grid axes (scenarios, planners, llms, modes) may grow between invocations, and
        transport settings (timeouts, limits, cache folder) may change."""
        rs = self.reasoning.resolved()
        fp: dict[str, Any] = {"controller": self.controller}
        fp.update({key: rs[_REASONING_KEYS[key][0]] for key in FINGERPRINT_REASONING_KEYS})
        return fp

    def to_dict(self) -> dict[str, Any]:
        """Plain YAML-able form with the resolved model settings (as recorded in run.yaml)."""
        rs = self.reasoning.resolved()
        out: dict[str, Any] = {
            "description": self.description,
            "scenarios": list(self.scenarios),
            "planners": list(self.planners),
            "llms": list(self.llms),
            "encoders": list(self.encoders),
            "modes": [m.value for m in self.modes],
            "controller": self.controller,
            "workers": self.workers,
            "out": self.out,
            "paper_settings": self.reasoning.paper,
            "save_rollouts": self.save_rollouts,
            "executor": self.executor,
            "ray_address": self.ray_address,
            "shard": self.shard,
        }
        out.update({key: rs[field] for key, (field, _kind, _fp) in _REASONING_KEYS.items()
                    if key != "paper_settings"})
        return out

    def with_overrides(self, **overrides: Any) -> "RunConfig":
        """A copy with every override that is not None applied (CLI flags over the file).

        Keys are those of ``to_dict``; reasoning keys are routed to ``ReasoningSettings``.
        """
        top = {k: v for k, v in overrides.items() if v is not None and k in _TOP_KEYS}
        rs = {_REASONING_KEYS[k][0]: v for k, v in overrides.items()
              if v is not None and k in _REASONING_KEYS}
        unknown = set(overrides) - set(_TOP_KEYS) - set(_REASONING_KEYS)
        if unknown:
            raise DualadError(f"unknown setting(s): {', '.join(sorted(unknown))}")
        if "modes" in top:
            top["modes"] = tuple(m if isinstance(m, Mode) else parse_mode(m) for m in top["modes"])
        for k in ("scenarios", "planners", "llms", "encoders"):
            if k in top:
                top[k] = tuple(top[k])
        return replace(self, reasoning=replace(self.reasoning, **rs), **top)


_TOP_KEYS = ("description", "scenarios", "planners", "llms", "encoders", "modes", "controller",
             "workers", "out", "save_rollouts", "executor", "ray_address", "shard")
#: Experiment keys (and ``dualad run`` flags, with dashes) of the upper layer:
#: key -> (ReasoningSettings field, value kind, part of the run fingerprint).
#: Kinds: str, int, float, bool, and "decoding" (a number or ``provider``; YAML null = provider).
_REASONING_KEYS: dict[str, tuple[str, str, bool]] = {
    "llm_model": ("model", "str", True),
    "parse": ("parse", "str", True),
    "prompt": ("prompt", "str", True),
    "trigger": ("trigger", "str", True),
    "temperature": ("temperature", "decoding-float", True),
    "max_tokens": ("max_tokens", "decoding-int", True),
    "seed": ("seed", "decoding-int", True),
    "every_n_steps": ("every_n_steps", "int", True),
    "paper_settings": ("paper", "bool", False),  # its effect is in parse/temperature/seed
    "cache_mode": ("cache_mode", "str", False),
    "cache_dir": ("cache_dir", "str", False),
    "timeout_s": ("timeout_s", "float", False),
    "max_concurrency": ("max_concurrency", "int", False),
    "requests_per_minute": ("requests_per_minute", "float", False),
    "max_retries": ("max_retries", "int", False),
}
FINGERPRINT_REASONING_KEYS = tuple(k for k, (_f, _k, fp) in _REASONING_KEYS.items() if fp)
REASONING_KEYS = tuple(_REASONING_KEYS)
ALLOWED_KEYS = frozenset(_TOP_KEYS) | frozenset(_REASONING_KEYS)


def default_parse() -> str | None:
    """The answer parser the upper layer uses when none is chosen (None while unavailable)."""
    try:
        from dualad_cli.reasoning.advisor import ReasoningConfig
    except ImportError:
        return None
    return str(ReasoningConfig().parse)


def coerce_setting(key: str, value: Any, kind: str, where: str) -> Any:
    """Check one setting's type (YAML value or flag text) and return it; errors name ``where``."""
    if kind.startswith("decoding"):
        if isinstance(value, str) and value.strip().lower() in (PROVIDER_DEFAULT, "none", "null"):
            return PROVIDER_DEFAULT
        kind = kind.split("-", 1)[1]
    if kind == "str":
        if not isinstance(value, str):
            raise DualadError(f"{where}: {key}: expected a string, got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise DualadError(f"{where}: {key}: expected true or false, got {value!r}")
        return value
    if isinstance(value, str):  # a flag's text
        try:
            value = int(value) if kind == "int" else float(value)
        except ValueError:
            pass
    ok = (isinstance(value, int) if kind == "int" else isinstance(value, (int, float)))
    if isinstance(value, bool) or not ok:
        extra = f" or {PROVIDER_DEFAULT}" if key in _DECODING_FIELDS else ""
        noun = "an integer" if kind == "int" else "a number"
        raise DualadError(f"{where}: {key}: expected {noun}{extra}, got {value!r}")
    return float(value) if kind == "float" else value


def check_choice(value: str, choices: tuple[str, ...], name: str) -> None:
    if value not in choices:
        raise DualadError(f"{name}: {value!r} is not one of {', '.join(choices)}")


def _as_list(value: Any, key: str, where: str) -> list[str]:
    """A YAML value that may be one string, a comma list or a YAML list."""
    if isinstance(value, str):
        return list(split_list(value) or ())
    if isinstance(value, list) and all(isinstance(v, (str, int, float)) for v in value):
        return [str(v) for v in value]
    raise DualadError(f"{where}: {key}: expected a list of strings, got {type(value).__name__}")


def config_from_mapping(data: Mapping[str, Any], where: str, base_dir: Path | None = None) -> RunConfig:
    """Build a RunConfig from a parsed experiment mapping; ``where`` names the file in errors.

    Scenario paths and ``out`` / ``cache_dir`` are resolved against ``base_dir`` when relative.
    """
    unknown = sorted(set(data) - ALLOWED_KEYS)
    if unknown:
        raise DualadError(
            f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(ALLOWED_KEYS))}"
        )

    def rel(p: str) -> str:
        if base_dir is None or os.path.isabs(p):
            return p
        return str((base_dir / p).resolve())

    kw: dict[str, Any] = {}
    for key in ("scenarios", "planners", "llms", "encoders", "modes"):
        if key in data and data[key] is not None:
            kw[key] = _as_list(data[key], key, where)
    if "scenarios" in kw:
        kw["scenarios"] = [rel(p) for p in kw["scenarios"]]
    if "modes" in kw:
        kw["modes"] = [parse_mode(m, f"{where}: modes") for m in kw["modes"]]
    kinds = {"controller": "str", "description": "str", "out": "str", "workers": "int",
             "save_rollouts": "bool", "executor": "str", "ray_address": "str", "shard": "str",
             **{k: kind for k, (_f, kind, _fp) in _REASONING_KEYS.items()}}
    for key, kind in kinds.items():
        if key not in data:
            continue
        if data[key] is None:
            if kind.startswith("decoding"):
                kw[key] = PROVIDER_DEFAULT  # null = send nothing, as the reference
            continue
        kw[key] = coerce_setting(key, data[key], kind, where)
    for key in ("out", "cache_dir"):
        if key in kw:
            kw[key] = rel(kw[key])
    try:
        return RunConfig().with_overrides(**kw)
    except DualadError as exc:
        raise DualadError(f"{where}: {exc}") from None


#: Largest experiment or set file read (bytes): a set of 10,000 scenarios is ~1 MB.
MAX_YAML_BYTES = 4 * 1024 * 1024


class _NoAliasLoader(yaml.SafeLoader):
    """YAML's safe loader without anchors and aliases.

    An alias is a reference, so ten lines of nested aliases ("billion laughs") describe a
    document of 10^9 strings that any code walking it never finishes; experiment and set files
    have no use for them, so they are refused where they appear.
    """

    def compose_node(self, parent, index):  # noqa: D401  (PyYAML hook)
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases (*name) are not allowed in dualad files", event.start_mark)
        return super().compose_node(parent, index)


def read_yaml(path: Path, what: str) -> Any:
    """The parsed YAML document at ``path``; a missing file or a syntax error is a DualadError
    naming the file (and the line), ``what`` says which kind of file was expected.

    Bounded: at most ``MAX_YAML_BYTES``, no aliases, no nesting deeper than Python can walk;
    only regular files are read (a FIFO would block)."""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise DualadError(f"{path}: not a regular file")
        if st.st_size > MAX_YAML_BYTES:
            raise DualadError(f"{path}: {st.st_size} bytes; a {what} may hold at most "
                              f"{MAX_YAML_BYTES} bytes")
        text = Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise DualadError(f"{path}: no such {what}") from None
    except UnicodeDecodeError as exc:
        raise DualadError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except IsADirectoryError:
        raise DualadError(f"{path}: is a directory, not a {what}") from None
    except OSError as exc:
        raise DualadError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        return yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506  (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        place = f"line {mark.line + 1}" if mark is not None else "?"
        raise DualadError(f"{path}: {place}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    except RecursionError:
        raise DualadError(f"{path}: nested too deeply") from None


#: Keys only a run record (``DIR/run.yaml``) holds: what the run saw, not what it was asked.
RUN_RECORD_KEYS = frozenset({"fingerprint", "scenario_files", "suite_version", "package_version",
                             "python_version", "sets", "rollouts_saved", "merged_from"})
#: How a run record names the built-in suite among its scenario sources.
DEFAULT_SUITE_SOURCE = "<default suite"


def config_from_run_record(data: Mapping[str, Any], path: Path) -> RunConfig:
    """The RunConfig that replays the run recorded in ``path`` (a results folder's run.yaml).

    Paths in a run record are as the run was given them (relative ones to the directory it was
    started in), so they are used as they are; the results folder defaults to the one holding
    the record, so a replay resumes it. The rebuilt settings must give the recorded
    fingerprint: a record edited into another experiment is refused.
    """
    where = str(path)
    body = {k: v for k, v in data.items() if k not in RUN_RECORD_KEYS}
    sources = body.get("scenarios") or []
    if isinstance(sources, list):
        body["scenarios"] = [s for s in sources if not str(s).startswith(DEFAULT_SUITE_SOURCE)]
    body["out"] = str(path.parent)
    cfg = config_from_mapping(body, where, base_dir=None)
    stored = data.get("fingerprint")
    if isinstance(stored, dict):
        now = cfg.fingerprint()
        diffs = [f"{k}: recorded {stored[k]!r}, rebuilt {v!r}" for k, v in now.items()
                 if k in stored and stored[k] != v]
        if diffs:
            raise DualadError(f"{where}: fingerprint: the settings of this run record do not "
                              f"give its fingerprint ({'; '.join(diffs)})")
    return cfg


def load_experiment(path: str | Path) -> RunConfig:
    """Read an experiment YAML file into a RunConfig (unknown keys are errors). A run record
    (``DIR/run.yaml``, recognised by its ``fingerprint``) replays that run."""
    p = Path(path)
    data = read_yaml(p, "experiment file")
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise DualadError(f"{p}: top level: expected a mapping of settings")
    if "fingerprint" in data:
        return config_from_run_record(data, p)
    return config_from_mapping(data, str(p), base_dir=p.resolve().parent)
