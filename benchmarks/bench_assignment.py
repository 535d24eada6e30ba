"""Benchmark: exact assignment against the thesis's random mapping (printed, never asserted).

Run with ``python benchmarks/bench_assignment.py [--n 100 1000 3000] [--repeat 3]``.

Prints, for each n (agents = slots, uniform in a square of side 10 sqrt(n),
:func:`optformation.mapping_compare.random_instance`):

- the wall time of :func:`optformation.assign` for ``sum``, ``sumsq`` and
  ``bottleneck`` (best of ``--repeat`` runs), and for ``sumsq`` with free
  translation (exact, closed form) and, for n <= 1000, ``sum`` with free
  translation (alternation, a local optimum);
- the optimality gap and wall time of the random mapper of thesis
  Algorithm 4 at eta = 5 and eta = 30 (patience 20 rounds, at most 2000).

Targets (issue 3): n = 1000 in <= 50 ms for ``sum`` and <= 2 s for
``bottleneck``; they are reported, not enforced.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from optformation.assignment import assign, distance_cost
from optformation.mapping_compare import random_instance
from optformation.thesis.mappers import RandomMapper

TARGETS_MS = {(1000, "sum"): 50.0, (1000, "bottleneck"): 2000.0}


def best_time(fn, repeat):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[100, 1000, 3000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    print(f"# bench_assignment  (python {platform.python_version()}, numpy {np.__version__}, {platform.machine()})")
    assign(*random_instance(5, seed=0), "bottleneck")  # warm-up (imports)
    print()
    print("## exact assignment, wall time (best of repeats)")
    print()
    print("| n | cost | time (ms) | cost value | target |")
    print("| ---: | --- | ---: | ---: | --- |")
    exact_sum = {}
    for n in args.n:
        P, F = random_instance(n, seed=args.seed)
        rep = args.repeat if n <= 1000 else 1
        cases = [("sum", False), ("sumsq", False), ("bottleneck", False), ("sumsq", True)]
        if n <= 1000:  # the alternation re-solves the assignment several times
            cases.append(("sum", True))
        for kind, free in cases:
            t, res = best_time(lambda: assign(P, F, cost=kind, free_translation=free), rep)
            label = kind + (" + free translation" + (" (exact)" if res.exact else f" (local, {res.iterations} rounds)") if free else "")
            target = TARGETS_MS.get((n, kind)) if not free else None
            verdict = "" if target is None else f"<= {target:g} ms: {'met' if t * 1e3 <= target else 'not met'}"
            print(f"| {n} | {label} | {t * 1e3:.1f} | {res.cost:.6g} | {verdict} |")
            if kind == "sum" and not free:
                exact_sum[n] = res.cost
    print()
    print("## thesis Algorithm 4 (random mapping), patience 20 rounds, at most 2000 rounds")
    print()
    print("| n | eta | gap (cost / exact - 1) | rounds | capped | time (ms) |")
    print("| ---: | ---: | ---: | ---: | --- | ---: |")
    for n in args.n:
        P, F = random_instance(n, seed=args.seed)
        cost = distance_cost(P, F)
        for eta in (5, 30):
            t0 = time.perf_counter()
            res = RandomMapper(eta=eta, seed=1000 * args.seed + eta).solve(P, F, cost=cost, patience=20, max_rounds=2000)
            dt = time.perf_counter() - t0
            gap = res.cost / exact_sum[n] - 1
            print(f"| {n} | {eta} | {gap * 100:.1f}% | {res.rounds} | {'yes' if res.capped else 'no'} | {dt * 1e3:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
