"""One module per ``seaeye`` sub-command.

Each module exposes ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``. The
modules only parse and call the library; they hold no maths.
"""
