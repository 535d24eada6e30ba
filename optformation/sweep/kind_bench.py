r"""Task kind ``bench``: one contender of ``optformation bench`` on one instance of its task, measured.

``optformation bench`` (:mod:`optformation.commands.bench`) runs every
contender (one file of a solvers folder: ``TASK``, ``NAME``, ``ROLE``,
``solve``) on every instance of its task.  Each (contender, instance) pair is
one task of the sweep engine, so the bench runs in this process by default
and on a dask cluster with ``--workers``/``--scheduler``.  A task calls the
contender and then measures its answer with the bench's own code, never
trusting what the contender claims:

``distance``
    ``solve(e1s, e2s) -> distances``; the maximum error against the
    independent reference :func:`optformation._reference.reference_distances`
    and the misclassified overlaps; time per pair.  A thesis baseline runs
    on the first 20 (quick) or 60 pairs of a set.
``mapping``
    ``solve(positions, formation, seed) -> permutation``, checked to be an
    injective mapping; its total moving distance
    :math:`L = \sum_i \lVert p_i - f_{\pi(i)} \rVert` (eq. 2.22); time.
``special_formation``
    ``solve(problem) -> (positions, headings)``; the expected total moving
    distance under optimal per-formation assignment
    (:func:`optformation.reconfiguration.expected_cost`), the minimum exact
    clearance and the overlapping pairs; time.
``avoidance``
    ``solve(problem) -> SimulationResult``; converged, steps, path length, the
    minimum clearance recomputed from the trajectory with the exact distance,
    collided; time.
``navigation``
    ``solve(instance) -> (positions, headings)``, measured by
    :func:`optformation.navigation.bench_navigation` (arrival, makespan, path
    ratio, clearances at and between the steps, CPU ms per step).

What compares contenders with each other (the gap to the best contender of
an instance) is computed by the bench after all the tasks have returned.  A
contender that raises is a result (``outcome = "error: ..."``), not a failed
task.

Parameters: ``bench_task`` (one of :data:`TASKS`); ``instance`` (a table whose ``label`` names it: the
regime of a distance set, ``n=...`` of a mapping instance, a navigation
instance's name, or a problem's name with the problem file's ``path`` and
``text``); ``contender`` (``label``, ``role``, ``path`` and the file's
``source``, so that the workers need no access to the solvers folder and the
task's hash covers the contender's code); ``quick``.

References
----------
Y. Liu, *Formation Control and Reconfiguration Strategy of Multi-Agent
Systems*, PhD thesis, University of Adelaide: Algorithms 1, 4, 5, 8, 10 (the
thesis baselines among the contenders).
"""

from __future__ import annotations

import hashlib
import math
import time
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .kinds import Param, TaskKind, boolean, choice

__all__ = [
    "BENCH",
    "TASKS",
    "COLUMNS",
    "Contender",
    "contender_payload",
    "load_contender",
    "distance_instances",
    "mapping_instances",
    "run_bench_task",
    "error_metrics",
]

#: The bench's tasks, in the order they run.
TASKS: tuple[str, ...] = ("distance", "mapping", "special_formation", "avoidance", "navigation")

_NAV = ("N", "arrived", "n arrived", "makespan", "path ratio", "clearance", "swept clearance", "colliding steps",
        "uncertified steps", "steps", "ms per step")

#: The columns of each task's table after ``instance``, ``contender`` and ``role`` (``status`` last).  Those
#: the bench computes across contenders (``gap to best``, ``gap to best feasible``) are not task metrics.
COLUMNS: dict[str, tuple[str, ...]] = {
    "distance": ("pairs", "max error", "misclassified overlaps", "time per pair (us)", "status"),
    "mapping": ("cost (sum of distances)", "gap to best", "time (ms)", "status"),
    "special_formation": ("expected cost (sum)", "gap to best feasible", "min clearance", "overlapping pairs",
                          "time (s)", "status"),
    "avoidance": ("converged", "steps", "path length", "min clearance", "collided", "time (s)", "status"),
    "navigation": (*_NAV, "status"),
}
_ACROSS = ("gap to best", "gap to best feasible")
#: The task metrics: every column but the gaps, with ``status`` (the contender's outcome) as ``outcome``.
_METRICS: tuple[str, ...] = tuple(dict.fromkeys(
    "outcome" if c == "status" else c for cols in COLUMNS.values() for c in cols if c not in _ACROSS))
_TIMES = ("time per pair (us)", "time (ms)", "time (s)", "ms per step")


@dataclass(frozen=True)
class Contender:
    """One contender: its label, task, role, ``solve`` and the file it comes from."""

    name: str
    task: str
    role: str
    solve: Callable
    path: Path


def contender_payload(c: Contender) -> dict:
    """The ``contender`` parameter of a task: label, role, path and the file's source."""
    return {"label": c.name, "role": c.role, "path": str(c.path), "source": Path(c.path).read_text(encoding="utf-8")}


_LOADED: dict[str, Contender] = {}


def load_contender(payload: dict) -> Contender:
    """The :class:`Contender` of a task's ``contender`` parameter, its source executed once per process.

    The module is built from the source the client read (not from the file,
    which a remote worker may not have), named as the bench names the
    contenders it imports (``optformation_solver_<stem>``).
    """
    source = payload["source"]
    key = hashlib.sha256((payload["path"] + "\0" + source).encode("utf-8")).hexdigest()
    if key not in _LOADED:
        path = Path(payload["path"])
        mod = types.ModuleType(f"optformation_solver_{path.stem}")
        mod.__file__ = str(path)
        exec(compile(source, str(path), "exec"), mod.__dict__)  # noqa: S102 - the user's contender file, as the bench imports it
        _LOADED[key] = Contender(payload["label"], str(mod.TASK), payload["role"], mod.solve, path)
    return _LOADED[key]


# ---------------------------------------------------------------------------
# instances (rebuilt in the worker from their label: they are seeded)
# ---------------------------------------------------------------------------

def distance_instances(quick: bool, seed: int = 0) -> dict:
    """Named sets of ellipse pairs, one per regime: random, aspect 100:1, near-touching, 1e4 apart, overlapping."""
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


def mapping_instances(quick: bool) -> list:
    """``(label, positions, formation)`` of the mapping task: n = 5, 10, 50, 100 (and 1000 unless ``quick``)."""
    ns = (5, 10, 50, 100) if quick else (5, 10, 50, 100, 1000)
    out = []
    for n in ns:
        rng = np.random.default_rng(1000 + n)
        out.append((f"n={n}", rng.uniform(-10, 10, (n, 2)) * math.sqrt(n), rng.uniform(-10, 10, (n, 2)) * math.sqrt(n)))
    return out


# ---------------------------------------------------------------------------
# one task: the contender's call, then the bench's measurement
# ---------------------------------------------------------------------------

def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def error_metrics(task: str, message: str, **known) -> dict:
    """The metrics of a contender that failed on an instance (``outcome = message``), as the bench reports them."""
    nan = float("nan")
    if task == "distance":
        out = {"pairs": -1, "max error": nan, "misclassified overlaps": -1, "time per pair (us)": nan}
    elif task == "mapping":
        out = {"cost (sum of distances)": nan, "time (ms)": nan}
    elif task == "special_formation":
        out = {"expected cost (sum)": nan, "min clearance": nan, "overlapping pairs": -1, "time (s)": nan}
    elif task == "avoidance":
        out = {"converged": False, "steps": -1, "path length": nan, "min clearance": nan, "collided": False,
               "time (s)": nan}
    else:
        out = dict.fromkeys(_NAV, nan)
    out.update(known)
    out["outcome"] = message
    return out


def _distance(c: Contender, label: str, quick: bool) -> dict:
    from .._reference import reference_distances

    A, B = distance_instances(quick)[label]
    limit = len(A) if c.role != "thesis baseline" else min(len(A), 20 if quick else 60)
    A, B = A[:limit], B[:limit]
    ref = reference_distances(A, B)  # pair by pair: the same values as on the whole set
    try:
        d, dt = _timed(c.solve, A, B)
        d = np.asarray(d, dtype=float)
        err = np.abs(d - ref)
        mis = int(np.count_nonzero((d <= 0) != (ref <= 0)))
        return {"pairs": limit, "max error": float(err.max()), "misclassified overlaps": mis,
                "time per pair (us)": 1e6 * dt / limit, "outcome": "ok"}
    except Exception as exc:  # a failing contender is a result, not a crash
        return error_metrics("distance", f"error: {exc}"[:80], pairs=limit)


def _mapping(c: Contender, label: str, quick: bool) -> dict:
    from ..assignment import distance_cost

    _, P, F = next(i for i in mapping_instances(quick) if i[0] == label)
    cost = distance_cost(P, F, cost="sum")
    try:
        perm, dt = _timed(c.solve, P, F, 0)
        perm = np.asarray(perm, dtype=int)
        if perm.shape != (len(P),) or len(set(perm.tolist())) != len(perm) or perm.min() < 0 or perm.max() >= len(F):
            raise ValueError("not an injective mapping")
        return {"cost (sum of distances)": float(cost(perm[None, :])[0]), "time (ms)": 1e3 * dt, "outcome": "ok"}
    except Exception as exc:
        return error_metrics("mapping", f"error: {exc}"[:80])


def _problem(instance: dict):
    from ..problem import loads_problem

    return loads_problem(instance["text"], path=instance["path"])


def _special_formation(c: Contender, instance: dict) -> dict:
    from ..reconfiguration import expected_cost
    from ..separation import pairwise_distances

    prob = _problem(instance)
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
        return {"expected cost (sum)": cost, "min clearance": clear, "overlapping pairs": overl, "time (s)": dt,
                "outcome": "ok"}
    except Exception as exc:
        return error_metrics("special_formation", f"error: {exc}"[:80])


def _avoidance(c: Contender, instance: dict) -> dict:
    from ..separation import pairwise_distances

    prob = _problem(instance)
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
        return {"converged": bool(s["converged"]), "steps": int(s["steps"]), "path length": path,
                "min clearance": clear, "collided": bool(clear <= 0), "time (s)": dt, "outcome": "ok"}
    except Exception as exc:
        return error_metrics("avoidance", f"error: {exc}"[:80])


def _navigation(c: Contender, name: str, quick: bool) -> dict:
    from ..navigation import bench_navigation, navigation_instances

    inst = next(i for i in navigation_instances(quick) if i["name"] == name)
    row = bench_navigation([c], quick, False, instances=[inst])[0]
    out = {k: row[k] for k in _NAV}
    out["outcome"] = row["status"]
    return out


def run_bench_task(*, bench_task: str, instance: dict, contender: dict, quick: bool, seed: int) -> dict:
    """Call the contender on the instance and measure its answer (see the module docstring)."""
    task = bench_task
    c = load_contender(contender)
    if task == "distance":
        return _distance(c, instance["label"], quick)
    if task == "mapping":
        return _mapping(c, instance["label"], quick)
    if task == "special_formation":
        return _special_formation(c, instance)
    if task == "avoidance":
        return _avoidance(c, instance)
    return _navigation(c, instance["label"], quick)


def _labelled(*required: str):
    def check(ctx, key, v: Any):
        if not isinstance(v, dict) or not isinstance(v.get("label"), str) or not v["label"]:
            ctx.fail(key, v if not isinstance(v, dict) else None, "must be a table with a non-empty string 'label'")
        for k in required:
            if not isinstance(v.get(k), str):
                ctx.fail(f"{key}.{k}", v.get(k), "must be a string")
        return v

    return check


BENCH = TaskKind(
    name="bench",
    run=run_bench_task,
    params=(
        Param("bench_task", choice(TASKS), doc="distance | mapping | special_formation | avoidance | navigation"),
        Param("instance", _labelled(), doc="{label = ...} (problem tasks: with the problem file's path and text)"),
        Param("contender", _labelled("role", "path", "source"), doc="{label, role, path, source} of a contender file"),
        Param("quick", boolean(), False, "the bench's small instances"),
    ),
    metrics=_METRICS,
    deterministic=tuple(m for m in _METRICS if m not in _TIMES),
    summary=(),
    doc="one contender of `optformation bench` on one instance, measured by the bench",
)
