"""The provider table: the named OpenAI-compatible chat providers ``--llm <name>:<model>`` accepts.

Kept apart from ``llm`` (the HTTP client) so that the run settings can list the providers in
their help text without importing the HTTP stack.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A named provider: base URL, default model, and the environment variable of its key.

    The provider table (``ENDPOINTS``) is the one place a provider is declared: a new one with
    an OpenAI-compatible chat endpoint is one entry here (``--llm <name>:<model>``, the error
    messages and the key check follow from it); ``greedy_as_do_sample`` is its quirk switch."""

    base_url: str
    default_model: str
    key_env: str | None
    key_required: bool
    #: Temperature 0 is refused; greedy decoding is asked for as ``do_sample: false`` (Zhipu).
    greedy_as_do_sample: bool = False


#: DualAD: GPT-4o (gpt-4o-2024-08-06) and GLM-4-Flash at Zhipu's OpenAI-compatible endpoint.
ENDPOINTS = {
    "openai": Endpoint("https://api.openai.com/v1", "gpt-4o-2024-08-06", "OPENAI_API_KEY", True),
    "zhipu": Endpoint("https://open.bigmodel.cn/api/paas/v4", "glm-4-flash", "ZHIPUAI_API_KEY",
                      True, greedy_as_do_sample=True),
}


def provider_choices() -> str:
    """The ``--llm`` values, for messages: none, local, rules, every provider, a base URL."""
    return ("none, local, rules, " + ", ".join(f"{n}:<model>" for n in ENDPOINTS)
            + " or an http(s):// base URL")
