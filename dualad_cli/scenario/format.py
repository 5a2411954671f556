"""Scenario log format v2 (v1 loads): its constants and the problem report of reader and writer.

``io`` writes and reads files with these; ``decode`` turns a parsed document into a
``Scenario`` while collecting every ``Problem``. docs/scenario-format.md describes the format.
"""

from __future__ import annotations

from dataclasses import dataclass

from dualad_cli.errors import DualadError
from dualad_cli.scenario.model import AgentKind, LightStatus

#: The version this code writes. A file of a version outside ``READABLE_VERSIONS`` is rejected
#: outright, since its structure may differ in ways the checks cannot describe.
FORMAT_VERSION = 2
#: Versions this code reads, each with its migration rule: v1 is v2 without ``future`` (a v1
#: file loads with ``Scenario.future = None``; a ``future`` key in a v1 file is an error).
READABLE_VERSIONS = (1, 2)

#: File name endings that ``iter_scenario_files`` picks up in a directory.
SCENARIO_SUFFIXES = (".json", ".json.gz")


@dataclass(frozen=True, slots=True)
class Precision:
    """Decimals kept per quantity when writing (formats v1 and v2).

    Chosen so rounding is far below anything a planner or metric resolves, while keeping numbers
    short: positions to 1 mm, headings to 1 urad (0.05 mm of lateral error 50 m ahead), speeds to
    1 mm/s, time to 1 us (logs tick at 0.05-0.1 s). Speed limits keep 4 decimals so that limits
    set in mph (30 mph = 13.4112 m/s) survive exactly.
    """

    position: int = 3
    heading: int = 6
    velocity: int = 3
    acceleration: int = 3
    time: int = 6
    size: int = 3
    #: Ego geometry: 0.1 mm, so that rear_axle_to_center = (front - rear) / 2 of a box given to
    #: the millimetre (a multiple of 0.5 mm) is stored exactly.
    params: int = 4
    speed_limit: int = 4


PRECISION = Precision()


@dataclass(frozen=True, slots=True)
class ListingLimits:
    """How many problems are spelled out, so one broken array cannot flood the report."""

    #: Problems listed in a ScenarioFormatError message; the rest are counted.
    message: int = 50
    #: Bad elements listed per array before one summary line ("... and 140 more").
    per_array: int = 3


LIMITS = ListingLimits()

#: One-letter traffic-light codes, one character per time step.
LIGHT_CODES: dict[LightStatus, str] = {
    LightStatus.GREEN: "G",
    LightStatus.YELLOW: "Y",
    LightStatus.RED: "R",
    LightStatus.UNKNOWN: "U",
}
LIGHT_FROM_CODE = {c: int(s) for s, c in LIGHT_CODES.items()}
KIND_FROM_LABEL = {k.label: int(k) for k in AgentKind}

EGO_FIELDS = ("x", "y", "heading", "vx", "vy", "ax", "ay")
AGENT_FIELDS = ("x", "y", "heading", "vx", "vy")
PARAM_FIELDS = ("width", "front_length", "rear_length", "rear_axle_to_center", "wheelbase", "height")
POLYGON_GROUPS = ("drivable_areas", "crosswalks", "intersections", "carpark_areas")

TOP_KEYS = ("format_version", "id", "scenario_type", "tags", "source", "timestamps", "ego",
             "agents", "map", "route_roadblock_ids", "traffic_lights", "mission_goal", "future")
#: Keys of the logged future (format v2) and of its agents (no kind or size: the agent list has).
FUTURE_KEYS = ("timestamps", "ego", "agents")
FUTURE_AGENT_KEYS = ("id", "valid", *AGENT_FIELDS)
SOURCE_KEYS = ("dataset", "original_id", "license", "defaults", "notes")
EGO_KEYS = (*EGO_FIELDS, "params")
AGENT_KEYS = ("id", "kind", "length", "width", "valid", *AGENT_FIELDS)
LANE_KEYS = ("id", "roadblock_id", "is_connector", "speed_limit", "centerline", "left_boundary",
              "right_boundary", "successors", "predecessors", "left_neighbor", "right_neighbor")
MAP_KEYS = ("lanes", *POLYGON_GROUPS, "stop_lines")
STOP_LINE_KEYS = ("id", "polygon", "lane_connector_id")
LIGHT_KEYS = ("lane_connector_id", "status")

#: Minimum points: a polyline needs a direction, a polygon an area.
MIN_POLYLINE_POINTS = 2
MIN_POLYGON_POINTS = 3


# =================================================================================== problems
@dataclass(frozen=True, slots=True)
class Problem:
    """One thing wrong with a scenario file: where (file, JSON path) and what."""

    file: str
    json_path: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.json_path}: {self.message}"


class ScenarioFormatError(DualadError):
    """A scenario file (or dict) that does not follow the format. ``problems`` lists them all."""

    def __init__(self, problems: list[Problem], limit: int = LIMITS.message):
        self.problems = list(problems)
        first = problems[0].file if problems else "<scenario>"
        lines = [str(p) for p in problems[:limit]]
        if len(problems) > limit:
            lines.append(f"... and {len(problems) - limit} more problems")
        super().__init__(
            f"{first}: invalid scenario ({len(problems)} problem"
            f"{'s' if len(problems) != 1 else ''}):\n" + "\n".join(lines)
        )


class NonFinite(str):
    """What the JSON parser returns for the non-standard literals NaN, Infinity, -Infinity.

    Python's json accepts them by default; keeping them as a distinct type lets the validator
    report them as "not a finite number" at their exact JSON path.
    """
