r"""Expansion of a sweep into tasks, each identified by a stable hash of its inputs.

A task's hash is the first 16 hexadecimal digits of

.. math::

    \operatorname{sha256}\bigl(\mathrm{JSON}(\{\texttt{kind}, \texttt{payload},
    \texttt{seed}, \texttt{version}\})\bigr)

where the JSON is canonical (sorted keys, no spaces), ``payload`` is what the
worker receives (after the kind's ``prepare``: for a problem file, its
*content* with the method and the overrides, never its path) and ``version``
is ``optformation.__version__``.  The hash therefore does not depend on the
order of keys in the sweep file, on the process (no Python ``hash``), or on
where the files live; it changes with any input and with the package version,
so ``--resume`` never reuses a row computed from other inputs or other code.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import Any, Mapping

from .kinds import REQUIRED

__all__ = ["Task", "expand", "task_hash", "canonical", "HASH_DIGITS"]

#: Hexadecimal digits of a task hash (64 bits).
HASH_DIGITS = 16


def canonical(value: Any) -> str:
    """Canonical compact JSON of a TOML value (sorted keys): the basis of labels and hashes."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str)


def _version() -> str:
    from .._version import __version__

    return str(__version__)


def task_hash(kind: str, payload: Mapping[str, Any], seed: int, version: str | None = None) -> str:
    """The stable hash of one task's inputs (see the module docstring)."""
    doc = {"kind": kind, "payload": payload, "seed": int(seed), "version": _version() if version is None else version}
    return hashlib.sha256(canonical(doc).encode("utf-8")).hexdigest()[:HASH_DIGITS]


@dataclass(frozen=True)
class Task:
    """One run of a sweep.

    Attributes
    ----------
    index : int
        Position in the stable order (0-based).
    hash : str
        :func:`task_hash` of the inputs; the name of its row file.
    kind : str
    labels : dict
        Axis name -> scalar label, in axis order (the row's label columns).
    seed : int
    payload : dict
        Keyword arguments of the kind's ``run`` (without ``seed``).
    """

    index: int
    hash: str
    kind: str
    labels: Mapping[str, Any]
    seed: int
    payload: Mapping[str, Any]


def expand(sweep) -> list[Task]:
    """All tasks of a :class:`~optformation.sweep.spec.Sweep`, in their stable order.

    Seeds vary slowest, then the axes blocks, then the axes of a block (the last fastest).

    Each distinct parameter set is passed once to the kind's ``prepare``
    (which validates it, raising :class:`~optformation.errors.ProblemFileError`).
    """
    version = _version()
    cached = sweep._tasks.get(version)
    if cached is not None:
        return list(cached)
    kind = sweep.task_kind
    ctx = sweep.context()
    base = {}
    for p in kind.params:
        if p.name in sweep.fixed:
            base[p.name] = sweep.fixed[p.name]
        elif p.default is not REQUIRED:
            base[p.name] = p.default
    where_base = {name: f"fixed.{name}" for name in sweep.fixed}
    names = sweep.axis_names
    prepared: list[tuple[dict, dict]] = []
    seen: dict[str, int] = {}
    for b, block in enumerate(sweep.blocks):
        for combo in itertools.product(*[range(len(a.values)) for a in block]):
            params = dict(base)
            where = dict(where_base)
            labels = dict.fromkeys(names)  # an axis this block does not vary is blank
            for a, k in zip(block, combo):
                params[a.name] = a.values[k]
                where[a.name] = f"axes.{a.name}[{k}]" if len(sweep.blocks) == 1 else f"axes[{b}].{a.name}[{k}]"
                labels[a.name] = a.labels[k]
            payload = kind.prepare(ctx, params, where) if kind.prepare is not None else params
            c = canonical(payload)
            if c in seen:
                other = prepared[seen[c]][0]
                ctx.fail("axes", {k: v for k, v in labels.items() if v is not None},
                         f"gives the same task inputs as {({k: v for k, v in other.items() if v is not None})}")
            seen[c] = len(prepared)
            prepared.append((labels, payload))
    tasks = []
    for seed in sweep.seeds:
        for labels, payload in prepared:
            tasks.append(Task(
                index=len(tasks),
                hash=task_hash(kind.name, payload, seed, version),
                kind=kind.name,
                labels=labels,
                seed=int(seed),
                payload=payload,
            ))
    sweep._tasks[version] = tuple(tasks)
    return tasks
