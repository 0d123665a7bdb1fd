"""argparse ``type=`` checks shared by the sub-commands: a bad value is a bad argument (exit 2)."""

from __future__ import annotations

import argparse


def int_at_least(lo: int):
    """An integer ≥ ``lo``."""
    def parse(text: str) -> int:
        try:
            x = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if x < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {x}")
        return x
    return parse


def number_in(lo: float, hi: float):
    """A number in [``lo``, ``hi``]."""
    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not lo <= x <= hi:
            raise argparse.ArgumentTypeError(f"expected a number in [{lo:g}, {hi:g}], got {text}")
        return x
    return parse


def number_above(lo: float):
    """A finite number > ``lo``."""
    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (x > lo and x < float("inf")):
            raise argparse.ArgumentTypeError(f"expected a finite number > {lo:g}, got {text}")
        return x
    return parse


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
