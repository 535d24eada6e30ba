"""Deprecated: moved to :mod:`optformation.commands.demo` (this alias goes in the next release)."""

from ._deprecated import moved

__getattr__ = moved(__name__, {name: "optformation.commands.demo:" + name for name in ('add_arguments', 'run', 'separation_demo', 'special_formation_demo', 'mapping_demo', 'DEMO_PAIRS')})
