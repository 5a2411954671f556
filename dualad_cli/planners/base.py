"""The planner contract and the registry of planners by plain name.

A planner is built fresh for every job by its factory (it may keep state across steps: a route,
a lattice path) and is called once per 0.1 s step. Every planner honours ``speed_cap``: the speed
of its plan never exceeds it (the DualAD upper layer's cap, v = max(0, min(v_planner, cap))).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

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


PlannerFactory = Callable[[PlannerContext], Planner]

_REGISTRY: dict[str, PlannerFactory] = {}


def register(name: str) -> Callable[[PlannerFactory], PlannerFactory]:
    """Decorator: register a planner factory under a plain name (``idm``, ``log-replay``)."""

    def deco(factory: PlannerFactory) -> PlannerFactory:
        if name in _REGISTRY:
            raise ValueError(f"planner {name!r} registered twice")
        _REGISTRY[name] = factory
        return factory

    return deco


def planner_names() -> tuple[str, ...]:
    from dualad_cli import planners  # noqa: F401  (imports every planner module once)

    return tuple(_REGISTRY)


def build_planner(name: str, ctx: PlannerContext) -> Planner:
    from dualad_cli import planners  # noqa: F401

    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise DualadError(
            f"unknown planner {name!r}; registered planners: {', '.join(sorted(_REGISTRY))}"
        ) from None
    return factory(ctx)
