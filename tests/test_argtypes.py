"""commands/argtypes.py: each check's boundaries and its message (an argparse error: exit 2)."""

from __future__ import annotations

import argparse

import pytest

from seaeye_calib.commands.argtypes import checked_by, int_at_least, number_above, number_in


@pytest.mark.parametrize("parse, text, value", [
    (int_at_least(1), "1", 1), (int_at_least(1), " 7 ", 7), (number_in(0, 1), "0", 0.0), (number_in(0, 1), "1", 1.0),
    (number_above(0), "1e-9", 1e-9), (number_above(0), "25", 25.0),
])
def test_values_inside_are_taken(parse, text, value):
    assert parse(text) == value


@pytest.mark.parametrize("parse, text, message", [
    (int_at_least(1), "0", "expected an integer >= 1, got 0"), (int_at_least(1), "1.5", "expected an integer, got '1.5'"),
    (number_in(0, 1), "1.01", "expected a number in [0, 1], got 1.01"), (number_in(0, 1), "nan", "in [0, 1]"),
    (number_above(0), "0", "expected a finite number > 0, got 0"), (number_above(0), "inf", "finite"),
    (number_above(0), "nan", "finite"), (number_above(0), "fast", "expected a number, got 'fast'"),
])
def test_values_outside_are_argument_errors(parse, text, message):
    with pytest.raises(argparse.ArgumentTypeError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse(text)


def test_checked_by_keeps_the_text_and_passes_the_checkers_message():
    def check(text):
        if ":" not in text:
            raise ValueError(f"{text!r}: expected HOST:PORT")
    parse = checked_by(check)
    assert parse("a:1") == "a:1"
    with pytest.raises(argparse.ArgumentTypeError, match="'a': expected HOST:PORT"):
        parse("a")
    with pytest.raises(KeyError):   # only the errors it is given become argument errors
        checked_by(lambda t: {}[t], errors=(ValueError,))("x")
