"""Reading and checking TOML input files: the part shared by problem files and sweep files.

Both :mod:`optformation.problem` (problem files) and
:mod:`optformation.sweep.spec` (sweep files) read a TOML file of bounded size
and nesting, then walk its tables with one *context* that knows the file's
path and raises :class:`~optformation.errors.ProblemFileError` naming the
dotted key (``method.alpha``, ``axes.n[2]``) on the first invalid value.  The
command line prints that error as one line and exits with status 2.

Contents
--------
:data:`MAX_FILE_BYTES`, :data:`MAX_DEPTH`
    The limits of an input file (a hostile or mistaken file is refused
    before it fills the memory or the stack).
:func:`read_text`
    Read a file (at most :data:`MAX_FILE_BYTES`, UTF-8) with one-line errors.
:func:`parse_toml`
    ``tomllib.loads`` with one-line errors for syntax, size and nesting.
:func:`nesting_depth`
    Nesting depth of a parsed document (iterative).
:class:`FileContext`
    ``fail``, ``table``, ``keys`` (unknown keys with a did-you-mean),
    ``string``, ``number``, ``integer``, ``resolve`` (paths relative to the
    file's directory).
"""

from __future__ import annotations

import math
import numbers
import os
import re
import tomllib
from pathlib import Path
from typing import Any, Sequence

from ._validate import did_you_mean
from .errors import ProblemFileError

__all__ = ["MAX_FILE_BYTES", "MAX_DEPTH", "FileContext", "read_text", "parse_toml", "nesting_depth",
           "too_deep", "too_large", "syntax_error"]

#: Input files larger than this are refused (read without loading more).
MAX_FILE_BYTES = 64 * 1024 * 1024

#: Deepest nesting of arrays and tables accepted in an input file (the deepest
#: legitimate one, a problem file's ``[[formations]] points``, has depth 4).
MAX_DEPTH = 32


def too_deep() -> str:
    """The reason of a file nested deeper than :data:`MAX_DEPTH`."""
    return f"nests arrays or tables too deeply (the limit is {MAX_DEPTH} levels)"


def too_large(what: str) -> str:
    """The reason of a file larger than :data:`MAX_FILE_BYTES` (``what``: ``"problem files"``)."""
    return f"is larger than {MAX_FILE_BYTES // (1024 * 1024)} MB, the limit for {what}"


def nesting_depth(data: Any) -> int:
    """Nesting depth of a parsed document (iterative: no recursion on hostile input).

    Stops counting once the depth exceeds :data:`MAX_DEPTH`.
    """
    deepest = 0
    stack = [(data, 1)]
    while stack:
        node, d = stack.pop()
        if isinstance(node, dict):
            items = node.values()
        elif isinstance(node, list):
            items = node
        else:
            continue
        deepest = max(deepest, d)
        if deepest > MAX_DEPTH:
            return deepest
        stack.extend((v, d + 1) for v in items if isinstance(v, (dict, list)))
    return deepest


def read_text(path: str | os.PathLike, *, what: str = "problem file") -> str:
    """The UTF-8 text of the input file ``path`` (never more than :data:`MAX_FILE_BYTES` read).

    ``what`` names the kind of file in messages (``"problem file"``,
    ``"sweep file"``).

    Raises
    ------
    ProblemFileError
        Key ``file``: no such file, a directory, unreadable, too large
        (``/dev/zero`` is refused after the limit), not UTF-8.
    """
    from ._io import read_limited

    path_s = os.fspath(path)
    try:
        data = read_limited(path_s, MAX_FILE_BYTES)
    except FileNotFoundError:
        raise ProblemFileError(path_s, "file", path_s, "no such file") from None
    except IsADirectoryError:
        raise ProblemFileError(path_s, "file", path_s, f"is a directory, not a {what}") from None
    except OSError as exc:
        raise ProblemFileError(path_s, "file", path_s, f"cannot be read ({exc.strerror or exc})") from None
    if data is None:
        raise ProblemFileError(path_s, "file", path_s, too_large(what + "s"))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProblemFileError(path_s, "file", path_s, f"is not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def syntax_error(path: str, exc: tomllib.TOMLDecodeError) -> ProblemFileError:
    """The one-line error ``"PATH: invalid TOML: ... (at line L, column C)"`` (key ``toml``, value the line)."""
    msg = str(exc)
    m = re.search(r"line (\d+)", msg)
    err = ProblemFileError(path, "toml", int(m.group(1)) if m else None, f"invalid TOML: {msg}")
    err.args = (f"{path}: invalid TOML: {msg}",)
    return err


def parse_toml(text: str, path: str, *, what: str = "problem file") -> dict:
    """``tomllib.loads(text)`` with one-line errors for size, syntax and excessive nesting.

    Raises
    ------
    ProblemFileError
        Key ``file`` for a text longer than :data:`MAX_FILE_BYTES` or nested
        deeper than :data:`MAX_DEPTH`; key ``toml`` (value: the line) for a
        syntax error.
    """
    if len(text) > MAX_FILE_BYTES:
        raise ProblemFileError(path, "file", path, too_large(what + "s"))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise syntax_error(path, exc) from None
    except RecursionError:
        raise ProblemFileError(path, "file", path, too_deep()) from None
    if nesting_depth(data) > MAX_DEPTH:
        raise ProblemFileError(path, "file", path, too_deep())
    return data


class FileContext:
    """Walks one input file: knows its path (for messages) and directory (for relative paths).

    Every check returns the clean value or raises
    :class:`~optformation.errors.ProblemFileError` ``(path, key, value,
    reason)``, whose message is one line naming the file and the dotted key.

    Parameters
    ----------
    path : str
        The file's name in messages (``"<string>"`` for text).
    base_dir : str, optional
        Directory that relative paths inside the file are taken from
        (default: the current directory).
    """

    def __init__(self, path: str, base_dir: str | None = None):
        self.path = str(path)
        self.base_dir = None if base_dir is None else str(base_dir)

    def fail(self, key: str, value: Any, reason: str):
        """Raise :class:`ProblemFileError` for ``key``."""
        raise ProblemFileError(self.path, key, value, reason)

    def resolve(self, path: str) -> str:
        """``path`` relative to the file's directory (``~`` expanded; absolute paths unchanged)."""
        p = Path(os.path.expanduser(path))
        return str(p if p.is_absolute() else Path(self.base_dir or os.getcwd()) / p)

    # -- containers -------------------------------------------------------
    def table(self, data: dict, key: str, *, required: bool) -> dict | None:
        """The table ``[key]`` of ``data``; ``None`` when absent and not ``required``."""
        if key not in data:
            if required:
                self.fail(key, None, f"missing required table [{key}]")
            return None
        value = data[key]
        if not isinstance(value, dict):
            self.fail(key, value, f"must be a table ([{key}])")
        return value

    def keys(self, table: dict, where: str, allowed: Sequence[str]) -> None:
        """Fail on the first key of ``table`` not in ``allowed`` (suggesting the closest one)."""
        for k, v in table.items():
            if k not in allowed:
                self.fail(f"{where}.{k}", v,
                          "unknown key" + did_you_mean(k, allowed) + "; allowed keys: " + ", ".join(allowed))

    # -- scalars ----------------------------------------------------------
    def string(self, table: dict, where: str, key: str, *, default: str | None = None,
               required: bool = False) -> str | None:
        """``table[key]`` as a string (``default`` when absent and not ``required``)."""
        if key not in table:
            if required:
                self.fail(f"{where}.{key}", None, "missing required key")
            return default
        v = table[key]
        if not isinstance(v, str):
            self.fail(f"{where}.{key}", v, "must be a string")
        return v

    def number(self, key: str, v: Any, *, positive: bool = False, nonnegative: bool = False,
               low: float | None = None, high: float | None = None) -> float:
        """A finite real number (``positive``: > 0; ``nonnegative``: >= 0; in ``[low, high]``), as a float."""
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            self.fail(key, v, "must be a number")
        x = float(v)
        if not math.isfinite(x):
            self.fail(key, v, "must be finite")
        if positive and not x > 0:
            self.fail(key, v, "must be > 0")
        if nonnegative and not x >= 0:
            self.fail(key, v, "must be >= 0")
        if low is not None and x < low:
            self.fail(key, v, f"must be >= {low:g}")
        if high is not None and x > high:
            self.fail(key, v, f"must be <= {high:g}")
        return x

    def integer(self, key: str, v: Any, *, low: int | None = None, high: int | None = None) -> int:
        """An integer (not a bool) in ``[low, high]``."""
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            self.fail(key, v, "must be an integer")
        if low is not None and v < low:
            self.fail(key, v, f"must be >= {low}")
        if high is not None and v > high:
            self.fail(key, v, f"must be <= {high}")
        return int(v)
