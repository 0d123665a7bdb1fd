"""Standard streams at the end of a command: a stdout whose reader has gone."""

from __future__ import annotations

import os
import sys


def stdout_to_devnull() -> None:
    """After EPIPE on stdout: its descriptor pointed at /dev/null, so that what is left in its buffer
    goes nowhere when Python flushes it at exit (instead of a second BrokenPipeError, "Exception
    ignored …", exit 120). Nobody reads it any more."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):   # (not a file: nothing is flushed to a pipe at exit)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)
