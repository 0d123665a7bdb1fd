"""Atomic file output: a reader never sees a half-written file, and a failed job leaves nothing.

Write to a temporary file in the destination folder, then ``os.replace`` it over the target (atomic
on POSIX within one file system).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator, IO


def temp_beside(path: str | os.PathLike) -> Path:
    """A new, empty temporary file in ``path``'s folder (made if missing), for one that will replace
    ``path``: hidden, named after it, with its suffix (some writers choose the format by it), and
    with the permissions a plain ``open()`` would give (mkstemp makes files private, 0600)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix or ".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    For writers that want a file name rather than a file object (``np.savez``, ``tifffile``, mrcal).
    The temporary name keeps the destination's suffix, because some writers choose the format by it.
    Any exception, KeyboardInterrupt included, leaves nothing: the job did not finish. (A writer
    whose partial output is worth keeping has its own: estimate/outputs.py's ``JsonlOutput``.)
    """
    path = Path(path)
    tmp = temp_beside(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """``open`` for writing that only makes ``path`` appear once the ``with`` block succeeded."""
    if not any(c in mode for c in "wx"):
        raise ValueError(f"atomic_open is for writing, got mode {mode!r}")
    with atomic_path(path) as tmp:
        with open(tmp, mode.replace("x", "w"), **kwargs) as f:
            yield f
