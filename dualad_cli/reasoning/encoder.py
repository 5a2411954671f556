"""Scene encoders of the DualAD upper layer: which agents the language model sees, and how.

Both encoders read the same selection (``select_agents``): every agent whose centre lies within
50 m of the ego centre (DualAD's IDM occupancy-map radius), generic objects dropped, static
objects kept, then filtered by the "kite" region in Frenet coordinates along the planner's current
reference path (100 m ahead, 10 m behind, +-25 m wide at the ego). The selection is also what the
rule-based advisor and the danger trigger read, so all three see exactly the same agents.

- ``encode_paper``: the paper's text encoder, Frenet coordinates with qualitative phrases.
- ``encode_raw``: the "without text encoder" ablation, raw ego-frame numbers, no phrases.

The layout, the phrases and the rounding follow the public DualAD code (dualad-reference.md §2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.geometry import Polyline, wrap_angle
from dualad_cli.scenario.model import AgentKind, VehicleParams
from dualad_cli.sim.state import Observation


@dataclass(frozen=True, slots=True)
class EncoderConfig:
    """Constants of the selection and of the phrases, with their source."""

    #: DualAD: IDM occupancy_map_radius, Euclidean from the ego centre (m).
    radius: float = 50.0
    #: DualAD: kite tip ahead of the ego along the path ("scope = 100") (m).
    kite_ahead: float = 100.0
    #: DualAD: kite tip behind the ego (m).
    kite_behind: float = 10.0
    #: DualAD: kite half-width at the ego (m).
    kite_half_width: float = 25.0
    #: DualAD: |theta| <= alpha is "the same direction" (rad).
    alpha: float = 0.06
    #: DualAD: |theta| >= beta is "the opposite direction" (rad).
    beta: float = 3.08
    #: DualAD: |s|, |d| above gamma get "ahead/behind", "left/right" (m); also the towards rule.
    gamma: float = 1.0
    #: DualAD: an agent at >= this speed is "moving", else "facing" (m/s).
    moving_speed: float = 0.01
    #: DualAD: only generic objects are excluded; static objects are kept.
    excluded_kinds: frozenset[AgentKind] = frozenset({AgentKind.GENERIC_OBJECT})
    #: Improvement (off = reference): print the orientation wrapped to [-pi, pi).
    wrap_orientation: bool = False
    #: Improvement (off = reference): extend the path backwards by this many metres so that
    #: agents behind the ego get a true Frenet position instead of clamping to the path start.
    extend_back: float = 0.0
    #: Length of the straight fallback path when the planner exposes none (m).
    fallback_path_length: float = 120.0


@dataclass(frozen=True, slots=True)
class SelectedAgents:
    """Agents the upper layer sees at one step, in observation order. Shapes (M,).

    ``s``, ``d`` (m) are Frenet offsets from the ego along the reference path (d > 0 = left),
    ``theta`` (rad, unwrapped) the heading relative to the path minus the ego's. ``x``, ``y``
    (m) are the ego frame about the ego centre (x forward, y left) and ``dheading`` (rad,
    unwrapped) the plain heading difference: the ablation's numbers. ``speed`` is |v| (m/s).
    """

    ids: tuple[str, ...]
    kind: np.ndarray
    s: np.ndarray
    d: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    y: np.ndarray
    dheading: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    width: np.ndarray
    #: Speed of the ego centre (m/s), printed unrounded as in the reference.
    ego_speed: float
    ego_length: float
    ego_width: float

    def __len__(self) -> int:
        return len(self.ids)


# A memo of a pure function of a frozenset (no state of a run), so process-wide is fine.
@lru_cache(maxsize=8)
def _kept_kinds(excluded: frozenset[AgentKind]) -> np.ndarray:
    """Lookup table by AgentKind value: True for the kinds the encoder keeps.

    Built once per exclusion set; indexing it costs far less than ``np.isin`` at every call.
    """
    keep = np.ones(max(int(k) for k in AgentKind) + 1, bool)
    keep[[int(k) for k in excluded]] = False
    return keep


@dataclass(frozen=True, slots=True)
class _Reference:
    """A planner path prepared for windowed Frenet projection: the whole path as a Polyline and
    its segments' start points ``a`` (S, 2), vectors ``ab`` (S, 2) and squared lengths (S,)."""

    source: np.ndarray
    extend_back: float
    line: Polyline
    a: np.ndarray
    ab: np.ndarray
    ab2: np.ndarray

    @staticmethod
    def build(path: np.ndarray, extend_back: float) -> "_Reference":
        xy = path[:, :2]
        if extend_back > 0:
            h = Polyline.from_xy(xy[:2]).heading[0]
            xy = np.vstack([xy[0] - extend_back * np.array([np.cos(h), np.sin(h)]), xy])
        line = Polyline.from_xy(xy)
        ab = np.diff(line.xy, axis=0)
        return _Reference(path, extend_back, line, line.xy[:-1], ab,
                          np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12))

    def window(self, centre: tuple[float, float], reach: float) -> Polyline:
        """The contiguous part of the path that can hold the nearest point of anything within
        ``reach / 2`` of ``centre``: segments within ``reach`` + the path's own distance to the
        centre (triangle inequality). Frenet offsets *relative to the ego* are unchanged by the
        cut, and projecting onto a 100 m window instead of a whole route keeps the cost flat."""
        line = self.line
        if len(line.xy) < 3:
            return line
        ap = np.asarray(centre) - self.a
        t = np.clip(np.einsum("ij,ij->i", ap, self.ab) / self.ab2, 0.0, 1.0)
        dist = np.hypot(*(ap - t[:, None] * self.ab).T)
        near = np.flatnonzero(dist <= dist.min() + reach)
        cut = slice(near[0], near[-1] + 2)
        return Polyline(line.xy[cut], line.s[cut], line.heading[cut])


class ReferenceMemo:
    """The last reference path prepared, kept by whoever consults the encoder (one per job:
    ``ReasoningPlanner`` holds one). Planners hand out the same path array until they replan (a
    fixed route is asked for ~15 times per rollout), so it is prepared once per path, not per
    call. Keyed by the array's identity and held with it (the array cannot be freed and its id
    reused while it is the key); per job, since the path belongs to that job's planner."""

    __slots__ = ("_last",)

    def __init__(self) -> None:
        self._last: _Reference | None = None

    def get(self, path: np.ndarray, extend_back: float) -> _Reference:
        ref = self._last
        if ref is None or ref.source is not path or ref.extend_back != extend_back:
            ref = self._last = _Reference.build(path, extend_back)
        return ref


def _path_polyline(path: np.ndarray | None, obs: Observation, cfg: EncoderConfig,
                   centre: tuple[float, float], memo: ReferenceMemo | None) -> Polyline:
    """The Frenet reference; a straight line along the ego heading when the planner has none."""
    if path is None or len(path) < 2:
        e = obs.ego
        s = np.linspace(0.0, cfg.fallback_path_length, 2)
        return Polyline.from_xy(np.stack([e.x + s * np.cos(e.heading),
                                          e.y + s * np.sin(e.heading)], -1))
    if not isinstance(path, np.ndarray) or path.dtype != float:
        path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] < 2 or not np.all(np.isfinite(path[:, :2])):
        raise DualadError(f"planner reference path must be a finite (P, 3) array, got shape "
                          f"{path.shape}")
    ref = memo.get(path, cfg.extend_back) if memo is not None else _Reference.build(path, cfg.extend_back)
    return ref.window(centre, 2.0 * cfg.radius)


def select_agents(obs: Observation, path: np.ndarray | None, params: VehicleParams,
                  cfg: EncoderConfig = EncoderConfig(),
                  memo: ReferenceMemo | None = None) -> SelectedAgents:
    """Select and transform the agents the language model is told about.

    ``path`` is the planner's reference path (P, 3) x, y, heading or None. All agents are
    projected in one vectorised call; the ego is projected with its centre pose (reference).
    ``memo`` (the caller's, one per job) saves preparing the same path array again; without
    one the path is prepared at every call (same result).
    """
    ag = obs.agents
    cx, cy = obs.ego.center(params)
    vcx, vcy = obs.ego.center_velocity(params)
    ego_speed = float(np.hypot(vcx, vcy))
    kind = np.asarray(ag.kind, dtype=int)
    near = np.hypot(ag.x - cx, ag.y - cy) <= cfg.radius
    keep_kind = _kept_kinds(cfg.excluded_kinds)[kind]
    cand = np.flatnonzero(near & keep_kind)

    line = _path_polyline(path, obs, cfg, (cx, cy), memo)
    pts = np.vstack([[cx, cy], np.stack([ag.x[cand], ag.y[cand]], -1)])
    s_all, d_all, k_all = line.project(pts)
    seg_heading = line.heading[k_all]
    hd_all = np.concatenate([[obs.ego.heading], ag.heading[cand]]) - seg_heading
    s, d, theta = s_all[1:] - s_all[0], d_all[1:] - d_all[0], hd_all[1:] - hd_all[0]

    # The kite: vertices (s, d) = (+A, 0), (0, +-W), (-B, 0).
    a, b, w = cfg.kite_ahead, cfg.kite_behind, cfg.kite_half_width
    kite = ((np.abs(d) < w) & (d < -w / a * s + w) & (d > w / a * s - w)
            & (d < w / b * s + w) & (d > -w / b * s - w))
    sel = cand[kite]

    c, sn = np.cos(obs.ego.heading), np.sin(obs.ego.heading)
    dx, dy = ag.x[sel] - cx, ag.y[sel] - cy
    return SelectedAgents(
        ids=tuple(ag.ids[i] for i in sel),
        kind=kind[sel],
        s=s[kite], d=d[kite], theta=theta[kite],
        x=c * dx + sn * dy, y=-sn * dx + c * dy,
        dheading=ag.heading[sel] - obs.ego.heading,
        speed=np.hypot(ag.vx[sel], ag.vy[sel]),
        length=np.asarray(ag.length, float)[sel], width=np.asarray(ag.width, float)[sel],
        ego_speed=ego_speed, ego_length=params.length, ego_width=params.width,
    )


# ------------------------------------------------------------------------------------ phrases
def _num(v: float, digits: int) -> str:
    """Python's round-and-str, as the reference's f-strings print (``-0.0`` made ``0.0``)."""
    r = round(float(v), digits)
    return str(r + 0.0)


def position_phrase(s: float, d: float, cfg: EncoderConfig = EncoderConfig()) -> str:
    """"12.3 meters ahead and 3.5 meters left", "parallel with the ego and directly in line ..."."""
    g = cfg.gamma
    lon = (f"{_num(s, 1)} meters ahead" if s > g else
           f"{_num(-s, 1)} meters behind" if s < -g else "parallel with the ego")
    lat = (f"{_num(d, 1)} meters left" if d > g else
           f"{_num(-d, 1)} meters right" if d < -g else "directly in line with the ego")
    return f"{lon} and {lat}"


def orientation_phrase(theta: float, d: float, speed: float,
                       cfg: EncoderConfig = EncoderConfig()) -> str:
    """Heading phrase: same/opposite direction, towards/away from the planned trajectory.

    ``theta`` is wrapped to [-pi, pi) first; "moving" becomes "facing" below 0.01 m/s.
    """
    t = float(wrap_angle(theta))
    verb = "moving" if speed >= cfg.moving_speed else "facing"
    if abs(t) <= cfg.alpha:
        return f"{verb} in the same direction as the ego vehicle"
    if abs(t) >= cfg.beta:
        return f"{verb} in the opposite direction of the ego vehicle"
    towards = ((d >= cfg.gamma and -cfg.beta <= t <= -cfg.alpha)
               or (d <= -cfg.gamma and cfg.alpha <= t <= cfg.beta))
    return f"{verb} {'towards' if towards else 'away from'} the ego vehicle's planned trajectory"


def agent_label(agent_id: str, kind: int) -> str:
    """``VEHICLE_<token>``: the type reaches the model only through this ID (reference)."""
    return f"{AgentKind(int(kind)).name}_{agent_id}"


# The reference builds its messages with triple-quoted f-strings inside a method, so every
# line after the first carries the source indentation; we keep that layout byte for byte.
_INDENT = " " * 12
_BULLET = " " * 16


def _agent_block(label: str, pos: str, size: str, speed: str, orient: str) -> str:
    return "\n".join([
        f"{_INDENT}**{label}**:",
        f"{_BULLET}- ID: {label}",
        f"{_BULLET}- Position: {pos}",
        f"{_BULLET}- Size: {size}",
        f"{_BULLET}- Speed: {speed} m/s",
        f"{_BULLET}- Orientation: {orient}",
    ])


def _scene(agents: SelectedAgents, blocks: list[str]) -> str:
    return "\n".join([
        "consider a driving scenario: The origin (0,0) is where the ego vehicle is located.",
        f"{_INDENT}### Scenario:",
        f"{_INDENT}#### Ego Vehicle:",
        f"{_INDENT}- **Ego Vehicle**: Positioned at (0, 0) with an orientation of 0 degrees.",
        f"{_INDENT}- **Speed**: {agents.ego_speed} m/s",
        f"{_INDENT}### Other Agents:",
        "\n\n".join(blocks),
    ])


def encode_paper(agents: SelectedAgents, cfg: EncoderConfig = EncoderConfig()) -> str:
    """The paper's text encoder: Frenet position with phrases, size, speed, orientation."""
    blocks = []
    for i in range(len(agents)):
        s, d, th, v = (float(agents.s[i]), float(agents.d[i]), float(agents.theta[i]),
                       float(agents.speed[i]))
        shown = float(wrap_angle(th)) if cfg.wrap_orientation else th
        blocks.append(_agent_block(
            agent_label(agents.ids[i], agents.kind[i]),
            f"({_num(s, 1)}, {_num(d, 1)}) meters ({position_phrase(s, d, cfg)})",
            f"Width: {_num(agents.width[i], 1)} meters, Length: {_num(agents.length[i], 1)} meters",
            _num(v, 2),
            f"{_num(shown, 2)} rad ({orientation_phrase(th, d, v, cfg)})",
        ))
    return _scene(agents, blocks)


def encode_raw(agents: SelectedAgents, cfg: EncoderConfig = EncoderConfig()) -> str:
    """The ablation ("without text encoder"): ego-frame numbers, no qualitative phrases."""
    blocks = []
    for i in range(len(agents)):
        th = float(agents.dheading[i])
        shown = float(wrap_angle(th)) if cfg.wrap_orientation else th
        blocks.append(_agent_block(
            agent_label(agents.ids[i], agents.kind[i]),
            f"({_num(agents.x[i], 1)}, {_num(agents.y[i], 1)}) meters",
            f"Width: {_num(agents.width[i], 1)} meters, Length: {_num(agents.length[i], 1)} meters",
            _num(agents.speed[i], 2),
            f"{_num(shown, 2)} rad",
        ))
    return _scene(agents, blocks)


ENCODERS = {"paper": encode_paper, "raw": encode_raw}
