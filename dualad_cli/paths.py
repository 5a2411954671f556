"""Where dualad keeps files between runs. One rule for every cache folder:

    cache root = $DUALAD_CACHE_DIR, else $XDG_CACHE_HOME/dualad, else ~/.cache/dualad

Below the root, one folder per kind of file:

- ``llm/``: the model-answer cache (``reasoning/cache.py``); ``--cache-dir`` (or the
  experiment key ``cache_dir``) names another folder for it;
- ``suite/``: the generated built-in scenario suites, one sub-folder per version, seed and
  count (``scenario/synth.py``).

Every folder is computed when asked for, so an environment change (a test's, say) applies at
once. ``make install`` keeps its wheel cache in ``~/.cache/dualad/wheels`` (the Makefile's
``WHEEL_CACHE``).
"""

from __future__ import annotations

import os
from pathlib import Path

#: The variable that moves every dualad cache folder (the root of the rule above).
CACHE_ENV = "DUALAD_CACHE_DIR"


def cache_root() -> Path:
    """The folder that holds every dualad cache (see the module docstring)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "dualad"


def llm_cache_dir() -> Path:
    """The default model-answer cache folder."""
    return cache_root() / "llm"


def suite_cache_dir() -> Path:
    """The folder of the generated built-in suites."""
    return cache_root() / "suite"
