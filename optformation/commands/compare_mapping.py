"""``optformation compare-mapping``: the thesis's mappers against exact assignment (Tables 2.1/2.2 analogues).

The library part is :func:`optformation.mapping_compare.compare_mapping`;
this module parses the options, runs it and writes the Markdown table, the
CSV files and the figure.
"""

from __future__ import annotations

import argparse
import os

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
    compare_mapping,
)
from ..plotting.mapping import plot_mapping_gap

__all__ = ["add_arguments", "run"]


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


def run(args: argparse.Namespace) -> int:
    """Run the comparison, print the Markdown table, write .md, .csv and .png (the directory is checked first)."""
    out = os.fspath(args.out)
    odir = OutputDir(out, command="compare-mapping").prepare(force=bool(args.force))
    result = compare_mapping(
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
        progress=not args.quiet,
    )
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
