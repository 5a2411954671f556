"""The importer registry: every real-log format ``dualad import`` reads, by plain name.

An importer is anything with ``name``, ``description``, ``discover(src) -> inputs`` and
``convert(input, cfg, ego_id) -> Scenario`` (``Importer``, in ``common``). Each importer module declares its
own ``IMPORTER`` at its end; ``IMPORTER_MODULES`` lists the modules (a test checks that every
module of this package that declares one is listed, so a new format cannot be forgotten), and
the ``dualad import FORMAT`` choices come from ``IMPORTERS``.
"""

from __future__ import annotations

import importlib

from dualad_cli.scenario.importers.common import FunctionImporter, Importer

__all__ = ["IMPORTERS", "IMPORTER_MODULES", "FunctionImporter", "Importer"]

#: The modules of this package that declare an ``IMPORTER``, in the order the CLI lists them.
IMPORTER_MODULES = ("av2", "scenarionet", "commonroad")


def _load() -> dict[str, Importer]:
    out: dict[str, Importer] = {}
    for module in IMPORTER_MODULES:
        imp = importlib.import_module(f"dualad_cli.scenario.importers.{module}").IMPORTER
        out[imp.name] = imp
    return out


#: Format name -> importer.
IMPORTERS: dict[str, Importer] = _load()
