"""Atomic file output: a reader never sees a half-written file, and a failed job leaves nothing.

Write to a temporary file in the destination folder, then ``os.replace`` it over the target (atomic
on POSIX within one file system).
"""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from pathlib import Path
from typing import Iterator, IO

try:   # (signal.signal, getsignal and pthread_sigmask are Python wrappers of these: at a Python
    # function's entry Python may run a pending signal's handler, which may raise before it acts —
    # signals_deferred left the mask blocked, once in some thousands of blocks under thousands of
    # signals a second; the C functions act first)
    import _signal as _csignal
except ImportError:   # pragma: no cover (not CPython)
    _csignal = signal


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


class _Hold:
    """A signal handler that notes the signals while ``holding``, and afterwards passes each on to
    the handler that was in place before (``old``)."""

    def __init__(self):
        self.old: dict = {}
        self.held: list[int] = []
        self.holding = True

    def __call__(self, signum, frame):
        if self.holding:
            self.held.append(signum)
            return
        handler = self.old.get(signum)
        if callable(handler):
            handler(signum, frame)
        elif handler == signal.SIG_DFL:   # (what the system does: SIGTERM ends the process)
            _csignal.signal(signum, signal.SIG_DFL)
            _csignal.raise_signal(signum)

    def put_back(self) -> None:
        """The old handlers back, then each signal noted raised again to this thread (which blocks
        them: pending until the mask is restored). Idempotent, so that it can be called again after
        a handler raised in it: a handler that is no longer this one (put back, or changed by a
        handler since) is left as it is, and a signal raised again goes off the list."""
        for s, handler in self.old.items():
            if _csignal.getsignal(s) is self:
                _csignal.signal(s, handler)
        while self.held:
            s = self.held[0]
            _csignal.raise_signal(s)
            self.held = [x for x in self.held if x != s]


@contextlib.contextmanager
def signals_deferred(signums=(signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Hold the signals ``signums`` (default SIGINT and SIGTERM) that arrive inside the block, and
    deliver them when it ends to the handlers in place before: each that came, once (one sent twice
    is delivered once), in signal-number order (SIGINT before SIGTERM). A handler that raises (the
    KeyboardInterrupt of SIGINT) does not keep the others from running: Python runs them at its next
    check, while that exception propagates.

    For the few steps that must not be cut in two, e.g. closing a file and moving it into place: a
    KeyboardInterrupt there would leave neither the old file nor the new one. A no-op outside the
    main thread (Python runs signal handlers only there, and only there may they be changed).

    How: the signals are blocked in this thread (``signal.pthread_sigmask``) and the kernel keeps
    one sent to the process pending until the old mask is restored, when it delivers it. A process
    with other threads (JAX's, a library's) gets the signal in one of those instead, and Python
    would then run its handler here at once: so for the block each signal's Python handler is also
    one that only notes it, and those noted are raised again to this thread, still blocked, once the
    old handlers are back, to be delivered with the others when the mask is restored. Putting the
    old handlers back cannot leave one swapped: a signal that lands meanwhile (and whose handler
    raises) does not stop the rest being put back, and a handler not yet put back by then passes
    the signal on to the old one.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    signums = tuple(dict.fromkeys(signums))
    # (the mask as it is, changing nothing: a handler that Python runs at this call and that raises
    # ends it before the block; once the signals are blocked, the ``finally`` restores the mask)
    old_mask = _csignal.pthread_sigmask(signal.SIG_BLOCK, ())
    hold = _Hold()
    late: list[BaseException] = []
    try:
        _csignal.pthread_sigmask(signal.SIG_BLOCK, signums)
        for s in signums:
            handler = _csignal.getsignal(s)
            if handler is None:   # (not set from Python: it could not be put back; blocked only)
                continue
            hold.old[s] = handler
            _csignal.signal(s, hold)
        yield
    finally:
        # (Python runs a handler, which may raise, at a call's return or a loop's back edge: every
        # one here is inside a ``try`` but the retry's own, and the mask is restored in any case)
        hold.holding = False
        try:
            tries = 0
            while tries < 5:
                try:
                    hold.put_back()
                    break
                except BaseException as e:   # a handler run meanwhile raised (a signal after the block)
                    late += [e]
                    tries += 1
        finally:
            try:
                _csignal.pthread_sigmask(signal.SIG_SETMASK, old_mask)   # the pending ones are delivered here
            except BaseException as e:
                late += [e]
            if late:
                raise late[0]


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """``open`` for writing that only makes ``path`` appear once the ``with`` block succeeded."""
    if not any(c in mode for c in "wx"):
        raise ValueError(f"atomic_open is for writing, got mode {mode!r}")
    with atomic_path(path) as tmp:
        with open(tmp, mode.replace("x", "w"), **kwargs) as f:
            yield f
