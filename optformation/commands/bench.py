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
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Callable

import numpy as np

from ..errors import ValidationError

__all__ = ["TASKS", "discover_solvers", "run_bench", "add_arguments", "run"]

TASKS = ("distance", "mapping", "special_formation", "avoidance", "navigation")


def default_solvers_dir() -> Path:
    """The shipped contenders: package data ``optformation/data/solvers`` (the checkout's ``solvers/``)."""
    from importlib.resources import files

    return Path(str(files("optformation").joinpath("data", "solvers")))


def default_problems_dir() -> Path:
    """The shipped problem files (:func:`optformation.problem.examples_dir`)."""
    from ..problem import examples_dir

    return examples_dir()


@dataclass(frozen=True)
class Contender:
    name: str
    task: str
    role: str
    solve: Callable
    path: Path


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

def distance_instances(quick: bool, seed: int = 0):
    """Named sets of ellipse pairs, one per regime."""
    from ..geometry import EllipseArray

    rng = np.random.default_rng(seed)
    n = 60 if quick else 400

    def rand(k, spread, lo=0.1, hi=3.0):
        return EllipseArray(
            rng.uniform(-spread, spread, (k, 2)),
            10 ** rng.uniform(math.log10(lo), math.log10(hi), k),
            10 ** rng.uniform(math.log10(lo), math.log10(hi), k),
            rng.uniform(-math.pi, math.pi, k),
        )

    sets = {}
    sets["random"] = (rand(n, 6), rand(n, 6))
    a1 = rand(n, 2, 1.0, 3.0)
    a2 = EllipseArray(rng.uniform(-20, 20, (n, 2)), 100 * rng.uniform(0.05, 0.1, n), rng.uniform(0.05, 0.1, n), rng.uniform(0, math.pi, n))
    sets["aspect 100:1"] = (a1, a2)
    # near-touching by construction: e2 placed at distance d along a normal of e1
    e1 = rand(n, 1)
    th = rng.uniform(0, 2 * math.pi, n)
    pts = e1.boundary_points(th)
    ct, st = np.cos(th), np.sin(th)
    cp, sp = np.cos(e1.headings), np.sin(e1.headings)
    nx = cp * ct / e1.a - sp * st / e1.b
    ny = sp * ct / e1.a + cp * st / e1.b
    nn = np.hypot(nx, ny)
    nrm = np.stack([nx / nn, ny / nn], -1)
    shape = rand(n, 0)
    sup = shape.support_points(-nrm) - shape.centers
    d = 10 ** rng.uniform(-9, -3, n)
    e2 = EllipseArray(pts + d[:, None] * nrm - sup, shape.a, shape.b, shape.headings)
    sets["near-touching"] = (e1, e2)
    f1 = rand(n, 1)
    f2 = rand(n, 1)
    sets["1e4 apart"] = (f1, f2.moved(rng.normal(size=(n, 2)) * 1e4))
    o1 = rand(n, 0.5, 1.0, 3.0)
    sets["overlapping"] = (o1, rand(n, 0.5, 1.0, 3.0))
    return sets


def mapping_instances(quick: bool):
    ns = (5, 10, 50, 100) if quick else (5, 10, 50, 100, 1000)
    out = []
    for n in ns:
        rng = np.random.default_rng(1000 + n)
        out.append((f"n={n}", rng.uniform(-10, 10, (n, 2)) * math.sqrt(n), rng.uniform(-10, 10, (n, 2)) * math.sqrt(n)))
    return out


def _problem_files(problems_dir: Path, kind: str, quick: bool, max_n: int) -> list[Path]:
    """The problem files of ``kind`` with at most ``max_n`` agents (20 with ``quick``)."""
    from ..problem import load_problem

    files = sorted((problems_dir / "thesis").glob("*.toml")) + sorted((problems_dir / "generated").glob("*.toml"))
    if not files:
        files = sorted(problems_dir.glob("*.toml"))
    limit = min(max_n, 20) if quick else max_n
    return [f for f in files if (p := load_problem(f)).kind == kind and p.n <= limit]


# ---------------------------------------------------------------------------
# Task runners: each returns a list of row dicts
# ---------------------------------------------------------------------------

def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def bench_distance(contenders, quick, progress):
    from .._reference import reference_distances

    rows = []
    for label, (A, B) in distance_instances(quick).items():
        ref = reference_distances(A, B)
        for c in contenders:
            limit = len(A) if c.role != "thesis baseline" else min(len(A), 20 if quick else 60)
            try:
                d, dt = _timed(c.solve, A[:limit], B[:limit])
                d = np.asarray(d, dtype=float)
                err = np.abs(d - ref[:limit])
                mis = int(np.count_nonzero((d <= 0) != (ref[:limit] <= 0)))
                rows.append({"instance": label, "contender": c.name, "role": c.role, "pairs": limit,
                             "max error": float(err.max()), "misclassified overlaps": mis,
                             "time per pair (us)": 1e6 * dt / limit, "status": "ok"})
            except Exception as exc:  # a failing contender is a result, not a crash
                rows.append({"instance": label, "contender": c.name, "role": c.role, "pairs": limit,
                             "max error": float("nan"), "misclassified overlaps": -1,
                             "time per pair (us)": float("nan"), "status": f"error: {exc}"[:80]})
    return rows


def bench_mapping(contenders, quick, progress):
    from ..assignment import distance_cost

    rows = []
    for label, P, F in mapping_instances(quick):
        cost = distance_cost(P, F, cost="sum")
        results = []
        for c in contenders:
            try:
                perm, dt = _timed(c.solve, P, F, 0)
                perm = np.asarray(perm, dtype=int)
                if perm.shape != (len(P),) or len(set(perm.tolist())) != len(perm) or perm.min() < 0 or perm.max() >= len(F):
                    raise ValueError("not an injective mapping")
                results.append((c, float(cost(perm[None, :])[0]), dt, "ok"))
            except Exception as exc:
                results.append((c, float("nan"), float("nan"), f"error: {exc}"[:80]))
        best = min((r[1] for r in results if np.isfinite(r[1])), default=float("nan"))
        for c, val, dt, status in results:
            rows.append({"instance": label, "contender": c.name, "role": c.role, "cost (sum of distances)": val,
                         "gap to best": val / best - 1.0 if np.isfinite(val) else float("nan"),
                         "time (ms)": 1e3 * dt, "status": status})
    return rows


def bench_special_formation(contenders, quick, progress, problems_dir):
    from ..problem import load_problem
    from ..reconfiguration import expected_cost
    from ..separation import pairwise_distances

    rows = []
    for f in _problem_files(problems_dir, "special_formation", quick, max_n=200):
        prob = load_problem(f)
        results = []
        for c in contenders:
            try:
                (pos, head), dt = _timed(c.solve, prob)
                pos = np.asarray(pos, dtype=float)
                cost = float(expected_cost(pos, prob.formations, prob.probabilities, objective="sum"))
                if prob.agents.shape == "point":
                    clear, overl = float("nan"), 0
                else:
                    E = prob.agents.ellipses().with_centers(pos).with_headings(head)
                    D = pairwise_distances(E)
                    iu = np.triu_indices(len(E), 1)
                    clear = float(D[iu].min())
                    overl = int(np.count_nonzero(D[iu] <= 0))
                results.append((c, cost, clear, overl, dt, "ok"))
            except Exception as exc:
                results.append((c, float("nan"), float("nan"), -1, float("nan"), f"error: {exc}"[:80]))
        best = min((r[1] for r in results if np.isfinite(r[1]) and r[3] == 0), default=float("nan"))
        for c, cost, clear, overl, dt, status in results:
            rows.append({"instance": prob.name, "contender": c.name, "role": c.role,
                         "expected cost (sum)": cost, "gap to best feasible": cost / best - 1.0 if np.isfinite(cost) else float("nan"),
                         "min clearance": clear, "overlapping pairs": overl, "time (s)": dt, "status": status})
    return rows


def bench_avoidance(contenders, quick, progress, problems_dir):
    from ..problem import load_problem
    from ..separation import pairwise_distances

    rows = []
    # N = 500 takes minutes per contender: benchmarks/bench_formation.py covers it
    for f in _problem_files(problems_dir, "formation", quick, max_n=100):
        prob = load_problem(f)
        for c in contenders:
            try:
                res, dt = _timed(c.solve, prob)
                s = res.summary()
                pos, head = res.positions, res.headings
                E0 = prob.agents.ellipses()
                clear = np.inf
                for k in range(pos.shape[0]):
                    D = pairwise_distances(E0.with_centers(pos[k]).with_headings(head[k]))
                    iu = np.triu_indices(D.shape[0], 1)
                    clear = min(clear, float(D[iu].min()))
                path = float(np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum())
                rows.append({"instance": prob.name, "contender": c.name, "role": c.role,
                             "converged": bool(s["converged"]), "steps": int(s["steps"]),
                             "path length": path, "min clearance": clear, "collided": bool(clear <= 0),
                             "time (s)": dt, "status": "ok"})
            except Exception as exc:
                rows.append({"instance": prob.name, "contender": c.name, "role": c.role, "converged": False,
                             "steps": -1, "path length": float("nan"), "min clearance": float("nan"),
                             "collided": False, "time (s)": float("nan"), "status": f"error: {exc}"[:80]})
    return rows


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


#: problem kind and size limit (agents; 20 with --quick) of the tasks that run on problem files
_TASK_PROBLEMS = {"special_formation": ("special_formation", 200), "avoidance": ("formation", 100)}


def run_bench(task: str, *, solvers_dir=None, problems_dir=None, out_dir="optformation-out/bench",
              quick: bool = False, progress: bool = True, verbose: bool = True, shipped: bool = True) -> list[dict]:
    """Run the contenders of ``task``; write Markdown, CSV and a plot (atomically); return the rows.

    The contenders are the shipped ones plus those of ``solvers_dir``
    (:func:`discover_solvers`); the problems those of ``problems_dir``
    (default: the shipped problem files).

    Raises
    ------
    ValidationError
        For an unknown task, a task without contenders, or a task that has no
        problem to run on (never an empty table).
    """
    if task not in TASKS:
        raise ValidationError("task", task, "must be one of " + ", ".join(TASKS))
    contenders = discover_solvers(solvers_dir, task, shipped=shipped)
    if not contenders:
        where = ", ".join(str(d) for d in ([default_solvers_dir()] if shipped else []) + ([solvers_dir] if solvers_dir else []))
        raise ValidationError("task", task, f"has no contenders (looked in {where})")
    problems_dir = Path(problems_dir) if problems_dir is not None else default_problems_dir()
    if task in _TASK_PROBLEMS:
        if not problems_dir.is_dir():
            raise ValidationError("--problems", str(problems_dir), "is not a directory")
        kind, max_n = _TASK_PROBLEMS[task]
        if not _problem_files(problems_dir, kind, quick, max_n):
            limit = min(max_n, 20) if quick else max_n
            raise ValidationError("--problems", str(problems_dir),
                                  f"holds no problem file of kind {kind!r} with at most {limit} agents "
                                  f"(looked in thesis/, generated/ and the folder itself) for task {task!r}")
    if task == "distance":
        rows = bench_distance(contenders, quick, progress)
    elif task == "mapping":
        rows = bench_mapping(contenders, quick, progress)
    elif task == "special_formation":
        rows = bench_special_formation(contenders, quick, progress, problems_dir)
    elif task == "navigation":
        from ..navigation import bench_navigation

        rows = bench_navigation(contenders, quick, progress)
    else:
        rows = bench_avoidance(contenders, quick, progress, problems_dir)
    if not rows:
        raise ValidationError("task", task, "measured nothing (no instance and contender pair ran)")
    from .._io import atomic_open, figures_or_warn, write_text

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


def run(args: argparse.Namespace) -> int:
    """Run the tasks into one output directory (checked first, listed in ``outputs.json``)."""
    from .._io import OutputDir

    tasks = list(dict.fromkeys(args.task or TASKS))
    # check the inputs before the first (possibly long) task runs
    if args.solvers is not None and not Path(args.solvers).is_dir():
        raise ValidationError("--solvers", args.solvers, "is not a directory")
    if args.problems is not None and not Path(args.problems).is_dir():
        raise ValidationError("--problems", args.problems, "is not a directory")
    odir = OutputDir(args.out, command="bench").prepare(force=bool(args.force))
    with odir:
        for task in tasks:
            run_bench(task, solvers_dir=args.solvers, problems_dir=args.problems, out_dir=args.out,
                      quick=args.quick, progress=not args.quiet)
    return 0
