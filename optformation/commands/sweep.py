"""``optformation sweep SWEEP.toml``: run a sweep on dask.distributed.

::

    optformation sweep problems/sweeps/mapping-tables.toml --out out/mapping --workers 2
    optformation sweep SWEEP.toml --dry-run            # count the tasks, show the first few
    optformation sweep SWEEP.toml --limit 20           # try the first 20 tasks
    optformation sweep SWEEP.toml --resume             # skip tasks whose rows exist
    optformation sweep SWEEP.toml --scheduler tcp://HOST:8786
    optformation sweep SWEEP.toml --workers 0          # in this process, no cluster (debugging)
    optformation sweep --kinds                         # the task kinds and their parameters

Writes ``DIR/rows/<hash>.parquet`` as tasks finish, then ``DIR/results.parquet``,
``results.csv``, ``summary.md``, ``summary.csv`` and ``plots/``.  Exit
status: 0 when every task has a row (failed tasks are rows too: see
``summary.md``), 1 when some tasks have none (the cluster lost them: run again
with ``--resume``), 2 for a bad sweep file or option, 130 after Ctrl-C (the
finished rows stay on disk).
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["add_arguments", "run", "DEFAULT_OUT"]

DEFAULT_OUT = os.path.join(".", "optformation-out", "sweeps")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``optformation sweep``."""
    parser.add_argument("sweep", nargs="?", metavar="SWEEP.toml", help="the sweep file")
    parser.add_argument("--out", "--out-dir", dest="out", default=None, metavar="DIR",
                        help=f"output directory (default: {DEFAULT_OUT}/<sweep name>)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of a running dask scheduler, e.g. tcp://HOST:8786 (default: a LocalCluster)")
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="worker processes of the LocalCluster, one thread each (default: number of cores; "
                            "0: run the tasks in this process, one after another, no cluster)")
    parser.add_argument("--resume", action="store_true", help="skip tasks whose rows exist in DIR/rows")
    parser.add_argument("--retry-failed", action="store_true", help="with --resume, run failed tasks again")
    parser.add_argument("--limit", type=int, default=None, metavar="K",
                        help="run only the first K tasks of the stable order (seeds slowest)")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the number of tasks and the first few with their hashes, then exit")
    parser.add_argument("--show", type=int, default=5, metavar="K", help="tasks listed by --dry-run (default: 5)")
    parser.add_argument("--kinds", action="store_true", help="list the task kinds and their parameters, then exit")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no messages")


def _print_kinds(out) -> None:
    from ..sweep.kinds import REQUIRED, get_kind, kind_names

    for name in kind_names():
        kind = get_kind(name)
        print(f"{name}: {kind.doc}", file=out)
        for p in kind.params:
            default = "required" if p.default is REQUIRED else f"default {p.default!r}"
            print(f"    {p.name} ({default}): {p.doc}", file=out)
        print(f"    metrics: {', '.join(kind.metrics) or '(none)'}", file=out)


def _dry_run(sweep, out_dir, args, out) -> int:
    from ..sweep.engine import plan

    selected, todo, done = plan(sweep, out_dir, resume=args.resume, retry_failed=args.retry_failed, limit=args.limit)
    cells = sweep.n_tasks // len(sweep.seeds)
    line = f"sweep {sweep.name} (kind {sweep.kind}): {sweep.n_tasks} tasks = {len(sweep.seeds)} seeds x {cells} cells"
    if args.limit is not None:
        line += f"; --limit {args.limit}: {len(selected)}"
    print(line, file=out)
    if args.resume:
        print(f"resume: {len(done)} with rows in {out_dir}, {len(todo)} to run", file=out)
    show = todo[: max(args.show, 0)]
    if show:
        names = ["index", "task", *sweep.axis_names, "seed"]
        table = [[str(t.index), t.hash, *[str(v) for v in t.labels.values()], str(t.seed)] for t in show]
        widths = [max(len(n), *(len(r[k]) for r in table)) for k, n in enumerate(names)]
        print("  ".join(n.ljust(w) for n, w in zip(names, widths)).rstrip(), file=out)
        for r in table:
            print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip(), file=out)
        if len(todo) > len(show):
            print(f"... and {len(todo) - len(show)} more", file=out)
    return 0


def run(args: argparse.Namespace) -> int:
    """Validate the sweep file (before any cluster starts), then run it or describe it."""
    from ..errors import ValidationError
    from ..sweep.engine import run_sweep
    from ..sweep.rows import ROWS_DIR, existing_rows
    from ..sweep.spec import load_sweep

    out = sys.stdout
    if args.kinds:
        _print_kinds(out)
        return 0
    if not args.sweep:
        raise ValidationError("SWEEP", None, "give a sweep file (or --kinds)")
    if args.limit is not None and args.limit < 1:
        raise ValidationError("--limit", args.limit, "must be >= 1")
    if args.workers is not None and args.workers < 0:
        raise ValidationError("--workers", args.workers, "must be >= 0 (0: in this process)")
    if args.retry_failed and not args.resume:
        raise ValidationError("--retry-failed", True, "only makes sense with --resume")
    sweep = load_sweep(args.sweep)
    out_dir = args.out if args.out is not None else os.path.join(DEFAULT_OUT, sweep.name)
    if args.dry_run:
        return _dry_run(sweep, out_dir, args, out)
    try:
        result = run_sweep(sweep, out_dir, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                           retry_failed=args.retry_failed, limit=args.limit, quiet=args.quiet)
    except KeyboardInterrupt:
        from ..sweep.engine import plan

        selected, _, _ = plan(sweep, out_dir, limit=args.limit)
        have = existing_rows(os.path.join(out_dir, ROWS_DIR), [t.hash for t in selected])
        print(f"interrupted: {len(have)} of {len(selected)} tasks have rows in {os.path.join(out_dir, ROWS_DIR)};"
              " run again with --resume to finish", file=sys.stderr)
        return 130
    if not args.quiet:
        for name in ("results.parquet", "results.csv", "summary.md"):
            print(f"wrote {result.files[name]}", file=out)
    if result.missing:
        print(f"{len(result.missing)} tasks have no row (lost by the cluster): run again with --resume",
              file=sys.stderr)
        return 1
    return 0
