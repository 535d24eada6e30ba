"""The ``optformation run`` command: solve or simulate one problem file.

::

    optformation run PROBLEM [--out DIR] [--force] [--method NAME] [--set KEY=VALUE ...]
                             [--animate] [--quiet]

``PROBLEM`` is a TOML problem file or the name of a shipped example
(``optformation run ch2-example3``; ``optformation examples`` lists them).
The problem is loaded and validated (:func:`optformation.problem.load_problem`;
a bad file is one line on standard error and exit status 2); keys that
``--method`` or ``--set mapping.name`` drop are said in one line each.  The
output directory is checked before anything runs (:class:`optformation._io.OutputDir`):
a directory holding another run's files is refused unless ``--force``,
which first removes the files the earlier run's ``outputs.json`` lists.
Then this command writes ``problem.toml`` (the effective problem after
``--method`` / ``--set``, so that every output directory is reproducible)
and hands the problem to the driver of its kind
(:func:`optformation.runs.run_problem`), which prints a collision warning
before it writes anything, then writes ``result.json`` and the trajectory
atomically, then the figures (a figure that fails is a warning).  The command
prints a short summary and, under ``outputs:``, exactly the files this run
wrote (also listed in ``outputs.json``).

Exit status: 0 converged (or solved); 3 the run reports a collision
(``"collided": true``); 5 it ran to its limit without converging (said in
one line); 2 bad input (problem file, option, output directory); 74 a file
could not be written (unless the run earned 3 or 5, which it keeps: the
collision or the non-convergence is the more important news); 130
interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .._io import OutputDir, sha256_text, write_json, write_text
from ..errors import OptformationError, OutputError
from ..problem import Problem, dumps_problem, load_problem, resolve_problem
from ..runs import run_problem

__all__ = ["add_arguments", "run", "collided", "not_converged", "exit_status", "EXIT_COLLIDED", "EXIT_NOT_CONVERGED"]

EXIT_COLLIDED = 3
EXIT_NOT_CONVERGED = 5
EXIT_OS_ERROR = 74


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``optformation run`` to ``parser``."""
    parser.add_argument("problem", metavar="PROBLEM",
                        help="a TOML problem file, or the name of a shipped example (see: optformation examples)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default: ./optformation-out/<problem name>)")
    parser.add_argument("--force", action="store_true",
                        help="replace the outputs of an earlier run in DIR (only the files its outputs.json lists)")
    parser.add_argument("--method", metavar="NAME", default=None,
                        help="use this method instead of the file's (keys it takes with the same meaning are kept, "
                             "the others dropped and named)")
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


def not_converged(summary: dict) -> bool:
    """Whether a summary says the run ended without converging (``"converged": false``; absent means solved)."""
    return isinstance(summary, dict) and summary.get("converged", True) is False


def exit_status(summary: dict) -> int:
    """0, :data:`EXIT_COLLIDED` or :data:`EXIT_NOT_CONVERGED` for a summary (a collision first)."""
    if collided(summary):
        return EXIT_COLLIDED
    if not_converged(summary):
        return EXIT_NOT_CONVERGED
    return 0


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


def _g(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def not_converged_line(problem: Problem, summary: dict) -> str:
    """One line saying how a run that did not converge ended."""
    stop = problem.stop
    if problem.kind == "special_formation":
        status = summary.get("status")
        return (f"{problem.name}: the {problem.method_name} method did not converge"
                + (f" (status {status})" if status else "") + "; its answer is in result.json")
    err, tol = summary.get("formation_error"), summary.get("tol", stop.tol)
    tail = f"formation error {_g(err)} > tol {_g(tol)}" if err is not None else "the formation was not reached"
    if summary.get("stalled"):
        return f"{problem.name}: stopped at a fixed point of the controller short of the formation ({tail})"
    reason = summary.get("stop_reason")
    if isinstance(reason, str) and reason and reason not in ("max_steps", "max_time", "converged", "arrived"):
        return f"{problem.name}: stopped without converging: {reason} ({tail})"
    steps = summary.get("steps")
    if stop.max_time is not None and isinstance(summary.get("time"), (int, float)) and summary["time"] >= stop.max_time * (1 - 1e-9):
        limit = f"stop.max_time = {_g(stop.max_time)}"
    else:
        limit = f"stop.max_steps = {stop.max_steps}"
    return (f"{problem.name}: ran to its limit ({limit}"
            + (f", {steps} steps" if steps is not None else "") + f") without converging: {tail}")


def run(args: argparse.Namespace) -> int:
    """Run ``optformation run``; see the module docstring for the exit statuses."""
    err = sys.stderr
    notes: list[str] = []
    path = resolve_problem(args.problem)
    problem: Problem = load_problem(path, method=args.method, overrides=args.overrides, notes=notes)
    if not args.quiet:
        for line in notes:
            print(f"optformation run: note: {line}", file=err)
    text = dumps_problem(problem)
    odir = OutputDir(args.out if args.out is not None else Path("optformation-out") / problem.name,
                     command="run", problem=problem.name, problem_sha256=sha256_text(text))
    out = odir.path
    odir.prepare(force=bool(getattr(args, "force", False)))  # a Namespace built by hand may lack it
    if odir.removed and not args.quiet:
        print(f"optformation run: --force: removed {len(odir.removed)} files of the earlier run in {out}", file=err)
    if odir.kept_foreign and not args.quiet:
        print(f"optformation run: note: {out} holds {odir.kept_foreign} files not written by optformation; "
              "they are kept (outputs.json lists this run's)", file=err)
    write_failure: OutputError | None = None
    with odir:
        write_text(out / "problem.toml", text)
        try:
            summary = run_problem(problem, out, progress=not args.quiet, animate=bool(args.animate))
        except OutputError as exc:
            write_failure = exc
            summary = exc.summary if isinstance(exc.summary, dict) else {}
        except OptformationError:
            # refused by a check of the solver (bad input found late): leave the directory as it was
            odir.discard()
            raise
        if summary is None:
            summary = {}
        result = out / "result.json"
        if write_failure is None and not result.exists():
            try:
                write_json(result, summary)
            except OSError as exc:
                write_failure = OutputError(result, exc.strerror or str(exc), summary)
    status = exit_status(summary)
    if not args.quiet:
        print(f"{problem.name}: kind {problem.kind}, method {problem.method_name}, {problem.n} agents")
        for k, v in summary.items():
            text_v = _short(v)
            if text_v is not None:
                print(f"  {k}: {text_v}")
        for w in summary.get("warnings", []) or []:
            print(f"optformation run: warning: {w}", file=err)
        print("outputs:")
        for f in odir.files:
            print(f"  {f}")
    if write_failure is not None:
        print(f"optformation run: error: {write_failure}", file=err)
    if status == EXIT_COLLIDED:
        print(f"optformation run: {problem.name}: the run reports a collision", file=err)
    elif status == EXIT_NOT_CONVERGED:
        print(f"optformation run: {not_converged_line(problem, summary)}", file=err)
    if write_failure is not None and status == 0:
        return EXIT_OS_ERROR
    return status
