"""Render docs/img/scenarios/<type>.png: one example of each built-in scenario type.

Run ``python docs/make_scenario_images.py`` from the repository root after changing the suite.
Each picture shows the scene at the step where the ego comes closest to a moving road user (the
moment the type is about), with the expert's logged path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dualad_cli.experiment.plots import PlotStyle, plot_scenario
from dualad_cli.scenario.model import AGENT_KINDS
from dualad_cli.scenario.synth import SCENARIO_TYPES, generate_scenario

OUT = Path(__file__).parent / "img" / "scenarios"
SEED = 2024
STYLE = PlotStyle(size=(5.0, 5.0), dpi=80, margin=20.0)


def key_step(s) -> int:
    a = s.agents
    moving = np.isin(a.kind, [int(k) for k in AGENT_KINDS])
    if not moving.any():
        return 0
    c = s.ego.center_xy
    d = np.hypot(a.x[:, moving] - c[:, :1], a.y[:, moving] - c[:, 1:])
    d = np.where(a.valid[:, moving], d, np.inf)
    return int(np.argmin(d.min(1)))


def main() -> None:
    for i, kind in enumerate(SCENARIO_TYPES):
        s = generate_scenario(kind, SEED, i)
        plot_scenario(s, OUT / f"{kind}.png", step=key_step(s), style=STYLE)
        print(OUT / f"{kind}.png")


if __name__ == "__main__":
    main()
