"""Shared pieces of the command line: the error edge and the consoles."""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

import typer
from rich.console import Console

from dualad_cli.errors import DualadError

#: Tables and results go to stdout; progress, logs and errors go to stderr.
out = Console()
err = Console(stderr=True)

F = TypeVar("F", bound=Callable)


def cli_errors(fn: F) -> F:
    """Turn a DualadError into ``error: <message>`` on stderr and exit code 1, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except DualadError as exc:
            err.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None

    return wrapper  # type: ignore[return-value]
