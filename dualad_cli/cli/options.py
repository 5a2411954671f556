"""The options of ``dualad run`` that set a setting, derived from the settings themselves.

Every field of ``RunConfig`` and ``ReasoningSettings`` with ``Setting`` metadata
(``experiment.settings``) becomes one option: its declarations, type, help and the default the
help names all come from there, so adding a setting adds its option. ``overrides`` turns the
parsed option values back into ``RunConfig.with_overrides`` keywords (None = not given).
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Mapping, Optional

import typer

from dualad_cli.experiment.config import SETTINGS, RunConfig, coerce_setting, split_list
from dualad_cli.experiment.settings import Entry


def _annotation(e: Entry) -> Any:
    kind = e.meta.kind
    if kind == "paths":
        return Optional[list[str]]
    if kind == "str" and e.meta.path:
        return Optional[Path]
    return Optional[{"int": int, "float": float, "bool": bool}.get(kind, str)]


def _default_text(e: Entry, value: Any) -> str:
    """How the help names a setting's default: its ``default_text``, else the value a run
    uses when the option is left out (``RunConfig().to_dict()``, model settings resolved by
    the upper layer), else nothing."""
    if e.meta.default_text:
        return e.meta.default_text
    if value is None or value == "" or value == [] or isinstance(value, bool):
        return ""
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _help(e: Entry, defaults: Mapping[str, Any]) -> str:
    text = _default_text(e, defaults.get(e.key))
    return f"{e.meta.help} (default: {text})" if text else e.meta.help


def setting_parameters() -> list[inspect.Parameter]:
    """One keyword parameter per setting with a ``dualad run`` option, as typer reads them."""
    defaults = RunConfig().to_dict()
    return [inspect.Parameter(e.key, inspect.Parameter.KEYWORD_ONLY, annotation=_annotation(e),
                              default=typer.Option(None, *e.flags, help=_help(e, defaults)))
            for e in SETTINGS if e.meta.cli]


def overrides(values: Mapping[str, Any]) -> dict[str, Any]:
    """``RunConfig.with_overrides`` keywords from the parsed options (by setting key)."""
    out: dict[str, Any] = {}
    for e in SETTINGS:
        if not e.meta.cli:
            continue
        value = values.get(e.key)
        flag = e.flags[0]
        if value is None:
            out[e.key] = None
        elif e.meta.kind == "paths":
            out[e.key] = list(value) or None
        elif e.meta.kind == "list":
            items = split_list(value)
            if not items:
                raise typer.BadParameter("names nothing (leave the option out for the default)",
                                         param_hint=flag)
            out[e.key] = items
        elif e.meta.kind.startswith("decoding"):
            out[e.key] = coerce_setting(e.key, value, e.meta.kind, flag)
        elif isinstance(value, Path):
            out[e.key] = str(value)
        else:
            out[e.key] = value
    return out
