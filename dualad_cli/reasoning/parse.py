"""Turning a model's reply into a speed (m/s), under two policies.

- ``faithful``: as the public DualAD code: strip the literal ``'t`` + newline prefix once, then
  ``float()``. Anything else is a format failure, and the job fails (LLMFormatError). Values out of
  [0, 15] are accepted unchanged (>15 raises the cap). Non-finite values are refused too, since a
  NaN cap would poison the speed profile rather than crash it.
- ``robust``: the first number anywhere in the reply (or the JSON ``speed`` field), clamped to
  [0, 15]. No number gives ``None`` so that the caller can retry once and then hold its cap.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Literal

from dualad_cli.errors import DualadError
from dualad_cli.reasoning.prompt import SPEED_MAX, SPEED_MIN

ParsePolicy = Literal["faithful", "robust"]

#: The reference removes exactly this 3-character artefact before float().
_REFERENCE_PREFIX = "'t\n"
_NUMBER = re.compile(r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?")
_SPEED_FIELD = re.compile(r'"speed"\s*:\s*"?\s*([-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)')


class LLMFormatError(DualadError):
    """A reply that the faithful policy cannot read as a number: the job fails with this reason."""


@dataclass(frozen=True, slots=True)
class Parsed:
    """``speed`` in m/s or None; ``clamped`` when robust parsing moved it into [0, 15]."""

    speed: float | None
    clamped: bool = False


def parse_faithful(reply: str, structured: bool = False) -> Parsed:
    """The reference's parse. For the structured prompt: strict JSON with a numeric ``speed``."""
    text = reply[len(_REFERENCE_PREFIX):] if reply.startswith(_REFERENCE_PREFIX) else reply
    try:
        if structured:
            obj = json.loads(text)
            value = obj["speed"]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError("speed is not a number")
            value = float(value)
        else:
            value = float(text)
    except (ValueError, TypeError, KeyError) as exc:
        raise LLMFormatError(f"reply is not a {'JSON speed' if structured else 'plain number'}: "
                             f"{_preview(reply)} ({exc.__class__.__name__})") from None
    if not math.isfinite(value):
        raise LLMFormatError(f"reply is not a finite number: {_preview(reply)}")
    return Parsed(value)


def parse_robust(reply: str, structured: bool = False) -> Parsed:
    """Tolerant extraction: the JSON ``speed`` field if any, else the first number; clamped."""
    m = _SPEED_FIELD.search(reply) if structured else None
    m = m or _NUMBER.search(reply)
    if m is None:
        return Parsed(None)
    value = float(m.group(1) if m.re is _SPEED_FIELD else m.group(0))
    if not math.isfinite(value):
        return Parsed(None)
    clamped = min(max(value, SPEED_MIN), SPEED_MAX)
    return Parsed(clamped, clamped != value)


def parse_reply(reply: str, policy: ParsePolicy, structured: bool = False) -> Parsed:
    return (parse_faithful if policy == "faithful" else parse_robust)(reply, structured)


def _preview(text: str, limit: int = 80) -> str:
    """A short repr of a reply for messages (replies can be long)."""
    return repr(text if len(text) <= limit else text[:limit] + "...")
