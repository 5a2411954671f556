"""Shared pieces of the command line: the error edge and the consoles."""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from dualad_cli.errors import DualadError

#: Tables and results go to stdout; progress, logs and errors go to stderr.
out = Console()
err = Console(stderr=True)

#: Width given to tables written to a pipe or a file: no terminal limits them, so they are
#: never cut (a reader or a CI log scrolls sideways instead).
PIPE_WIDTH = 10_000

F = TypeVar("F", bound=Callable)


def print_table(table: Table, console: Console | None = None) -> None:
    """Print a rich table on stdout: fitted to a terminal, at full width into a pipe or file."""
    console = console or out
    if console.is_terminal:
        console.print(table)
        return
    # Console.print never renders wider than its console, so a wide one writes to the pipe.
    Console(file=console.file, width=PIPE_WIDTH, color_system=None).print(table)


def cli_errors(fn: F) -> F:
    """Turn a DualadError into ``error: <message>`` on stderr and exit code 1, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except DualadError as exc:
            # The message is text, not markup: "pip install 'dualad[ray]'" keeps its brackets.
            err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None

    return wrapper  # type: ignore[return-value]
