"""The ``optformation run`` command: solve or simulate one problem file.

::

    optformation run PROBLEM [--out DIR] [--method NAME] [--set KEY=VALUE ...]
                             [--animate] [--quiet]

The problem is loaded and validated (:func:`optformation.problem.load_problem`;
a bad file is one line on standard error and exit status 2), then handed to
the driver of its kind (:func:`optformation.runs.run_problem`, which finds
the module of :mod:`optformation.runs` by the kind), whose
``run_problem(problem, out_dir, *, progress, animate) -> dict`` writes ``result.json`` (its returned summary), ``trajectory.npz`` for
simulations, PNG figures and, with ``animate``, a GIF into ``out_dir``, and
returns the summary.  This command also writes ``problem.toml``, the
effective problem after ``--method`` / ``--set`` (so that every output
directory is reproducible), prints a short summary and the output files.

Exit status: 0 success; 2 bad input (problem file, option); 3 the summary
reports a collision (``"collided": true``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..problem import Problem, dump_problem, load_problem
from ..runs import run_problem
from .._json import jsonable as _jsonable

__all__ = ["add_arguments", "run", "collided", "EXIT_COLLIDED"]

EXIT_COLLIDED = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``optformation run`` to ``parser``."""
    parser.add_argument("problem", metavar="PROBLEM", help="a TOML problem file (see problems/)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default: ./optformation-out/<problem name>)")
    parser.add_argument("--method", metavar="NAME", default=None,
                        help="use this method instead of the file's (keys it shares with the file's method are kept)")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                        help="override a value of the file, e.g. --set method.alpha=0.7 --set stop.max_steps=200 (repeatable)")
    parser.add_argument("--animate", action="store_true", help="also write an animated GIF")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary (only errors)")


def collided(summary: dict) -> bool:
    """Whether a runner's summary reports a collision.

    The contract is the boolean ``summary["collided"]``; ``"collision"`` (bool)
    and ``"n_collisions"`` (> 0) are accepted too.
    """
    if not isinstance(summary, dict):
        return False
    if bool(summary.get("collided", False)) or summary.get("collision") is True:
        return True
    nc = summary.get("n_collisions", 0)
    return isinstance(nc, (int, np.integer)) and nc > 0


def _short(v: Any) -> str | None:
    if isinstance(v, bool) or isinstance(v, (np.bool_,)):
        return str(bool(v)).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    if isinstance(v, str) and len(v) <= 60:
        return v
    return None


def run(args: argparse.Namespace) -> int:
    """Run ``optformation run``; see the module docstring for the exit statuses."""
    problem: Problem = load_problem(args.problem, method=args.method, overrides=args.overrides)
    out = Path(args.out) if args.out else Path("optformation-out") / problem.name
    out.mkdir(parents=True, exist_ok=True)
    dump_problem(problem, out / "problem.toml")
    summary = run_problem(problem, out, progress=not args.quiet, animate=bool(args.animate))
    if summary is None:
        summary = {}
    result = out / "result.json"
    if not result.exists():
        result.write_text(json.dumps(_jsonable(summary), indent=2) + "\n", encoding="utf-8")
    hit = collided(summary)
    if not args.quiet:
        print(f"{problem.name}: kind {problem.kind}, method {problem.method_name}, {problem.n} agents")
        for k, v in summary.items():
            text = _short(v)
            if text is not None:
                print(f"  {k}: {text}")
        print("outputs:")
        for f in sorted(p for p in out.iterdir() if p.is_file()):
            print(f"  {f}")
    if hit:
        print(f"optformation run: {problem.name}: the run reports a collision", file=sys.stderr)
        return EXIT_COLLIDED
    return 0
