"""`dualad cache stats|export|import|clear` through Typer's CliRunner."""

from __future__ import annotations

from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.reasoning.cache import ReplyCache
from tests.reasoning.test_cache import req, store

runner = CliRunner()


def test_stats_export_import_clear(tmp_path, monkeypatch):
    src = tmp_path / "src"
    cache = ReplyCache(src)
    for i in range(3):
        store(cache, req(f"s{i}"))
    r = runner.invoke(app, ["cache", "stats", "--cache-dir", str(src)])
    assert r.exit_code == 0 and "3 entries" in r.output and "gpt-4o" in r.output

    dump = tmp_path / "dump.jsonl"
    r = runner.invoke(app, ["cache", "export", str(dump), "--cache-dir", str(src)])
    assert r.exit_code == 0 and len(dump.read_text().splitlines()) == 3

    monkeypatch.setenv("DUALAD_CACHE_DIR", str(tmp_path / "dst"))  # the default root: dst/llm
    r = runner.invoke(app, ["cache", "import", str(dump)])
    assert r.exit_code == 0 and "imported 3" in r.output
    assert ReplyCache(tmp_path / "dst" / "llm").stats()["entries"] == 3

    r = runner.invoke(app, ["cache", "clear"], input="n\n")
    assert r.exit_code == 1 and ReplyCache(tmp_path / "dst" / "llm").stats()["entries"] == 3
    r = runner.invoke(app, ["cache", "clear", "--yes"])
    assert r.exit_code == 0 and ReplyCache(tmp_path / "dst" / "llm").stats()["entries"] == 0


def test_importing_a_bad_file_is_a_clean_error(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"key": 1}\n')
    r = runner.invoke(app, ["cache", "import", str(bad), "--cache-dir", str(tmp_path)])
    assert r.exit_code == 1 and "bad.jsonl:1: not a cache entry" in r.output
    assert "Traceback" not in r.output
    r = runner.invoke(app, ["cache", "import", str(tmp_path / "missing.jsonl")])
    assert r.exit_code == 1 and "no such file" in r.output
