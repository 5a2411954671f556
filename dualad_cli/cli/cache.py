"""`dualad cache stats|export|import|clear`: the language-model answer cache on disk."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from dualad_cli.cli.common import cli_errors, out, print_table
from dualad_cli.errors import DualadError
from dualad_cli.reasoning.cache import ReplyCache, default_cache_dir

cache_app = typer.Typer(help="Inspect, move and clear the language-model answer cache.",
                        no_args_is_help=True)

CacheDir = typer.Option(None, "--cache-dir", help="Cache folder (default: llm/ under $DUALAD_CACHE_DIR, "
                        "else under $XDG_CACHE_HOME/dualad or ~/.cache/dualad).", show_default=False)


def _cache(cache_dir: Optional[Path]) -> ReplyCache:
    return ReplyCache(cache_dir or default_cache_dir())


@cache_app.command("stats")
@cli_errors
def stats(cache_dir: Optional[Path] = CacheDir) -> None:
    """Entries per provider and model, their stored latency and tokens."""
    s = _cache(cache_dir).stats()
    out.print(f"{s['path']}: {s['entries']} entries, {s['bytes'] / 1e6:.2f} MB", highlight=False)
    if not s["models"]:
        return
    table = Table("provider", "model", "entries", "unparsed", "latency_s", "prompt_tokens",
                  "completion_tokens")
    for m in s["models"]:
        table.add_row(m["provider"], m["model"], str(m["entries"]), str(m["unparsed"]),
                      f"{m['latency_s']:.1f}", str(m["prompt_tokens"]), str(m["completion_tokens"]))
    print_table(table)


@cache_app.command("export")
@cli_errors
def export(path: Path = typer.Argument(..., help="JSON-lines file to write."),
           cache_dir: Optional[Path] = CacheDir) -> None:
    """Write every entry to a JSON-lines file (to move a warm cache to another machine)."""
    n = _cache(cache_dir).export_jsonl(path)
    out.print(f"exported {n} entries to {path}", highlight=False)


@cache_app.command("import")
@cli_errors
def import_(path: Path = typer.Argument(..., help="JSON-lines file from `dualad cache export`."),
            cache_dir: Optional[Path] = CacheDir) -> None:
    """Merge entries from an export; an entry with the same key is replaced."""
    if not path.is_file():
        raise DualadError(f"{path}: no such file")
    n = _cache(cache_dir).import_jsonl(path)
    out.print(f"imported {n} entries from {path}", highlight=False)


@cache_app.command("clear")
@cli_errors
def clear(cache_dir: Optional[Path] = CacheDir,
          yes: bool = typer.Option(False, "--yes", "-y",
                                   help="Do not ask for confirmation.")) -> None:
    """Delete every cached answer."""
    cache = _cache(cache_dir)
    if not yes and not typer.confirm(f"delete every answer in {cache.path}?"):
        raise typer.Exit(1)
    out.print(f"deleted {cache.clear()} entries from {cache.path}", highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``dualad cache`` to the app."""
    app.add_typer(cache_app, name="cache")
