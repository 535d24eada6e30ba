"""``optformation bench``: every contender in ``solvers/`` on the problems of its task.

A contender is one small Python file in a solvers folder that defines::

    TASK = "distance"            # one of TASKS below
    NAME = "fast kernel"         # its label in the tables
    ROLE = "optimisation"        # "optimisation" or "thesis baseline"
    def solve(instance): ...     # the task's signature, see below

The built-in contenders ship with the package (package data
``optformation/data/solvers``; in a checkout, the top-level ``solvers/``)
and always run; ``--solvers DIR`` adds the contenders in ``DIR`` (a file
identical to a shipped one is not run twice; another file with a shipped
contender's ``NAME`` is labelled ``NAME [file.py]``).  The problems are the
shipped problem files (``--problems DIR`` replaces them: ``DIR/thesis`` and
``DIR/generated``, or ``DIR`` itself).  Adding a contender means adding one
file.  The bench measures quality
itself, independently of what a contender claims (exact distances, exact
costs), and times each call:

``distance``
    ``solve(e1s, e2s) -> distances (n,)`` on sets of ellipse pairs (random,
    near-touching, high aspect ratio, far apart, overlapping); quality: the
    maximum error against an independent high-accuracy reference
    (:func:`optformation._reference.reference_distances`) and the number of
    misclassified overlaps; time per pair.
``mapping``
    ``solve(positions, formation, seed) -> permutation`` on random instances;
    quality: total moving distance (eq. 2.22) and the gap to the best
    contender; time.
``special_formation``
    ``solve(problem) -> (positions, headings)`` on the Chapter 5 problems and
    generated crowded families; quality: the expected total moving distance
    under optimal per-formation assignment, the minimum exact clearance and
    the number of overlapping pairs; time.
``avoidance``
    ``solve(problem) -> optformation.simulation.SimulationResult`` on
    formation problems; quality: converged, steps to formation, path length,
    minimum clearance recomputed from the trajectory with the exact distance,
    collisions; time.
``navigation``
    ``solve(instance) -> (positions (T+1, N, 2), headings (T+1, N))`` on goal
    navigation instances (circle swaps, crossing groups, random; N from 8 to
    1024; circles and ellipses; :func:`optformation.navigation.navigation_instances`);
    quality recomputed from the trajectories
    (:func:`optformation.navigation.navigation_metrics`): arrived, makespan,
    path length ratio, minimum clearance at the steps and swept between
    them, colliding steps; CPU ms per step.  A contender may skip an
    instance (``SkipInstance``: ORCA without the ``peers`` extra).

Each (contender, instance) pair is one task of the sweep engine
(:func:`optformation.sweep.run_sweep`, task kind ``bench``:
:mod:`optformation.sweep.kind_bench`, which also holds the instances and the
measurements), built in memory; all the requested tasks are one sweep.  By
default the pairs run in this process, one after another (no cluster to
start, and no two timings share the machine); ``--workers N`` spreads them
over a dask ``LocalCluster`` of N processes and ``--scheduler ADDRESS`` over
a running dask cluster (the timings are then those of each worker, with
other pairs running at the same time).  A task measures its contender's
answer; the gap to the best contender of an instance is computed here,
after every task has returned.

Writes ``bench-<task>.md``, ``bench-<task>.csv`` and ``bench-<task>.png`` to
the output directory (checked before anything runs; an earlier run's files
need ``--force``; ``outputs.json`` lists what was written) and prints the
Markdown tables.  A task with nothing to measure (no problem file of its
kind within the size limit) is one error line, never an empty table.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

from ..errors import OptformationError, ValidationError
from ..sweep.kind_bench import (
    COLUMNS,
    TASKS,
    Contender,
    contender_payload,
    distance_instances,
    error_metrics,
    mapping_instances,
)
from .compare_mapping import add_engine_arguments, engine_options

__all__ = ["TASKS", "discover_solvers", "run_bench", "bench_sweep", "bench_rows", "add_arguments", "run"]


def default_solvers_dir() -> Path:
    """The shipped contenders: package data ``optformation/data/solvers`` (the checkout's ``solvers/``)."""
    from importlib.resources import files

    return Path(str(files("optformation").joinpath("data", "solvers")))


def default_problems_dir() -> Path:
    """The shipped problem files (:func:`optformation.problem.examples_dir`)."""
    from ..problem import examples_dir

    return examples_dir()


def discover_solvers(folder: str | Path | None = None, task: str | None = None, *,
                     shipped: bool = True) -> list[Contender]:
    """The contenders of ``task`` (all tasks if None): the shipped ones, then those of ``folder``.

    Every ``*.py`` of a folder (not starting with ``_``) must declare
    ``TASK``, ``NAME`` and ``solve``.  A file of ``folder`` identical to a
    shipped one is skipped; another file with a shipped ``NAME`` gets the
    label ``NAME [file.py]``.  ``shipped=False`` takes ``folder``'s only.
    """
    out: list[Contender] = []
    seen: dict[str, bytes] = {}
    if shipped:
        out.extend(_load_folder(default_solvers_dir(), task, "shipped contenders", seen, {}))
    if folder is not None:
        folder = Path(folder)
        if not folder.is_dir():
            raise ValidationError("--solvers", str(folder), "is not a directory")
        out.extend(_load_folder(folder, task, "--solvers", seen, {c.name: c for c in out}))
    elif not shipped:
        raise ValidationError("--solvers", None, "give a folder of contenders (shipped=False)")
    return out


def _load_folder(folder: Path, task: str | None, what: str, seen: dict[str, bytes],
                 names: dict[str, "Contender"]) -> list[Contender]:
    """Import the contender files of one folder (see :func:`discover_solvers`)."""
    if not folder.is_dir():
        raise ValidationError(what, str(folder), "is not a directory (an incomplete installation: reinstall optformation)")
    out = []
    for path in sorted(folder.glob("*.py")):
        if path.name.startswith("_"):
            continue
        data = path.read_bytes()
        if data in seen.values():
            continue  # the same file as a shipped contender (e.g. --solvers <checkout>/solvers)
        seen[str(path)] = data
        spec = importlib.util.spec_from_file_location(f"optformation_solver_{path.stem}", path)
        mod: ModuleType = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)  # type: ignore[union-attr]
        missing = [k for k in ("TASK", "NAME", "solve") if not hasattr(mod, k)]
        if missing:
            raise ValidationError(f"solvers/{path.name}", missing, "a contender must define TASK, NAME and solve")
        if mod.TASK not in TASKS:
            raise ValidationError(f"solvers/{path.name}: TASK", mod.TASK, "must be one of " + ", ".join(TASKS))
        if task is None or mod.TASK == task:
            name = str(mod.NAME)
            if name in names:
                name = f"{name} [{path.name}]"
            c = Contender(name, mod.TASK, getattr(mod, "ROLE", "optimisation"), mod.solve, path)
            names[name] = c
            out.append(c)
    return out


# ---------------------------------------------------------------------------
# Instances
# ---------------------------------------------------------------------------

def _problem_files(problems_dir: Path, kind: str, quick: bool, max_n: int) -> list[Path]:
    """The problem files of ``kind`` with at most ``max_n`` agents (20 with ``quick``)."""
    from ..problem import load_problem

    files = sorted((problems_dir / "thesis").glob("*.toml")) + sorted((problems_dir / "generated").glob("*.toml"))
    if not files:
        files = sorted(problems_dir.glob("*.toml"))
    limit = min(max_n, 20) if quick else max_n
    return [f for f in files if (p := load_problem(f)).kind == kind and p.n <= limit]


#: problem kind and size limit (agents; 20 with --quick) of the tasks that run on problem files
_TASK_PROBLEMS = {"special_formation": ("special_formation", 200), "avoidance": ("formation", 100)}


def _instances(task: str, quick: bool, problems_dir: Path | None) -> list[dict]:
    """The ``instance`` values of ``task``'s tasks (``{"label": ...}``; problem files with path and text)."""
    if task == "distance":
        return [{"label": k} for k in distance_instances(quick)]
    if task == "mapping":
        return [{"label": label} for label, _, _ in mapping_instances(quick)]
    if task == "navigation":
        from ..navigation import navigation_instances

        return [{"label": inst["name"]} for inst in navigation_instances(quick)]
    from ..problem import load_problem

    kind, max_n = _TASK_PROBLEMS[task]
    out, seen = [], set()
    # N = 500 takes minutes per contender: benchmarks/bench_formation.py covers it
    for f in _problem_files(problems_dir, kind, quick, max_n):
        label = load_problem(f).name
        if label in seen:  # two files of one problem name: tell them apart by file
            label = f"{label} [{f.name}]"
        seen.add(label)
        out.append({"label": label, "path": str(f), "text": f.read_text(encoding="utf-8")})
    return out


def _check_task(task: str, contenders: list, problems_dir: Path, quick: bool, shipped: bool, solvers_dir) -> None:
    if not contenders:
        where = ", ".join(str(d) for d in ([default_solvers_dir()] if shipped else []) + ([solvers_dir] if solvers_dir else []))
        raise ValidationError("task", task, f"has no contenders (looked in {where})")
    if task in _TASK_PROBLEMS:
        if not problems_dir.is_dir():
            raise ValidationError("--problems", str(problems_dir), "is not a directory")
        kind, max_n = _TASK_PROBLEMS[task]
        if not _problem_files(problems_dir, kind, quick, max_n):
            limit = min(max_n, 20) if quick else max_n
            raise ValidationError("--problems", str(problems_dir),
                                  f"holds no problem file of kind {kind!r} with at most {limit} agents "
                                  f"(looked in thesis/, generated/ and the folder itself) for task {task!r}")


# ---------------------------------------------------------------------------
# The bench as a sweep: one task per (contender, instance)
# ---------------------------------------------------------------------------

def bench_sweep(tasks, *, solvers_dir=None, problems_dir=None, quick: bool = False, shipped: bool = True,
                contenders: dict | None = None):
    """The in-memory sweep of the bench's ``tasks`` and their contenders: ``(sweep, {task: [Contender]})``.

    One ``[[axes]]`` block per task (``bench_task``, ``instance``,
    ``contender``; the contender fastest, as the bench's tables list them).
    Everything is checked first (a task without contenders, or without a
    problem file to run on, is an error before anything runs).
    ``contenders`` gives a task's contenders instead of discovering them.
    """
    from ..sweep.spec import sweep_from_dict

    for task in tasks:
        if task not in TASKS:
            raise ValidationError("task", task, "must be one of " + ", ".join(TASKS))
    problems_dir = Path(problems_dir) if problems_dir is not None else default_problems_dir()
    found, blocks = {}, []
    for task in tasks:
        cs = list(contenders[task]) if contenders is not None and task in contenders else \
            discover_solvers(solvers_dir, task, shipped=shipped)
        _check_task(task, cs, problems_dir, quick, shipped, solvers_dir)
        instances = _instances(task, quick, problems_dir)
        if not instances:
            raise ValidationError("task", task, "measured nothing (no instance to run on)")
        found[task] = cs
        blocks.append({"bench_task": [task], "instance": instances, "contender": [contender_payload(c) for c in cs]})
    sweep = sweep_from_dict({
        "sweep": {"name": "bench", "kind": "bench", "title": "optformation bench"},
        "axes": blocks,
        "fixed": {"quick": bool(quick)},
        "record": {"plots": False},
    }, path="<bench>")
    return sweep, found


def bench_rows(done, task: str, contenders: list) -> list[dict]:
    """The bench's table of ``task`` from a finished :func:`bench_sweep` (``done``: its :class:`~optformation.sweep.SweepRun`).

    One row per (instance, contender): ``instance``, ``contender``, ``role``
    and the task's columns (:data:`optformation.sweep.kind_bench.COLUMNS`).
    A task the engine could not run (its worker died) is a row whose status
    says so.  The gaps to the best contender of an instance (the cheapest
    answer; for the special formation the cheapest without overlap) are
    computed here from the measured costs.

    Raises
    ------
    OptformationError
        Some pairs have no row (lost by the cluster).
    """
    if done.missing:
        lost = [t for t in done.missing if t.labels["bench_task"] == task]
        if lost:
            raise OptformationError(f"bench: {len(lost)} runs of task {task!r} have no result (lost by the cluster); "
                                    "run the bench again")
    role = {c.name: c.role for c in contenders}
    cols = COLUMNS[task]
    rows = []
    for r in done.rows:
        if r["bench_task"] != task:
            continue
        if r["status"] == "ok":
            m = {k: r[k] for k in r if k not in ("status",)}
        else:
            m = error_metrics(task, f"error: {r['error']}"[:80])
        row = {"instance": r["instance"], "contender": r["contender"], "role": role[r["contender"]]}
        for c in cols:
            row[c] = m["outcome"] if c == "status" else m.get(c)
        rows.append(row)
    if task == "mapping":
        _gaps(rows, "cost (sum of distances)", "gap to best", lambda r: True)
    elif task == "special_formation":
        _gaps(rows, "expected cost (sum)", "gap to best feasible", lambda r: r["overlapping pairs"] == 0)
    return rows


def _gaps(rows: list[dict], cost: str, gap: str, feasible) -> None:
    """``row[gap] = row[cost] / best - 1`` with ``best`` the least finite feasible cost of the row's instance."""
    best: dict[str, float] = {}
    for r in rows:
        v = r[cost]
        if v is not None and np.isfinite(v) and feasible(r):
            best[r["instance"]] = min(best.get(r["instance"], math.inf), v)
    for r in rows:
        v = r[cost]
        b = best.get(r["instance"], float("nan"))
        r[gap] = v / b - 1.0 if v is not None and np.isfinite(v) else float("nan")


def _run(sweep, *, quiet: bool, scheduler=None, workers=0):
    from ..sweep.engine import run_sweep

    return run_sweep(sweep, None, scheduler=scheduler, workers=workers, quiet=quiet,
                     echo=lambda line: print(line, file=sys.stderr))


def _task_rows(task: str, contenders, quick: bool, progress: bool, problems_dir=None) -> list[dict]:
    sweep, found = bench_sweep([task], problems_dir=problems_dir, quick=quick, contenders={task: contenders})
    return bench_rows(_run(sweep, quiet=not progress), task, found[task])


def bench_distance(contenders, quick, progress):
    """Rows of the ``distance`` task for ``contenders`` (through the sweep engine, in this process)."""
    return _task_rows("distance", contenders, quick, progress)


def bench_mapping(contenders, quick, progress):
    """Rows of the ``mapping`` task for ``contenders`` (through the sweep engine, in this process)."""
    return _task_rows("mapping", contenders, quick, progress)


def bench_special_formation(contenders, quick, progress, problems_dir):
    """Rows of the ``special_formation`` task for ``contenders`` (through the sweep engine, in this process)."""
    return _task_rows("special_formation", contenders, quick, progress, problems_dir)


def bench_avoidance(contenders, quick, progress, problems_dir):
    """Rows of the ``avoidance`` task for ``contenders`` (through the sweep engine, in this process)."""
    return _task_rows("avoidance", contenders, quick, progress, problems_dir)


# ---------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------

def _fmt(v):
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.2e}"
        return f"{v:.4g}"
    return str(v)


def to_markdown(rows: list[dict]) -> str:
    if not rows:
        return "(no rows)\n"
    keys = list(rows[0].keys())
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        out.append("| " + " | ".join(_fmt(r.get(k)) for k in keys) + " |")
    return "\n".join(out) + "\n"


def _plot(task: str, rows: list[dict], path: Path) -> None:
    from ..plotting.bench import plot_bench

    plot_bench(task, rows, path)


def write_outputs(task: str, rows: list[dict], out_dir, *, verbose: bool = True) -> None:
    """Write ``bench-<task>.md``, ``.csv`` and ``.png`` (atomically) and, with ``verbose``, print the table."""
    from .._io import atomic_open, figures_or_warn, write_text

    if not rows:
        raise ValidationError("task", task, "measured nothing (no instance and contender pair ran)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = to_markdown(rows)
    write_text(out / f"bench-{task}.md", f"# optformation bench: {task}\n\n" + md)
    with atomic_open(out / f"bench-{task}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    figures_or_warn(lambda: [_plot(task, rows, out / f"bench-{task}.png")], what=f"bench-{task}.png")
    if verbose:
        print(f"\n## {task}\n\n{md}")
        print(f"written: {out / f'bench-{task}.md'}, .csv, .png")


def run_bench(task: str, *, solvers_dir=None, problems_dir=None, out_dir="optformation-out/bench",
              quick: bool = False, progress: bool = True, verbose: bool = True, shipped: bool = True,
              scheduler: str | None = None, workers: int | None = 0) -> list[dict]:
    """Run the contenders of ``task``; write Markdown, CSV and a plot (atomically); return the rows.

    The contenders are the shipped ones plus those of ``solvers_dir``
    (:func:`discover_solvers`); the problems those of ``problems_dir``
    (default: the shipped problem files).  The (contender, instance) pairs
    run on the sweep engine: in this process (``workers=0``, the default),
    on a LocalCluster of ``workers`` processes, or on the dask scheduler at
    ``scheduler``.

    Raises
    ------
    ValidationError
        For an unknown task, a task without contenders, or a task that has no
        problem to run on (never an empty table).
    """
    sweep, found = bench_sweep([task], solvers_dir=solvers_dir, problems_dir=problems_dir, quick=quick,
                               shipped=shipped)
    rows = bench_rows(_run(sweep, quiet=not progress, scheduler=scheduler, workers=workers), task, found[task])
    write_outputs(task, rows, out_dir, verbose=verbose)
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", action="append", choices=TASKS,
                        help="task to run (repeatable; default: all tasks)")
    parser.add_argument("--solvers", default=None, metavar="DIR",
                        help="a folder of your contender files, run besides the shipped ones")
    parser.add_argument("--problems", default=None, metavar="DIR",
                        help="folder of problem files (default: the shipped ones, see: optformation examples)")
    parser.add_argument("--out", default="optformation-out/bench", metavar="DIR",
                        help="output directory (default: %(default)s)")
    parser.add_argument("--force", action="store_true",
                        help="replace the outputs of an earlier bench in DIR (only the files its outputs.json lists)")
    parser.add_argument("--quick", action="store_true", help="small instances only (a minute or so)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    add_engine_arguments(parser, "(contender, instance) runs")


def run(args: argparse.Namespace) -> int:
    """Run the tasks as one sweep, then write each task's files into one output directory.

    The options, the contenders and the problems of every task and the
    output directory are checked before anything runs; the directory's
    files are listed in ``outputs.json``.
    """
    from .._io import OutputDir

    tasks = list(dict.fromkeys(args.task or TASKS))
    # check the inputs before the first (possibly long) task runs
    if args.solvers is not None and not Path(args.solvers).is_dir():
        raise ValidationError("--solvers", args.solvers, "is not a directory")
    if args.problems is not None and not Path(args.problems).is_dir():
        raise ValidationError("--problems", args.problems, "is not a directory")
    where = engine_options(args)
    odir = OutputDir(args.out, command="bench").prepare(force=bool(args.force))
    sweep, found = bench_sweep(tasks, solvers_dir=args.solvers, problems_dir=args.problems, quick=args.quick)
    done = _run(sweep, quiet=bool(args.quiet), **where)
    with odir:
        for task in tasks:
            write_outputs(task, bench_rows(done, task, found[task]), args.out, verbose=True)
    return 0
