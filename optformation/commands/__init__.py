"""The command-line front-ends: one module per ``optformation`` sub-command.

Each module provides ``add_arguments(parser)`` and ``run(args) -> int`` and
is wired into :data:`optformation.cli.COMMANDS`.  Commands parse options,
call the drivers of :mod:`optformation.runs` (or a library function) and
print; they hold no algorithm.
"""
