"""``optformation check FILE``: validate a problem file without running it.

::

    optformation check problems/thesis/ch2-example1.toml          # the normalised file on stdout
    optformation check my.toml --method safety-filter --set stop.max_steps=200
    optformation check my.toml --quiet                            # only the verdict (exit status)

The file is read and validated exactly as ``optformation run`` would
(:func:`optformation.problem.load_problem`, with the same ``--method`` and
``--set``); on success its normalised form is printed: every table and every
parameter of its method written out with its default filled in (degrees,
1-based identities, as in files), so that the printout is itself a valid
problem file equal to the input (``check FILE > full.toml`` and
``run full.toml`` run the same problem).  One line on standard error says
what was checked.  Exit status 0 for a valid file, 2 for an invalid one
(one line naming the file and the key).
"""

from __future__ import annotations

import argparse
import sys

from ..problem import dumps_problem, load_problem, resolve_problem

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``optformation check``."""
    parser.add_argument("problem", metavar="FILE", help="a TOML problem file, or the name of a shipped example")
    parser.add_argument("--method", metavar="NAME", default=None, help="check with this method instead of the file's")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                        help="override a value of the file, as for optformation run (repeatable)")
    parser.add_argument("--quiet", action="store_true", help="print nothing; the exit status is the verdict")


def run(args: argparse.Namespace) -> int:
    """Validate, print the normalised problem, return 0 (errors raise and exit 2)."""
    notes: list[str] = []
    path = resolve_problem(args.problem)
    problem = load_problem(path, method=args.method, overrides=args.overrides, notes=notes)
    if args.quiet:
        return 0
    for line in notes:
        print(f"optformation check: note: {line}", file=sys.stderr)
    header = (f"optformation problem file: {problem.name}\n"
              f"normalised by optformation check from {path}: every default written out")
    sys.stdout.write(dumps_problem(problem, header=header))
    sys.stdout.flush()
    print(f"optformation check: {path}: ok ({problem.kind}, {problem.n} agents, method {problem.method_name}, "
          f"mapping {problem.mapping.name})", file=sys.stderr)
    return 0
