"""``optformation examples``: the problem files and contenders shipped with the package.

::

    optformation examples                 # list the shipped problem files
    optformation examples --copy DIR      # copy them (and the bench contenders) to DIR for editing
    optformation run ch2-example3         # a shipped example runs by its name

The thesis's examples (``thesis/``: Chapters 2-5, transcribed from the
thesis with their printed numbers as ``[reference]``) and generated families
(``generated/``) ship as package data (:func:`optformation.problem.examples_dir`;
in a checkout, the top-level ``problems/``), as do the contenders of
``optformation bench`` (``solvers/``).  ``--copy DIR`` writes
``DIR/problems/thesis/*.toml``, ``DIR/problems/generated/*.toml`` and
``DIR/solvers/*.py``; existing files are refused unless ``--force``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tomllib
from pathlib import Path

from .._io import write_bytes
from .bench import default_solvers_dir
from ..errors import ValidationError
from ..problem import EXAMPLE_GROUPS, examples_dir, list_examples

__all__ = ["add_arguments", "run", "describe", "solvers_dir"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``optformation examples``."""
    parser.add_argument("--copy", metavar="DIR", default=None,
                        help="copy the shipped problem files and bench contenders to DIR (DIR/problems, DIR/solvers)")
    parser.add_argument("--force", action="store_true", help="with --copy, replace files that exist in DIR")
    parser.add_argument("--paths", action="store_true", help="list the files' paths instead of the table")


def solvers_dir() -> Path:
    """The shipped bench contenders (package data ``optformation/data/solvers``; the checkout's ``solvers/``)."""
    return default_solvers_dir()


def describe(path: Path) -> dict:
    """Name, group, kind, number of agents, method and title of a shipped file (read, not validated)."""
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    prob = data.get("problem", {}) if isinstance(data.get("problem"), dict) else {}
    agents = data.get("agents", {}) if isinstance(data.get("agents"), dict) else {}
    method = data.get("method", {}) if isinstance(data.get("method"), dict) else {}
    x = agents.get("x")
    return {"name": path.stem, "group": path.parent.name, "kind": prob.get("kind", "?"),
            "n": len(x) if isinstance(x, list) else "?", "method": method.get("name", "?"),
            "title": prob.get("title", "")}


def _table(rows: list[dict]) -> str:
    head = ("name", "kind", "n", "method", "title")
    cells = [[str(r[h]) for h in head] for r in rows]
    widths = [max(len(h), *(len(c[k]) for c in cells)) if cells else len(h) for k, h in enumerate(head)]
    widths[-1] = 0
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(cs, widths)).rstrip() for cs in cells]
    return "\n".join(lines)


def _copy(dest: Path, force: bool) -> list[Path]:
    root = examples_dir()
    pairs = [(p, dest / "problems" / p.relative_to(root)) for p in list_examples()]
    pairs += [(p, dest / "solvers" / p.name) for p in sorted(solvers_dir().glob("*.py"))]
    if dest.exists() and not dest.is_dir():
        raise ValidationError("--copy", str(dest), "is not a directory")
    clash = [t for _, t in pairs if t.exists()]
    if clash and not force:
        raise ValidationError("--copy", str(dest), f"already holds {len(clash)} of the files (e.g. {clash[0]}); "
                              "give --force to replace them")
    written = []
    for src, target in pairs:
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise ValidationError("--copy", str(dest), f"cannot create {target.parent}: a file is in the way") from None
        write_bytes(target, src.read_bytes())
        shutil.copymode(src, target)
        written.append(target)
    return written


def run(args: argparse.Namespace) -> int:
    """List or copy the shipped files."""
    files = list_examples()
    if not files:
        raise ValidationError("examples", str(examples_dir()), "holds no problem files: the installation is incomplete "
                              "(reinstall optformation)")
    if args.copy is not None:
        written = _copy(Path(args.copy), bool(args.force))
        n_prob = sum(1 for p in written if p.suffix == ".toml")
        print(f"copied {n_prob} problem files to {Path(args.copy) / 'problems'} and {len(written) - n_prob} "
              f"contenders to {Path(args.copy) / 'solvers'}")
        print(f"run one with: optformation run {Path(args.copy) / 'problems' / 'thesis' / 'ch2-example1.toml'}")
        return 0
    if args.paths:
        for p in files:
            print(p)
        return 0
    for group in EXAMPLE_GROUPS:
        rows = [describe(p) for p in files if p.parent.name == group]
        if not rows:
            continue
        title = {"thesis": "The thesis's examples", "generated": "Generated families"}.get(group, group)
        print(f"{title} ({examples_dir() / group}):\n")
        print(_table(rows))
        print()
    print("Run one by name (optformation run ch2-example1), check one (optformation check ch5-example3-F1), "
          "or copy them all for editing (optformation examples --copy DIR).")
    return 0
