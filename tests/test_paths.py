"""One rule for every cache folder: $DUALAD_CACHE_DIR, else $XDG_CACHE_HOME/dualad, else
~/.cache/dualad; the model answers and the built-in suites sit below the same root."""

from __future__ import annotations

from pathlib import Path

from dualad_cli.paths import cache_root, llm_cache_dir, suite_cache_dir
from dualad_cli.reasoning.cache import default_cache_dir
from dualad_cli.scenario.synth import default_suite_dir


def test_dualad_cache_dir_moves_every_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("DUALAD_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root() == tmp_path
    assert default_cache_dir() == llm_cache_dir() == tmp_path / "llm"
    assert default_suite_dir(0, 1).parent == suite_cache_dir() == tmp_path / "suite"


def test_xdg_cache_home_is_honoured_by_every_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("DUALAD_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "dualad" / "llm"
    assert default_suite_dir(0, 1).parent == tmp_path / "dualad" / "suite"


def test_without_either_the_caches_live_in_the_home_cache_folder(monkeypatch, tmp_path):
    monkeypatch.delenv("DUALAD_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert cache_root() == Path(tmp_path) / ".cache" / "dualad"
    assert default_suite_dir(0, 1).parent.parent == default_cache_dir().parent == cache_root()
