"""Deprecated: moved to :mod:`optformation.commands.run` (this alias goes in the next release)."""

from ._deprecated import moved

__getattr__ = moved(__name__, {name: "optformation.commands.run:" + name for name in ('RUNNERS', 'add_arguments', 'run', 'resolve_runner', 'EXIT_COLLIDED', 'EXIT_UNAVAILABLE', 'collided', 'RunnerUnavailable')})
