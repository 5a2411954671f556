"""Cutting a log into the simulated window and its logged future (``Scenario.future``).

One rule for every producer (importers with ``--max-seconds``, the built-in suite): the first
``n`` steps are the scenario; the steps after them, up to a horizon, become the future. Agents
seen only after the cut are dropped (nothing in the window could see them); the others keep
their columns, so ``future.agents`` lines up with ``scenario.agents``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dualad_cli.scenario.model import EgoTrack, LoggedFuture, Scenario, Tracks, TrafficLights


def split_future(scenario: Scenario, n: int, future_seconds: float | None) -> Scenario:
    """The first ``n`` steps of ``scenario``, the next ``future_seconds`` (None: all) as its
    logged future. ``n`` >= the number of steps returns the scenario unchanged."""
    if n >= scenario.num_steps:
        return scenario
    t = scenario.timestamps
    stop = scenario.num_steps if future_seconds is None else int(
        np.searchsorted(t, t[n - 1] + future_seconds + 1e-6, side="right"))
    sl, fl = slice(0, n), slice(n, stop)
    keep = np.flatnonzero(scenario.agents.valid[sl].any(axis=0))
    tl = scenario.traffic_lights
    future = None
    if stop > n:
        future = LoggedFuture(timestamps=t[fl], ego=_ego_slice(scenario.ego, fl),
                              agents=_columns(scenario.agents.sliced(fl), keep))
    return replace(scenario, timestamps=t[sl], ego=_ego_slice(scenario.ego, sl),
                   agents=_columns(scenario.agents.sliced(sl), keep),
                   traffic_lights=TrafficLights(tl.lane_connector_ids, tl.status[sl]), future=future)


def _ego_slice(e: EgoTrack, sl: slice) -> EgoTrack:
    return EgoTrack(e.x[sl], e.y[sl], e.heading[sl], e.vx[sl], e.vy[sl], e.ax[sl], e.ay[sl],
                    e.params)


def _columns(tr: Tracks, idx: np.ndarray) -> Tracks:
    return Tracks(tuple(tr.ids[i] for i in idx), tr.kind[idx], tr.x[:, idx], tr.y[:, idx],
                  tr.heading[:, idx], tr.vx[:, idx], tr.vy[:, idx], tr.length[idx],
                  tr.width[idx], tr.valid[:, idx])
