"""``optformation demo``: the main job on embedded defaults.

Runs, with no arguments and no files:

1. ellipse separations: a handful of characteristic pairs, the exact fast
   kernel against the convex program and the thesis's search (Algorithm 1),
   with the contact function and the relation of each pair;
2. the Chapter 5 ellipse example (Section 5.5, Example 3, agents located in
   F^1) solved by the NLP and by the thesis's two-stage heuristic, side by
   side with the positions the thesis printed (P_1(e));
3. the thesis's random mappers against exact assignment at a few sizes.

Prints short tables and writes figures to ``./optformation-out/demo/`` (or
``--out``; a directory holding an earlier run's files needs ``--force``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ..geometry import Ellipse

__all__ = ["add_arguments", "run", "separation_demo", "special_formation_demo", "mapping_demo"]


DEFAULT_OUT = "optformation-out/demo"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default: ./{DEFAULT_OUT})")
    parser.add_argument("--force", action="store_true",
                        help="replace the outputs of an earlier demo in DIR (only the files its outputs.json lists)")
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
    from ..separation import contact_function, min_distance, relation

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
    from ..plotting.geometry import plot_pairs_grid

    plot_pairs_grid(DEMO_PAIRS, path, title="Minimum distance, closest points and common tangents")


#: Thesis Section 5.5, Example 3 (formations of Example 2; probabilities of Example 1)
CH5_FORMATIONS = [
    [(20, 16), (28, 16), (36, 16), (24, 8), (31, 8)],
    [(-18, -32), (-12, -40), (-5, -48), (-4, -40), (-1, -32)],
    [(-37, 15), (-33, 5), (-38, -2), (-29, -2), (-29, 15)],
    [(21, -18), (27, -23), (30, -12), (34, -25), (23, -31)],
]
CH5_PROBABILITIES = [0.15, 0.3, 0.35, 0.2]
#: [a, b, theta (deg)] of the five elliptical agents
CH5_SHAPES = [(2, 1, 0), (4, 2, 127), (3, 1, 341), (5, 3, 76), (2, 1, 42)]
#: P_1(e), the special formation the thesis printed for the agents located in F^1
CH5_PRINTED_P1E = [(-11.15, -5.55), (-3.55, -6.75), (0.99, -12.85), (-7.00, -15.30), (-1.60, -18.50)]


def special_formation_demo(out_dir: Path, *, seed: int = 0, verbose: bool = True) -> list[dict]:
    """Chapter 5, Example 3 from F^1: NLP against the thesis; writes ``special_formation.png``."""
    from ..plotting import save
    from ..plotting.reconfiguration import plot_comparison
    from ..reconfiguration import RenamedKeys, expected_cost, special_formation
    from ..separation import pairwise_distances

    a = np.array([s[0] for s in CH5_SHAPES], dtype=float)
    b = np.array([s[1] for s in CH5_SHAPES], dtype=float)
    h = np.radians([s[2] for s in CH5_SHAPES])
    F = [np.asarray(f, dtype=float) for f in CH5_FORMATIONS]
    agents = [Ellipse(F[0][j], a[j], b[j], h[j]) for j in range(5)]
    rows = []
    results = {}
    for label, kwargs in (
        ("NLP, sum (casadi + ipopt)", dict(method="nlp", objective="sum")),
        ("NLP, bottleneck", dict(method="nlp", objective="bottleneck")),
        ("thesis (Alg. 10 + Theorem 4)", dict(method="thesis")),
    ):
        # d_safe: the default of optformation.params (0.2, the thesis's epsilon)
        res = special_formation(agents, F, CH5_PROBABILITIES, seed=seed, **kwargs)
        results[label] = res
        rows.append(RenamedKeys({"method": label, "positions": res.positions, "sum": res.costs["sum"],
                                 "bottleneck": res.costs["bottleneck"], "min_clearance": res.min_clearance,
                                 "time": res.solve_time, "status": res.status},
                                {"makespan": "bottleneck", "clearance": "min_clearance"}, "special_formation_demo"))
    P = np.asarray(CH5_PRINTED_P1E)
    from ..geometry import EllipseArray

    D = pairwise_distances(EllipseArray(P, a, b, h))
    rows.append(RenamedKeys({"method": "thesis's printed P_1(e)", "positions": P,
                             "sum": float(expected_cost(P, F, CH5_PROBABILITIES, objective="sum")),
                             "bottleneck": float(expected_cost(P, F, CH5_PROBABILITIES, objective="bottleneck")),
                             "min_clearance": float(D[np.triu_indices(5, 1)].min()), "time": float("nan"),
                             "status": "printed"},
                            {"makespan": "bottleneck", "clearance": "min_clearance"}, "special_formation_demo"))
    print("\nSpecial formation, thesis Section 5.5 Example 3 (five ellipses located in F^1, d_safe 0.2)\n")
    print("| method | expected total distance | expected bottleneck | min clearance | time | status |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        t = "-" if not np.isfinite(r["time"]) else f"{r['time']:.2f} s"
        print(f"| {r['method']} | {r['sum']:.3f} | {r['bottleneck']:.3f} | {r['min_clearance']:.3f} | {t} | {r['status']} |")
    panels = {r["method"]: r["positions"] for r in rows if r["method"] != "NLP, bottleneck"}
    fig = plot_comparison(F, F[0], panels, a=a, b=b, headings=h, probabilities=CH5_PROBABILITIES,
                          title="Section 5.5, Example 3: five ellipses located in F^1 (d_safe 0.2)")
    save(fig, out_dir / "special_formation.png")
    if verbose:
        print(f"\nfigure: {out_dir / 'special_formation.png'}")
    return rows


def mapping_demo(out_dir: Path, *, verbose: bool = True):
    """The thesis's mappers against exact assignment, a few sizes; writes ``mapping.png``."""
    from ..mapping_compare import compare_mapping
    from ..plotting.mapping import plot_mapping_gap

    ns = (5, 10, 20, 50, 100)
    res = compare_mapping(ns=ns, etas=(5,), seeds=3, patience=20, max_rounds=1000)
    print("\nMapping: mean optimality gap of the thesis's mappers against exact assignment")
    print("(total moving distance / exact - 1; eta = 5; 3 seeds; each run until 20 rounds without improvement)\n")
    labels = list(dict.fromkeys(r["label"] for r in res.rows))
    print("| mapper | " + " | ".join(f"n = {n}" for n in ns) + " |")
    print("|---|" + "---|" * len(ns))
    for lab in labels:
        cells = []
        for n in ns:
            row = next((r for r in res.rows if r["label"] == lab and r["n"] == n), None)
            cells.append("-" if row is None else f"{100 * row['gap_mean']:.1f}%")
        print(f"| {lab} | " + " | ".join(cells) + " |")
    print("\n(the full comparison, with the Table 2.1/2.2 analogues: optformation compare-mapping)")
    plot_mapping_gap(res, out_dir / "mapping.png")
    if verbose:
        print(f"figure: {out_dir / 'mapping.png'}")
    return res


def run(args: argparse.Namespace) -> int:
    """Run the three parts; the output directory is checked first and listed in ``outputs.json``."""
    from .._io import OutputDir

    odir = OutputDir(args.out, command="demo").prepare(force=bool(args.force))
    out = odir.path
    t0 = time.perf_counter()
    with odir:
        separation_demo(out, seed=args.seed, verbose=not args.quiet)
        special_formation_demo(out, seed=args.seed, verbose=not args.quiet)
        mapping_demo(out, verbose=not args.quiet)
    print(f"\ndone in {time.perf_counter() - t0:.1f} s; outputs in {out}/ (listed in {out / 'outputs.json'})")
    return 0
