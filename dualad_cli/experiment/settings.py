"""One source per setting: each user setting is one field of the frozen config of its concern,
and that field's metadata says everything else about it.

The concerns: ``RunConfig`` (the job grid and the run: scenarios, planners, modes, controller,
workers, output) and ``ReasoningSettings`` (the DualAD upper layer: model, parser, prompt,
decoding, cache and transport), both in ``experiment/config.py``. From the fields and their
``Setting`` metadata derive:

- the keys of an experiment file (``key``; unknown keys are errors) and their value checks;
- the options of ``dualad run`` (``flag``, ``help``, the default shown in the help);
- ``run.yaml`` (``RunConfig.to_dict``: every setting under its key, resolved values);
- the run fingerprint (``fingerprint=True``: settings that change what a job computes, so a
  resumed run must agree on them);
- documentation of the model-answer cache key (``cache_key=True``: the setting is part of the
  request whose answer is cached, ``reasoning/cache.py``; such a setting is always in the
  fingerprint as well, a test checks it).

How to add a setting
--------------------
1. Add the field to the config of its concern with ``setting(...)`` as its default, e.g. in
   ``RunConfig``::

       executor: str = setting("local", kind="str", choices=("local", "ray"),
                               help="Where jobs run: local (a process pool) or ray.")

   That is the experiment key ``executor``, the option ``dualad run --executor``, its line in
   run.yaml and, with ``fingerprint=True``, its part of the fingerprint. Check the value in the
   config's ``__post_init__`` when it has a range (``choices`` are checked for you).
2. Use it where it acts (``cfg.executor``).
3. A model setting that the upper layer consumes is also a field of ``ReasoningConfig``
   (``reasoning/advisor.py``, under the same name, with the default the upper layer uses):
   ``ReasoningSettings.resolved()`` hands every field the two share to it, and the help of
   ``dualad run`` shows that default.

Kinds: ``str``, ``int``, ``float``, ``bool`` (a ``--x/--no-x`` flag), ``list`` (a comma list
or a YAML list), ``paths`` (a repeatable option or a YAML list), ``decoding-int`` /
``decoding-float`` (a number or ``provider`` = send nothing; YAML null means the same).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields
from typing import Any

#: The key of the ``dataclasses.field`` metadata that holds a ``Setting``.
SETTING = "setting"
KINDS = ("str", "int", "float", "bool", "list", "paths", "decoding-int", "decoding-float")


@dataclass(frozen=True, slots=True)
class Setting:
    """What a config field is to the user. Empty ``key`` / ``flag`` = derived from the name."""

    kind: str
    help: str
    #: Experiment-file and run.yaml key (default: the field name).
    key: str = ""
    #: ``dualad run`` option declarations (default: ``--key`` with dashes; ``--x/--no-x`` for a
    #: bool); ``cli=False`` = the setting has no option (experiment files only).
    flag: tuple[str, ...] = ()
    cli: bool = True
    unit: str = ""
    #: Allowed values (checked when the config is built).
    choices: tuple[str, ...] = ()
    #: Part of the run fingerprint / of the model-answer cache key (see the module docstring).
    fingerprint: bool = False
    cache_key: bool = False
    #: A path; relative ones in an experiment file are relative to the file.
    path: bool = False
    #: How the help names a default that the field itself leaves open (None / empty).
    default_text: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"setting kind {self.kind!r}: use one of {', '.join(KINDS)}")
        if self.cache_key and not self.fingerprint:
            raise ValueError("a setting in the cache key changes answers: put it in the fingerprint")


def setting(default: Any = MISSING, *, default_factory: Any = MISSING, **meta: Any) -> Any:
    """A dataclass field carrying its ``Setting`` (keyword arguments: ``Setting``'s fields)."""
    return field(default=default, default_factory=default_factory, metadata={SETTING: Setting(**meta)})


@dataclass(frozen=True, slots=True)
class Entry:
    """One setting of a config class: its field name, its key, its metadata, its default."""

    name: str
    key: str
    meta: Setting
    default: Any

    @property
    def flags(self) -> tuple[str, ...]:
        if self.meta.flag:
            return self.meta.flag
        dashed = self.key.replace("_", "-")
        return (f"--{dashed}/--no-{dashed}",) if self.meta.kind == "bool" else (f"--{dashed}",)


def settings_of(cls: type) -> tuple[Entry, ...]:
    """The settings of a config class, in field order (fields without metadata are not
    settings: a nested config, say)."""
    out = []
    for f in fields(cls):
        meta = f.metadata.get(SETTING)
        if meta is None:
            continue
        default = f.default if f.default is not MISSING else (
            f.default_factory() if f.default_factory is not MISSING else None)
        out.append(Entry(f.name, meta.key or f.name, meta, default))
    return tuple(out)
