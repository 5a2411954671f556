"""Pictures of scenes: lanes, drivable area, crosswalks, agents, the logged and simulated ego.

Uses matplotlib's Agg backend (no display) and fixed figure settings, so the same scene gives
the same PNG bytes on the same matplotlib version (no time stamps in the metadata).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualad_cli.errors import DualadError
from dualad_cli.geometry import box_corners
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind, Scenario
from dualad_cli.sim.state import Rollout


#: Velocity arrows show this many seconds of travel (m/s x s = m).
ARROW_S = 2.0


@dataclass(frozen=True, slots=True)
class PlotStyle:
    """Figure settings: size in inches, dpi, margin around the scene (m), colours by kind."""

    size: tuple[float, float] = (8.0, 8.0)
    dpi: int = 110
    margin: float = 15.0
    drivable: str = "#e6e6e6"
    lane_edge: str = "#9a9a9a"
    connector_edge: str = "#c4a46b"
    centerline: str = "#bdbdbd"
    crosswalk: str = "#f2d7a8"
    route: str = "#cfe3f7"
    ego: str = "#d62728"
    sim_ego: str = "#1f77b4"
    #: Font size of ticks and legend (labels and title are 2 pt larger); agent path width.
    font: float = 7.0
    path_width: float = 0.5
    kinds: tuple[tuple[AgentKind, str], ...] = (
        (AgentKind.VEHICLE, "#2ca02c"), (AgentKind.PEDESTRIAN, "#9467bd"),
        (AgentKind.BICYCLE, "#ff7f0e"), (AgentKind.TRAFFIC_CONE, "#8c564b"),
        (AgentKind.BARRIER, "#7f7f7f"), (AgentKind.CZONE_SIGN, "#bcbd22"),
        (AgentKind.GENERIC_OBJECT, "#17becf"),
    )


def _fill(ax, geom, **kw) -> None:
    for g in getattr(geom, "geoms", [geom]):
        if g.geom_type == "Polygon" and not g.is_empty:
            x, y = np.asarray(g.exterior.coords).T
            ax.fill(x, y, **kw)


def draw_map(ax, scenario: Scenario, index: MapIndex, style: PlotStyle = PlotStyle()) -> None:
    """The map layers under a scene: drivable area, route lanes, crosswalks, lane edges and
    centre lines (z-orders 0-2, so agents and paths drawn later lie on top)."""
    _fill(ax, index.drivable_area, color=style.drivable, lw=0, zorder=0)
    route = set(index.route_lanes(scenario.route_roadblock_ids))
    for i, poly in enumerate(index.lane_polygons):
        if i in route:
            _fill(ax, poly, color=style.route, lw=0, zorder=1)
    for cw in scenario.map.crosswalks:
        ax.fill(*np.asarray(cw).T, color=style.crosswalk, lw=0, zorder=1)
    for lane in scenario.map.lanes:
        edge = style.connector_edge if lane.is_connector else style.lane_edge
        for b in (lane.left_boundary, lane.right_boundary):
            ax.plot(*b.T, color=edge, lw=0.5, zorder=2)
        ax.plot(*lane.centerline.T, color=style.centerline, lw=0.4, ls="--", zorder=2)


def plot_scenario(scenario: Scenario, path: str | Path, rollout: Rollout | None = None,
                  map_index: MapIndex | None = None, *, step: int = 0,
                  style: PlotStyle = PlotStyle(),
                  window: tuple[float, float, float] | None = None) -> Path:
    """Write a PNG of ``scenario`` at log step ``step``: map, agents as boxes coloured by kind
    (with their paths faint and, when moving, an arrow of the next ``ARROW_S`` seconds of
    travel), the logged ego path and box, and the simulated ego path of ``rollout`` if given.
    ``window`` = (x, y, half height) in m frames that region (1.6 x wider than high) instead
    of the whole scene. Returns the path written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Polygon as MplPolygon

    if not 0 <= step < scenario.num_steps:
        raise DualadError(f"plot step {step} outside the log (0..{scenario.num_steps - 1})")
    index = map_index or MapIndex(scenario.map)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=style.size, dpi=style.dpi)
    try:
        draw_map(ax, scenario, index, style)
        tr = scenario.agents
        colours = dict(style.kinds)
        v = tr.valid[step]
        if v.any():
            corners = box_corners(tr.x[step, v], tr.y[step, v], tr.heading[step, v],
                                  tr.length[v], tr.width[v])
            for c, k in zip(corners, tr.kind[v]):
                ax.add_patch(MplPolygon(c, closed=True, fc=colours[AgentKind(int(k))],
                                        ec="black", lw=0.4, alpha=0.85, zorder=4))
        for i in range(tr.num_agents):
            m = tr.valid[:, i]
            if m.sum() > 1:
                ax.plot(tr.x[m, i], tr.y[m, i], color=colours[AgentKind(int(tr.kind[i]))],
                        lw=style.path_width, alpha=0.45, zorder=3)
        moving = v & (np.hypot(tr.vx[step], tr.vy[step]) > 0.5)
        if moving.any():
            ax.quiver(tr.x[step, moving], tr.y[step, moving], ARROW_S * tr.vx[step, moving],
                      ARROW_S * tr.vy[step, moving], angles="xy", scale_units="xy", scale=1.0,
                      width=0.003, color="black", alpha=0.7, zorder=7)
        e = scenario.ego
        cxy = e.center_xy
        ax.plot(*cxy.T, color=style.ego, lw=1.5, zorder=5, label="logged ego path")
        ev = np.array([e.vx[step] * np.cos(e.heading[step]) - e.vy[step] * np.sin(e.heading[step]),
                       e.vx[step] * np.sin(e.heading[step]) + e.vy[step] * np.cos(e.heading[step])])
        if np.hypot(*ev) > 0.5:
            ax.quiver([cxy[step, 0]], [cxy[step, 1]], [ARROW_S * ev[0]], [ARROW_S * ev[1]],
                      angles="xy", scale_units="xy", scale=1.0, width=0.003, color=style.ego,
                      zorder=7)
        ec = box_corners(cxy[step, 0], cxy[step, 1], e.heading[step], e.params.length,
                         e.params.width)
        ax.add_patch(MplPolygon(ec, closed=True, fc=style.ego, ec="black", lw=0.6, zorder=6))
        handles = [Patch(color=style.ego, label="ego (logged)")]
        if rollout is not None:
            d = e.params.rear_axle_to_center
            sx = rollout.ego.x + d * np.cos(rollout.ego.heading)
            sy = rollout.ego.y + d * np.sin(rollout.ego.heading)
            ax.plot(sx, sy, color=style.sim_ego, lw=1.5, ls="-.", zorder=5)
            handles.append(Patch(color=style.sim_ego, label=f"ego ({rollout.planner}, "
                                                            f"{rollout.mode.value})"))
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], color="black", lw=1.2,
                              label=f"arrow: the next {ARROW_S:.0f} s of travel"))
        present = sorted({int(k) for k in tr.kind})
        handles += [Patch(color=colours[AgentKind(k)], label=AgentKind(k).label) for k in present]
        ax.legend(handles=handles, loc="upper right", fontsize=style.font, framealpha=0.9)
        # Frame the scene: the ego path and the agents near it, plus a margin.
        pts = [cxy]
        if v.any():
            near = np.hypot(tr.x[step, v] - cxy[step, 0], tr.y[step, v] - cxy[step, 1]) < 60.0
            pts.append(np.stack([tr.x[step, v][near], tr.y[step, v][near]], -1))
        if window is not None:
            wx, wy, wh = window
            ax.set_xlim(wx - 1.6 * wh, wx + 1.6 * wh)
            ax.set_ylim(wy - wh, wy + wh)
            ax.set_aspect("equal", adjustable="datalim")
        else:
            allp = np.vstack(pts)
            lo, hi = allp.min(0) - style.margin, allp.max(0) + style.margin
            half = 0.5 * float(max(hi - lo))
            mid = 0.5 * (lo + hi)
            ax.set_xlim(mid[0] - half, mid[0] + half)
            ax.set_ylim(mid[1] - half, mid[1] + half)
            ax.set_aspect("equal")
        ax.set_xlabel("x (m)", fontsize=style.font + 2)
        ax.set_ylabel("y (m)", fontsize=style.font + 2)
        ax.set_title(f"{scenario.id}  ({scenario.source.dataset}, t = "
                     f"{scenario.timestamps[step]:.1f} s)", fontsize=style.font + 2)
        ax.tick_params(labelsize=style.font)
        fig.tight_layout()
        fig.savefig(path, format="png", metadata={"Software": None})
    finally:
        plt.close(fig)
    return path


__all__ = ["PlotStyle", "draw_map", "plot_scenario"]
