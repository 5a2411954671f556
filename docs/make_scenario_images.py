"""Render docs/img/scenarios/<type>.png: one example of each built-in scenario type.

Run ``python docs/make_scenario_images.py`` from the repository root after changing the suite.
Each picture shows the scene at the step where the ego comes closest to a moving road user (the
moment the type is about), framed around the ego and that road user, with the expert's logged
path and arrows of the next 2 s of travel. 1320 x 825 px.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dualad_cli.experiment.plots import PlotStyle, plot_scenario
from dualad_cli.scenario.model import AGENT_KINDS
from dualad_cli.scenario.synth import SCENARIO_TYPES, generate_scenario

OUT = Path(__file__).parent / "img" / "scenarios"
SEED = 2024
STYLE = PlotStyle(size=(12.0, 7.5), dpi=110, margin=20.0, font=11.0, path_width=1.2)
#: Half height of the framed region (m): at least this, more when the two are far apart.
MIN_HALF = 22.0


def key_moment(s) -> tuple[int, tuple[float, float, float]]:
    """(step, window): the step of the ego's closest approach to a moving road user and a
    frame around the ego and that road user then (the ego's surroundings without one)."""
    a = s.agents
    c = s.ego.center_xy
    moving = np.flatnonzero(np.isin(a.kind, [int(k) for k in AGENT_KINDS]))
    if moving.size == 0:
        return 0, (float(c[0, 0]), float(c[0, 1]), MIN_HALF)
    d = np.hypot(a.x[:, moving] - c[:, :1], a.y[:, moving] - c[:, 1:])
    d = np.where(a.valid[:, moving], d, np.inf)
    step = int(np.argmin(d.min(1)))
    n = moving[int(np.argmin(d[step]))]
    mx, my = 0.5 * (c[step, 0] + a.x[step, n]), 0.5 * (c[step, 1] + a.y[step, n])
    half = max(MIN_HALF, 0.5 * float(d[step].min()) + 15.0)
    return step, (float(mx), float(my), half)


def main() -> None:
    for i, kind in enumerate(SCENARIO_TYPES):
        s = generate_scenario(kind, SEED, i)
        step, window = key_moment(s)
        plot_scenario(s, OUT / f"{kind}.png", step=step, style=STYLE, window=window)
        print(OUT / f"{kind}.png")


if __name__ == "__main__":
    main()
