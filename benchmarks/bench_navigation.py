"""Goal navigation at swarm scale: the two safety filters against ORCA, side by side in one run.

Prints

1. the table of the ``navigation`` bench task (circle swaps N = 8 .. 1024,
   two 4x4 groups crossing, random instances N = 50 and 1024; circles and
   ellipses up to 4:1): arrived, makespan, path ratio, exact clearance at the
   steps and swept between them, colliding steps, CPU ms per step -- all
   recomputed from the trajectories by the bench itself
   (:func:`optformation.navigation.bench_navigation`);
2. the ratios the targets are stated in: decentralised filter / ORCA CPU time
   per step at N = 128 (circle swap) and N = 1024 (random);
3. one step of N = 10,000 random ellipses, exact audit included (wall time of
   the loop's step on one core);
4. the memory of a 100-step run of N = 10,000 with records (tracemalloc peak);
5. numba against the same per-agent QP kernel interpreted (a fresh process
   with ``NUMBA_DISABLE_JIT=1``), and the exact mapping assigned once, over a
   whole run to arrival, against re-solved every step;
6. Chapter 2 Example 3 with the central filter and ``v_max``, end to end, with
   the proportional nominal and with the thesis-ch2 nominal;

and writes ``bench-navigation.png``: ms per step against N (log-log) for the
filters and ORCA.  ORCA needs the ``peers`` extra (``pip install -e
".[peers]"``); without it its rows say "skipped".

Usage::

    python benchmarks/bench_navigation.py [--quick] [--out DIR] [--max-wall S]

``--max-wall`` caps each run's wall-clock time (default 300 s): a capped run
is reported with ``arrived`` False and its status, never silently.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _warm_up() -> None:
    """Load (or compile) the numba kernel outside the timings."""
    from optformation.control._agent_qp import solve_agent_qps

    solve_agent_qps(np.arange(1), np.array([0, 1]), np.ones((1, 3)), -np.ones(1), np.zeros((1, 3)), np.ones(1), 1.0, 1.0)


def _table(rows):
    from optformation.commands.bench import to_markdown

    return to_markdown(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N up to 128, no N = 10,000 run")
    ap.add_argument("--out", default="optformation-out/bench-navigation")
    ap.add_argument("--max-wall", type=float, default=300.0, help="wall-clock cap per run (s)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    import optformation as of
    from optformation.commands.bench import discover_solvers
    from optformation.navigation import bench_navigation, navigation_instances

    _warm_up()
    contenders = discover_solvers(None, "navigation")
    sizes = (8, 16, 32, 64, 128) if args.quick else (8, 16, 32, 64, 128, 256, 1024)
    insts = navigation_instances(False, sizes=sizes)
    if args.quick:
        insts = [i for i in insts if i["n"] <= 128]
    print(f"# navigation: {len(insts)} instances x {len(contenders)} contenders "
          f"({', '.join(c.name for c in contenders)}); wall cap {args.max_wall:g} s per run\n", flush=True)
    rows = bench_navigation(contenders, instances=insts, max_wall_s=args.max_wall)
    print(_table(rows), flush=True)

    # ratios at the target sizes (same run, same instances)
    def ms(name, contender):
        r = [x for x in rows if x["instance"] == name and x["contender"].startswith(contender) and x["status"] == "ok"]
        return r[0]["ms per step"] if r else math.nan

    print("## decentralised filter / ORCA, CPU ms per step (target <= 3)\n")
    for name in ("circle swap 128 (circles)", "random 1024 (circles)", "circle swap 128 (ellipses)",
                 "random 1024 (ellipses)"):
        d, o = ms(name, "safety filter (decentralised)"), ms(name, "ORCA")
        print(f"- {name}: decentralised {d:.3g} ms, ORCA {o:.3g} ms, ratio {d / o:.3g}")
    print()

    # plot: ms per step against N, circle swaps
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for c in contenders:
            for shape, style in (("circles", "-o"), ("ellipses", "--s")):
                pts = sorted((r["N"], r["ms per step"]) for r in rows if r["contender"] == c.name
                             and r["status"] == "ok" and r["instance"].startswith("circle swap")
                             and r["instance"].endswith(f"({shape})"))
                if pts:
                    ax.plot(*zip(*pts), style, label=f"{c.name}, {shape}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("N (agents, circle swap)")
        ax.set_ylabel("CPU ms per step")
        ax.legend(fontsize=7)
        ax.set_title("navigation: cost per step, measured side by side")
        fig.tight_layout()
        fig.savefig(out / "bench-navigation.png", dpi=120)
        print(f"written: {out / 'bench-navigation.png'}\n")
    except Exception as exc:  # a figure never costs the numbers
        print(f"(no figure: {exc})\n")

    if not args.quick:
        # one step of N = 10,000 random ellipses, audit included
        rng = np.random.default_rng(0)
        n = 10_000
        side = math.sqrt(16.0 * n)
        from optformation.navigation import _scatter

        p = _scatter(rng, n, side, 1.5)
        g = _scatter(rng, n, side, 1.5)
        alpha = rng.uniform(1.0, 4.0, n)
        E = of.EllipseArray(p, 0.5, 0.5 / alpha, rng.uniform(-math.pi, math.pi, n))
        t0 = time.process_time()
        res = of.simulate(E, g, max_time=0.1)
        one = time.process_time() - t0
        print(f"## N = 10,000 random ellipses: one step, audit included: {res.timing['total'] - res.timing['setup']:.3f} s "
              f"wall in the loop, {one:.3f} s CPU for the whole call (target <= 0.5 s)\n")
        # memory of 100 steps with records
        tracemalloc.start()
        res = of.simulate(E, g, max_time=10.0)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"## N = 10,000, {res.steps} steps with records: peak traced memory {peak / 2**30:.3f} GiB (target < 2)\n")

    # numba against the interpreted kernel, on the QPs of one crowded step
    from optformation.control import _agent_qp

    rng = np.random.default_rng(1)
    N = 1000
    m = rng.integers(0, 8, N)
    ptr = np.r_[0, np.cumsum(m)]
    G = rng.normal(size=(ptr[-1], 3))
    c = -np.abs(rng.normal(size=ptr[-1]))
    zh = rng.normal(size=(N, 3)) * 2
    args_ = (np.arange(N), ptr, G, c, zh, np.ones(N), 1.0, 1.0)
    t0 = time.process_time()
    for _ in range(20):
        _agent_qp.solve_agent_qps(*args_)
    t_fast = (time.process_time() - t0) / 20
    if _agent_qp.HAVE_NUMBA:
        # the same kernel interpreted: a fresh process with NUMBA_DISABLE_JIT=1 (every function of the kernel in
        # Python), on the same QPs, its answers compared with the compiled ones
        import pickle
        import subprocess
        import tempfile

        code = ("import pickle, sys, time\n"
                "from optformation.control import _agent_qp\n"
                "args = pickle.load(open(sys.argv[1], 'rb'))\n"
                "t0 = time.process_time()\n"
                "z, _ = _agent_qp.solve_agent_qps(*args)\n"
                "t = time.process_time() - t0\n"
                "pickle.dump((t, z), open(sys.argv[1], 'wb'))\n")
        with tempfile.TemporaryDirectory() as tmp:
            f = os.path.join(tmp, "qps.pkl")
            with open(f, "wb") as fh:
                pickle.dump(args_, fh)
            subprocess.run([sys.executable, "-c", code, f], check=True, env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
            with open(f, "rb") as fh:
                t_py, z_py = pickle.load(fh)
        z_fast, _ = _agent_qp.solve_agent_qps(*args_)
        assert np.allclose(z_py, z_fast, atol=1e-8), "interpreted and compiled kernels disagree"
        print(f"## per-agent QP kernel, 1000 agents with up to 7 rows: numba {1e3 * t_fast:.3f} ms, "
              f"interpreted (NUMBA_DISABLE_JIT=1) {1e3 * t_py:.1f} ms ({t_py / t_fast:.0f} x)\n")

    # the exact mapping: once against every step (N = 500 random instance)
    from optformation.assignment import assign

    n = 500
    side = math.sqrt(16.0 * n)
    from optformation.navigation import _scatter

    p = _scatter(rng, n, side, 1.5)
    g = _scatter(rng, n, side, 1.5)
    t0 = time.perf_counter()
    assign(p, g, cost="sumsq")
    t_assign = time.perf_counter() - t0
    # the whole run, to arrival: the mapper's time inside the loop (timing["mapper"]) and the one assignment at
    # the start spread over the run's steps
    res = of.simulate(of.EllipseArray(p, 0.5, 0.5, 0.0), g, mapping="exact", max_wall_s=args.max_wall)
    loop = res.timing["total"] - res.timing["setup"]
    per_step = loop / max(res.steps, 1)
    in_loop = res.timing.get("mapper", 0.0) / loop if loop > 0 else math.nan
    amortised = (t_assign + res.timing.get("mapper", 0.0)) / (t_assign + loop)
    print(f"## N = 500, mapping='exact' (assigned once), run to arrival ({res.steps} steps, arrived "
          f"{res.summary()['arrived']}): one exact assignment {1e3 * t_assign:.1f} ms; a step {1e3 * per_step:.2f} ms; "
          f"mapping inside the loop {100 * in_loop:.2f} % of the steps' time; with the assignment spread over the "
          f"run {100 * amortised:.2f} % (target < 10 %); re-solved every step it would be "
          f"{100 * t_assign / (t_assign + per_step):.0f} %\n")

    # Chapter 2 Example 3 with the central filter and v_max, end to end
    import dataclasses

    from optformation.params import Ch2Params, SafetyFilterParams
    from optformation.runs.formation import simulate_problem

    root = Path(__file__).resolve().parents[1]
    path = root / "problems" / "thesis" / "ch2-example3.toml"
    prob = of.load_problem(path)
    # the problem file with --method safety-filter (its proportional nominal), and the thesis's Chapter 2
    # controller (exact kernel) as the filter's nominal
    cases = (
        ("nominal proportional (--method safety-filter)",
         of.load_problem(path, method="safety-filter").method),
        ("nominal thesis-ch2 (distance fast)",
         SafetyFilterParams(nominal="thesis-ch2", nominal_params=dataclasses.replace(prob.method, distance="fast")
                            if isinstance(prob.method, Ch2Params) else None, dt=prob.method.dt)),
    )
    for label, base in cases:
        m_ = dataclasses.replace(base, v_max=1.0, filter="central")
        t0 = time.perf_counter()
        res = simulate_problem(dataclasses.replace(prob, method=m_))
        wall = time.perf_counter() - t0
        s = res.summary()
        print(f"## Chapter 2 Example 3, central filter with v_max = 1, {label}: {wall:.2f} s end to end "
              f"(target <= 5 s); {s['stop_reason']} after {s['steps']} steps, formation error "
              f"{s['formation_error']:.3g}, collided {s['collided']}, max |u| "
              f"{float(np.hypot(*res.controls.transpose(2, 0, 1)).max()):.6f}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
