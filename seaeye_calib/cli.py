"""seaeye — camera calibration and geometry toolkit for ships.

Commission a fixed ship camera at sea (fit height, attitude and lens from horizons and AIS-matched
vessels), export per-pixel range and bearing products, and run a detector that reports each vessel's
range and bearing. Run `seaeye COMMAND --help` for each command.

Exit status: 0 success, 1 refused or failed job (one-line reason on stderr), 2 bad arguments.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from seaeye_calib.errors import SeaeyeError

# (name, module) in the order of the commissioning chain. A module that is not there yet is left out
# of the help instead of breaking the whole command line.
COMMANDS = [
    ("simulate", "seaeye_calib.commands.simulate"),
    ("horizon", "seaeye_calib.commands.horizon"),
    ("match", "seaeye_calib.commands.match"),
    ("calibrate", "seaeye_calib.commands.calibrate"),
    ("export", "seaeye_calib.commands.export"),
    ("estimate", "seaeye_calib.commands.estimate"),
    ("evaluate", "seaeye_calib.commands.evaluate"),
    ("demo", "seaeye_calib.commands.demo"),
]


def _available_commands():
    for name, modname in COMMANDS:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name == modname:
                continue
            raise
        yield name, mod


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="seaeye", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    from seaeye_calib import __version__
    parser.add_argument("--version", action="version", version=f"seaeye_calib {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, mod in _available_commands():
        p = sub.add_parser(name, help=mod.HELP, description=(mod.__doc__ or mod.HELP),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit status. ``argv`` None: the program's own (sys.argv), and then the
    process is exiting once the command has returned, so SIGINT and SIGTERM are ignored from then
    on — its outcome is decided and printed, and a Ctrl-C landing in the interpreter's clean-up
    (JAX's atexit) only turned it into a traceback or exit 1. Called with a list (from Python, the
    tests) the handlers are left alone."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except SeaeyeError as e:
        print(f"seaeye {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"seaeye {args.command}: interrupted", file=sys.stderr)
        return 1
    except OSError as e:
        # the system refused a file at run time (a full disk, a place that takes no files such as
        # /proc); the outputs are checked before the work where they can be (commands/argtypes.py)
        if os.environ.get("SEAEYE_TRACEBACK"):   # (for a bug report: the whole traceback)
            raise
        # (of a move into place, the destination; the temporary file is gone)
        name = e.filename2 if e.filename2 is not None else e.filename
        if isinstance(e, BrokenPipeError):
            from seaeye_calib.stdio import stdout_to_devnull
            stdout_to_devnull()
            print(f"seaeye {args.command}: stdout was closed by its reader", file=sys.stderr)
            return 1
        print(f"seaeye {args.command}: error: {os.fspath(name) + ': ' if name is not None else ''}"
              f"{e.strerror or e}", file=sys.stderr)
        return 1
    finally:
        if argv is None:
            _ignore_signals_to_the_exit()


def _ignore_signals_to_the_exit() -> None:
    import signal
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)


if __name__ == "__main__":
    raise SystemExit(main())
