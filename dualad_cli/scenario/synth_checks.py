"""Acceptance checks of the built-in suite: does a finished draw show its type's defining event?

Each type's builder sets ``Scene.check`` to one of these (or a combination); a draw that fails
its check is redrawn from the same random stream.
"""

from __future__ import annotations

import numpy as np

from dualad_cli.scenario.model import LightStatus, Scenario
from dualad_cli.scenario.synth_expert import RefPath
from dualad_cli.scenario.synth_maps import Intersection

def _yielded(s: Scenario, net: Intersection, prefix: str) -> bool:
    """The expert let at least one vehicle of the stream ``prefix`` through the box first."""
    c = s.ego.center_xy
    ego_in = np.flatnonzero(_in_box(c[:, 0], c[:, 1], net))
    if not len(ego_in):
        return False
    for j, aid in enumerate(s.agents.ids):
        if aid.startswith(prefix):
            inside = np.flatnonzero(_in_box(s.agents.x[:, j], s.agents.y[:, j], net) & s.agents.valid[:, j])
            if len(inside) and inside[0] < ego_in[0]:
                return True
    return False



def _col(s: Scenario, agent_id: str) -> int:
    return s.agents.ids.index(agent_id)


def _speed(s: Scenario, agent_id: str) -> np.ndarray:
    return s.agents.speed()[:, _col(s, agent_id)]


def _min_gap_ahead(s: Scenario, agent_id: str) -> float:
    j = _col(s, agent_id)
    c = s.ego.center_xy
    return float(np.min(np.hypot(s.agents.x[:, j] - c[:, 0], s.agents.y[:, j] - c[:, 1])))


def _count_near(s: Scenario, radius: float) -> int:
    c = s.ego.center_xy[0]
    d = np.hypot(s.agents.x[0] - c[0], s.agents.y[0] - c[1])
    return int(np.sum(s.agents.valid[0] & (d < radius)))


def _crosses_lane(s: Scenario, agent_id: str, path: RefPath) -> bool:
    """The agent walks from one side of the ego path to the other and is on the path's centre
    (within 1 m) at some step while the ego is still behind it."""
    j = _col(s, agent_id)
    sp, d = path.project(np.stack([s.agents.x[:, j], s.agents.y[:, j]], -1))
    se, _ = path.project(s.ego.center_xy)
    on = np.abs(d) < 1.0
    return bool(d.min() < -0.3 and d.max() > 0.3 and on.any() and np.all(sp[on] > se[on]))


def _enters_lane_ahead(s: Scenario, agent_id: str, path: RefPath, max_gap: float) -> bool:
    """The agent starts outside the ego's lane (|offset| > 2 m), ends on it (within 1 m), and
    when it crosses the lane edge it is ahead of the ego by a gap in (0, max_gap) m."""
    j = _col(s, agent_id)
    sa, d = path.project(np.stack([s.agents.x[:, j], s.agents.y[:, j]], -1))
    se, _ = path.project(s.ego.center_xy)
    if not (abs(d[0]) > 2.0 and abs(d[-1]) < 1.0):
        return False
    k = int(np.argmax(np.abs(d) < 1.75))
    gap = sa[k] - se[k] - (s.agents.length[j] + s.ego.params.length) / 2
    return bool(0.0 < gap < max_gap)


def _in_box(x: np.ndarray, y: np.ndarray, net: Intersection) -> np.ndarray:
    return (np.abs(x) < net.half) & (np.abs(y) < net.half)


def _ego_in_box(s: Scenario, net: Intersection) -> bool:
    c = s.ego.center_xy
    return bool(_in_box(c[:, 0], c[:, 1], net).any())


def _runs_red(s: Scenario, agent_id: str, net: Intersection) -> bool:
    """The agent enters the intersection box while its light is red."""
    j = _col(s, agent_id)
    inside = _in_box(s.agents.x[:, j], s.agents.y[:, j], net)
    ew = s.traffic_lights.status[:, [i for i, c in enumerate(s.traffic_lights.lane_connector_ids)
                                     if c[3] in "ew"][0]]
    entered = np.flatnonzero(inside)
    return bool(len(entered)) and int(ew[entered[0]]) == LightStatus.RED
