"""The reactive agents' state (``sim.agents.ReactiveAgents``) as a few frozen values.

Fixed when the model is built: the ego's footprint (``EgoBox``), the open-loop objects of every
step (``OpenLoopObstacles``) and the traffic lights by lane (``LaneLights``). Per agent, over the
K live (not deleted) agents, G = points of the longest stored path, R = route segments:
``AgentBodies`` (what never changes about an agent), ``IDMState`` (progress, speed, headway
extension, desired speed), ``AgentPaths`` (padded path rows), ``AgentRoutes`` (route deque,
stop lines, blocked epochs), ``KernelViews`` (the kernels' flat views of paths and routes,
rebuilt on every route change) and ``StepState`` (the step's pose and leaders).

Each value holds C-contiguous float64 / complex128 / int64 arrays (the compiled kernels of
``sim.agents_kernel`` take its fields one by one, with one signature). A value is replaced as a
whole (deleting agents keeps some rows of every array: ``rows_kept``; a longer path widens every
path row: ``AgentPaths.widened``), while its arrays are written in place: by the kernels at
every step, by Python when a route is extended.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TypeVar

import numpy as np

from dualad_cli.geometry import Polyline
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import Tracks, TrafficLights


@dataclass(frozen=True, slots=True)
class OpenLoopObstacles:
    """The open-loop objects (L of them) of every step, fixed when the model is built: centre
    ``z`` = x + iy (T, L), heading unit ``u`` (T, L), ``valid`` (T, L), half sizes (L,) m.
    float64 / complex128 whatever the log's dtype: the compiled kernels take one signature."""

    z: np.ndarray
    u: np.ndarray
    valid: np.ndarray
    half_length: np.ndarray
    half_width: np.ndarray


def open_loop_obstacles(log: Tracks, open_loop: np.ndarray) -> OpenLoopObstacles:
    """The log's columns ``open_loop`` (N,) bool as obstacles."""
    ol = np.flatnonzero(open_loop)
    ox, oy = log.x[:, ol].astype(float), log.y[:, ol].astype(float)
    return OpenLoopObstacles(ox + 1j * oy, np.exp(1j * log.heading[:, ol].astype(float)),
                             np.ascontiguousarray(log.valid[:, ol]),
                             np.ascontiguousarray(0.5 * log.length[ol], dtype=float),
                             np.ascontiguousarray(0.5 * log.width[ol], dtype=float))


@dataclass(frozen=True, slots=True)
class LaneLights:
    """Traffic lights by lane index. ``status`` (T, C + 1) int64: the light table with one
    extra never-RED column, so that lanes without a light index it directly; ``slot`` (lanes,)
    the column of each lane; ``has_light`` (lanes,) bool; ``epoch`` (T,) grows whenever any
    status changes: a route blocked by its lights stays blocked while the epoch is the same,
    so it is not asked again."""

    status: np.ndarray
    slot: np.ndarray
    has_light: np.ndarray
    epoch: np.ndarray


def lane_lights(tl: TrafficLights, map_index: MapIndex) -> LaneLights:
    """The scenario's lights on the lanes of ``map_index``."""
    light_col = np.full(len(map_index.lanes), -1, dtype=int)
    for c, cid in enumerate(tl.lane_connector_ids):
        if cid in map_index.index_of:
            light_col[map_index.index_of[cid]] = c
    has_light = light_col >= 0
    nl = tl.status.shape[1]
    status = np.full((max(tl.status.shape[0], 1), nl + 1), -1, dtype=np.int64)
    status[:tl.status.shape[0], :nl] = tl.status
    changed = np.any(status[1:] != status[:-1], axis=1)
    return LaneLights(status, np.where(has_light, light_col, nl), has_light,
                      np.concatenate([[0], np.cumsum(changed)]))


@dataclass(frozen=True, slots=True)
class EgoBox:
    """The ego's footprint as the agents see it: half length and half width (m), and the
    offset (m) from its rear axle, where its state is given, forward to the box centre."""

    half_length: float
    half_width: float
    rear_to_center: float


@dataclass(frozen=True, slots=True)
class AgentBodies:
    """What never changes about an agent (K,): the log column ``cols`` its boxes are recorded
    in, its box ``length`` and ``width`` (m) and their halves ``half_length``, ``half_width``."""

    cols: np.ndarray
    length: np.ndarray
    width: np.ndarray
    half_length: np.ndarray
    half_width: np.ndarray


@dataclass(frozen=True, slots=True)
class IDMState:
    """The IDM state of every agent (K,): ``progress`` (m) along its path, speed ``v`` (m/s),
    ``extension`` (m) = v T, the headway extension of its footprint stored at the last step
    (``agents_kernel.idm`` advances these three), and its desired speed ``v_target`` (m/s): the
    speed limit of its route's last lane, kept from earlier lanes when that one has none,
    ``IDMAgentsConfig.target_velocity`` when no lane had one."""

    progress: np.ndarray
    v: np.ndarray
    extension: np.ndarray
    v_target: np.ndarray


@dataclass(frozen=True, slots=True)
class AgentPaths:
    """Every agent's path, resampled at ``path_resolution`` and stored once per route change:
    points ``z`` = x + iy (K, G) complex, arc length ``s`` (K, G) m, ``heading`` (K, G) of the
    segment leaving each point (rad) and its unit ``u`` = exp(i heading); each row is padded
    with its last point. ``n`` (K,) points of each row, ``length`` (K,) m. Complex points make a
    rotation into an agent's frame one multiplication."""

    z: np.ndarray
    u: np.ndarray
    s: np.ndarray
    heading: np.ndarray
    n: np.ndarray
    length: np.ndarray

    def widened(self, extra: int) -> AgentPaths:
        """The same paths with ``extra`` more padding points in every row."""
        z, u, s, hd = (np.pad(a, ((0, 0), (0, extra)), mode="edge") for a in (self.z, self.u, self.s, self.heading))
        return AgentPaths(z, u, s, hd, self.n, self.length)

    def store(self, row: int, path: Polyline) -> None:
        """Write ``path`` (at most G points) into row ``row``, padded with its last point."""
        n = len(path.s)
        z = path.xy[:, 0] + 1j * path.xy[:, 1]
        self.z[row, :n], self.z[row, n:] = z, z[-1]
        self.s[row, :n], self.s[row, n:] = path.s, path.s[-1]
        self.heading[row, :n], self.heading[row, n:] = path.heading, path.heading[-1]
        self.u[row] = np.exp(1j * self.heading[row])
        self.n[row] = n
        self.length[row] = path.s[-1]


@dataclass(frozen=True, slots=True)
class AgentRoutes:
    """Every agent's route deque (nuPlan idm_agent.py): ``lanes`` (K, R) lane indices, oldest
    first, -1 for unused slots; ``stop_s`` (K, R) the arc length (m) of each segment's stop
    line in the current path's coordinates (NaN for lanes and unused slots); ``blocked`` (K,)
    the light epoch (``LaneLights.epoch``) at which the route was found blocked, else -1."""

    lanes: np.ndarray
    stop_s: np.ndarray
    blocked: np.ndarray


@dataclass(frozen=True, slots=True)
class KernelViews:
    """What the kernels read that follows from the paths and routes, rebuilt on every route
    change (``kernel_views``). The paths flattened to (K * G,) views ``z``, ``u``, ``s``,
    ``heading`` (row a starts at ``off[a]``; the last segment index a pose may use is
    ``imax[a]``, the last point ``ilast[a]``, (K,) int64); the length ``seg_len`` (m, floored at
    1e-12) and complex delta ``seg_dz`` of the segment leaving every flat point; ``need`` (K,) m:
    the route is extended while less path than this is left (-inf for a route ending in a
    dead end); ``route_slot`` (K, R) int64: the light column of each route segment in
    ``LaneLights.status`` (the never-RED column for lanes without a light); ``route_lit``:
    some route has a light (without one no stop line can lead, and the step skips them)."""

    off: np.ndarray
    imax: np.ndarray
    ilast: np.ndarray
    z: np.ndarray
    u: np.ndarray
    s: np.ndarray
    heading: np.ndarray
    seg_len: np.ndarray
    seg_dz: np.ndarray
    need: np.ndarray
    route_slot: np.ndarray
    route_lit: bool


@dataclass(frozen=True, slots=True)
class StepState:
    """The step's outputs, written in place by the kernels (K,): the centre pose ``cz`` complex
    (m), ``heading`` (rad) and ``u`` = exp(i heading), the flat segment index ``j``, the
    progress clamped to the path ``p`` (m) and the path left ``togo`` (m)
    (``agents_kernel.pose``); the leaders' ``gap`` (gap - l_rear, m) and ``v_lead`` (m/s)
    (``agents_kernel.leaders``)."""

    cz: np.ndarray
    u: np.ndarray
    heading: np.ndarray
    j: np.ndarray
    p: np.ndarray
    togo: np.ndarray
    gap: np.ndarray
    v_lead: np.ndarray

    @staticmethod
    def zeros(k: int) -> StepState:
        return StepState(np.zeros(k, dtype=complex), np.ones(k, dtype=complex), np.zeros(k),
                         np.zeros(k, dtype=np.int64), np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k))


PerAgent = TypeVar("PerAgent", AgentBodies, IDMState, AgentPaths, AgentRoutes)


def rows_kept(value: PerAgent, keep: np.ndarray) -> PerAgent:
    """``value`` with only the agents (rows) ``keep`` (K,) bool of every array."""
    return type(value)(*(np.ascontiguousarray(getattr(value, f.name)[keep]) for f in fields(value)))


def kernel_views(paths: AgentPaths, routes: AgentRoutes, need: np.ndarray, lights: LaneLights) -> KernelViews:
    """The kernels' views of ``paths`` and ``routes``; ``need`` (K,) m as in ``KernelViews``."""
    k, g = paths.z.shape
    off = np.arange(k, dtype=np.int64) * g
    zf, uf, sf, hf = paths.z.reshape(-1), paths.u.reshape(-1), paths.s.reshape(-1), paths.heading.reshape(-1)
    # The segment leaving a row's last point is never used: the index stops before it.
    seg_len = np.ones(k * g)
    seg_dz = np.zeros(k * g, dtype=complex)
    if k * g > 1:
        seg_len[:-1] = np.maximum(sf[1:] - sf[:-1], 1e-12)
        seg_dz[:-1] = zf[1:] - zf[:-1]
    unlit = lights.status.shape[1] - 1
    slot = np.where(routes.lanes >= 0, lights.slot[np.maximum(routes.lanes, 0)], unlit).astype(np.int64)
    return KernelViews(off, off + np.maximum(paths.n - 2, 0), off + paths.n - 1, zf, uf, sf, hf,
                       seg_len, seg_dz, need, slot, bool(np.any(slot != unlit)))
