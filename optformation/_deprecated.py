"""Names that moved, kept working for one release with a :class:`DeprecationWarning`.

A module whose public names moved elsewhere ends with

.. code-block:: python

    __getattr__ = moved(__name__, {"old_name": "new.module:new_name", ...})

Attribute access on the old module then imports the new location by name
(:func:`importlib.import_module`, the same mechanism as
:mod:`optformation.registry`), warns once per access site and returns the
object.  Nothing here is imported by the module that a name moved *to*, so a
moved name never closes an import cycle.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any, Callable

__all__ = ["moved", "warn_renamed"]


def moved(module: str, table: dict[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` that resolves the moved names of ``table`` with a warning."""

    def __getattr__(name: str) -> Any:
        spec = table.get(name)
        if spec is None:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        target, _, attr = spec.partition(":")
        warnings.warn(
            f"{module}.{name} moved to {target}.{attr or name}; the old name will be removed in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(target), attr or name)

    return __getattr__


def warn_renamed(where: str, old: str, new: str, *, stacklevel: int = 3) -> None:
    """Warn that the argument/value ``old`` of ``where`` is now called ``new``."""
    warnings.warn(
        f"{where}: {old!r} is deprecated, use {new!r} (the old spelling will be removed in the next release)",
        DeprecationWarning,
        stacklevel=stacklevel,
    )
