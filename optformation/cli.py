"""The ``optformation`` command line.

Each sub-command lives in its own module of :mod:`optformation.commands`,
which provides ``add_arguments(parser)`` and ``run(args) -> int``; this file
only wires them (importing just the module of the command being run) and
holds the one top-level handler through which every path of the command
line goes:

========================================  ==========================================================
what happened                             what the user sees (standard error), exit status
========================================  ==========================================================
bad input (:class:`ValidationError`,      one line ``optformation CMD: error: ...``, status 2
a bad problem file, a bad option, an
:class:`OptformationError` of a solver)
a file could not be read or written       one line naming the file and the OS's reason, status
(``OSError``)                             :data:`EXIT_OS_ERROR` (74, ``EX_IOERR`` of sysexits.h)
Ctrl-C                                    ``optformation CMD: interrupted``, status 130
anything else (a bug)                     one line with the exception, "please report", and the
                                          path of a file holding the traceback, status 1
========================================  ==========================================================

Commands return their own statuses on top (``optformation run``: 0
converged, 3 collided, 5 ran to its limit).  Argument errors are argparse's
(status 2), with a "did you mean" for a mistyped command.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import os
import sys
import tempfile
import traceback

from ._version import __version__
from .errors import OptformationError

__all__ = ["COMMANDS", "build_parser", "main", "EXIT_BAD_INPUT", "EXIT_OS_ERROR", "EXIT_INTERNAL", "EXIT_INTERRUPTED"]

EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_OS_ERROR = 74
EXIT_INTERRUPTED = 130

#: where bug reports go (printed with an unexpected error)
REPORT_TO = "the optformation maintainers (an issue in the project's repository)"

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("optformation.commands.demo", "run the main job on an embedded default and write figures"),
    "run": ("optformation.commands.run", "solve or simulate a problem file (or a shipped example by name)"),
    "check": ("optformation.commands.check", "validate a problem file and print it with every default filled in"),
    "new": ("optformation.commands.new", "write a generated, commented problem file to start from"),
    "examples": ("optformation.commands.examples", "list the shipped problem files, or copy them for editing"),
    "compare-mapping": ("optformation.commands.compare_mapping", "the thesis's random, adaptive, Chapter 5 and nearest mappers against exact assignment"),
    "bench": ("optformation.commands.bench", "run every contender (shipped, and yours with --solvers) on the problems of its task"),
    "sweep": ("optformation.commands.sweep", "run a parameter sweep (a sweep file) on dask.distributed"),
}


class _Parser(argparse.ArgumentParser):
    """argparse with a "did you mean" for a mistyped command."""

    def error(self, message):  # pragma: no cover - exercised through main()
        if "invalid choice" in message and self.prog == "optformation":
            from ._validate import did_you_mean

            for token in sys.argv[1:] if _ARGV is None else _ARGV:
                if not token.startswith("-"):
                    message += did_you_mean(token, list(COMMANDS))
                    break
        super().error(message)


_ARGV: list[str] | None = None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Build the parser; only ``command``'s module is imported."""
    parser = _Parser(
        prog="optformation",
        description="Optimisation-centric formation planning for elliptical agents.",
        epilog="Exit status: 0 success, 2 bad input, 3 a collision, 5 ran to its limit without converging "
               "(run), 74 a file could not be read or written, 130 interrupted, 1 an internal error.",
    )
    parser.add_argument("--version", action="version", version=f"optformation {__version__}")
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


def _save_traceback(command: str, argv: list[str]) -> str | None:
    """Write the current exception's traceback to a file; return its path (None if that failed too)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    text = (f"optformation {__version__}, python {sys.version.split()[0]}, {sys.platform}\n"
            f"command: optformation {' '.join(argv)}\n\n" + traceback.format_exc())
    try:
        fd, path = tempfile.mkstemp(prefix=f"optformation-{command or 'error'}-{stamp}-", suffix=".txt")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        return path
    except OSError:
        return None


def _os_error_line(exc: OSError) -> str:
    what = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is not None:
        where = f"{exc.filename}"
        if getattr(exc, "filename2", None):
            where += f" -> {exc.filename2}"
        return f"{where}: {what}"
    return what


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status (see the module docstring)."""
    global _ARGV
    argv = sys.argv[1:] if argv is None else list(argv)
    _ARGV = argv
    command = _command_of(argv)
    name = f"optformation {command}" if command else "optformation"
    try:
        parser = build_parser(command)
        args = parser.parse_args(argv)
        if getattr(args, "_module", None) is None:
            parser.print_help()
            return EXIT_BAD_INPUT
        return int(args._module.run(args) or 0)
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OptformationError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # the reader of our output went away (``optformation examples | head``): not an error
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 0
    except OSError as exc:
        print(f"{name}: error: {_os_error_line(exc)}", file=sys.stderr)
        return EXIT_OS_ERROR
    except SystemExit:
        raise
    except BaseException as exc:  # a bug: never silent, never a bare traceback
        saved = _save_traceback(command or "", argv)
        what = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        if len(what) > 300:
            what = what[:297] + "..."
        where = f"the traceback is in {saved}" if saved else "the traceback follows"
        print(f"{name}: internal error: {what} (this is a bug: please report it to {REPORT_TO}; {where})",
              file=sys.stderr)
        if saved is None:
            traceback.print_exc()
        return EXIT_INTERNAL
    finally:
        _ARGV = None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
