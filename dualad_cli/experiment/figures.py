"""Pictures of a run (``dualad plot``): velocity profiles, bird's-eye views, score bars.

- ``velocity_figure``: the paper's Fig. 5, the ego's speed over time for the bare planner and
  each model variant on one scenario; the model's speed cap as a step line in the variant's
  colour, a marker at each moment the model answered (a cross where it gave no usable answer),
  and each variant's first at-fault collision.
- ``birdseye_figure``: one rollout from above: the map, the ego path coloured by speed, ego and
  agent boxes (as driven: log replay or IDM) at a few chosen times, and the first at-fault
  collision.
- ``score_bars``: per set, the table's score of every variant (bars per mode) with its failed
  jobs.

Every figure is at least ``MIN_WIDTH_PX`` wide, has labelled axes with units and a legend, and
uses the Agg backend with fixed settings (same inputs, same PNG bytes on one matplotlib).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from dualad_cli.experiment.plots import PlotStyle, draw_map
from dualad_cli.geometry import box_corners
from dualad_cli.scenario.map_index import MapIndex
from dualad_cli.scenario.model import AgentKind
from dualad_cli.sim.state import Rollout

#: The narrowest picture written (px).
MIN_WIDTH_PX = 1200
DPI = 100
#: Colours of the variants of one planner, bare first (matplotlib's tab10 without red, which
#: marks collisions).
VARIANT_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                   "#bcbd22", "#7f7f7f")
COLLISION = "#d62728"
#: Bird's-eye view: agent and ego boxes are drawn at these times (s from the start) and at the
#: first at-fault collision.
SNAPSHOT_TIMES = (0.0, 5.0, 10.0)


@dataclass(frozen=True)
class Trace:
    """One variant of a velocity figure: a label, its rollout, its model answers and the
    sample of its first at-fault collision (None without one)."""

    label: str
    rollout: Rollout
    answer_steps: np.ndarray
    answer_speeds: np.ndarray
    collision_step: int | None = None


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", metadata={"Software": None})
    return path


def first_at_fault_collision(rollout: Rollout, map_index: MapIndex) -> tuple[int, int] | None:
    """(sample, agent column) of the first at-fault collision, scored as the metrics score it."""
    from dualad_cli.metrics.context import MetricContext

    ev = MetricContext.build(rollout, map_index).collisions
    at = np.flatnonzero(ev.at_fault)
    if at.size == 0:
        return None
    return int(ev.step[at[0]]), int(ev.agent[at[0]])


def velocity_figure(traces: Sequence[Trace], path: str | Path, title: str) -> Path:
    """Speed (m/s) over time (s) of each trace; caps as step lines, answers and collisions
    marked (see the module docstring)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(13.0, 6.0), dpi=DPI)
    try:
        top = 1.0
        for i, tr in enumerate(traces):
            colour = VARIANT_COLOURS[i % len(VARIANT_COLOURS)]
            e = tr.rollout.ego
            t = e.t - e.t[0]
            v = np.hypot(e.vx, e.vy)
            top = max(top, float(np.nanmax(v)))
            ax.plot(t, v, color=colour, lw=2.2, label=f"{tr.label}: speed", zorder=3)
            cap = tr.rollout.planner_info.get("llm_cap")
            if cap is not None and np.isfinite(cap).any():
                ax.plot(t, cap, color=colour, lw=1.4, ls="--", drawstyle="steps-post",
                        label=f"{tr.label}: speed cap", zorder=2)
            if len(tr.answer_steps):
                steps = np.clip(tr.answer_steps.astype(int), 0, len(t) - 1)
                ok = np.isfinite(tr.answer_speeds)
                if ok.any():
                    top = max(top, float(np.max(tr.answer_speeds[ok])))
                    ax.scatter(t[steps[ok]], tr.answer_speeds[ok], s=46, marker="o",
                               facecolor="white", edgecolor=colour, lw=1.6, zorder=4,
                               label=f"{tr.label}: model answer")
                if (~ok).any():
                    ax.scatter(t[steps[~ok]], np.zeros(int((~ok).sum())), s=60, marker="x",
                               color=colour, zorder=4, label=f"{tr.label}: no usable answer")
            if tr.collision_step is not None:
                k = tr.collision_step
                ax.scatter([t[k]], [v[k]], s=220, marker="X", color=COLLISION, edgecolor="black",
                           lw=0.8, zorder=5, label=f"{tr.label}: at-fault collision "
                                                   f"(t = {t[k]:.1f} s)")
                ax.axvline(t[k], color=COLLISION, lw=0.8, ls=":", zorder=1)
        ax.set_ylim(0.0, top * 1.15 + 0.5)
        ax.set_xlim(left=0.0)
        ax.set_xlabel("time (s)", fontsize=12)
        ax.set_ylabel("ego speed (m/s)", fontsize=12)
        ax.set_title(title, fontsize=13)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=11)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=10, framealpha=0.95)
        fig.tight_layout()
        return _save(fig, path)
    finally:
        plt.close(fig)


def key_step(rollout: Rollout, collision: tuple[int, int] | None) -> int:
    """The sample a close-up shows: the first at-fault collision, else the ego's closest
    approach to a moving road user (0 when there is none)."""
    if collision is not None:
        return collision[0]
    from dualad_cli.scenario.model import AGENT_KINDS

    e, a = rollout.ego, rollout.agents
    d = rollout.params.rear_axle_to_center
    cx, cy = e.x + d * np.cos(e.heading), e.y + d * np.sin(e.heading)
    n = min(len(cx), a.num_steps)
    moving = np.isin(a.kind, [int(k) for k in AGENT_KINDS])
    if n == 0 or not moving.any():
        return 0
    dist = np.hypot(a.x[:n, moving] - cx[:n, None], a.y[:n, moving] - cy[:n, None])
    dist = np.where(a.valid[:n, moving], dist, np.inf)
    return int(np.argmin(dist.min(1))) if np.isfinite(dist).any() else 0


def birdseye_figure(rollout: Rollout, path: str | Path, title: str,
                    map_index: MapIndex | None = None,
                    collision: tuple[int, int] | None = None,
                    times: Sequence[float] = SNAPSHOT_TIMES, style: PlotStyle = PlotStyle()) -> Path:
    """The rollout from above (see the module docstring); ``collision`` = (sample, agent).

    Two panels: the whole rollout, and a close-up (36 m high) around ``key_step`` (the collision, or
    the closest approach) with the boxes 1 s before, at and 1 s after it.
    """
    plt = _plt()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    sc = rollout.scenario
    index = map_index or MapIndex(sc.map)
    e, p = rollout.ego, rollout.params
    t = e.t - e.t[0]
    d = p.rear_axle_to_center
    cx, cy = e.x + d * np.cos(e.heading), e.y + d * np.sin(e.heading)
    a = rollout.agents
    steps = sorted({int(np.argmin(np.abs(t - tt))) for tt in times if tt <= t[-1] + 1e-9}
                   | ({collision[0]} if collision else set()))
    k0 = key_step(rollout, collision)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    close_steps = sorted({max(0, k0 - int(round(1.0 / dt))), k0,
                          min(len(t) - 1, k0 + int(round(1.0 / dt)))})
    # Overview frame: the ego path and the agents near it at the marked times, plus a margin;
    # the panel takes the frame's aspect (a straight road gives a wide, short panel).
    frame_pts = [np.stack([cx, cy], -1)]
    for k in steps:
        if k < a.num_steps:
            m = a.valid[k] & (np.hypot(a.x[k] - cx[k], a.y[k] - cy[k]) < 60.0)
            frame_pts.append(np.stack([a.x[k, m], a.y[k, m]], -1))
    allp = np.vstack(frame_pts)
    lo, hi = allp.min(0) - style.margin, allp.max(0) + style.margin
    span = np.maximum(hi - lo, 40.0)
    mid = 0.5 * (lo + hi)
    lo, hi = mid - span / 2, mid + span / 2
    width_in = 13.0
    top_h = float(np.clip(width_in * 0.85 * span[1] / span[0], 3.5, 9.0))
    fig, (ax, az) = plt.subplots(2, 1, figsize=(width_in, top_h + 7.5), dpi=DPI,
                                 gridspec_kw={"height_ratios": [top_h, 6.5]})
    try:
        lc = _draw_rollout(ax, rollout, index, style, steps, collision, label_agents=False)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_title(f"{title}: whole rollout", fontsize=13)
        _draw_rollout(az, rollout, index, style, close_steps, collision, label_agents=True)
        half = 18.0
        az.set_xlim(cx[k0] - 1.6 * half, cx[k0] + 1.6 * half)
        az.set_ylim(cy[k0] - half, cy[k0] + half)
        what = "first at-fault collision" if collision else "closest approach to a road user"
        az.set_title(f"close-up at the {what}, t = {t[k0]:.1f} s (boxes at "
                     f"{', '.join(f'{t[k]:.1f}' for k in close_steps)} s)", fontsize=12)
        for axis in (ax, az):
            axis.set_aspect("equal", adjustable="datalim")
            axis.set_xlabel("x (m)", fontsize=12)
            axis.set_ylabel("y (m)", fontsize=12)
            axis.tick_params(labelsize=11)
        cb = fig.colorbar(lc, cax=fig.add_axes([0.925, 0.15, 0.015, 0.75]))
        cb.set_label("ego speed (m/s)", fontsize=12)
        colours = dict(style.kinds)
        handles = [Line2D([], [], color="black", lw=1.2, label="ego box (label = time)"),
                   Line2D([], [], color="#21918c", lw=4, label="ego path (colour = speed)")]
        if collision is not None:
            k, n = collision
            kind = AgentKind(int(a.kind[n])).label if n < a.num_agents else "agent"
            handles.append(Line2D([], [], marker="*", color=COLLISION, ls="", markersize=16,
                                  markeredgecolor="black",
                                  label=f"first at-fault collision, t = {t[k]:.1f} s ({kind}, "
                                        "red outline)"))
        handles += [Patch(color=colours[AgentKind(k)], label=f"{AgentKind(k).label} (label = "
                          "time in s; fainter = earlier)") for k in sorted({int(k) for k in a.kind})]
        fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=10, framealpha=0.95)
        fig.subplots_adjust(left=0.06, right=0.9, top=0.96, bottom=0.1, hspace=0.25)
        return _save(fig, path)
    finally:
        plt.close(fig)


def _draw_rollout(ax, rollout: Rollout, index: MapIndex, style: PlotStyle, steps: Sequence[int],
                  collision: tuple[int, int] | None, label_agents: bool):
    """Map, speed-coloured ego path, ego and agent boxes at ``steps``, the collision; returns
    the path's LineCollection (for the colour bar)."""
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon as MplPolygon

    e, p, a = rollout.ego, rollout.params, rollout.agents
    t = e.t - e.t[0]
    d = p.rear_axle_to_center
    cx, cy = e.x + d * np.cos(e.heading), e.y + d * np.sin(e.heading)
    speed = np.hypot(e.vx, e.vy)
    colours = dict(style.kinds)
    draw_map(ax, rollout.scenario, index, style)
    pts = np.stack([cx, cy], -1)
    lc = LineCollection(np.stack([pts[:-1], pts[1:]], 1), cmap="viridis", linewidths=4.0,
                        zorder=5)
    lc.set_array(0.5 * (speed[:-1] + speed[1:]))
    lc.set_clim(0.0, max(1.0, float(speed.max())))
    ax.add_collection(lc)
    for j, k in enumerate(steps):
        alpha = 0.3 + 0.65 * (j + 1) / len(steps)
        ec = box_corners(cx[k], cy[k], e.heading[k], p.length, p.width)
        ax.add_patch(MplPolygon(ec, closed=True, fc="none", ec="black", lw=1.2, zorder=7))
        ax.annotate(f"{t[k]:.1f} s", (cx[k], cy[k]), xytext=(0, 12), textcoords="offset points",
                    ha="center", fontsize=10, zorder=12, clip_on=True,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8))
        if k >= a.num_steps:
            continue
        show = a.valid[k] & (np.hypot(a.x[k] - cx[k], a.y[k] - cy[k]) < 60.0)
        if not show.any():
            continue
        corners = box_corners(a.x[k, show], a.y[k, show], a.heading[k, show], a.length[show],
                              a.width[show])
        for c, kind in zip(corners, a.kind[show]):
            ax.add_patch(MplPolygon(c, closed=True, fc=colours[AgentKind(int(kind))],
                                    ec="black", lw=0.5, alpha=alpha, zorder=8))
        if label_agents:
            for n in np.flatnonzero(show):
                ax.annotate(f"{t[k]:.1f}", (a.x[k, n], a.y[k, n]), xytext=(0, -12),
                            textcoords="offset points", ha="center", va="center", fontsize=9,
                            color="#222222", zorder=9, clip_on=True)
    if collision is not None:
        k, n = collision
        if n < a.num_agents and k < a.num_steps:
            hit = box_corners(a.x[k, n], a.y[k, n], a.heading[k, n], a.length[n], a.width[n])
            ax.add_patch(MplPolygon(hit, closed=True, fc="none", ec=COLLISION, lw=2.5, zorder=10))
        ax.scatter([cx[k]], [cy[k]], s=260, marker="*", color=COLLISION, edgecolor="black",
                   zorder=11, alpha=0.9)
    return lc


def score_bars(wide, path: str | Path, title: str = "Closed-loop score per set") -> Path:
    """One panel per set: a bar per (variant, mode) of the summary's wide table, the score
    (0-100) written on top, ``n failed`` under it when jobs failed."""
    from dualad_cli.experiment.sets import set_label
    from dualad_cli.experiment.tables import MODE_LABEL, SET_KEY, variant_label

    plt = _plt()
    sets = list(dict.fromkeys(wide[SET_KEY])) if len(wide) else [""]
    modes = [lb for lb in MODE_LABEL.values() if lb in wide.columns]
    n_var = max(1, max((int((wide[SET_KEY] == s).sum()) for s in sets), default=1))
    width_in = max(MIN_WIDTH_PX / DPI, 1.2 + 0.9 * n_var * max(1, len(modes)))
    fig, axes = plt.subplots(len(sets), 1, figsize=(width_in, 4.8 * len(sets)), dpi=DPI,
                             squeeze=False)
    mode_colours = ("#4c72b0", "#dd8452")
    try:
        for ax, s in zip(axes[:, 0], sets):
            sub = wide[wide[SET_KEY] == s]
            labels = [variant_label(p, l, e) for p, l, e in
                      zip(sub["planner"], sub["llm"], sub["encoder"])]
            x = np.arange(len(sub))
            bw = 0.8 / max(1, len(modes))
            for j, lb in enumerate(modes):
                vals = sub[lb].to_numpy(dtype=float)
                pos = x + (j - (len(modes) - 1) / 2) * bw
                ax.bar(pos, np.nan_to_num(vals), bw * 0.95, color=mode_colours[j % 2], label=lb)
                for xi, v, f in zip(pos, vals, sub[f"{lb} failed"]):
                    if math.isnan(v):
                        continue
                    ax.text(xi, v + 1.0, f"{v:.1f}", ha="center", va="bottom", fontsize=9)
                    if int(f):
                        ax.text(xi, 2.0, f"{int(f)} failed", ha="center", va="bottom",
                                fontsize=8, rotation=90, color="white")
            ax.set_xticks(x)
            ax.set_xticklabels(labels, rotation=20, ha="right", fontsize=10)
            ax.set_ylim(0, 115)
            ax.set_ylabel("closed-loop score (0-100)", fontsize=11)
            ax.set_title(f"set: {set_label(s)}", fontsize=12)
            ax.grid(True, axis="y", alpha=0.3)
            ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=10)
        axes[-1, 0].set_xlabel("planner variant", fontsize=11)
        fig.suptitle(title, fontsize=13)
        fig.tight_layout()
        return _save(fig, path)
    finally:
        plt.close(fig)


# --------------------------------------------------------------------------- a run's pictures

PLOT_DIR = "plots"
#: ``dualad plot`` without ``--scenario``: this many scenarios, those whose score the model
#: changed most (or, without model variants, the lowest scores).
DEFAULT_TOP = 3


def _file_part(text: str) -> str:
    from dualad_cli.experiment.rollout_store import _UNSAFE

    return _UNSAFE.sub("-", str(text)).strip(".-")[:60] or "x"


def pick_scenarios(rows, top: int = DEFAULT_TOP) -> list[str]:
    """The ``top`` scenario ids where a model variant moved the score most against its bare
    planner (same planner and mode), else the lowest-scoring ones; ties by id."""
    from dualad_cli.experiment.tables import NO_LLM, STATUS_OK

    ok = [r for r in rows if r.get("status") == STATUS_OK and r.get("score") not in ("", None)]
    bare = {(r["scenario_id"], r["planner"], r["mode"]): float(r["score"]) for r in ok
            if r.get("llm") in ("", NO_LLM)}
    moved: dict[str, float] = {}
    for r in ok:
        b = bare.get((r["scenario_id"], r["planner"], r["mode"]))
        if r.get("llm") not in ("", NO_LLM) and b is not None:
            moved[r["scenario_id"]] = max(moved.get(r["scenario_id"], 0.0), abs(float(r["score"]) - b))
    if moved:
        return [k for k, _ in sorted(moved.items(), key=lambda kv: (-kv[1], kv[0]))][:top]
    low: dict[str, float] = {}
    for (sid, _p, _m), v in bare.items():
        low[sid] = min(low.get(sid, math.inf), v)
    return [k for k, _ in sorted(low.items(), key=lambda kv: (kv[1], kv[0]))][:top]


def plot_run(results_dir: str | Path, *, scenarios: Sequence[str] = (),
             planners: Sequence[str] = (), modes: Sequence[str] = (),
             top: int = DEFAULT_TOP) -> list[Path]:
    """Write the pictures of a run folder into ``DIR/plots``; returns the files written.

    Always the per-set score bars; for each chosen scenario (``scenarios``, or
    ``pick_scenarios``), planner and mode with saved rollouts, a velocity figure of the bare
    planner and its model variants and a bird's-eye view of each variant. Raises DualadError
    when a named scenario has no saved rollout.
    """
    from dualad_cli.errors import DualadError
    from dualad_cli.experiment.rollout_store import ROLLOUT_DIR, load_rollout, rollout_path
    from dualad_cli.experiment.runner import load_results, row_key
    from dualad_cli.experiment.tables import MODE_LABEL, NO_LLM, STATUS_OK, summarize, variant_label
    from dualad_cli.scenario.io import load_scenario

    out = Path(results_dir)
    rows = load_results(out)
    plots = out / PLOT_DIR
    written = [score_bars(summarize(rows).wide, plots / "scores_by_set.png")]
    saved = [r for r in rows if r.get("status") == STATUS_OK
             and (not planners or r["planner"] in planners) and (not modes or r["mode"] in modes)
             and rollout_path(out, row_key(r)).is_file()]
    if scenarios:
        have = {r["scenario_id"] for r in saved}
        lost = [s for s in scenarios if s not in have]
        if lost:
            raise DualadError(f"{out / ROLLOUT_DIR}: no saved rollout of scenario(s) "
                              f"{', '.join(lost)} (with the --planner / --mode filters); run with "
                              "--save-rollouts to keep them")
        chosen = list(dict.fromkeys(scenarios))
    else:
        chosen = pick_scenarios(saved, top)
    for sid in chosen:
        mine = [r for r in saved if r["scenario_id"] == sid]
        scenario = load_scenario(mine[0]["scenario_file"])
        index = MapIndex(scenario.map)
        groups = list(dict.fromkeys((r["planner"], r["mode"]) for r in mine))
        for planner, mode in groups:
            variants = sorted((r for r in mine if (r["planner"], r["mode"]) == (planner, mode)),
                              key=lambda r: r["llm"] not in ("", NO_LLM))
            traces = []
            for r in variants:
                sr = load_rollout(rollout_path(out, row_key(r)))
                ro = sr.to_rollout(scenario)
                coll = first_at_fault_collision(ro, index)
                label = variant_label(planner, r["llm"], r["encoder"])
                traces.append(Trace(label, ro, sr.answer_steps, sr.answer_speeds,
                                    None if coll is None else coll[0]))
                score = float(r["score"]) * 100.0
                name = "__".join(_file_part(x) for x in (sid, planner, r["llm"], r["encoder"], mode))
                written.append(birdseye_figure(
                    ro, plots / f"bev__{name}.png",
                    f"{sid}: {label}, {MODE_LABEL.get(mode, mode)} = {score:.1f}", index, coll))
            name = "__".join(_file_part(x) for x in (sid, planner, mode))
            written.append(velocity_figure(
                traces, plots / f"velocity__{name}.png",
                f"{sid} ({scenario.scenario_type}): {planner}, {MODE_LABEL.get(mode, mode)}"))
    return written


__all__ = ["MIN_WIDTH_PX", "Trace", "first_at_fault_collision", "velocity_figure",
           "birdseye_figure", "key_step", "score_bars", "PLOT_DIR", "DEFAULT_TOP", "pick_scenarios",
           "plot_run"]
