"""The expert: replays the ego's logged trajectory from the current step (nuPlan's log planner).

The plan is the logged rear-axle poses and speeds of ``scenario.ego`` from the current log step
on, continued by the scenario's logged future (``Scenario.future``, never simulated or scored)
where it has one, as nuPlan's expert trajectory continues past the scenario's end. Logs end;
when fewer than ``min_horizon`` seconds of log and future remain, the last pose is carried
forward at its logged speed along its heading (constant velocity), so the plan still covers the
8 s a trajectory must (nuPlan's challenge rule). Under a speed cap below the logged speed the same path
is driven at min(v_log, cap): the logged poses are re-timed along their arc length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.planners.base import PlannerContext, register
from dualad_cli.scenario.model import Scenario
from dualad_cli.sim.state import Observation, Trajectory


@dataclass(frozen=True, slots=True)
class LogReplayConfig:
    #: nuPlan docs/competition.md: a trajectory must cover at least 8 s.
    min_horizon: float = 8.0
    #: Ours: spacing (s) of the padded and re-timed samples, the log's 10 Hz.
    pad_interval: float = 0.1


class LogReplayPlanner:
    """Replays the logged ego track; the future is known to this planner by definition."""

    name = "log-replay"

    def __init__(self, scenario: Scenario, cfg: LogReplayConfig | None = None):
        self.cfg = cfg or LogReplayConfig()
        # The window's steps come first, so log step i is still sample i; the future follows.
        t, ego = scenario.ego_with_future()
        self._num_log_steps = scenario.num_steps
        self._t = np.asarray(t, dtype=float)
        self._x, self._y = np.asarray(ego.x, float), np.asarray(ego.y, float)
        self._h = np.unwrap(np.asarray(ego.heading, float))
        self._v = np.hypot(ego.vx, ego.vy)
        self._path = np.column_stack([self._x, self._y, self._h])
        self.last_info: dict[str, float] = {}

    def _future(self, step: int, t_now: float) -> tuple[np.ndarray, ...]:
        """Logged samples from ``step`` on, padded to the minimum horizon; times shifted so that
        the first sample is at ``t_now`` (the simulation clock)."""
        t = self._t[step:] - self._t[step] + t_now
        x, y, h, v = self._x[step:], self._y[step:], self._h[step:], self._v[step:]
        missing = self.cfg.min_horizon - (t[-1] - t[0])
        if missing > 1e-9 or len(t) < 2:
            n = max(1, int(math.ceil(max(missing, 0.0) / self.cfg.pad_interval - 1e-9)))
            dt = self.cfg.pad_interval * np.arange(1, n + 1)
            t = np.concatenate([t, t[-1] + dt])
            x = np.concatenate([x, x[-1] + v[-1] * dt * np.cos(h[-1])])
            y = np.concatenate([y, y[-1] + v[-1] * dt * np.sin(h[-1])])
            h = np.concatenate([h, np.full(n, h[-1])])
            v = np.concatenate([v, np.full(n, v[-1])])
        return t, x, y, h, v

    def _retimed(self, t, x, y, h, v, cap: float) -> tuple[np.ndarray, ...]:
        """Drive the same poses at min(v_log, cap): integrate arc length at 10 Hz and look the
        poses up by arc length, so the path is unchanged and only its timing stretches."""
        s_log = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
        dt = self.cfg.pad_interval
        n = int(math.ceil(self.cfg.min_horizon / dt - 1e-9)) + 1
        s_out, v_out = np.empty(n), np.empty(n)
        s = 0.0
        for k in range(n):  # one dimension, ~81 samples: a scalar recurrence
            vk = min(float(np.interp(s, s_log, v)), cap)
            s_out[k], v_out[k] = s, vk
            s += vk * dt
        # np.interp needs increasing abscissae: drop standstill samples of the log.
        keep = np.concatenate([[True], np.diff(s_log) > 1e-9])
        sk = s_log[keep]
        return (t[0] + dt * np.arange(n), np.interp(s_out, sk, x[keep]), np.interp(s_out, sk, y[keep]),
                np.interp(s_out, sk, h[keep]), v_out)

    def plan(self, obs: Observation, speed_cap: float = math.inf) -> Trajectory:
        if not 0 <= obs.step < self._num_log_steps:
            raise DualadError(f"log-replay: step {obs.step} is outside the log of "
                              f"{self._num_log_steps} steps")
        t, x, y, h, v = self._future(obs.step, obs.t)
        cap = max(float(speed_cap), 0.0)
        if np.any(v > cap):
            t, x, y, h, v = self._retimed(t, x, y, h, v, cap)
        self.last_info = {"log_replay_step": float(obs.step)}
        return Trajectory(t=t, x=x, y=y, heading=h, v=v)

    def reference_path(self) -> np.ndarray | None:
        """The whole logged rear-axle path (T + F, 3): x, y, heading, future included."""
        return self._path


@register("log-replay")
def build_log_replay(ctx: PlannerContext) -> LogReplayPlanner:
    return LogReplayPlanner(ctx.scenario)
