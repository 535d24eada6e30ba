"""Benchmark of the special formation (Chapter 5): the NLP against the thesis's heuristic.

Prints, never asserts.  Targets (issue 6): N = 5 in <= 1 s, N = 50 ellipses in
<= 20 s, N = 200 circles in <= 60 s (wall clock, default options).

::

    python benchmarks/bench_reconfiguration.py                 # all sizes, objective "sum"
    python benchmarks/bench_reconfiguration.py --objectives sum sumsq bottleneck
    python benchmarks/bench_reconfiguration.py --sizes 5 50 --no-thesis
    python benchmarks/bench_reconfiguration.py --scales        # one scene from 1e-100 to 1e100

Instances: N = 5 are the thesis's Examples 2 (circles) and 3 (ellipses),
agents located in F^1; N = 50 and 200 are generated (``generate_problem``,
formations overlapping by 0.6 of their width; the committed files
``problems/generated/special-*.toml`` where they exist); "crowded" are 20
and 50 ellipses whose four formations occupy the same region (overlap 1.0),
where the thesis's shifting heuristic moves agents far.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from optformation.params import as_objective
from optformation.problem import generate_problem, load_problem
from optformation.reconfiguration import OBJECTIVES, special_formation

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {(5, "ellipse"): 1.0, (5, "circle"): 1.0, (50, "ellipse"): 20.0, (200, "circle"): 60.0}


def instances(sizes):
    gen = ROOT / "problems" / "generated"
    th = ROOT / "problems" / "thesis"
    for n in sizes:
        for shape in ("ellipse", "circle"):
            if n == 5:
                f = th / ("ch5-example3-F1.toml" if shape == "ellipse" else "ch5-example2-F1.toml")
                yield f"thesis {f.stem}", load_problem(f)
                continue
            f = gen / f"special-{shape}s-n{n}.toml"
            if f.exists():
                yield f"generated {f.stem}", load_problem(f)
            else:
                yield f"generated {shape}s n={n}", generate_problem("special_formation", n, seed=n, shape=shape)


def crowded():
    for n in (20, 50):
        yield f"crowded ellipses n={n}", generate_problem("special_formation", n, seed=n, shape="ellipse", overlap=1.0)


def scales(factors=(1e-100, 1e-10, 1e-4, 1.0, 1e4, 1e10, 1e100)) -> None:
    """The NLP on one scene scaled by each factor, side by side: time and cost in units of the scene, as ratios to 1."""
    import numpy as np

    from optformation.geometry import Ellipse

    agents = [Ellipse((0.0, 0.0), 2.0, 1.0), Ellipse((6.0, 0.0), 2.0, 1.0), Ellipse((12.0, 0.0), 2.0, 1.0)]
    F = [np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]]), np.array([[0.0, 5.0], [5.0, 5.0], [10.0, 5.0]])]
    rows = []
    for s in factors:
        t0 = time.perf_counter()
        res = special_formation([Ellipse(e.center * s, e.a * s, e.b * s, e.heading) for e in agents],
                                [f * s for f in F], [0.4, 0.6], d_safe=0.2 * s, seed=0)
        rows.append((s, time.perf_counter() - t0, res.expected_cost / s, res.min_clearance / s, res.info["scale"]))
    t1, c1 = next((t, c) for s, t, c, _, _ in rows if s == 1.0)
    print(f"\n{'scale':>8} {'NLP s':>7} {'time/unit':>9} {'cost/scale':>14} {'cost/unit':>10} {'min cl./scale':>13} {'solved in units of':>18}")
    for s, t, c, m, u in rows:
        print(f"{s:>8.0e} {t:>7.2f} {t / t1:>9.2f} {c:>14.10g} {c / c1:>10.6f} {m:>13.6g} {u:>18.3g}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 50, 200])
    ap.add_argument("--objectives", nargs="+", default=["sum"], choices=OBJECTIVES + ("makespan",),
                    help="\"makespan\" is the deprecated name of \"bottleneck\"")
    ap.add_argument("--no-thesis", action="store_true", help="skip the thesis heuristic")
    ap.add_argument("--no-crowded", action="store_true", help="skip the crowded instances")
    ap.add_argument("--scales", action="store_true",
                    help="only the scale sweep: one scene scaled from 1e-100 to 1e100 (the NLP is scale-free)")
    args = ap.parse_args(argv)
    args.objectives = [as_objective(o) for o in args.objectives]
    if args.scales:
        scales()
        return

    head = (f"{'instance':<34} {'N':>4} {'shape':<7} {'objective':<10} {'NLP s':>7} {'target':>6} "
            f"{'NLP cost':>12} {'min cl.':>7} {'status':<15} {'thesis s':>8} {'thesis cost':>12} {'min cl.':>7} {'conv.':>5} {'gain':>7}")
    print(head)
    print("-" * len(head))
    cases = list(instances(args.sizes)) + ([] if args.no_crowded else list(crowded()))
    for label, pb in cases:
        thesis = None
        t_thesis = float("nan")
        if not args.no_thesis:
            t0 = time.perf_counter()
            thesis = special_formation(pb.agents, pb.formations, pb.probabilities, method="thesis", seed=pb.seed)
            t_thesis = time.perf_counter() - t0
        for obj in args.objectives:
            t0 = time.perf_counter()
            try:
                res = special_formation(pb.agents, pb.formations, pb.probabilities, objective=obj, seed=pb.seed)
                t = time.perf_counter() - t0
                cost, clear, status = res.expected_cost, res.min_clearance, res.status
            except Exception as exc:  # printed, never hidden
                t = time.perf_counter() - t0
                cost, clear, status = float("nan"), float("nan"), f"ERROR {type(exc).__name__}"
            target = TARGETS.get((pb.n, pb.agents.shape))
            tc = thesis.costs[obj] if thesis is not None else float("nan")
            gain = (tc - cost) / tc if thesis is not None and tc > 0 else float("nan")
            print(f"{label:<34} {pb.n:>4} {pb.agents.shape:<7} {obj:<10} {t:>7.2f} "
                  f"{(f'{target:g}' if target else '-'):>6} {cost:>12.6g} {clear:>7.3g} {status:<15} "
                  f"{t_thesis:>8.2f} {tc:>12.6g} {(thesis.min_clearance if thesis else float('nan')):>7.3g} "
                  f"{(str(thesis.converged) if thesis else '-'):>5} {100 * gain:>6.1f}%", flush=True)


if __name__ == "__main__":
    main()
