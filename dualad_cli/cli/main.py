"""The ``dualad`` Typer app. Each command lives in its own module with a ``register(app)``."""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="dualad",
    help="Closed-loop benchmark for dual-layer (language model + rule-based) driving planners.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)



@app.callback()
def _root() -> None:
    """Closed-loop benchmark for dual-layer (language model + rule-based) driving planners."""


#: Command modules under dualad_cli.cli, in the order ``dualad --help`` lists them.
COMMAND_MODULES = ("run", "select_hard", "generate", "import_", "validate", "cache", "report",
                   "compare", "plot", "merge")

for _name in COMMAND_MODULES:
    importlib.import_module(f"dualad_cli.cli.{_name}").register(app)
