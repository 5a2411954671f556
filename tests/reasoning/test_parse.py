"""Reply parsing: the reference's plain float(), and the tolerant, clamped policy."""

from __future__ import annotations

import pytest

from dualad_cli.errors import DualadError
from dualad_cli.reasoning.parse import LLMFormatError, parse_faithful, parse_robust


@pytest.mark.parametrize("reply, speed", [
    ("8", 8.0), (" 7.5\n", 7.5), ("'t\n6", 6.0), ("20", 20.0), ("-3", -3.0),
])
def test_faithful_accepts_what_float_accepts_unclamped(reply, speed):
    assert parse_faithful(reply).speed == speed


@pytest.mark.parametrize("reply", ["10 m/s", "I suggest 8.", "", "nan", "inf", "'t\n't\n5"])
def test_faithful_rejects_everything_else_as_a_format_failure(reply):
    with pytest.raises(LLMFormatError):
        parse_faithful(reply)
    assert issubclass(LLMFormatError, DualadError)


def test_faithful_structured_needs_strict_json_with_a_numeric_speed():
    assert parse_faithful('{"reason": "car ahead", "speed": 4.5}', structured=True).speed == 4.5
    for bad in ('{"speed": "4.5"}', "speed: 4", '{"reason": "x"}', '{"speed": true}'):
        with pytest.raises(LLMFormatError):
            parse_faithful(bad, structured=True)


@pytest.mark.parametrize("reply, speed, clamped", [
    ("10 m/s", 10.0, False), ("I suggest 8.5 m/s.", 8.5, False), ("20", 15.0, True),
    ("-2", 0.0, True), ("speed=.5", 0.5, False),
])
def test_robust_extracts_the_first_number_and_clamps_to_0_15(reply, speed, clamped):
    got = parse_robust(reply)
    assert (got.speed, got.clamped) == (speed, clamped)


def test_robust_prefers_the_json_speed_field_over_numbers_in_the_reason():
    reply = '{"reason": "car 12 m ahead at 3 m/s", "speed": 4}'
    assert parse_robust(reply, structured=True).speed == 4.0
    assert parse_robust('sure: {"speed": "7.25"}', structured=True).speed == 7.25


def test_robust_without_a_number_gives_none():
    assert parse_robust("keep a safe distance").speed is None
