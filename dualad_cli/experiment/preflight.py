"""Settings checked before any job starts, so a run that cannot work fails once, up front.

Every ``--llm`` entry must be a known provider or a base URL; a named provider needs its API
key in the environment, a base URL needs ``--llm-model`` (the served model's name), ``local``
needs the embedded model's package, and a base URL must answer one probe request. Under
``--cache-mode only`` no request is ever sent, so keys, the local package and the probe are
not needed and not checked. Without these checks the same problem would fail every job of the
grid, one message per job.
"""

from __future__ import annotations

import importlib.util
import os
from urllib.parse import urlsplit

import httpx

from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import NO_LLM, RunConfig

#: The probe's own time limit (s): the run's request timeout, but never longer than this.
PROBE_TIMEOUT_S = 5.0


def _is_url(name: str) -> bool:
    return name.startswith(("http://", "https://"))


def probe(base_url: str, timeout_s: float) -> str | None:
    """None when the server at ``base_url`` answers ``GET <base>/models`` with any HTTP status
    (it is up; a 404 or 401 still proves that), else why it did not answer."""
    url = f"{base_url.rstrip('/')}/models"
    try:
        with httpx.Client(timeout=httpx.Timeout(timeout_s)) as client:
            client.get(url)
    except httpx.TimeoutException:
        return f"no answer within {timeout_s:g} s"
    except httpx.TransportError as exc:
        return f"connection failed ({type(exc).__name__})"
    return None


def llm_problems(cfg: RunConfig) -> list[str]:
    """One message per ``--llm`` entry that cannot work with these settings (empty = fine)."""
    from dualad_cli.reasoning.llm import ENDPOINTS, provider_choices, public_url, split_spec

    offline = cfg.reasoning.cache_mode == "only"
    problems: list[str] = []
    for spec in cfg.llms:
        if spec in (NO_LLM, "rules"):
            continue
        if spec == "local":
            if offline:
                continue
            try:
                from dualad_cli.reasoning.local import gguf_path

                gguf_path()
            except DualadError as exc:
                problems.append(str(exc))
                continue
            if importlib.util.find_spec("llama_cpp") is None:
                problems.append("--llm local needs llama-cpp-python; install it with `make install`")
            continue
        name, model = split_spec(spec, cfg.reasoning.model)
        if _is_url(name):
            shown = public_url(name)
            if not urlsplit(name).hostname:
                problems.append(f"--llm {shown!r}: not a valid base URL")
                continue
            if not model:
                problems.append(f"--llm {shown}: name the served model with --llm-model "
                                "(llm_model in an experiment file)")
                continue
            if offline:
                continue
            timeout = min(PROBE_TIMEOUT_S, cfg.reasoning.timeout_s or PROBE_TIMEOUT_S)
            why = probe(name, timeout)
            if why is not None:
                problems.append(f"--llm {shown}: the server does not answer ({why} on GET "
                                f"{shown}/models); start it, or replay answers from the cache "
                                "with --cache-mode only")
            continue
        if name not in ENDPOINTS:
            problems.append(f"--llm {spec!r}: unknown provider {name!r}; use {provider_choices()}")
            continue
        key_env = ENDPOINTS[name].key_env
        if not offline and ENDPOINTS[name].key_required and not os.environ.get(key_env or ""):
            problems.append(f"--llm {spec!r} needs an API key in the environment variable "
                            f"{key_env}")
    return problems


def check_settings(cfg: RunConfig) -> None:
    """Raise one DualadError listing every problem of ``llm_problems`` (nothing has run yet)."""
    problems = llm_problems(cfg)
    if problems:
        raise DualadError("; ".join(dict.fromkeys(problems)) + " (no job was started)")
