"""Chapter 4 comparison: Examples 1 and 2 under the thesis's scheme and its exact replacements.

Runs every variant of :data:`optformation.control.event_triggered.VARIANTS`
(thesis, exact time of impact, exact assignment, time-triggered) on the two
problem files of Section 4.4, prints the table (events per agent against the
time-triggered run with the same step, distance to formation at the start and
end, minimum clearance, steps, convergence, collisions) and writes the
comparison figures.  Printed figures only; nothing is asserted.

Usage::

    python benchmarks/bench_event_triggered.py [--out DIR] [--seeds K] [--stuck-draws K]

``--seeds K`` also runs the thesis variant with seeds 0..K-1 (robustness of
the random rotation).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from optformation.runs.event_triggered import compare_variants, event_summary, format_table, run_variant
from optformation.plotting.event_triggered import save_comparison_figures
from optformation.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
FILES = [ROOT / "problems" / "thesis" / "ch4-example1.toml", ROOT / "problems" / "thesis" / "ch4-example2.toml"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="optformation-out/bench-event-triggered")
    ap.add_argument("--seeds", type=int, default=0)
    ap.add_argument("--stuck-draws", type=int, default=1)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    opts = {"stuck_draws": args.stuck_draws}
    rows = compare_variants(FILES, keep_runs=True, print_table=True, controller_options=opts)
    refs = {load_problem(f).name: load_problem(f).reference.distance for f in FILES}
    figs = save_comparison_figures(rows, out, reference=refs)
    plain = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    (out / "comparison.json").write_text(json.dumps(plain, indent=2, default=float) + "\n")
    (out / "comparison.txt").write_text(format_table(rows) + "\n")
    print("events per agent:")
    for r in rows:
        print(f"  {r['problem']:14s} {r['variant']:17s} {r['events_per_agent']}")
    print("figures:", ", ".join(str(p) for p in figs))
    if args.seeds:
        print(f"\nthesis variant, seeds 0..{args.seeds - 1}:")
        for f in FILES:
            pr = load_problem(f)
            for s in range(args.seeds):
                res, ctrl = run_variant(pr.replace(seed=s), "thesis", controller_options=opts)
                e = event_summary(res, ctrl)
                print(f"  {pr.name} seed {s}: converged {e['converged']}, collisions {e['n_collisions']}, "
                      f"events {e['events_total']}, steps {e['steps']}, min clearance {e['min_clearance']:.3f}")
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
