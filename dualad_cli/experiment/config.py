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
from dualad_cli.experiment.settings import setting, settings_of
from dualad_cli.reasoning.providers import provider_choices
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
    be ``PROVIDER_DEFAULT`` (send nothing). Each field's metadata (``experiment.settings``)
    gives its experiment key, ``dualad run`` option, help and fingerprint membership.
    """

    model: str | None = setting(None, kind="str", key="llm_model", fingerprint=True,
                                cache_key=True, help="Model name passed to the provider.")
    parse: str | None = setting(None, kind="str", choices=PARSERS, fingerprint=True,
                                help="Answer parser: faithful (DualAD's float()) or robust.")
    prompt: str | None = setting(
        None, kind="str", fingerprint=True, cache_key=True,
        help="Question to the model: faithful (a bare number) or structured (JSON with a reason).")
    trigger: str | None = setting(
        None, kind="str", fingerprint=True,
        help="When to ask: always (every --every-n-steps) or danger (only with an agent in conflict).")
    temperature: float | str | None = setting(
        None, kind="decoding-float", fingerprint=True, cache_key=True,
        help=f"Sampling temperature, or '{PROVIDER_DEFAULT}' to send none.")
    max_tokens: int | str | None = setting(
        None, kind="decoding-int", unit="tokens", fingerprint=True, cache_key=True,
        default_text="none sent", help=f"Answer length limit in tokens, or '{PROVIDER_DEFAULT}'.")
    seed: int | str | None = setting(
        None, kind="decoding-int", fingerprint=True, cache_key=True,
        help=f"Sampling seed, or '{PROVIDER_DEFAULT}' to send none.")
    #: DualAD: the language model is asked once per second = every 10 steps of 0.1 s.
    every_n_steps: int = setting(10, kind="int", unit="planning steps", fingerprint=True,
                                 help="Ask the model every N planning steps (10 = 1 Hz).")
    #: ``ReasoningConfig.paper``: faithful parsing, provider-default sampling; explicit
    #: settings still win over the preset. Not in the fingerprint: its effect is in
    #: parse / temperature / seed.
    paper: bool = setting(False, kind="bool", key="paper_settings",
                          help="The paper's set-up: faithful parsing, provider-default "
                               "temperature and seed (explicit flags still win).")
    cache_mode: str = setting("use", kind="str", choices=CACHE_MODES,
                              help="LLM answer cache: use, refresh, off, only.")
    cache_dir: str | None = setting(None, kind="str", path=True, default_text="the user cache folder",
                                    help="LLM answer cache folder.")
    timeout_s: float | None = setting(None, kind="float", unit="s", flag=("--timeout",),
                                      help="Seconds per model request.")
    max_concurrency: int | None = setting(
        None, kind="int", help="Model requests in flight at once, across workers.")
    requests_per_minute: float | None = setting(
        None, kind="float", default_text="unlimited",
        help="Model requests per minute, across workers.")
    max_retries: int | None = setting(None, kind="int", help="Retries of a failed model request.")

    def resolved(self) -> dict[str, Any]:
        """The ``ReasoningConfig`` keyword arguments (all but llm and encoder) a job uses.

        Raises DualadError naming the setting when a value is out of range.
        """
        # Imported here: the upper layer imports every planner, which the run's
        # configuration (and a pool worker starting up) must not wait for.
        from dualad_cli.reasoning.advisor import ReasoningConfig

        given = {e.name: getattr(self, e.name) for e in _REASONING
                 if getattr(self, e.name) is not None and e.name != "paper"}
        for e in _REASONING:
            if e.meta.kind.startswith("decoding") and given.get(e.name) == PROVIDER_DEFAULT:
                given[e.name] = None
        given.pop("cache_dir", None)  # the folder is not the config's to resolve
        # llm "rules" builds no client: constructing the config only validates the values.
        rc = ReasoningConfig.paper("rules", **given) if self.paper else ReasoningConfig("rules", **given)
        out = {e.name: getattr(rc, e.name) for e in _REASONING if e.name not in ("paper", "cache_dir")}
        out["cache_dir"] = self.cache_dir  # None = the upper layer's default folder
        return out


@dataclass(frozen=True, slots=True)
class RunConfig:
    """Everything ``run_experiment`` needs. Empty ``scenarios`` = the embedded default suite;
    empty ``planners`` = every registered planner.

    ``out`` None means ``results/<timestamp>``; ``workers`` None means one per CPU. Each
    field's metadata (``experiment.settings``) gives its experiment key, ``dualad run``
    option, help and fingerprint membership; ``reasoning`` is the upper layer's own config.
    """

    #: Free text copied into run.yaml (what the experiment reproduces).
    description: str = setting("", kind="str", cli=False,
                               help="What the experiment reproduces (copied into run.yaml).")
    scenarios: tuple[str, ...] = setting(
        (), kind="paths", flag=("--scenarios", "-s"), path=True, default_text="the built-in suite",
        help="Scenario file, folder or set file (*.yaml); repeat for several.")
    planners: tuple[str, ...] = setting(
        (), kind="list", default_text="all registered",
        help="Comma list of planners or planner specs such as idm:extend_route=true "
             "(docs/planners.md).")
    llms: tuple[str, ...] = setting(
        (NO_LLM,), kind="list", flag=("--llm",),
        help=f"Comma list of language models: {provider_choices()}.")
    encoders: tuple[str, ...] = setting(
        ("paper",), kind="list", flag=("--encoder",),
        help="Comma list of scene encoders: paper, raw (ablation).")
    modes: tuple[Mode, ...] = setting(
        (Mode.NON_REACTIVE, Mode.REACTIVE), kind="list",
        help="Comma list of modes: nr (NR-CLS), r (R-CLS).")
    controller: str = setting("lqr", kind="str", choices=CONTROLLERS, fingerprint=True,
                              help="Ego controller: lqr (nuPlan's two-stage) or perfect.")
    workers: int | None = setting(None, kind="int", default_text="one per CPU",
                                  help="Worker processes (with --executor ray and a local "
                                       "instance: its CPUs).")
    out: str | None = setting(None, kind="str", path=True, default_text="results/<timestamp>",
                              help="Results folder; an existing one is resumed.")
    #: Save every job's rollout under ``out/rollouts`` (``rollout_store``); None = only when the
    #: grid has at most ``rollout_store.AUTO_MAX_JOBS`` jobs. Never changes a score.
    save_rollouts: bool | None = setting(
        None, kind="bool", default_text="on for grids of at most 300 jobs, off beyond",
        help="Save each job's rollout under DIR/rollouts (for `dualad plot`).")
    executor: str = setting("local", kind="str", choices=EXECUTORS,
                            help="Where jobs run: local (a process pool) or ray (docs/scale.md).")
    ray_address: str | None = setting(
        None, kind="str", default_text="local",
        help="With --executor ray: local (a private instance on this machine), auto (the "
             "running cluster) or host:port.")
    shard: str | None = setting(
        None, kind="str", default_text="the whole grid",
        help="Run only shard I of N of the grid (I/N, e.g. 2/3); combine the folders with "
             "dualad merge.")
    reasoning: ReasoningSettings = field(default_factory=ReasoningSettings)

    def __post_init__(self) -> None:
        # Accept lists and mode strings from callers; store tuples of Mode (hashable, frozen).
        for name in ("scenarios", "planners", "llms", "encoders"):
            object.__setattr__(self, name, tuple(str(v) for v in getattr(self, name)))
        object.__setattr__(self, "modes", tuple(
            m if isinstance(m, Mode) else parse_mode(str(m)) for m in self.modes))
        for e in _RUN:
            if e.meta.choices:
                check_choice(getattr(self, e.name), e.meta.choices, e.key)
        for enc in self.encoders:
            check_choice(enc, ENCODERS, "encoder")
        for e in _REASONING:
            value = getattr(self.reasoning, e.name)
            if e.meta.choices and value is not None:
                check_choice(value, e.meta.choices, e.key)
        if self.workers is not None and self.workers < 1:
            raise DualadError(f"workers: must be >= 1, got {self.workers}")
        if self.ray_address is not None and not self.ray_address.strip():
            raise DualadError("ray_address: empty; use local, auto or host:port")
        if self.shard is not None:
            from dualad_cli.experiment.shards import parse_shard

            object.__setattr__(self, "shard", str(parse_shard(self.shard, "shard")))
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
        """The settings that change what a job computes (``fingerprint=True`` in their
        metadata). A resumed run must agree on these; the grid axes (scenarios, planners, llms,
        modes) may grow between invocations, and transport settings (timeouts, limits, cache
        folder) may change."""
        rs = self.reasoning.resolved()
        fp: dict[str, Any] = {e.key: _plain(getattr(self, e.name)) for e in _RUN if e.meta.fingerprint}
        fp.update({e.key: rs[e.name] for e in _REASONING if e.meta.fingerprint})
        return fp

    def to_dict(self) -> dict[str, Any]:
        """Plain YAML-able form with the resolved model settings (as recorded in run.yaml):
        every setting under its key."""
        rs = self.reasoning.resolved()
        out: dict[str, Any] = {e.key: _plain(getattr(self, e.name)) for e in _RUN}
        out.update({e.key: self.reasoning.paper if e.name == "paper" else rs[e.name]
                    for e in _REASONING})
        return out

    def with_overrides(self, **overrides: Any) -> "RunConfig":
        """A copy with every override that is not None applied (CLI flags over the file).

        Keys are those of ``to_dict``; reasoning keys are routed to ``ReasoningSettings``.
        """
        top = {_RUN_BY_KEY[k].name: v for k, v in overrides.items() if v is not None and k in _RUN_BY_KEY}
        rs = {_REASONING_BY_KEY[k].name: v for k, v in overrides.items()
              if v is not None and k in _REASONING_BY_KEY}
        unknown = set(overrides) - set(_RUN_BY_KEY) - set(_REASONING_BY_KEY)
        if unknown:
            raise DualadError(f"unknown setting(s): {', '.join(sorted(unknown))}")
        if "modes" in top:
            top["modes"] = tuple(m if isinstance(m, Mode) else parse_mode(m) for m in top["modes"])
        for e in _RUN:
            if e.meta.kind in ("list", "paths") and e.name in top:
                top[e.name] = tuple(top[e.name])
        return replace(self, reasoning=replace(self.reasoning, **rs), **top)


def _plain(value: Any) -> Any:
    """A setting's value as YAML holds it: tuples as lists, modes by their value."""
    if isinstance(value, tuple):
        return [getattr(v, "value", v) for v in value]
    return value


#: The settings of each concern (``experiment.settings``), by field order and by key.
_RUN = settings_of(RunConfig)
_REASONING = settings_of(ReasoningSettings)
_RUN_BY_KEY = {e.key: e for e in _RUN}
_REASONING_BY_KEY = {e.key: e for e in _REASONING}
#: Every setting, run settings first: what an experiment file may set, what run.yaml records.
SETTINGS = _RUN + _REASONING
FINGERPRINT_REASONING_KEYS = tuple(e.key for e in _REASONING if e.meta.fingerprint)
REASONING_KEYS = tuple(_REASONING_BY_KEY)
ALLOWED_KEYS = frozenset(_RUN_BY_KEY) | frozenset(_REASONING_BY_KEY)


def coerce_setting(key: str, value: Any, kind: str, where: str) -> Any:
    """Check one setting's type (YAML value or flag text) and return it; errors name ``where``."""
    decoding = kind.startswith("decoding")
    if decoding:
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
        extra = f" or {PROVIDER_DEFAULT}" if decoding else ""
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
    for e in SETTINGS:
        key, kind = e.key, e.meta.kind
        if key not in data:
            continue
        if data[key] is None:
            if kind.startswith("decoding"):
                kw[key] = PROVIDER_DEFAULT  # null = send nothing, as the reference
            continue
        if kind in ("list", "paths"):
            kw[key] = _as_list(data[key], key, where)
            if key == "modes":
                kw[key] = [parse_mode(m, f"{where}: modes") for m in kw[key]]
        else:
            kw[key] = coerce_setting(key, data[key], kind, where)
        if e.meta.path:
            kw[key] = [rel(p) for p in kw[key]] if kind == "paths" else rel(kw[key])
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
                             "python_version", "sets", "rollouts_saved", "merged_from",
                             "default_suite"})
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
