"""The planner contract and the registry of planners by plain name.

A planner is built fresh for every job by its factory (it may keep state across steps: a route,
a lattice path) and is called once per 0.1 s step. Every planner honours ``speed_cap``: the speed
of its plan never exceeds it (the DualAD upper layer's cap, v = max(0, min(v_planner, cap))).

A planner may declare named options (a frozen dataclass of bool / str fields, each with a
``help`` in its metadata). They are chosen with a planner spec, ``name:key=value:key=value``
(``idm:extend_route=true``), wherever a planner name is accepted (experiment file, ``--planners``).
The canonical spec (options sorted, defaults left out) is the planner's name in the rollout and
the ``planner`` column of the results, so each variant is its own job and names itself.
"""

from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Scenario
from dualad_cli.sim.state import Observation, Trajectory


class Planner(Protocol):
    name: str

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        """Plan from the current observation; at least 8 s ahead at <= 0.5 s spacing."""
        ...

    def reference_path(self) -> np.ndarray | None:
        """The path the planner currently follows, (P, 3) x, y, heading, or None.

        The DualAD text encoder expresses agents in Frenet coordinates along it.
        """
        ...


@dataclass(frozen=True, slots=True)
class PlannerContext:
    """What a planner may know at initialisation (nuPlan's PlannerInitialization).

    ``scenario`` is there for the map, route, mission goal and vehicle parameters. Only
    ``log-replay`` (the expert by definition) may read the logged future.
    """

    scenario: Scenario
    map_index: MapIndex


PlannerFactory = Callable[..., Planner]

_REGISTRY: dict[str, PlannerFactory] = {}
#: Planner name -> its options dataclass (planners without options are absent).
_OPTIONS: dict[str, type] = {}

_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


def register(name: str, options: type | None = None) -> Callable[[PlannerFactory], PlannerFactory]:
    """Decorator: register a planner factory under a plain name (``idm``, ``log-replay``).

    With ``options`` (a frozen dataclass), the factory is called as ``factory(ctx, opts)``."""

    def deco(factory: PlannerFactory) -> PlannerFactory:
        if name in _REGISTRY:
            raise ValueError(f"planner {name!r} registered twice")
        _REGISTRY[name] = factory
        if options is not None:
            _OPTIONS[name] = options
        return factory

    return deco


def planner_names() -> tuple[str, ...]:
    from dualad_cli import planners  # noqa: F401  (imports every planner module once)

    return tuple(_REGISTRY)


def _option_value(spec: str, field: dataclasses.Field, raw: str) -> Any:
    choices = field.metadata.get("choices")
    if field.type in (bool, "bool"):
        low = raw.strip().lower()
        if low in _TRUE:
            return True
        if low in _FALSE:
            return False
        raise DualadError(f"planner {spec!r}: option {field.name} takes true or false, got {raw!r}")
    if choices and raw not in choices:
        raise DualadError(f"planner {spec!r}: option {field.name} takes one of "
                          f"{', '.join(choices)}, got {raw!r}")
    return raw


def parse_planner_spec(spec: str) -> tuple[str, Any]:
    """``name[:key=value]...`` -> (registered name, options dataclass or None).

    Unknown planners, unknown options and bad values are a ``DualadError`` naming the spec."""
    planner_names()
    name, *parts = spec.strip().split(":")
    if name not in _REGISTRY:
        raise DualadError(
            f"unknown planner {name!r}; registered planners: {', '.join(sorted(_REGISTRY))}"
        )
    cls = _OPTIONS.get(name)
    if cls is None:
        if parts:
            raise DualadError(f"planner {spec!r}: {name} has no options")
        return name, None
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for part in parts:
        key, eq, raw = part.partition("=")
        key = key.strip()
        if key not in fields:
            raise DualadError(f"planner {spec!r}: unknown option {key!r}; {name} options: "
                              f"{', '.join(fields)}")
        if not eq:
            raise DualadError(f"planner {spec!r}: option {key} needs a value ({key}=...)")
        values[key] = _option_value(spec, fields[key], raw.strip())
    return name, cls(**values)


def canonical_planner_spec(spec: str) -> str:
    """The spec with options in declaration order, defaults left out (``idm`` for all defaults)."""
    name, opts = parse_planner_spec(spec)
    if opts is None:
        return name
    default = type(opts)()
    parts = [f"{f.name}={str(v).lower() if isinstance(v, bool) else v}"
             for f in dataclasses.fields(opts)
             if (v := getattr(opts, f.name)) != getattr(default, f.name)]
    return ":".join([name, *parts])


def planner_options_help() -> dict[str, dict[str, str]]:
    """Planner name -> option -> help line (default and choices included), for docs and --help."""
    planner_names()
    out: dict[str, dict[str, str]] = {}
    for name, cls in _OPTIONS.items():
        out[name] = {f.name: f"{f.metadata.get('help', '')} (default {f.default})"
                     for f in dataclasses.fields(cls)}
    return out


def build_planner(spec: str, ctx: PlannerContext) -> Planner:
    """Build the planner a spec names; its ``name`` is the canonical spec."""
    name, opts = parse_planner_spec(spec)
    factory = _REGISTRY[name]
    planner = factory(ctx) if opts is None else factory(ctx, opts)
    if opts is not None:
        planner.name = canonical_planner_spec(spec)
    return planner
