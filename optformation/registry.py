"""Names -> implementations: one table per interface, resolved on first use.

Every name a user can give (a distance method, a mapper, an avoidance step, a
safety filter, a rotation step, a nominal controller, a special-formation
solver, the runner of a problem kind) is looked up here, in the style of
qpsolvers' ``solve_function`` table or cvxpy's solver maps.  Entries are
``"module:attribute"`` strings, imported only when the name is used: this is
how the thesis's baselines (:mod:`optformation.thesis`) sit *beside* the core
instead of under it.  No core module imports :mod:`optformation.thesis`; it
asks this table for a name, and a test of the suite checks, with Python's
``ast``, that no import (function-level imports included) says otherwise.

The defaults of every name's parameters live in :mod:`optformation.params`
and nowhere else; this module holds names only.

============================  ==================================================================
interface                     names
============================  ==================================================================
``"distance"``                ``fast`` (exact kernel), ``qp`` (cvxpy + clarabel), ``search``
                              (thesis Algorithm 1)
``"mapper"``                  ``fixed``, ``exact``, ``random`` (Algorithm 4), ``adaptive``
                              (Section 3.4), ``nearest`` (Algorithm 8), ``ch5-random`` (Section 5.2)
``"avoidance"``               ``thesis-ch2`` (Algorithm 5), ``thesis-ch3`` (eqs. 3.7-3.12),
                              ``safety-filter`` (the QP safety filter)
``"filter"``                  ``central`` (one QP over all agents), ``decentralised`` (one QP
                              per agent, reciprocal split)
``"rotation"``                ``self-centre`` (Section 2.3.5), ``algorithm9`` (Chapter 4)
``"controller"``              ``proportional``, ``thesis-ch2`` (2.18-2.19), ``thesis-ch3``
                              (3.5-3.6), ``event-triggered`` (Chapter 4)
``"special_formation"``       ``nlp`` (casadi + ipopt), ``thesis`` (Algorithm 10, Theorems 3-4)
``"driver"``                  the driver module of each problem kind: ``formation``,
                              ``event_triggered``, ``special_formation``
============================  ==================================================================

Examples
--------
>>> from optformation import registry
>>> registry.names("mapper")
('fixed', 'exact', 'random', 'adaptive', 'nearest', 'ch5-random')
>>> registry.get("mapper", "exact").__name__
'ExactMapper'
>>> registry.get("mapper", "greedy")
Traceback (most recent call last):
...
optformation.errors.ValidationError: mapper='greedy': must be one of 'fixed', 'exact', 'random', 'adaptive', 'nearest', 'ch5-random'
"""

from __future__ import annotations

import difflib
import importlib
from typing import Any

from .errors import MissingDependencyError, ValidationError

__all__ = ["TABLES", "get", "names", "register", "target"]

#: interface -> name -> "module:attribute" (or "module" for a module itself)
TABLES: dict[str, dict[str, str]] = {
    "distance": {
        "fast": "optformation.separation:distance_fast",
        "qp": "optformation.separation:distance_qp",
        "search": "optformation.thesis.search:search_min_distance",
    },
    "mapper": {
        "fixed": "optformation.assignment:FixedMapper",
        "exact": "optformation.assignment:ExactMapper",
        "random": "optformation.thesis.mappers:RandomMapper",
        "adaptive": "optformation.thesis.mappers:AdaptiveRandomMapper",
        "nearest": "optformation.thesis.mappers:NearestMapper",
        "ch5-random": "optformation.thesis.mappers:Ch5RandomMapper",
    },
    "avoidance": {
        "thesis-ch2": "optformation.thesis.avoidance:CollisionAngleAvoidance",
        "thesis-ch3": "optformation.thesis.avoidance:AdaptiveAvoidance",
        "safety-filter": "optformation.control.safety_filter:SafetyFilter",
    },
    "filter": {
        "central": "optformation.control.safety_filter:SafetyFilter",
        "decentralised": "optformation.control.decentralised:DecentralisedFilter",
    },
    "rotation": {
        "self-centre": "optformation.thesis.rotation:SelfCentreRotation",
        "algorithm9": "optformation.thesis.rotation_ch4:Algorithm9Rotation",
    },
    "controller": {
        "proportional": "optformation.control.proportional:ProportionalController",
        "thesis-ch2": "optformation.control.displacement:Ch2Controller",
        "thesis-ch3": "optformation.control.displacement:Ch3Controller",
        "event-triggered": "optformation.control.event_triggered:EventTriggeredController",
    },
    "special_formation": {
        "nlp": "optformation.reconfiguration:special_formation_nlp",
        "thesis": "optformation.thesis.anti_overlap:special_formation_thesis",
    },
    "driver": {
        "formation": "optformation.runs.formation",
        "event_triggered": "optformation.runs.event_triggered",
        "special_formation": "optformation.runs.special_formation",
    },
}

_CACHE: dict[tuple[str, str, str], Any] = {}


def _table(kind: str) -> dict[str, str]:
    try:
        return TABLES[kind]
    except KeyError:
        raise ValidationError("kind", kind, f"must be one of {', '.join(map(repr, TABLES))}") from None


def names(kind: str) -> tuple[str, ...]:
    """The names registered for interface ``kind``, in table order."""
    return tuple(_table(kind))


def target(kind: str, name: str) -> str:
    """The ``"module:attribute"`` string behind ``name``, validated.

    Raises
    ------
    ValidationError
        Naming the field ``kind`` (e.g. ``mapper='greedy'``) and, when one is
        close, the registered name it was probably meant to be.
    """
    table = _table(kind)
    if not isinstance(name, str) or name not in table:
        reason = f"must be one of {', '.join(map(repr, table))}"
        if isinstance(name, str):
            close = difflib.get_close_matches(name, list(table), n=1)
            if close:
                reason = f"did you mean {close[0]!r}? ({reason})"
        raise ValidationError(kind, name, reason)
    return table[name]


def get(kind: str, name: str) -> Any:
    """The implementation registered as ``name`` for interface ``kind`` (imported on first use).

    Raises
    ------
    ValidationError
        When ``name`` is not registered.
    MissingDependencyError
        When its module needs a package that is not installed (the message
        says which to install).
    """
    spec = target(kind, name)
    key = (kind, name, spec)
    if key not in _CACHE:
        module, _, attr = spec.partition(":")
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and not exc.name.startswith("optformation"):
                raise MissingDependencyError(
                    f"{kind} {name!r} needs the package {exc.name!r}, which is not installed "
                    f"(pip install {exc.name})") from None
            raise
        _CACHE[key] = getattr(mod, attr) if attr else mod
    return _CACHE[key]


def register(kind: str, name: str, spec: str, *, replace: bool = False) -> None:
    """Register ``spec`` (``"module:attribute"``) as ``name`` for interface ``kind``.

    For plug-ins: a package can add its own mapper or filter by name.  A name
    already taken raises :class:`ValidationError` unless ``replace``.
    """
    table = _table(kind)
    if not isinstance(spec, str) or spec.count(":") > 1 or not spec.strip(":"):
        raise ValidationError("spec", spec, "must be a 'module:attribute' (or 'module') string")
    if name in table and not replace:
        raise ValidationError("name", name, f"is already registered for {kind!r} (pass replace=True)")
    table[name] = spec
