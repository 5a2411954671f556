"""A deterministic reference advisor: no language model, the same agents, the same cap.

It reads the agents the encoder selected (Frenet offsets along the planner's path) and suggests
the highest speed in [0, 15] m/s that keeps, to every agent in potential conflict with the ego's
path, both

- a safe gap: the ego could still stop behind where that agent would stop, after a headway,
  with a comfortable deceleration (v*tau + v^2/2b <= gap - g0 + v_a^2/2b), and
- a safe time to collision: (gap - g0) / (v - v_a) >= ttc_min.

It goes through the same cadence, cap and accounting as a model, so comparing it with a model
separates the gain of the cap mechanism itself from the gain of the model's reasoning.

"Potential conflict" (also the danger trigger) = ahead of the ego and either overlapping the
ego's corridor along the path now, or moving towards it and entering it within the horizon.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dualad_cli.reasoning.encoder import SelectedAgents
from dualad_cli.reasoning.llm import Advice
from dualad_cli.reasoning.prompt import SPEED_MAX, SPEED_MIN


@dataclass(frozen=True, slots=True)
class RulesConfig:
    """Constants of the conflict test and of the safe speed, with their source."""

    #: DualAD prompt: the suggested speed lies in [0, 15] m/s.
    v_max: float = SPEED_MAX
    #: DualAD IDM: min_gap_to_lead_agent (m).
    min_gap: float = 1.0
    #: DualAD IDM: headway_time (s).
    headway: float = 1.5
    #: DualAD IDM: decel_max, used as the comfortable braking of the gap rule (m/s^2).
    decel: float = 3.0
    #: nuPlan: TTC is checked over a 3.0 s horizon; keeping TTC above it passes that metric.
    ttc_min: float = 3.0
    #: Lateral clearance added to the half widths of ego and agent (m): a lane-keeping
    #: tolerance (half of nuPlan's 1.0 m drivable-area tolerance, rounded).
    lateral_margin: float = 0.5
    #: How far ahead an agent's lateral motion is extrapolated (s): nuPlan's TTC horizon plus
    #: the 1 s between two advisor calls.
    horizon: float = 4.0


def conflict_mask(agents: SelectedAgents, cfg: RulesConfig = RulesConfig()) -> np.ndarray:
    """(M,) bool: agents ahead of the ego that overlap its corridor now or enter it in time."""
    if len(agents) == 0:
        return np.zeros(0, bool)
    half = (agents.ego_width + agents.width) / 2.0 + cfg.lateral_margin
    v_lat = agents.speed * np.sin(agents.theta)
    inside = np.abs(agents.d) < half
    towards = agents.d * v_lat < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_enter = (np.abs(agents.d) - half) / np.abs(v_lat)
    entering = towards & (t_enter <= cfg.horizon)
    ahead = _gap(agents) > -agents.length / 2.0
    return ahead & (inside | entering)


def _gap(agents: SelectedAgents) -> np.ndarray:
    """Bumper-to-bumper distance along the path (m): centre offset minus both half extents."""
    extent = (agents.length / 2.0 * np.abs(np.cos(agents.theta))
              + agents.width / 2.0 * np.abs(np.sin(agents.theta)))
    return agents.s - agents.ego_length / 2.0 - extent


def safe_speed(agents: SelectedAgents, cfg: RulesConfig = RulesConfig()) -> float:
    """The highest speed (m/s) in [0, v_max] that keeps gap and TTC to every conflicting agent."""
    mask = conflict_mask(agents, cfg)
    if not mask.any():
        return cfg.v_max
    room = _gap(agents)[mask] - cfg.min_gap
    v_a = agents.speed[mask] * np.cos(agents.theta[mask])  # along the path; < 0 = oncoming
    v_follow = np.maximum(v_a, 0.0)
    b, tau = cfg.decel, cfg.headway
    # v*tau + v^2/(2b) = room + v_a^2/(2b), solved for v >= 0.
    rhs = np.maximum(room + v_follow ** 2 / (2 * b), 0.0)
    v_gap = -b * tau + np.sqrt((b * tau) ** 2 + 2 * b * rhs)
    v_ttc = v_a + np.maximum(room, 0.0) / cfg.ttc_min
    v = float(np.min(np.minimum(v_gap, v_ttc)))
    return float(np.clip(v, SPEED_MIN, cfg.v_max))


@dataclass
class RulesAdvisor:
    """The rule-based advisor behind ``--llm rules``; answers in microseconds, never fails."""

    cfg: RulesConfig = RulesConfig()
    label: str = "rules"

    def advise(self, agents: SelectedAgents) -> Advice:
        t0 = time.perf_counter()
        v = safe_speed(agents, self.cfg)
        return Advice(speed=v, raw=f"{v:.2f}", latency_s=time.perf_counter() - t0)
