"""`dualad plot` and `dualad report --layout` through Typer's CliRunner: valid PNGs of the
stated size, the paper layout on stdout, links from summary.md."""

from __future__ import annotations

import struct

import pytest
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.experiment.figures import MIN_WIDTH_PX

runner = CliRunner()
PNG = b"\x89PNG\r\n\x1a\n"


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == PNG and head[12:16] == b"IHDR", path
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def run_dir(two_scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("plot") / "run"
    res = invoke("run", "-s", two_scenes, "--planners", "idm", "--llm", "none,rules",
                 "--modes", "nr", "--workers", 1, "--out", out, "--no-progress")
    assert res.exit_code == 0, res.output
    return out


def test_plot_writes_velocity_birdseye_and_bar_pictures_at_least_1200_px_wide(run_dir):
    res = invoke("plot", run_dir, "--scenario", "lead")
    assert res.exit_code == 0, res.output
    plots = run_dir / "plots"
    names = sorted(p.name for p in plots.glob("*.png"))
    assert names == ["bev__lead__idm__none__none__nr.png", "bev__lead__idm__rules__paper__nr.png",
                     "scores_by_set.png", "velocity__lead__idm__nr.png"]
    for p in plots.glob("*.png"):
        w, h = png_size(p)
        assert w >= MIN_WIDTH_PX and h >= 400, (p.name, w, h)
    md = (run_dir / "summary.md").read_text()
    assert "(plots/velocity__lead__idm__nr.png)" in md and "(plots/scores_by_set.png)" in md


def test_plot_of_a_scenario_without_a_rollout_is_a_clean_error(run_dir):
    res = invoke("plot", run_dir, "--scenario", "nope")
    assert res.exit_code == 1
    assert "no saved rollout of scenario(s) nope" in res.stderr and "Traceback" not in res.output


def test_report_prints_the_paper_and_metric_layouts(run_dir):
    res = invoke("report", run_dir, "--layout", "paper")
    assert res.exit_code == 0, res.output
    assert "Table I" in res.stdout and "| idm + rules |" in res.stdout
    res = invoke("report", run_dir, "--layout", "metrics")
    assert res.exit_code == 0 and "at-fault collisions %" in res.stdout
    res = invoke("report", run_dir, "--layout", "wide")
    assert res.exit_code == 1 and "--layout: 'wide' is not one of long, paper, metrics" in res.stderr
