"""commands/argtypes.py: each check's boundaries and its message (an argparse error: exit 2)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import pytest

from seaeye_calib.commands.argtypes import (checked_by, int_at_least, number_above, number_in, output_file,
                                           output_file_or_stdout, output_folder)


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


def test_output_places_are_checked_before_the_work(tmp_path):
    """-o FILE and -o DIR: an existing folder where a file goes, a file where a folder goes or on
    the way to one, are argument errors naming the path (they failed with a traceback after the
    work: calibrate's whole fit lost), and so are an empty path (taken as the current folder), a
    symbolic link to nothing, and - where the command has no stdout output (it made a file "-");
    a new path in a folder that exists, or in folders still to be made, pass."""
    f = tmp_path / "camera.json"
    f.write_text("{}")
    d = tmp_path / "out"
    d.mkdir()
    for ok in (str(f), str(tmp_path / "new.csv"), str(tmp_path / "a" / "b" / "new.csv")):
        assert output_file(ok) == ok == output_file_or_stdout(ok)
    assert output_file_or_stdout("-") == "-"
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "nowhere" / "x")
    for ok in (str(d), str(tmp_path / "a" / "b")):
        assert output_folder(ok) == ok
    for parse, text, message in ((output_file, d, f"{d}: is a folder"),
                                 (output_file, f / "x.csv", f"{f / 'x.csv'}: cannot be made, {f} is a file, not a folder"),
                                 (output_folder, f, f"{f}: is a file; give a folder"),
                                 (output_folder, f / "sub", f"cannot be made, {f} is a file"),
                                 (output_file, "-", "stdout.*is not an output of this command"),
                                 (output_file, "", "an empty path"), (output_folder, " ", "an empty path"),
                                 (output_folder, link, f"{link}: is a symbolic link to nothing"),
                                 (output_file, link, "symbolic link to nothing")):
        with pytest.raises(argparse.ArgumentTypeError, match=message.replace("[", r"\[")):
            parse(str(text))


def test_an_output_in_a_folder_without_write_permission_is_an_argument_error(tmp_path, monkeypatch):
    """The folder's write permission as os.access reports it (made to say no: the tests run as root
    in CI, for whom a chmod 0500 folder is writable, and a real-permission test was always skipped):
    a file in it, the folder itself, and a folder still to be made under it are refused."""
    from seaeye_calib.commands import argtypes
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(argtypes.os, "access", lambda p, mode: False if Path(p) == ro else real(p, mode))
    for parse, text in ((output_file, ro / "x.csv"), (output_folder, ro), (output_folder, ro / "new" / "deeper")):
        with pytest.raises(argparse.ArgumentTypeError, match=f"{text}: cannot be written, no write permission in {ro}"):
            parse(str(text))
    assert output_file(str(tmp_path / "x.csv"))   # (the folder beside it is writable)
