"""The ``optformation`` command line.

Each sub-command lives in its own module, which provides
``add_arguments(parser)`` and ``run(args) -> int``; this file only wires them
(importing just the module of the command being run) and turns bad input into
one error line (exit status 2) instead of a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import OptformationError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("optformation.commands.demo", "run the main job on an embedded default and write figures"),
    "run": ("optformation.commands.run", "solve or simulate a problem file"),
    "compare-mapping": ("optformation.commands.compare_mapping", "the thesis's random, adaptive, Chapter 5 and nearest mappers against exact assignment"),
    "bench": ("optformation.commands.bench", "run every contender in solvers/ on the problems of its task"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Build the parser; only ``command``'s module is imported."""
    parser = argparse.ArgumentParser(
        prog="optformation",
        description="Optimisation-centric formation planning for elliptical agents.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:
            mod = importlib.import_module(module)
            mod.add_arguments(p)
            p.set_defaults(_module=mod)
    return parser


def _command_of(argv: list[str]) -> str | None:
    for token in argv:
        if not token.startswith("-"):
            return token if token in COMMANDS else None
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    if getattr(args, "_module", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args._module.run(args) or 0)
    except OptformationError as exc:
        print(f"optformation {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
