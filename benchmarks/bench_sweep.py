"""Benchmark: the sweep engine on dask.distributed (printed, never asserted).

Run with ``python benchmarks/bench_sweep.py [--quick]``.

Prints, side by side in one run:

1. **Scheduling overhead per task**: a sweep of ``--trivial`` (default 1000)
   trivial tasks (``sleep`` kind, 0 s) through :func:`optformation.sweep.run_sweep`
   on a LocalCluster of 2 worker processes (cluster start excluded): wall
   time per task, all included (submission, scheduling, result transfer, one
   atomic Parquet row per task); next to it the same number of no-op tasks
   through bare ``client.map`` + ``as_completed`` (dask's own floor), and the
   ratio.
2. **Speed-up from 1 to 2 workers**: ``--tasks`` (default 200) CPU-bound
   tasks of ``--seconds`` (default 2 s) of CPU time each (``sleep`` kind,
   ``mode = "spin"``: a task computes until its thread has used that much
   CPU, so two tasks sharing a core take twice as long and the speed-up is
   that of real cores), on a LocalCluster of 1 and then of 2 worker
   processes.  Other processes on the machine lower it; the load average is
   printed with the table.

``--quick`` uses 40 tasks of 0.5 s for the speed-up (about a minute in all);
``--mode sleep`` makes the speed-up tasks wait instead of compute, which
measures the engine's parallelism alone when other processes share the cores.
Targets (issue 13): overhead <= 50 ms per task; speed-up >= 1.8 x on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import textwrap
import time

from optformation.sweep import load_sweep, local_cluster, run_sweep

TARGET_OVERHEAD_MS = 50.0
TARGET_SPEEDUP = 1.8


def _noop(i):
    return i


def _sweep(tmp: str, name: str, tasks: int, seconds: float, mode: str):
    path = os.path.join(tmp, f"{name}.toml")
    with open(path, "w") as fh:
        fh.write(textwrap.dedent(f"""\
            [sweep]
            name = "{name}"
            kind = "sleep"
            seeds = {tasks}
            [fixed]
            seconds = {seconds}
            mode = "{mode}"
            [record]
            plots = false
            """))
    return load_sweep(path)


def _bare_map(address: str, n: int) -> float:
    from distributed import Client, as_completed

    with Client(address) as client:
        t0 = time.perf_counter()
        futures = client.map(_noop, range(n), pure=False)
        for f in as_completed(futures):
            f.result()
        return time.perf_counter() - t0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="40 tasks of 0.5 s for the speed-up")
    parser.add_argument("--trivial", type=int, default=1000, help="trivial tasks for the overhead (default 1000)")
    parser.add_argument("--tasks", type=int, default=None, help="tasks for the speed-up (default 200, quick 40)")
    parser.add_argument("--seconds", type=float, default=None, help="seconds per task (default 2, quick 0.5)")
    parser.add_argument("--mode", choices=("spin", "sleep"), default="spin",
                        help="speed-up tasks: 'spin' uses CPU time (real cores), 'sleep' waits (the engine's "
                             "parallelism alone, whatever else runs on the machine)")
    args = parser.parse_args(argv)
    n_tasks = args.tasks or (40 if args.quick else 200)
    seconds = args.seconds or (0.5 if args.quick else 2.0)
    import dask
    import distributed

    print(f"# bench_sweep  (python {platform.python_version()}, dask {dask.__version__}, distributed "
          f"{distributed.__version__}, {os.cpu_count()} cores, {platform.machine()})")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # 1. overhead
        trivial = _sweep(tmp, "trivial", args.trivial, 0.0, "sleep")
        with local_cluster(2) as cluster:
            addr = cluster.scheduler_address
            bare = _bare_map(addr, args.trivial)
            t0 = time.perf_counter()
            res = run_sweep(trivial, os.path.join(tmp, "out-trivial"), scheduler=addr, quiet=True)
            total = time.perf_counter() - t0
        assert res.table.num_rows == args.trivial and res.failed == 0
        per_task = 1000 * res.wall_time_s / args.trivial
        per_bare = 1000 * bare / args.trivial
        rows.append(("overhead per task, sweep (ms)", f"{per_task:.2f}", f"<= {TARGET_OVERHEAD_MS:g}",
                     "ok" if per_task <= TARGET_OVERHEAD_MS else "MISSED"))
        rows.append(("overhead per task, bare client.map (ms)", f"{per_bare:.2f}", "", ""))
        rows.append(("sweep / bare client.map", f"{per_task / per_bare:.2f} x", "", ""))
        rows.append(("sweep incl. table, summary (s)", f"{total:.2f}", "", ""))
        # 2. speed-up
        spin = _sweep(tmp, args.mode, n_tasks, seconds, args.mode)
        times = {}
        for k in (1, 2):
            with local_cluster(k) as cluster:
                res = run_sweep(spin, os.path.join(tmp, f"out-spin-{k}"), scheduler=cluster.scheduler_address,
                                quiet=True)
            assert res.table.num_rows == n_tasks and res.failed == 0
            times[k] = res.wall_time_s
            ideal = n_tasks * seconds / k
            rows.append((f"{n_tasks} x {seconds:g} s {args.mode}, {k} worker(s) (s)", f"{times[k]:.2f}",
                         f"ideal {ideal:.1f}", f"efficiency {ideal / times[k]:.3f}"))
        speedup = times[1] / times[2]
        rows.append(("speed-up 1 -> 2 workers", f"{speedup:.3f} x", f">= {TARGET_SPEEDUP:g}",
                     "ok" if speedup >= TARGET_SPEEDUP else "MISSED"))
    rows.append(("load average (1, 5, 15 min) at the end", " ".join(f"{x:.2f}" for x in os.getloadavg()), "", ""))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    head = ("measure", "value", "target", "")
    w = [max(a, len(b)) for a, b in zip(w, head)]
    print("| " + " | ".join(h.ljust(x) for h, x in zip(head, w)) + " |")
    print("|" + "|".join("-" * (x + 2) for x in w) + "|")
    for r in rows:
        print("| " + " | ".join(c.ljust(x) for c, x in zip(r, w)) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
