"""Benchmark: formation simulation at scale, and thesis Algorithm 5 against the safety filter (printed, never asserted).

Run with ``python benchmarks/bench_formation.py [--sizes 10 100 500] [--steps-500 200] [--skip-thesis]``.

Prints

1. **Scale** (issue 4, section 6): the generated random feasible problems
   ``problems/generated/formation-n{N}.toml`` (safety filter around the
   proportional controller, exact mapping, ``d_safe = 0.1``) for each N:
   steps, whether the formation was reached, seconds in total and per step
   (and per step in the mapper, the filter and the audit), minimum clearance
   and collisions.  N = 500 is capped at ``--steps-500`` steps unless
   ``--full``.
2. **Thesis examples** (``problems/thesis/ch2-example*.toml``,
   ``ch3-example.toml``): the thesis's method as written in the file
   (Chapter 2: ``Ch2Controller`` + Algorithm 5 ``CollisionAngleAvoidance`` +
   ``SelfCentreRotation``; Chapter 3: ``Ch3Controller`` +
   ``AdaptiveAvoidance``), the same with the exact distance kernel instead of
   the thesis's search (``method.distance = "fast"``), and the safety filter
   around the *same* nominal controller and mapping (``--method
   safety-filter --set method.nominal=...``), side by side: time to
   formation (simulated), steps, wall seconds, total path length, minimum
   clearance, collisions.  Skipped with a note when the thesis components
   are not available.

Targets (issue 4): Example 3 of Chapter 2 end to end in <= 5 s (the thesis
reports 1255 s, Table 2.2); N = 100 to formation in <= 60 s with zero
collisions.  They are reported, not enforced.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings
from pathlib import Path

import numpy as np

from optformation.problem import load_problem
from optformation.errors import CollisionWarning
from optformation.runs.formation import build_components
from optformation.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "problems" / "generated"
THESIS = ROOT / "problems" / "thesis"


def simulate(problem, *, max_steps: int | None = None, remap_every: int | None = 1):
    """Run a formation problem; return ``(result, wall seconds)``."""
    parts = build_components(problem)
    sim = Simulation(
        problem.agents.ellipses(), problem.formation, remap_every=remap_every,
        controller=parts["controller"], mapper=parts["mapper"], avoidance=parts["avoidance"],
        rotation=parts["rotation"], dt=parts["dt"],
        max_steps=max_steps or problem.stop.max_steps, tol=problem.stop.tol, max_time=problem.stop.max_time,
        initial_mapping=problem.mapping.initial_array(problem.n), seed=problem.seed,
        displacement=parts["displacement"],
    )
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CollisionWarning)
        res = sim.run()
    return res, time.perf_counter() - t0


def _fmt(x, spec=".3g"):
    return "-" if x is None else format(x, spec)


def scale(sizes, steps_500: int, full: bool) -> None:
    print("## scale: generated random feasible problems, safety filter (proportional nominal, exact mapping)")
    print()
    print("Variants, side by side: the central filter re-solving the exact mapping at every state (as before), "
          "and the decentralised filter with the mapping re-solved every 10 states (mapping.every = 10).")
    print()
    print("| N | variant | steps | formation reached | total (s) | per step (ms) | mapper (ms/step) | mapping share "
          "| filter (ms/step) | audit (ms/step) | min clearance | collisions | target |")
    print("| ---: | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    import dataclasses

    for n, (label, filt, every) in ((n, v) for n in sizes for v in (("central, every state", "central", 1),
                                                                      ("decentralised, every 10", "decentralised", 10))):
        path = GENERATED / f"formation-n{n}.toml"
        if not path.is_file():
            print(f"| {n} | {label} | - | (no file {path.name}) | | | | | | | | | |")
            continue
        p = load_problem(path)
        if hasattr(p.method, "filter"):
            p = dataclasses.replace(p, method=dataclasses.replace(p.method, filter=filt))
        cap = steps_500 if (n >= 500 and not full) else None
        res, wall = simulate(p, max_steps=cap, remap_every=every)
        s = res.summary()
        S = max(res.steps, 1)
        tm = res.timing
        target = "<= 60 s, 0 collisions" if n == 100 else ""
        reached = "yes" if res.converged else ("stalled" if res.stalled else f"no (capped at {res.steps})")
        share = 100.0 * tm["mapper"] / max(wall, 1e-12)
        print(f"| {n} | {label} | {res.steps} | {reached} | {wall:.2f} | {1e3 * wall / S:.1f} | {1e3 * tm['mapper'] / S:.1f} "
              f"| {share:.1f} % | {1e3 * tm['avoidance'] / S:.1f} | {1e3 * tm['audit'] / S:.1f} | {_fmt(s['min_clearance'], '.4g')} "
              f"| {s['n_collisions']} | {target} |")
    print()


def thesis_row(label, problem, *, max_steps=None):
    res, wall = simulate(problem, max_steps=max_steps)
    s = res.summary()
    reached = "yes" if res.converged else ("stalled" if res.stalled else "no")
    ttf = _fmt(s["time_to_formation"], ".4g")
    return (f"| {label} | {reached} | {ttf} | {res.steps} | {wall:.2f} | {s['path_length']:.1f} "
            f"| {_fmt(s['min_clearance'], '.4g')} | {s['n_collisions']} ({s['collided_pairs']} pairs) "
            f"| {s['formation_error']:.3g} |")


def thesis(max_steps: int | None, search: bool) -> None:
    print("## thesis examples: Algorithm 5 (and eqs. 3.7-3.12) against the safety filter on the same problems")
    print()
    print("Time to formation is simulated time (the thesis's dt = 1 per iteration); wall seconds end to end "
          "(Table 2.2: 1255 s for Example 3 with eta = 10; target <= 5 s).")
    print()
    print("| problem / method | formation reached | time to formation | steps | wall (s) | path length "
          "| min clearance | collisions | formation error |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name in ("ch2-example1", "ch2-example2", "ch2-example3", "ch3-example"):
        path = THESIS / f"{name}.toml"
        if not path.is_file():
            continue
        base = load_problem(path)
        nominal = base.method_name
        variants = []
        if search:
            variants.append((f"{name} / {nominal} (thesis search)", base))
        variants.append((f"{name} / {nominal} (exact distances)", load_problem(path, overrides=['method.distance="fast"'])))
        variants.append((f"{name} / safety filter, nominal {nominal}",
                         load_problem(path, method="safety-filter", overrides=[f'method.nominal="{nominal}"'])))
        variants.append((f"{name} / safety filter, nominal proportional",
                         load_problem(path, method="safety-filter")))
        for label, prob in variants:
            print(thesis_row(label, prob, max_steps=max_steps), flush=True)
    print()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 500])
    parser.add_argument("--steps-500", type=int, default=200, help="step cap for N >= 500 (unless --full)")
    parser.add_argument("--full", action="store_true", help="run every size to formation")
    parser.add_argument("--skip-thesis", action="store_true")
    parser.add_argument("--thesis-search", action="store_true",
                        help="also run the thesis's methods with their own distance search (slow)")
    parser.add_argument("--thesis-max-steps", type=int, default=None, help="step cap for the thesis examples")
    args = parser.parse_args(argv)
    print(f"# bench_formation  (python {platform.python_version()}, numpy {np.__version__}, {platform.machine()})")
    print()
    # warm-up: imports and the first QP build are not part of the figures
    simulate(load_problem(GENERATED / "formation-n10.toml"), max_steps=3)
    scale(args.sizes, args.steps_500, args.full)
    if not args.skip_thesis:
        thesis(args.thesis_max_steps, args.thesis_search)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
