"""Validation helpers used at every API boundary.

Each helper either returns the cleaned value or raises
:class:`optformation.errors.ValidationError` naming the field and the value.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, Sequence

import numpy as np

from .errors import ValidationError

__all__ = [
    "as_float",
    "as_int",
    "as_array",
    "as_points",
    "as_rng",
    "as_permutation",
    "as_choice",
    "did_you_mean",
    "as_bool",
    "as_agents_and_slots",
]


def as_float(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Return ``value`` as a finite Python float, checking its range.

    ``low``/``high`` are inclusive bounds unless ``low_open``/``high_open``.
    """
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ValidationError(name, value, "must be a real number")
    x = float(value)
    if not math.isfinite(x):
        raise ValidationError(name, value, "must be finite")
    if positive and not x > 0:
        raise ValidationError(name, value, "must be > 0")
    if nonnegative and not x >= 0:
        raise ValidationError(name, value, "must be >= 0")
    if low is not None:
        if low_open and not x > low:
            raise ValidationError(name, value, f"must be > {low:g}" + _range_text(low, high, low_open, high_open))
        if not low_open and not x >= low:
            raise ValidationError(name, value, f"must be >= {low:g}" + _range_text(low, high, low_open, high_open))
    if high is not None:
        if high_open and not x < high:
            raise ValidationError(name, value, f"must be < {high:g}" + _range_text(low, high, low_open, high_open))
        if not high_open and not x <= high:
            raise ValidationError(name, value, f"must be <= {high:g}" + _range_text(low, high, low_open, high_open))
    return x


def _range_text(low, high, low_open, high_open) -> str:
    if low is None or high is None:
        return ""
    lb = "(" if low_open else "["
    hb = ")" if high_open else "]"
    return f" (allowed range {lb}{low:g}, {high:g}{hb})"


def as_int(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as a Python int (no silent truncation of floats)."""
    if isinstance(value, bool):
        raise ValidationError(name, value, "must be an integer")
    if isinstance(value, (numbers.Integral, np.integer)):
        n = int(value)
    elif isinstance(value, (float, np.floating)) and float(value).is_integer():
        n = int(value)
    else:
        raise ValidationError(name, value, "must be an integer")
    if low is not None and n < low:
        raise ValidationError(name, value, f"must be >= {low}")
    if high is not None and n > high:
        raise ValidationError(name, value, f"must be <= {high}")
    return n


def as_array(
    name: str,
    value: Any,
    *,
    shape: Sequence[int | None] | None = None,
    ndim: int | None = None,
    finite: bool = True,
    positive: bool = False,
    nonnegative: bool = False,
    nonempty: bool = False,
    dtype=float,
) -> np.ndarray:
    """Return ``value`` as a numpy array of ``dtype`` with checked shape.

    ``shape`` may contain ``None`` for a free dimension.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise ValidationError(name, value, f"must be an array of {np.dtype(dtype).name}") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValidationError(name, value, f"must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape)):
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
            raise ValidationError(name, value, f"must have shape {want}, got {arr.shape}")
    if nonempty and arr.size == 0:
        raise ValidationError(name, value, "must not be empty")
    if finite and arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise ValidationError(name, value, "must contain only finite numbers")
    if positive and not np.all(arr > 0):
        raise ValidationError(name, value, "must contain only values > 0")
    if nonnegative and not np.all(arr >= 0):
        raise ValidationError(name, value, "must contain only values >= 0")
    return arr


def as_points(name: str, value: Any, *, n: int | None = None, nonempty: bool = True) -> np.ndarray:
    """Return an ``(n, 2)`` float array of finite points."""
    arr = as_array(name, value, shape=(n, 2), nonempty=nonempty)
    return arr


def as_rng(seed: Any = None, name: str = "seed") -> np.random.Generator:
    """Return a :class:`numpy.random.Generator` from a seed or a Generator.

    All randomness in optformation goes through this function, so that the same
    seed always gives the same result.  ``None`` means seed 0 (deterministic by
    default); pass a Generator to share a stream.
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None:
        return np.random.default_rng(0)
    if isinstance(seed, bool) or not isinstance(seed, (numbers.Integral, np.integer)):
        raise ValidationError(name, seed, "must be an integer seed or a numpy.random.Generator")
    if int(seed) < 0:
        raise ValidationError(name, seed, "must be >= 0")
    return np.random.default_rng(int(seed))


def as_permutation(name: str, value: Any, n: int, *, m: int | None = None, one_based: bool = False) -> np.ndarray:
    """Return ``value`` as an injective map ``{0..n-1} -> {0..m-1}`` (``m`` defaults to ``n``).

    With ``one_based=True`` the input uses the thesis's 1-based identities and
    is converted to 0-based.
    """
    m = n if m is None else m
    try:
        raw = np.asarray(value)
    except Exception:  # pragma: no cover - defensive
        raise ValidationError(name, value, "must be a sequence of integers") from None
    if raw.ndim != 1 or raw.shape[0] != n:
        raise ValidationError(name, value, f"must be a sequence of {n} integers")
    if raw.dtype.kind == "f":
        if not np.all(np.isfinite(raw)) or not np.all(raw == np.round(raw)):
            raise ValidationError(name, value, "must contain integers")
    elif raw.dtype.kind not in "iu":
        raise ValidationError(name, value, "must contain integers")
    perm = raw.astype(np.int64) - (1 if one_based else 0)
    lo, hi = (1, m) if one_based else (0, m - 1)
    if perm.size and (perm.min() < 0 or perm.max() > m - 1):
        raise ValidationError(name, value, f"entries must lie in {lo}..{hi}")
    if np.unique(perm).size != perm.size:
        raise ValidationError(name, value, "is not a permutation (repeated entries)")
    return perm


def did_you_mean(value: Any, choices: Sequence[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices`` to ``value`` (:func:`difflib.get_close_matches`), else ``""``."""
    import difflib

    if not isinstance(value, str) or not choices:
        return ""
    # case-insensitive first (r_sen -> R_sen), then by similarity
    folded = [c for c in choices if c.lower() == value.lower()]
    best = folded or difflib.get_close_matches(value, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {best[0]!r}?)" if best else ""


def as_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``choices`` (the error suggests the closest one)."""
    if not isinstance(value, str) or value not in choices:
        raise ValidationError(name, value, "must be one of " + ", ".join(repr(c) for c in choices)
                              + did_you_mean(value, choices))
    return value


def as_bool(name: str, value: Any) -> bool:
    """``value`` if it is a bool (``numpy.bool_`` too); anything else (``1``, ``"yes"``) is a :class:`ValidationError`."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValidationError(name, value, "must be True or False")


def as_agents_and_slots(positions: Any, formation: Any) -> tuple[np.ndarray, np.ndarray]:
    """Agents ``(N, 2)`` (field ``positions``) and formation slots ``(M, 2)`` (field ``formation``) with ``M >= N >= 1``."""
    P = as_points("positions", positions)
    F = as_points("formation", formation)
    if F.shape[0] < P.shape[0]:
        raise ValidationError(
            "formation",
            formation,
            f"has {F.shape[0]} slots for {P.shape[0]} agents; it needs at least as many slots as agents",
        )
    return P, F
