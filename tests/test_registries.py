"""Registries cannot silently lose a member: every planner module and every importer module is
listed where the registry is built, and the CLI choices come from the registries."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

import dualad_cli
from dualad_cli.cli.main import app
from dualad_cli.errors import DualadError
from dualad_cli.reasoning.llm import ENDPOINTS, HttpSettings, make_http_model, provider_choices
from dualad_cli.scenario.importers.registry import IMPORTER_MODULES, IMPORTERS

PACKAGE = Path(dualad_cli.__file__).parent
ROOT = PACKAGE.parent


def _declared_planners() -> set[str]:
    names: set[str] = set()
    for f in (PACKAGE / "planners").glob("*.py"):
        names |= set(re.findall(r'@register\(\s*"([^"]+)"', f.read_text(encoding="utf-8")))
    return names


def test_every_planner_declared_in_the_package_is_registered_in_a_fresh_process():
    """A fresh interpreter: planner tests import planner modules directly, which would hide
    a module missing from ``planners/__init__.py`` in this process."""
    out = subprocess.run(
        [sys.executable, "-c", "from dualad_cli.planners.base import planner_names; "
                               "print(' '.join(planner_names()))"],
        capture_output=True, text=True, check=True, cwd=ROOT)
    declared = _declared_planners()
    assert declared >= {"idm", "log-replay", "pdm-closed"}
    assert set(out.stdout.split()) == declared


def test_every_importer_module_is_listed_and_offered_by_dualad_import():
    declaring = {f.stem for f in (PACKAGE / "scenario" / "importers").glob("*.py")
                 if re.search(r"^IMPORTER\s*=", f.read_text(encoding="utf-8"), re.M)}
    assert declaring == set(IMPORTER_MODULES)
    assert list(IMPORTERS) == ["av2", "scenarionet", "commonroad"]
    res = CliRunner().invoke(app, ["import", "nosuch", "x", "--out", "y"])
    assert res.exit_code == 2  # a usage error, naming every registered format
    assert all(name in res.output for name in IMPORTERS)


def test_the_provider_table_names_every_provider_in_the_messages():
    for name in ENDPOINTS:
        assert f"{name}:<model>" in provider_choices()
    try:
        make_http_model("nosuch:m", None, HttpSettings(), None)
    except DualadError as exc:
        assert provider_choices() in str(exc)
    else:
        raise AssertionError("an unknown provider was accepted")
