"""Exception types raised where files and users come in.

Every message says what was expected and what was found, and names the file (and line or key) it
came from, so that the CLI can print it as a one-line reason and exit 1.
"""

from __future__ import annotations

import os


class SeaeyeError(Exception):
    """Base of every error the toolkit raises on purpose (the CLI turns it into exit status 1)."""


class InputFileError(SeaeyeError):
    """A file that cannot be used as given: names the file, and the line or key when known."""

    def __init__(self, path: str | os.PathLike | None, problem: str, *, line: int | None = None,
                 key: str | None = None):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        self.line = line
        self.key = key
        where = self.path if self.path is not None else "<input>"
        if line is not None:
            where += f":{line}"
        if key is not None:
            where += f": key '{key}'"
        super().__init__(f"{where}: {problem}")


class CameraFileError(InputFileError):
    """A camera.json, INIT or .cameramodel file that is malformed or physically impossible."""


class RefusedError(SeaeyeError):
    """A job that was refused because it is ill-posed (the message says why and how to fix it)."""
