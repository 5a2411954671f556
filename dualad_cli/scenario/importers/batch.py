"""Import a file or a folder of one source format into JSON logs, collecting failures.

A folder import converts what it can and lists what it could not; the caller (the CLI) exits 1
if anything failed. Each converted scenario is written with ``io.save_scenario`` as
``<out>/<file name>.json``, the name made from the scenario id by ``naming.safe_stem``
(ids from the data may hold ``/`` or ``..``; the id itself is kept inside the file).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from dualad_cli.errors import DualadError
from dualad_cli.scenario.importers.common import ImportConfig
from dualad_cli.scenario.importers.registry import IMPORTERS
from dualad_cli.scenario.model import Scenario

#: Format name -> (discover(src) -> inputs, import(input, cfg, ego_id) -> Scenario): the
#: registry's importers as pairs, for the callers that unpack them.
FORMATS: dict[str, tuple[Callable[[Path], list[Path]], Callable[..., Scenario]]] = {
    name: (imp.discover, imp.convert) for name, imp in IMPORTERS.items()}


@dataclass
class Imported:
    source: Path
    scenario: Scenario
    output: Path
    seconds: float


@dataclass
class ImportReport:
    done: list[Imported] = field(default_factory=list)
    failed: list[tuple[Path, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed and bool(self.done)


def import_source(fmt: str, src: Path, out: Path, cfg: ImportConfig = ImportConfig(), *,
                  ego_id: str | None = None,
                  on_done: Callable[[Imported], None] | None = None) -> ImportReport:
    """Convert every scenario of format ``fmt`` found at ``src`` into ``out``."""
    from dualad_cli.scenario.io import ScenarioFormatError, save_scenario
    from dualad_cli.scenario.naming import scenario_path

    if fmt not in IMPORTERS:
        raise DualadError(f"unknown import format {fmt!r}; formats: {', '.join(IMPORTERS)}")
    src = Path(src)
    if not src.exists():
        raise DualadError(f"{src}: no such file or folder")
    discover, convert = IMPORTERS[fmt].discover, IMPORTERS[fmt].convert
    inputs = discover(src)
    if not inputs:
        raise DualadError(f"{src}: no {fmt} scenarios found")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = ImportReport()
    for item in inputs:
        t0 = time.perf_counter()
        try:
            sc = convert(item, cfg, ego_id)
            dest = save_scenario(sc, scenario_path(out, sc.id))
        except ScenarioFormatError as exc:
            # The converted scenario broke a format rule: name the input, one line.
            first = exc.problems[0] if exc.problems else None
            more = f" (and {len(exc.problems) - 1} more problems)" if len(exc.problems) > 1 else ""
            report.failed.append((item, f"{item}: converts to an invalid scenario: "
                                        f"{first.json_path}: {first.message}{more}"
                                  if first else f"{item}: {exc}"))
            continue
        except DualadError as exc:
            report.failed.append((item, " ".join(str(exc).split())))
            continue
        except (TypeError, ValueError, AttributeError, KeyError, IndexError, OverflowError,
                RecursionError, MemoryError, ZeroDivisionError) as exc:
            # Hostile or damaged inputs reach places a well-formed file never does; whatever
            # the importer tripped over, the user gets one line naming the input file.
            msg = " ".join(str(exc).split())[:200]
            report.failed.append((item, f"{item}: not a valid {fmt} scenario "
                                        f"({type(exc).__name__}: {msg})"))
            continue
        done = Imported(item, sc, Path(dest), time.perf_counter() - t0)
        report.done.append(done)
        if on_done is not None:
            on_done(done)
    return report
