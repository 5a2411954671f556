"""Procedural road networks for the built-in scenario suite.

Two families, both with real geometry and a full lane graph:

* a **corridor**: a one-way multi-lane road made of roadblocks in series (straight, circular arc,
  straight), an oncoming carriageway on its left, optional pick-up/drop-off bay and parking strip
  on its right (``carpark_areas``), and an optional mid-block crosswalk;
* a **four-way intersection**: four arms with inbound and outbound roadblocks, lane connectors
  (their own roadblock id per arm pair) for right, straight and left movements, stop lines,
  crosswalks on every arm, the intersection polygon and a two-phase signal plan.

Lanes are parallel offsets of one reference line per carriageway, so a lane's centreline is its
neighbour's shifted by one lane width. Lane index 0 is the curb lane (rightmost); indices grow to
the left. Right-hand traffic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dualad_cli.geometry import Polyline, resample_polyline
from dualad_cli.scenario.model import Lane, LightStatus, MapData, StopLine


@dataclass(frozen=True, slots=True)
class MapConfig:
    """Geometry constants of the generated maps."""

    #: Sampling of centrelines and boundaries (m): fine enough for curvature on a 10 m turn.
    point_spacing: float = 1.0
    #: Points per lane connector: a 90 degree turn of radius ~10 m at ~0.4 m spacing.
    connector_points: int = 41
    #: Yellow interval and all-red clearance (s): common urban signal timing.
    yellow_duration: float = 3.0
    all_red_duration: float = 1.0
    #: Intersection: clearance from the outermost lane to the box edge (m; it sets the curb-lane
    #: right-turn radius, about 9 m), the crosswalk strip inside the box (measured inward from
    #: the stop line) and its width.
    box_margin: float = 2.5
    crosswalk_from_stop: float = 1.0
    crosswalk_width: float = 3.0
    box_inner: float = 1.0  # m between the crosswalk and the crossing road's edge
    stop_line_depth: float = 0.5
    #: Paved shoulder beyond the outer lane boundaries, part of the road segment (m).
    shoulder: float = 0.5
    #: Kerb-side strip for parked vehicles and bays (m).
    strip_width: float = 2.6


MAP_CFG = MapConfig()


def left_normals(xy: np.ndarray) -> np.ndarray:
    """Unit normals pointing left of the direction of travel at each point (P, 2)."""
    d = np.gradient(xy, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return np.stack([-d[:, 1], d[:, 0]], -1)


def offset_line(xy: np.ndarray, offset: float | np.ndarray,
                normals: np.ndarray | None = None) -> np.ndarray:
    """The polyline shifted left by ``offset`` metres (negative = right). Shape (P, 2).

    ``normals`` (P, 2) overrides the normals estimated from ``xy`` itself: pieces of one longer
    line take theirs from the whole line, so their offsets still meet end to end.
    """
    off = np.asarray(offset, dtype=float)
    n = left_normals(xy) if normals is None else normals
    return xy + n * (off[:, None] if off.ndim else off)


def arc_reference(length_in: float, radius: float | None, angle: float, length_out: float,
                  spacing: float = MAP_CFG.point_spacing) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A straight - circular arc - straight reference line from (0, 0) heading +x.

    ``angle`` > 0 turns left. Returns the three pieces (P_i, 2) sharing their end points, so the
    roadblocks built on them join without a gap. ``radius`` None (or angle 0) gives straights.
    """
    # linspace, not arange: each piece must end exactly where the next begins.
    a = np.linspace(0.0, length_in, max(2, int(np.ceil(length_in / spacing)) + 1))
    first = np.stack([a, np.zeros_like(a)], -1)
    if radius is None or abs(angle) < 1e-9:
        arc = np.array([[length_in, 0.0], [length_in + 10.0, 0.0]])
        arc = resample_polyline(arc, spacing)
        end, heading = arc[-1], 0.0
    else:
        n = max(3, int(np.ceil(radius * abs(angle) / spacing)) + 1)
        phi = np.linspace(0.0, angle, n)
        sign = np.sign(angle)
        # Centre of the arc lies to the left (angle > 0) or right of the start point.
        cx, cy = length_in, sign * radius
        arc = np.stack([cx + radius * np.sin(np.abs(phi)) * 1.0,
                        cy - sign * radius * np.cos(phi)], -1)
        end, heading = arc[-1], float(angle)
    b = np.linspace(0.0, length_out, max(2, int(np.ceil(length_out / spacing)) + 1))
    last = end + np.stack([b * np.cos(heading), b * np.sin(heading)], -1)
    return first, arc, last


def _lane(lane_id: str, center: np.ndarray, width: float, roadblock: str, speed_limit: float,
          **kw) -> Lane:
    return Lane(
        id=lane_id,
        centerline=center,
        left_boundary=offset_line(center, width / 2),
        right_boundary=offset_line(center, -width / 2),
        roadblock_id=roadblock,
        speed_limit=speed_limit,
        **kw,
    )


def _ring_between(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """A polygon ring from a left edge (forward) and a right edge (backward)."""
    return np.vstack([left, right[::-1]])


@dataclass(slots=True)
class NetworkBuilder:
    """Accumulates lanes and map layers, then links the lane graph once at the end."""

    lanes: dict[str, dict] = field(default_factory=dict)
    drivable: list[np.ndarray] = field(default_factory=list)
    crosswalks: list[np.ndarray] = field(default_factory=list)
    intersections: list[np.ndarray] = field(default_factory=list)
    stop_lines: list[StopLine] = field(default_factory=list)
    carparks: list[np.ndarray] = field(default_factory=list)
    links: list[tuple[str, str]] = field(default_factory=list)

    def roadblock(self, rb_id: str, reference: np.ndarray, num_lanes: int, width: float,
                  speed_limit: float, normals: np.ndarray | None = None) -> list[str]:
        """Lanes ``{rb_id}-{k}``; the reference line is the centre of lane 0 (curb lane)."""
        ids = [f"{rb_id}-{k}" for k in range(num_lanes)]
        normals = left_normals(reference) if normals is None else normals
        for k, lid in enumerate(ids):
            self.lanes[lid] = dict(
                id=lid, center=offset_line(reference, k * width, normals), width=width, roadblock=rb_id,
                speed_limit=speed_limit,
                left_neighbor=ids[k + 1] if k + 1 < num_lanes else None,
                right_neighbor=ids[k - 1] if k > 0 else None,
            )
        # The paved road segment: the lanes plus a narrow shoulder on either side.
        left = offset_line(reference, (num_lanes - 0.5) * width + MAP_CFG.shoulder, normals)
        right = offset_line(reference, -0.5 * width - MAP_CFG.shoulder, normals)
        self.drivable.append(_ring_between(left, right))
        return ids

    def connector(self, lane_id: str, rb_id: str, center: np.ndarray, width: float,
                  speed_limit: float, src: str, dst: str) -> None:
        self.lanes[lane_id] = dict(id=lane_id, center=center, width=width, roadblock=rb_id,
                                   speed_limit=speed_limit, is_connector=True)
        self.links += [(src, lane_id), (lane_id, dst)]

    def link(self, src: str, dst: str) -> None:
        self.links.append((src, dst))

    def build(self) -> MapData:
        succ: dict[str, list[str]] = {k: [] for k in self.lanes}
        pred: dict[str, list[str]] = {k: [] for k in self.lanes}
        for a, b in self.links:
            succ[a].append(b)
            pred[b].append(a)
        lanes = tuple(
            _lane(spec["id"], spec["center"], spec["width"], spec["roadblock"], spec["speed_limit"],
                  is_connector=spec.get("is_connector", False),
                  successors=tuple(succ[lid]), predecessors=tuple(pred[lid]),
                  left_neighbor=spec.get("left_neighbor"), right_neighbor=spec.get("right_neighbor"))
            for lid, spec in self.lanes.items()
        )
        return MapData(lanes=lanes, drivable_areas=tuple(self.drivable),
                       crosswalks=tuple(self.crosswalks), intersections=tuple(self.intersections),
                       stop_lines=tuple(self.stop_lines), carpark_areas=tuple(self.carparks))


def lane_by_id(map_data: MapData) -> dict[str, Lane]:
    return {l.id: l for l in map_data.lanes}


def chain_path(map_data: MapData, lane_ids: list[str] | tuple[str, ...]) -> Polyline:
    """The concatenated centrelines of consecutive lanes as one polyline."""
    by_id = lane_by_id(map_data)
    parts = [by_id[lid].centerline for lid in lane_ids]
    return Polyline.from_xy(np.vstack(parts))


# ------------------------------------------------------------------------------------ corridor
@dataclass(frozen=True, slots=True)
class Corridor:
    """A generated corridor. ``lanes[k]`` lists the lane ids of curb-index k along the road
    (one per roadblock); ``oncoming[k]`` the same for the opposite carriageway (its own curb
    lane first). ``crosswalk_s`` is the arc length of the crosswalk centre along lane 0."""

    map: MapData
    roadblocks: tuple[str, ...]
    lanes: tuple[tuple[str, ...], ...]
    oncoming: tuple[tuple[str, ...], ...]
    lane_width: float
    speed_limit: float
    crosswalk_s: float | None = None
    bay: tuple[float, float] | None = None  # (s_from, s_to) along lane 0, kerb side
    strip: tuple[float, float] | None = None  # parking strip along lane 0, kerb side

    def lane_path(self, k: int) -> Polyline:
        return chain_path(self.map, self.lanes[k])

    def oncoming_path(self, k: int) -> Polyline:
        return chain_path(self.map, self.oncoming[k])


def build_corridor(*, num_lanes: int, lane_width: float, speed_limit: float,
                   length_in: float, radius: float | None, angle: float, length_out: float,
                   oncoming_lanes: int = 1, bay: tuple[float, float] | None = None,
                   strip: tuple[float, float] | None = None,
                   crosswalk_s: float | None = None, cfg: MapConfig = MAP_CFG) -> Corridor:
    """A one-way road of three roadblocks (straight, arc, straight) plus an oncoming carriageway.

    ``bay`` / ``strip``: arc-length ranges of lane 0's first roadblock with a kerb-side area
    (a pick-up/drop-off bay or a parking strip, both nuPlan ``carpark_areas``).
    """
    pieces = arc_reference(length_in, radius, angle, length_out, cfg.point_spacing)
    # Normals of the whole line, split per piece (the joint points are shared).
    whole = np.vstack([pieces[0], *(p[1:] for p in pieces[1:])])
    cuts = np.cumsum([0, len(pieces[0]) - 1, len(pieces[1]) - 1, len(pieces[2]) - 1])
    n_all = left_normals(whole)
    normals = [n_all[cuts[i]:cuts[i + 1] + 1] for i in range(3)]
    nb = NetworkBuilder()
    rbs = ("rb-fwd-0", "rb-fwd-1", "rb-fwd-2")
    ids = [nb.roadblock(rb, ref, num_lanes, lane_width, speed_limit, n)
           for rb, ref, n in zip(rbs, pieces, normals)]
    for a, b in zip(ids[:-1], ids[1:]):
        for la, lb in zip(a, b):
            nb.link(la, lb)
    onc_rbs = ("rb-onc-2", "rb-onc-1", "rb-onc-0")
    onc_ids = []
    if oncoming_lanes:
        # The oncoming carriageway: reversed reference, its curb lane farthest left of ours.
        gap = (num_lanes - 1) * lane_width + (oncoming_lanes - 1) * lane_width + lane_width
        for rb, ref, n in zip(onc_rbs, pieces[::-1], normals[::-1]):
            rev = offset_line(ref, gap, n)[::-1]
            onc_ids.append(nb.roadblock(rb, rev, oncoming_lanes, lane_width, speed_limit, -n[::-1]))
        for a, b in zip(onc_ids[:-1], onc_ids[1:]):
            for la, lb in zip(a, b):
                nb.link(la, lb)
    first = pieces[0]
    s_first = Polyline.from_xy(first)
    for rng_s in (bay, strip):
        if rng_s is None:
            continue
        seg = s_first.substring(*rng_s)
        inner = offset_line(seg, -lane_width / 2)
        outer = offset_line(seg, -lane_width / 2 - cfg.strip_width)
        nb.carparks.append(_ring_between(inner, outer))
    if crosswalk_s is not None:
        c = s_first.interpolate(crosswalk_s)
        along = np.array([np.cos(c[2]), np.sin(c[2])])
        across = np.array([-along[1], along[0]])
        lo = -lane_width / 2 - (cfg.strip_width if strip or bay else 0.0) - 1.0
        hi = (num_lanes - 0.5) * lane_width + (oncoming_lanes * lane_width) + 1.0
        hw = cfg.crosswalk_width / 2
        nb.crosswalks.append(np.array([c[:2] + lo * across - hw * along, c[:2] + lo * across + hw * along,
                                       c[:2] + hi * across + hw * along, c[:2] + hi * across - hw * along]))
    lanes_by_k = tuple(tuple(rb_ids[k] for rb_ids in ids) for k in range(num_lanes))
    onc_by_k = tuple(tuple(rb_ids[k] for rb_ids in onc_ids) for k in range(oncoming_lanes)) if onc_ids else ()
    return Corridor(nb.build(), rbs, lanes_by_k, onc_by_k, lane_width, speed_limit,
                    crosswalk_s, bay, strip)


# -------------------------------------------------------------------------------- intersection
#: Arm order: east, north, west, south (counter-clockwise); arm a points outward at a * 90 deg.
ARMS = ("e", "n", "w", "s")


def _turn_of(a: int, b: int) -> str:
    """Movement from inbound arm a to outbound arm b: right, straight or left (right-hand traffic)."""
    return {1: "right", 2: "straight", 3: "left"}[(b - a) % 4] if (b - a) % 4 else "u"


def bezier(p0: np.ndarray, h0: float, p1: np.ndarray, h1: float, n: int) -> np.ndarray:
    """Cubic Bezier from pose (p0, h0) to (p1, h1); for a right angle the control arms make it
    within 0.03 % of a circular arc. Shape (n, 2)."""
    chord = float(np.linalg.norm(p1 - p0))
    turn = abs(float(np.sin(h1 - h0))) > 0.5
    # Quarter circle of radius R = chord / sqrt(2): control arm 0.5523 R; a straight: chord / 3.
    k = 0.5523 * chord / np.sqrt(2.0) if turn else chord / 3.0
    c0 = p0 + k * np.array([np.cos(h0), np.sin(h0)])
    c1 = p1 - k * np.array([np.cos(h1), np.sin(h1)])
    t = np.linspace(0.0, 1.0, n)[:, None]
    return ((1 - t) ** 3) * p0 + 3 * ((1 - t) ** 2) * t * c0 + 3 * (1 - t) * t ** 2 * c1 + t ** 3 * p1


@dataclass(frozen=True, slots=True)
class Intersection:
    """A generated four-way intersection.

    ``inbound[a][k]`` / ``outbound[a][k]``: lane id of arm a, curb index k. ``connector[(a, k,
    b)]``: the connector from inbound lane (a, k) to outbound arm b. ``phase_of_arm[a]``: 0 for
    the east-west arms, 1 for north-south. ``half`` is the half-size of the intersection box.
    """

    map: MapData
    inbound: tuple[tuple[str, ...], ...]
    outbound: tuple[tuple[str, ...], ...]
    connector: dict[tuple[int, int, int], str]
    num_lanes: int
    lane_width: float
    arm_length: float
    half: float
    speed_limit: float

    def route(self, a: int, k: int, b: int) -> tuple[list[str], tuple[str, str, str]]:
        """Lane ids and roadblock ids of the movement from inbound (a, k) to arm b."""
        conn = self.connector[(a, k, b)]
        by_id = lane_by_id(self.map)
        out = by_id[conn].successors[0]
        lanes = [self.inbound[a][k], conn, out]
        return lanes, tuple(by_id[l].roadblock_id for l in lanes)

    def crosswalk_center_offset(self) -> float:
        """Radial distance of the crosswalk centreline from the intersection centre (m)."""
        return self.half - MAP_CFG.crosswalk_from_stop - MAP_CFG.crosswalk_width / 2


def build_intersection(*, num_lanes: int, lane_width: float, arm_length: float,
                       speed_limit: float, turn_speed: float, cfg: MapConfig = MAP_CFG) -> Intersection:
    """Four arms, ``num_lanes`` each way; every inbound lane goes straight, the curb lane also
    turns right, the innermost lane also turns left."""
    nb = NetworkBuilder()
    road_half = num_lanes * lane_width  # from the median to the outer edge
    half = road_half + cfg.box_margin + cfg.crosswalk_from_stop + cfg.crosswalk_width + cfg.box_inner
    inbound, outbound = [], []
    ends: dict[tuple[str, int, int], tuple[np.ndarray, float]] = {}
    for a, name in enumerate(ARMS):
        th = a * np.pi / 2
        u = np.array([np.cos(th), np.sin(th)])
        r = np.linspace(half, half + arm_length, int(np.ceil(arm_length / cfg.point_spacing)) + 1)
        # Outbound runs outward along u on the right of the median (-left_u side); inbound runs
        # toward the centre on the other side. The references are the curb lanes (index 0),
        # farthest from the median; further lanes are offset toward it.
        left_u = np.array([-u[1], u[0]])
        curb = (num_lanes - 0.5) * lane_width
        out_ref = r[:, None] * u - left_u * curb
        in_ref = r[::-1, None] * u + left_u * curb
        outbound.append(tuple(nb.roadblock(f"rb-{name}-out", out_ref, num_lanes, lane_width, speed_limit)))
        inbound.append(tuple(nb.roadblock(f"rb-{name}-in", in_ref, num_lanes, lane_width, speed_limit)))
        for k in range(num_lanes):
            cin = offset_line(in_ref, k * lane_width)
            cout = offset_line(out_ref, k * lane_width)
            ends[("in", a, k)] = (cin[-1], th + np.pi)
            ends[("out", a, k)] = (cout[0], th)
        # A stop line across each inbound lane at the box edge; the crosswalk inside the box.
        for k in range(num_lanes):
            cin = offset_line(in_ref, k * lane_width)[-1]
            poly = np.array([
                cin + left_u * (lane_width / 2), cin - left_u * (lane_width / 2),
                cin - left_u * (lane_width / 2) + u * cfg.stop_line_depth,
                cin + left_u * (lane_width / 2) + u * cfg.stop_line_depth,
            ])
            nb.stop_lines.append(StopLine(f"stop-{name}-{k}", poly, None))
        c_in = half - cfg.crosswalk_from_stop
        c_out = c_in - cfg.crosswalk_width
        edge = road_half + 1.0
        nb.crosswalks.append(np.array([
            c_in * u + edge * left_u, c_in * u - edge * left_u,
            c_out * u - edge * left_u, c_out * u + edge * left_u,
        ]))
    connector: dict[tuple[int, int, int], str] = {}
    stop_lines = []
    for a in range(4):
        for b in range(4):
            turn = _turn_of(a, b)
            if turn == "u":
                continue
            ks = {"straight": range(num_lanes), "right": [0], "left": [num_lanes - 1]}[turn]
            for k in ks:
                kb = k if turn == "straight" else (0 if turn == "right" else num_lanes - 1)
                p0, h0 = ends[("in", a, k)]
                p1, h1 = ends[("out", b, kb)]
                h1u = h0 + {"straight": 0.0, "left": np.pi / 2, "right": -np.pi / 2}[turn]
                center = bezier(p0, h0, p1, h1u, cfg.connector_points)
                cid = f"lc-{ARMS[a]}{k}-{ARMS[b]}{kb}"
                limit = speed_limit if turn == "straight" else turn_speed
                nb.connector(cid, f"rbc-{ARMS[a]}-{ARMS[b]}", center, lane_width, limit,
                             inbound[a][k], outbound[b][kb])
                connector[(a, k, b)] = cid
    # Each inbound lane's stop line guards its straight connector (nuPlan links one connector).
    for sl in nb.stop_lines:
        name, k = sl.id.split("-")[1], int(sl.id.split("-")[2])
        a = ARMS.index(name)
        stop_lines.append(StopLine(sl.id, sl.polygon, connector[(a, k, (a + 2) % 4)]))
    nb.stop_lines = stop_lines
    nb.intersections.append(np.array([[half, half], [-half, half], [-half, -half], [half, -half]]))
    return Intersection(nb.build(), tuple(inbound), tuple(outbound), connector, num_lanes,
                        lane_width, arm_length, half, speed_limit)


# --------------------------------------------------------------------------------- signal plan
def phase_status(num_steps: int, dt: float, green_from: float, green_to: float,
                 yellow: float = MAP_CFG.yellow_duration) -> np.ndarray:
    """One signal group's status per step (T,) int8: green in [green_from, green_to), yellow for
    ``yellow`` seconds after, red otherwise."""
    t = np.arange(num_steps) * dt
    out = np.full(num_steps, LightStatus.RED, np.int8)
    out[(t >= green_from) & (t < green_to)] = LightStatus.GREEN
    out[(t >= green_to) & (t < green_to + yellow)] = LightStatus.YELLOW
    return out


def two_phase_plan(num_steps: int, dt: float, ns_green: tuple[float, float],
                   yellow: float = MAP_CFG.yellow_duration,
                   all_red: float = MAP_CFG.all_red_duration) -> tuple[np.ndarray, np.ndarray]:
    """Statuses (T,) of the north-south and east-west groups of a fixed-time two-phase plan.

    North-south is green over ``ns_green`` (it may start before 0 or end after the log), then
    yellow. East-west is green whenever north-south is neither green nor yellow nor within the
    all-red clearance on either side, and shows yellow before its own red begins.
    """
    g0, g1 = ns_green
    ns = phase_status(num_steps, dt, g0, g1, yellow)
    ew_before = phase_status(num_steps, dt, -1e9, g0 - all_red - yellow, yellow)
    ew_after = phase_status(num_steps, dt, g1 + yellow + all_red, 1e9, yellow)
    ew = np.where(ew_before != LightStatus.RED, ew_before, ew_after).astype(np.int8)
    return ns, ew
