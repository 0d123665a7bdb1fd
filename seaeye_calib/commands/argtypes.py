"""argparse ``type=`` checks shared by the sub-commands: a bad value is a bad argument (exit 2)."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path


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


def _writable_place(name: str, folder: Path) -> None:
    """Refuse the output ``name`` when ``folder`` (where it goes), or the nearest existing folder
    above it, is a file or cannot be written into: the job would fail only at its end, its work
    lost (a calibration's fit, minutes of frames)."""
    up = folder.absolute()
    while not up.exists():
        up = up.parent
    if not up.is_dir():
        raise argparse.ArgumentTypeError(f"{name}: cannot be made, {up} is a file, not a folder")
    if not os.access(up, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{name}: cannot be written, no write permission in {up}")


def _named(text: str) -> Path:
    """An output's path: not empty (it was taken as the current folder) and not a symbolic link to
    nothing (it passed, and the job failed at its end on "File exists")."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; give a file or folder name")
    p = Path(text)
    if p.is_symlink() and not p.exists():
        raise argparse.ArgumentTypeError(f"{text}: is a symbolic link to nothing ({os.readlink(p)})")
    return p


def output_file(text: str) -> str:
    """A file to write: not an existing folder, in a place that can be written; not ``-`` (this
    command writes no file to stdout: it made a file named "-")."""
    if text == "-":
        raise argparse.ArgumentTypeError("- (stdout) is not an output of this command; give a file name")
    p = _named(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder; give the file's name (in it, or beside it)")
    _writable_place(text, p.parent)
    return text


def output_file_or_stdout(text: str) -> str:
    """``output_file``, or ``-`` for stdout."""
    return text if text == "-" else output_file(text)


def output_folder(text: str) -> str:
    """A folder to write into (made if missing): not an existing file, in a place that can be written."""
    p = _named(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a file; give a folder (made if missing)")
    _writable_place(text, p)
    return text
