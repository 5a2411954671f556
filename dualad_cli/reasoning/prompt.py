"""Chat messages for the speed question: the reference's bare-number prompt and a JSON variant.

The scene description is the system message and the question the user message, as in the public
DualAD code (dualad-reference.md §3). The structured prompt asks for a short reason and the
speed as JSON, which is easier to parse and to audit.
"""

from __future__ import annotations

from typing import Literal

PromptStyle = Literal["faithful", "structured"]

#: DualAD: the driver may set a speed "between 0 and 15" (m/s).
SPEED_MIN = 0.0
SPEED_MAX = 15.0

FAITHFUL_QUESTION = (
    "You are the driver of the ego vehicle. You can set the speed of the ego vehicle between "
    "0 and 15 m/s. What speed do you suggest for the ego vehicle now? Do not accelerate or "
    "brake too hard, ensure comfort driving. "
    "Only Output a simple number, don't answer anything else."
)

STRUCTURED_QUESTION = (
    "You are the driver of the ego vehicle. You can set the speed of the ego vehicle between "
    "0 and 15 m/s. What speed do you suggest for the ego vehicle now? Do not accelerate or "
    "brake too hard, ensure comfort driving. "
    'Answer with JSON only, in the form {"reason": "<a few words>", "speed": <number '
    'between 0 and 15>}.'
)

#: Sent once after an unusable answer under the robust policy. It changes the messages, so the
#: retry has its own cache entry instead of replaying the bad answer.
RETRY_NUMBER = "Your answer was not a number. Only output one number between 0 and 15."
RETRY_JSON = 'Your answer was not valid. Output only JSON: {"reason": "...", "speed": <0-15>}.'


def build_messages(scene: str, style: PromptStyle = "faithful") -> tuple[dict[str, str], ...]:
    """System = scene, user = question. Returned as an immutable tuple of role/content dicts."""
    question = {"faithful": FAITHFUL_QUESTION, "structured": STRUCTURED_QUESTION}[style]
    return ({"role": "system", "content": scene}, {"role": "user", "content": question})


def retry_messages(messages: tuple[dict[str, str], ...], bad_reply: str,
                   style: PromptStyle) -> tuple[dict[str, str], ...]:
    """The conversation extended by the bad reply and a corrective user message."""
    fix = RETRY_JSON if style == "structured" else RETRY_NUMBER
    return (*messages, {"role": "assistant", "content": bad_reply},
            {"role": "user", "content": fix})
