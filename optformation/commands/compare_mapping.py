"""``optformation compare-mapping``: the thesis's mappers against exact assignment (Tables 2.1/2.2 analogues).

The runs are tasks of the sweep engine (:func:`optformation.sweep.run_sweep`,
the ``mapping`` task kind), built in memory from the options
(:func:`optformation.sweep.kind_mapping.comparison_sweep`): by default they
run in this process, one after another (no cluster to start: the default
comparison takes seconds); ``--workers N`` spreads them over a dask
``LocalCluster`` of N processes, ``--scheduler ADDRESS`` over a running dask
cluster.  The result is aggregated from the sweep's table as the library's
:func:`optformation.mapping_compare.compare_mapping` aggregates its own runs
(one function, :func:`~optformation.mapping_compare.run_record`, makes every
run), so the numbers are the same whichever way it runs (the times are those
of each run where it ran).  Writes the Markdown table, the CSV files and the
figure.
"""

from __future__ import annotations

import argparse
import os

import sys

from .._io import OutputDir, figures_or_warn, write_text
from ..assignment import COSTS
from ..mapping_compare import (
    DEFAULT_MAX_ROUNDS,
    DEFAULT_NS,
    DEFAULT_ETAS,
    DEFAULT_OUT,
    DEFAULT_PATIENCE,
    DEFAULT_SEEDS,
    HEURISTICS,
    comparison_settings,
)
from ..plotting.mapping import plot_mapping_gap

__all__ = ["add_arguments", "run", "add_engine_arguments", "engine_options"]


def add_engine_arguments(parser: argparse.ArgumentParser, unit: str = "runs") -> None:
    """``--workers N`` / ``--scheduler ADDRESS``: where the sweep engine runs the command's tasks."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=0, metavar="N",
                       help=f"spread the {unit} over a dask LocalCluster of N worker processes "
                            "(default: 0, in this process, one after another)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help=f"run the {unit} on a running dask scheduler, e.g. tcp://HOST:8786")


def engine_options(args: argparse.Namespace) -> dict:
    """``scheduler`` and ``workers`` for :func:`optformation.sweep.run_sweep` from the parsed options."""
    from ..errors import ValidationError

    workers = getattr(args, "workers", 0)
    workers = 0 if workers is None else workers
    if workers < 0:
        raise ValidationError("--workers", workers, "must be >= 0 (0: in this process)")
    scheduler = getattr(args, "scheduler", None)
    return {"scheduler": scheduler, "workers": None if scheduler is not None else workers}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``optformation compare-mapping``."""
    parser.add_argument("--n", dest="ns", type=int, nargs="+", default=list(DEFAULT_NS), metavar="N",
                        help="numbers of agents (default: %(default)s)")
    parser.add_argument("--eta", dest="etas", type=int, nargs="+", default=list(DEFAULT_ETAS), metavar="ETA",
                        help="random mappings per round (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="S",
                        help="random instances per n, seeds 0..S-1 (default: %(default)s)")
    parser.add_argument("--cost", choices=COSTS, default="sum", help="cost to minimise (default: %(default)s)")
    parser.add_argument("--patience", type=int, default=DEFAULT_PATIENCE, metavar="K",
                        help="stop a heuristic after K rounds without improvement (default: %(default)s)")
    parser.add_argument("--max-rounds", type=int, default=DEFAULT_MAX_ROUNDS, metavar="R",
                        help="cap on the rounds of one run (default: %(default)s)")
    parser.add_argument("--mappers", nargs="+", choices=HEURISTICS, default=list(HEURISTICS),
                        help="heuristics to compare with the exact assignment (default: all)")
    parser.add_argument("--kappa-adaptive", type=int, default=6, metavar="KAPPA",
                        help="kappa of the adaptive mapping, Section 3.4 (default: %(default)s)")
    parser.add_argument("--kappa-ch5", type=int, default=10, metavar="KAPPA",
                        help="kappa of the Chapter 5 mapping (default: %(default)s)")
    parser.add_argument("--r-min", type=int, default=None, metavar="R",
                        help="Chapter 5 'r << n' threshold (default: ceil(n/4))")
    parser.add_argument("--out", "--out-dir", dest="out", default=DEFAULT_OUT, metavar="DIR",
                        help="output directory (default: %(default)s)")
    parser.add_argument("--force", action="store_true",
                        help="replace the outputs of an earlier run in DIR (only the files its outputs.json lists)")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress bar and no printed table (the files are still written)")
    add_engine_arguments(parser, "runs")


def run(args: argparse.Namespace) -> int:
    """Run the comparison on the sweep engine, print the Markdown table, write .md, .csv and .png.

    The options and the output directory are checked before anything runs.
    """
    from ..sweep.engine import run_sweep
    from ..sweep.kind_mapping import comparison_from_table, comparison_sweep

    settings = comparison_settings(
        ns=args.ns,
        etas=args.etas,
        seeds=args.seeds,
        cost=args.cost,
        patience=args.patience,
        max_rounds=args.max_rounds,
        mappers=args.mappers,
        kappa_adaptive=args.kappa_adaptive,
        kappa_ch5=args.kappa_ch5,
        r_min=args.r_min,
    )
    where = engine_options(args)
    sweep = comparison_sweep(settings)
    out = os.fspath(args.out)
    odir = OutputDir(out, command="compare-mapping").prepare(force=bool(args.force))
    done = run_sweep(sweep, None, quiet=bool(args.quiet), echo=lambda line: print(line, file=sys.stderr), **where)
    result = comparison_from_table(done.table, settings)
    md = result.to_markdown()
    base = os.path.join(out, "compare-mapping")
    with odir:
        write_text(base + ".md", md)
        result.to_csv(base + ".csv")
        result.to_csv(base + "-runs.csv", raw=True)
        figures_or_warn(lambda: [plot_mapping_gap(result, base + ".png")], what=base + ".png")
    if not args.quiet:
        print(md)
        print("wrote " + ", ".join(str(p) for p in odir.files))
    return 0
