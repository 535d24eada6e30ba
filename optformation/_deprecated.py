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

import functools
import importlib
import inspect
import warnings
from typing import Any, Callable

__all__ = ["moved", "warn_renamed", "keyword_only"]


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


def keyword_only(func: Callable) -> Callable:
    """Accept, for one release, options passed by position that are now keyword-only.

    ``func`` declares its options after ``*``; a call that still passes them
    by position gets them mapped onto those names in order, with a
    :class:`DeprecationWarning` naming them.  Calls with too many positional
    arguments still fail as usual.

    Examples
    --------
    >>> @keyword_only
    ... def f(x, *, scale=1.0):
    ...     return x * scale
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as w:
    ...     warnings.simplefilter("always")
    ...     f(2, 3.0), w[0].category.__name__
    (6.0, 'DeprecationWarning')
    """
    sig = inspect.signature(func)
    params = list(sig.parameters.values())
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    kwonly = [p.name for p in params if p.kind is p.KEYWORD_ONLY]

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        n = len(positional)
        if len(args) > n and kwonly:
            extra = args[n:]
            if len(extra) > len(kwonly):
                return func(*args, **kwargs)  # let Python raise its TypeError
            names = kwonly[: len(extra)]
            clash = [k for k in names if k in kwargs]
            if clash:
                return func(*args, **kwargs)
            warnings.warn(
                f"{func.__qualname__}(): pass {', '.join(names)} by keyword "
                f"({', '.join(f'{k}=...' for k in names)}); positional options will be refused in the next release",
                DeprecationWarning,
                stacklevel=2,
            )
            kwargs.update(zip(names, extra))
            args = args[:n]
        return func(*args, **kwargs)

    return wrapper
