"""Drivers: problem -> parts -> run -> results and files, one module per problem kind.

Library modules (geometry, mapping, control, simulation, reconfiguration) end
where their subject ends; the code that turns a validated
:class:`~optformation.problem.Problem` into a run lives here.  Each driver
module (:mod:`.formation`, :mod:`.event_triggered`,
:mod:`.special_formation`) provides

- ``solve(problem, *, progress=False) -> dict``: run in memory, return the
  JSON-ready summary (used by the sweeps);
- ``run_problem(problem, out_dir, *, progress=True, animate=False) -> dict``:
  run and write ``result.json``, the trajectory and the figures (used by
  ``optformation run``).

They are found by the problem's kind through :mod:`optformation.registry`
(table ``"driver"``), so this package's functions take any kind.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .. import registry

__all__ = ["driver", "solve", "run_problem"]


def driver(kind: str):
    """The driver module of problem kind ``kind`` (:class:`ValidationError` for an unknown kind)."""
    return registry.get("driver", kind)


def solve(problem: Any, *, progress: bool = False) -> dict:
    """Run a validated problem in memory and return its JSON-ready summary (no files)."""
    return driver(problem.kind).solve(problem, progress=progress)


def run_problem(problem: Any, out_dir: str | Path, *, progress: bool = True, animate: bool = False) -> dict:
    """Run a validated problem and write its outputs into ``out_dir``; return the summary."""
    return driver(problem.kind).run_problem(problem, out_dir, progress=progress, animate=animate)
