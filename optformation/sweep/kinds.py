"""Task kinds: what one task of a sweep computes, by name.

A *task kind* describes one kind of run the sweep engine can spread over a
cluster: the parameters it takes (each with a check that runs on the client,
before any cluster starts), how a complete set of parameters becomes the
task's *payload* (the JSON-ready inputs the worker receives and the task's hash
is computed from), and the function that runs in the worker and returns a flat
dict of metrics.

Kinds are looked up by name in :data:`KINDS` (``name -> "module:attribute"``,
imported on first use, in the style of :mod:`optformation.registry`), so the
engine never imports what a task computes until a sweep asks for it.

======================  ====================================================================
kind                    what a task does
======================  ====================================================================
``echo``                returns its inputs and a seeded normal draw (engine tests)
``sleep``               sleeps or spins for ``seconds`` (engine tests, ``bench_sweep.py``)
``fail``                raises with a given message (engine tests)
``problem``             a problem file or generated family, by :func:`optformation.runs.solve`
``mapping``             a thesis mapper against exact assignment (Tables 2.1-2.2 analogue)
``special_formation``   Section 5.5 under a random perturbation: thesis heuristic vs NLP
``bench``               one contender of ``optformation bench`` on one instance, measured
======================  ====================================================================

Writing a kind
--------------
A kind is a :class:`TaskKind`: its ``run`` is a module-level function
``run(**params, seed=seed) -> dict`` (importable on the workers), and its
``params`` are :class:`Param` entries built with the checks of this module
(:func:`number`, :func:`integer`, :func:`boolean`, :func:`string`,
:func:`choice`, :func:`anything`).  A check is ``check(ctx, key, value) ->
value`` with ``ctx`` the sweep file's
:class:`~optformation.sweep.spec.SweepContext` (whose number and integer
checks are those of problem files, :class:`optformation._files.FileContext`).
``prepare(ctx, params, where)`` may turn the checked parameters into the payload (e.g. read a problem file so that its
content, not its path, travels to the workers and enters the hash); it raises
through ``ctx.fail(key, value, reason)``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

from ..errors import ValidationError

__all__ = [
    "KINDS",
    "META_COLUMNS",
    "SUMMARY_COLUMNS",
    "REQUIRED",
    "Param",
    "TaskKind",
    "get_kind",
    "kind_names",
    "number",
    "integer",
    "boolean",
    "string",
    "choice",
    "anything",
]

#: kind name -> "module:attribute" of its :class:`TaskKind`.
KINDS: dict[str, str] = {
    "echo": "optformation.sweep._trivial:ECHO",
    "sleep": "optformation.sweep._trivial:SLEEP",
    "fail": "optformation.sweep._trivial:FAIL",
    "problem": "optformation.sweep.kind_problem:PROBLEM",
    "mapping": "optformation.sweep.kind_mapping:MAPPING",
    "special_formation": "optformation.sweep.kind_special:SPECIAL",
    "bench": "optformation.sweep.kind_bench:BENCH",
}

#: Columns every row has, before the axis labels and the metrics.
META_COLUMNS: tuple[str, ...] = ("task", "index", "kind", "status", "error", "wall_time_s", "worker")


#: Columns of ``summary.csv`` after the grouping axes (no parameter may take these names either).
SUMMARY_COLUMNS: tuple[str, ...] = ("runs", "failed", "metric", "values", "mean", "std", "ci_low", "ci_high", "min",
                                    "max")


class _Required:
    def __repr__(self) -> str:  # pragma: no cover - cosmetic
        return "REQUIRED"


#: Marks a parameter without a default.
REQUIRED = _Required()

Check = Callable[[Any, str, Any], Any]


@dataclass(frozen=True)
class Param:
    """One parameter of a task kind.

    Attributes
    ----------
    name : str
        The key in the sweep file (``[axes]`` or ``[fixed]``).
    check : callable
        ``check(ctx, key, value) -> value``: returns the cleaned value or
        raises through ``ctx.fail(key, value, reason)``.
    default : Any
        Used when the sweep gives no value; :data:`REQUIRED` if it must.
    doc : str
        One line for ``optformation sweep --kinds``.
    """

    name: str
    check: Check
    default: Any = REQUIRED
    doc: str = ""


@dataclass(frozen=True)
class TaskKind:
    """A named kind of task (see the module docstring).

    Attributes
    ----------
    name : str
    run : callable
        Module-level ``run(**payload, seed=seed) -> dict`` executed in a worker.
    params : tuple of Param
    metrics : tuple of str
        The metrics ``run`` may return (the row's columns after the labels).
    deterministic : tuple of str
        The metrics that depend on the inputs only (not on time or machine):
        those a resumed sweep must reproduce exactly.
    counts : tuple of str
        Boolean metrics the summary counts (e.g. ``collided``, ``stalled``).
    summary : tuple of str
        Numeric metrics summarised and plotted by default.
    prepare : callable, optional
        ``prepare(ctx, params, where) -> payload`` (client side, once per
        task); default: the parameters themselves.
    doc : str
    """

    name: str
    run: Callable[..., Mapping[str, Any]]
    params: tuple[Param, ...]
    metrics: tuple[str, ...]
    deterministic: tuple[str, ...] = ()
    counts: tuple[str, ...] = ()
    summary: tuple[str, ...] = ()
    prepare: Callable[[Any, dict, Mapping[str, str]], dict] | None = None
    doc: str = ""
    _names: tuple[str, ...] = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self):
        names = tuple(p.name for p in self.params)
        object.__setattr__(self, "_names", names)
        reserved = set(META_COLUMNS) | {"seed"} | set(SUMMARY_COLUMNS)
        for p in names:
            if p in reserved:
                raise ValidationError(f"{self.name}.params", p, "is a reserved column name")
        clash = (set(self.metrics) & (reserved | set(names)))
        if clash:
            raise ValidationError(f"{self.name}.metrics", sorted(clash), "clash with parameter or row column names")
        for attr in ("deterministic", "counts", "summary"):
            extra = set(getattr(self, attr)) - set(self.metrics)
            if extra:
                raise ValidationError(f"{self.name}.{attr}", sorted(extra), "are not metrics of the kind")

    @property
    def param_names(self) -> tuple[str, ...]:
        """The parameter names, in declaration order."""
        return self._names

    def param(self, name: str) -> Param:
        """The :class:`Param` called ``name``."""
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)


_CACHE: dict[str, TaskKind] = {}


def kind_names() -> tuple[str, ...]:
    """The registered kind names, in table order."""
    return tuple(KINDS)


def get_kind(name: str) -> TaskKind:
    """The :class:`TaskKind` registered as ``name`` (imported on first use).

    Raises
    ------
    ValidationError
        Naming the field ``kind`` when ``name`` is not registered.
    """
    if not isinstance(name, str) or name not in KINDS:
        raise ValidationError("kind", name, "must be one of " + ", ".join(map(repr, KINDS)))
    if name not in _CACHE:
        module, _, attr = KINDS[name].partition(":")
        obj = getattr(importlib.import_module(module), attr)
        if not isinstance(obj, TaskKind) or obj.name != name:
            raise ValidationError("kind", name, f"{KINDS[name]} is not the TaskKind {name!r}")
        _CACHE[name] = obj
    return _CACHE[name]


# ---------------------------------------------------------------------------
# checks (client side)
# ---------------------------------------------------------------------------

def number(*, low: float | None = None, high: float | None = None, positive: bool = False) -> Check:
    """A finite real number in ``[low, high]`` (``positive``: > 0), returned as a float."""

    def check(ctx, key, v):
        # always a float: 1 and 1.0 are the same input (and the same hash)
        return ctx.number(key, v, positive=positive, low=low, high=high)

    return check


def integer(*, low: int | None = None, high: int | None = None) -> Check:
    """An integer in ``[low, high]``."""

    def check(ctx, key, v):
        return ctx.integer(key, v, low=low, high=high)

    return check


def boolean() -> Check:
    """``true`` or ``false``."""

    def check(ctx, key, v):
        if not isinstance(v, bool):
            ctx.fail(key, v, "must be true or false")
        return v

    return check


def string(*, nonempty: bool = True) -> Check:
    """A string (non-empty unless ``nonempty=False``)."""

    def check(ctx, key, v):
        if not isinstance(v, str):
            ctx.fail(key, v, "must be a string")
        if nonempty and not v:
            ctx.fail(key, v, "must not be empty")
        return v

    return check


def choice(options: Sequence[str]) -> Check:
    """One of ``options``."""
    options = tuple(options)

    def check(ctx, key, v):
        if not isinstance(v, str) or v not in options:
            ctx.fail(key, v, "must be one of " + ", ".join(map(repr, options)))
        return v

    return check


def anything() -> Check:
    """Any TOML value (the kind's ``prepare`` checks it)."""

    def check(ctx, key, v):
        return v

    return check
