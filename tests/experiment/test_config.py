"""Experiment files load into RunConfig; unknown keys and bad values are clear errors."""

from __future__ import annotations

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import NO_ENCODER, RunConfig, load_experiment
from dualad_cli.sim.state import Mode


def write(tmp_path, text):
    p = tmp_path / "exp.yaml"
    p.write_text(text)
    return p


def test_experiment_file_fills_the_config_and_resolves_paths_against_the_file(tmp_path):
    p = write(tmp_path, "planners: [idm, log-replay]\nllms: none\nmodes: r\n"
                        "scenarios: [sets/hard55.yaml]\ncontroller: perfect\nworkers: 2\n")
    cfg = load_experiment(p)
    assert cfg.planners == ("idm", "log-replay")
    assert cfg.llms == ("none",)
    assert cfg.modes == (Mode.REACTIVE,)
    assert cfg.controller == "perfect"
    assert cfg.workers == 2
    assert cfg.scenarios == (str((tmp_path / "sets" / "hard55.yaml").resolve()),)


def test_unknown_key_is_an_error_naming_file_and_key(tmp_path):
    p = write(tmp_path, "planners: [idm]\ncontrolller: lqr\n")
    with pytest.raises(DualadError, match=r"exp\.yaml: unknown key\(s\) controlller"):
        load_experiment(p)


@pytest.mark.parametrize("text, match", [
    ("controller: pid\n", "controller: 'pid' is not one of lqr, perfect"),
    ("modes: [nr, rx]\n", "unknown mode 'rx'"),
    ("workers: two\n", "workers: expected an integer"),
    ("encoders: [paper, prose]\n", "encoder: 'prose'"),
    ("- a\n- b\n", "top level: expected a mapping"),
    ("planners: [idm\n", "not valid YAML"),
])
def test_bad_values_name_the_file(tmp_path, text, match):
    with pytest.raises(DualadError, match=match) as exc:
        load_experiment(write(tmp_path, text))
    assert "exp.yaml" in str(exc.value)


def test_flags_override_the_file_and_none_means_not_given(tmp_path):
    cfg = load_experiment(write(tmp_path, "planners: [idm]\ncontroller: perfect\nparse: robust\n"))
    cfg2 = cfg.with_overrides(controller="lqr", planners=None, modes=("nr",), parse=None)
    assert cfg2.controller == "lqr"
    assert cfg2.planners == ("idm",)
    assert cfg2.modes == (Mode.NON_REACTIVE,)
    assert cfg2.reasoning.parse == "robust"


def test_the_bare_planner_appears_once_whatever_the_encoders():
    cfg = RunConfig(llms=("none", "rules"), encoders=("paper", "raw"))
    assert cfg.variants() == ((("none", NO_ENCODER)), ("rules", "paper"), ("rules", "raw"))


def test_fingerprint_changes_with_the_controller_but_not_with_the_grid():
    a = RunConfig(planners=("idm",))
    assert a.fingerprint() == RunConfig(planners=("idm", "log-replay")).fingerprint()
    assert a.fingerprint() != RunConfig(controller="perfect").fingerprint()


def test_every_shipped_experiment_file_loads():
    from pathlib import Path

    files = sorted((Path(__file__).resolve().parents[2] / "benchmarks" / "experiments").glob("*.yaml"))
    assert files
    for f in files:
        cfg = load_experiment(f)
        assert cfg.planners, f
        assert cfg.description, f
