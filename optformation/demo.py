"""``optformation demo``: the main job on embedded defaults.

Runs, with no arguments and no files:

1. ellipse separations: a handful of characteristic pairs, the exact fast
   kernel against the convex program and the thesis's search (Algorithm 1),
   with the contact function and the relation of each pair;
2. (when available) the random-versus-exact mapping comparison at a few sizes;
3. (when available) the Chapter 5 ellipse example solved by the NLP and by
   the thesis's heuristic, side by side.

Prints short tables and writes figures to ``./optformation-out/`` (or
``--out``).
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np

from .geometry import Ellipse

__all__ = ["add_arguments", "run", "separation_demo"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="optformation-out", help="output directory (default: ./optformation-out)")
    parser.add_argument("--quiet", action="store_true", help="print only the tables")
    parser.add_argument("--seed", type=int, default=0, help="seed of the thesis's randomised baselines (default 0)")


#: characteristic pairs: (label, e1, e2)
DEMO_PAIRS = [
    ("disjoint", Ellipse((0.0, 0.0), 3.0, 1.0, 0.4), Ellipse((6.0, 2.0), 2.0, 1.0, -0.8)),
    ("near-touching", Ellipse((0.0, 0.0), 2.0, 1.0, 0.0), Ellipse((3.0 + 1e-6, 0.0), 1.0, 1.0, 0.0)),
    ("aspect 50:1", Ellipse((0.0, 0.0), 10.0, 0.2, 0.3), Ellipse((1.0, 3.0), 1.5, 0.8, 1.2)),
    ("crossing (overlap)", Ellipse((0.0, 0.0), 4.0, 0.8, 0.0), Ellipse((0.5, 0.5), 4.0, 0.8, 1.4)),
    ("nested", Ellipse((0.0, 0.0), 4.0, 2.5, 0.2), Ellipse((0.5, 0.3), 1.5, 0.7, 1.0)),
    ("thesis Fig. 2.1-like", Ellipse((3.0, -2.0), 5.0, 3.0, 0.0), Ellipse((11.0, 10.0), 6.0, 4.0, np.radians(37.0))),
]


def separation_demo(out_dir: Path, *, seed: int = 0, verbose: bool = True) -> list[dict]:
    """Distances of :data:`DEMO_PAIRS` by the three methods; writes ``separations.png``."""
    from .separation import contact_function, min_distance, relation

    rows = []
    for label, e1, e2 in DEMO_PAIRS:
        t0 = time.perf_counter()
        fast = min_distance(e1, e2)
        t_fast = time.perf_counter() - t0
        qp = min_distance(e1, e2, method="qp")
        t0 = time.perf_counter()
        search = min_distance(e1, e2, method="search", seed=seed)
        t_search = time.perf_counter() - t0
        rows.append(
            {
                "pair": label,
                "relation": relation(e1, e2),
                "fast": fast.distance,
                "qp": qp.distance,
                "search": search.distance,
                "contact F": contact_function(e1, e2).F,
                "fast us": 1e6 * t_fast,
                "search ms": 1e3 * t_search,
            }
        )
    header = "| pair | relation | fast (exact) | convex program | thesis search (Alg. 1) | contact F | fast time | search time |"
    lines = [header, "|" + "---|" * 8]
    for r in rows:
        lines.append(
            f"| {r['pair']} | {r['relation']} | {r['fast']:.9f} | {r['qp']:.9f} | {r['search']:.9f} | "
            f"{r['contact F']:.6g} | {r['fast us']:.0f} us | {r['search ms']:.1f} ms |"
        )
    print("\nEllipse separations (distance; 0 = overlap)\n")
    print("\n".join(lines))
    _plot_separations(out_dir / "separations.png")
    if verbose:
        print(f"\nfigure: {out_dir / 'separations.png'}")
    return rows


def _plot_separations(path: Path) -> None:
    from .plotting import draw_ellipses, plt, save
    from .separation import min_distance

    fig, axes = plt.subplots(2, 3, figsize=(12, 7.5))
    for ax, (label, e1, e2) in zip(axes.ravel(), DEMO_PAIRS):
        if importlib.util.find_spec("optformation.plotting.geometry") is not None:
            from .plotting.geometry import plot_separation

            plot_separation(e1, e2, ax=ax)
        else:  # pragma: no cover - during development
            draw_ellipses(ax, [e1, e2])
            r = min_distance(e1, e2)
            ax.plot(*np.stack([r.point1, r.point2]).T, "k.-")
        ax.set_title(label)
        ax.set_aspect("equal", adjustable="datalim")
    fig.suptitle("Minimum distance, closest points and common tangents")
    save(fig, path)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    separation_demo(out, seed=args.seed, verbose=not args.quiet)
    print(f"\ndone in {time.perf_counter() - t0:.1f} s; outputs in {out}/")
    return 0
