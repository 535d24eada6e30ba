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

Where a speed-up falls short, the table says why, with three figures
measured in the same run:

- **the workers' busy fraction**: the sum of the tasks' wall times (measured
  in the workers) over ``workers x wall time`` of the sweep; below 1, the
  workers waited for the engine (scheduling, results, rows);
- **a task's wall time**: a task computes ``--seconds`` of its own CPU time,
  so a wall time above that means its core was shared (by the other
  worker, the client, the scheduler, or other processes on the machine);
- **the machine's own speed-up**: the same spin in bare processes (no dask,
  no Python beyond the loop: ``subprocess``), one after another and then two
  at once, with the CPU time the hypervisor *stole* from this machine
  (``/proc/stat``) and the load average.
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


_SPIN = ("import time\n"
         "end = time.thread_time() + {seconds}\n"
         "while time.thread_time() < end:\n"
         "    for _ in range(1000):\n"
         "        pass\n")


def _cpu_times() -> list[int] | None:
    """The ``cpu`` line of ``/proc/stat`` (user nice system idle iowait irq softirq steal ...), or None."""
    try:
        with open("/proc/stat") as fh:
            return [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def _steal(before, after) -> str:
    """The share of CPU time stolen by the hypervisor between two :func:`_cpu_times`."""
    if before is None or after is None or len(before) < 8:
        return "n/a"
    d = [b - a for a, b in zip(before, after)]
    total = sum(d[:8])
    return f"{100 * d[7] / total:.1f} %" if total > 0 else "n/a"


def _machine_speedup(seconds: float) -> tuple[float, float]:
    """Wall times of two bare spinning processes, one after the other and both at once (no dask)."""
    import subprocess

    code = _SPIN.format(seconds=seconds)

    def run(k):
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-S", "-c", code]) for _ in range(k)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t0

    one = run(1) + run(1)
    two = run(2)
    return one, two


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
    load0 = os.getloadavg()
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
        diagnosis = []
        for k in (1, 2):
            with local_cluster(k) as cluster:
                cpu0 = _cpu_times()
                res = run_sweep(spin, os.path.join(tmp, f"out-spin-{k}"), scheduler=cluster.scheduler_address,
                                quiet=True)
                cpu1 = _cpu_times()
            assert res.table.num_rows == n_tasks and res.failed == 0
            times[k] = res.wall_time_s
            ideal = n_tasks * seconds / k
            rows.append((f"{n_tasks} x {seconds:g} s {args.mode}, {k} worker(s) (s)", f"{times[k]:.2f}",
                         f"ideal {ideal:.1f}", f"efficiency {ideal / times[k]:.3f}"))
            walls = res.table.column("wall_time_s").to_pylist()
            busy = sum(walls) / (k * times[k])
            diagnosis.append((f"  {k} worker(s): busy fraction of the workers", f"{busy:.3f}",
                              "1 = never waiting for the engine", ""))
            diagnosis.append((f"  {k} worker(s): task wall time, mean / max (s)",
                              f"{sum(walls) / len(walls):.3f} / {max(walls):.3f}",
                              f"{seconds:g} = its core not shared", f"CPU stolen {_steal(cpu0, cpu1)}"))
        speedup = times[1] / times[2]
        rows.append(("speed-up 1 -> 2 workers", f"{speedup:.3f} x", f">= {TARGET_SPEEDUP:g}",
                     "ok" if speedup >= TARGET_SPEEDUP else "MISSED"))
        rows.extend(diagnosis)
        if args.mode == "spin":
            cpu0 = _cpu_times()
            one, two = _machine_speedup(seconds)
            cpu1 = _cpu_times()
            rows.append((f"  the machine: 2 bare processes spinning {seconds:g} s, in turn / at once (s)",
                         f"{one:.2f} / {two:.2f}", "", f"CPU stolen {_steal(cpu0, cpu1)}"))
            rows.append(("  the machine's own speed-up 1 -> 2 processes (no dask)", f"{one / two:.3f} x", "", ""))
    rows.insert(0, ("load average (1, 5, 15 min) at the start", " ".join(f"{x:.2f}" for x in load0), "", ""))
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
