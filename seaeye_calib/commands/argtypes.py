"""argparse ``type=`` checks shared by the sub-commands: a bad value is a bad argument (exit 2)."""

from __future__ import annotations

import argparse
import math


def _checked(conv, what: str, ok, expected: str):
    """``conv(text)`` (else "expected ``what``"), refused unless ``ok`` of it (else "expected ``expected``")."""
    def parse(text: str):
        try:
            x = conv(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(x):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text.strip()}")
        return x
    return parse


def int_at_least(lo: int):
    """An integer ≥ ``lo``."""
    return _checked(int, "an integer", lambda x: x >= lo, f"an integer >= {lo}")


def number_in(lo: float, hi: float):
    """A number in [``lo``, ``hi``]."""
    return _checked(float, "a number", lambda x: lo <= x <= hi, f"a number in [{lo:g}, {hi:g}]")


def number_above(lo: float):
    """A finite number > ``lo``."""
    return _checked(float, "a number", lambda x: lo < x < math.inf, f"a finite number > {lo:g}")


def checked_by(check, errors=(ValueError,)):
    """The text itself, once ``check(text)`` has not raised one of ``errors`` (its message becomes
    the argument error): for values whose syntax is checked now and which are used later."""
    def parse(text: str) -> str:
        try:
            check(text)
        except errors as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return text
    return parse
