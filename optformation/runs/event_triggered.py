"""Driver of ``event_triggered`` problems (thesis Chapter 4): problem -> parts -> runs -> files.

The variants of the scheme (:data:`VARIANTS`: as in the file, exact time of
impact, exact assignment, time-triggered), their runs and the comparison
table of Chapter 4.  The controller is
:class:`optformation.control.event_triggered.EventTriggeredController`; the
rotation step (Algorithm 9) and the mappers are found by name in
:mod:`optformation.registry`.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .. import registry
from .._validate import as_choice
from ..assignment import make_mapper
from ..control.event_triggered import EventTriggeredController
from ..errors import CollisionWarning, ValidationError
from ..params import Ch4Params
from ..problem import load_problem
from ..simulation import Simulation

__all__ = [
    "VARIANTS",
    "build_parts",
    "run_variant",
    "event_summary",
    "compare_variants",
    "format_table",
    "run_problem",
    "save_event_log",
    "solve",
]


#: variant name -> (description, changes to the problem's setup)
VARIANTS: dict[str, dict[str, Any]] = {
    "thesis": {"description": "as in the problem file (Algorithm 7, collision time 4.9-4.12)"},
    "exact-toi": {"description": "collision time = exact time of impact", "collision_time": "toi"},
    "exact-assignment": {"description": "mapping = exact assignment (instead of the file's)", "mapping": "exact"},
    "time-triggered": {"description": "every agent updates its control at every step", "trigger": "time"},
}


def build_parts(
    problem: Any,
    *,
    trigger: str = "event",
    collision_time: str | None = None,
    mapping: str | None = None,
    controller_options: dict | None = None,
) -> dict[str, Any]:
    """The simulation parts of an ``event_triggered`` problem.

    Parameters
    ----------
    problem : optformation.problem.Problem
        Of kind ``"event_triggered"`` with method ``Ch4Params``.
    trigger : {"event", "time"}
        See :class:`EventTriggeredController`.
    collision_time : {"thesis", "toi"}, optional
        Replaces the method's ``collision_time``.
    mapping : str, optional
        Replaces the problem's mapping name (e.g. ``"exact"``); ``"fixed"``
        means no mapper.
    controller_options : dict, optional
        Extra keywords of :class:`EventTriggeredController` (``stuck_draws``,
        ``group_update``).

    Returns
    -------
    dict
        ``controller``, ``mapper``, ``rotation``, ``params``, ``dt``,
        ``mapping_name``.
    """
    kind = getattr(problem, "kind", None)
    if kind != "event_triggered":
        raise ValidationError("problem.kind", kind, "must be 'event_triggered'")
    params = problem.method
    if not isinstance(params, Ch4Params):
        raise ValidationError("problem.method", params, "must be Ch4Params (method 'thesis-ch4')")
    if collision_time is not None:
        params = params.replace(collision_time=collision_time)
    # T_ref of the right length, checked here so that the error names it
    params.T_ref_array(problem.n, problem.seed)
    controller = EventTriggeredController(params, trigger=trigger, seed=problem.seed, tol=problem.stop.tol,
                                          **(controller_options or {}))
    mp = problem.mapping
    name = mp.name if mapping is None else mapping
    mapper = None
    if name != "fixed":
        same = name == mp.name
        mapper = make_mapper(name, eta=mp.eta if same else None, kappa=mp.kappa if same else None, seed=problem.seed)
    rotation = None
    if params.rotation:
        rotation = registry.get("rotation", "algorithm9")(params, controller=controller)
    return {"controller": controller, "mapper": mapper, "rotation": rotation, "params": params,
            "dt": float(params.dt), "mapping_name": name}


def run_variant(problem: Any, variant: str = "thesis", *, progress: bool = False, max_steps: int | None = None,
                meta: dict | None = None, controller_options: dict | None = None):
    """Run ``problem`` as one of :data:`VARIANTS`; return ``(result, controller)``.

    ``result`` is the :class:`optformation.simulation.SimulationResult` (with
    its collision audit); ``controller.log`` holds the event sequences.
    ``controller_options`` go to :class:`EventTriggeredController`.
    """
    variant = as_choice("variant", variant, tuple(VARIANTS))
    spec = {k: v for k, v in VARIANTS[variant].items() if k != "description"}
    parts = build_parts(problem, **spec, controller_options=controller_options)
    n = problem.n
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CollisionWarning)
        sim = Simulation(
            problem.agents.ellipses(),
            problem.formation,
            controller=parts["controller"],
            mapper=parts["mapper"],
            avoidance=None,
            rotation=parts["rotation"],
            dt=parts["dt"],
            max_steps=problem.stop.max_steps if max_steps is None else max_steps,
            tol=problem.stop.tol,
            max_time=problem.stop.max_time,
            max_wall_s=problem.stop.max_wall_s,
            stall_window=problem.stop.stall_window,
            stall_ratio=problem.stop.stall_ratio,
            initial_mapping=problem.mapping.initial_array(n),
            seed=problem.seed,
            progress=progress,
            displacement=False,
            meta={"problem": problem.name, "method": problem.method_name, "variant": variant,
                  "mapping_name": parts["mapping_name"], **(meta or {})},
        )
        result = sim.run()
    return result, parts["controller"]


def event_summary(result: Any, controller: EventTriggeredController) -> dict[str, Any]:
    """The Chapter 4 numbers of one run (JSON-ready).

    ``events_per_agent`` (list), ``events_total``, ``events_mean``, ``steps``,
    ``converged``, ``collided``, ``distance_start`` / ``distance_end`` (the
    total distance to the mapped formation (4.30) at the first and last
    state), ``min_clearance`` (exact minimum pairwise distance over the
    states), ``min_clearance_audit`` (smallest distance the between-steps
    audit sampled), ``stuck_events``, and Theorem 2's report
    (:meth:`EventTriggeredController.gamma_report`).
    """
    counts = controller.event_counts()
    audit = result.audit_min_distance
    out = {
        "variant": result.meta.get("variant"),
        "trigger": controller.trigger,
        "collision_time": controller.params.collision_time,
        "mapping": result.meta.get("mapping_name"),
        "steps": int(result.steps),
        "time": float(result.t[-1]),
        "converged": bool(result.converged),
        "collided": bool(result.collided),
        "n_collisions": len(result.collisions),
        "events_per_agent": [int(c) for c in counts],
        "events_total": int(counts.sum()),
        "events_mean": float(counts.mean()) if counts.size else 0.0,
        "distance_start": float(result.formation_error[0]),
        "distance_end": float(result.formation_error[-1]),
        "min_clearance": float(result.min_clearance),
        "min_clearance_audit": float(np.min(audit)) if audit.size else math.inf,
        "stuck_events": int(sum(r["stuck"] for r in controller.log.records)),
    }
    out.update(controller.gamma_report())
    return out


def compare_variants(
    problems: Iterable[Any],
    variants: Sequence[str] = tuple(VARIANTS),
    *,
    progress: bool = False,
    print_table: bool = True,
    keep_runs: bool = False,
    controller_options: dict | None = None,
) -> list[dict[str, Any]]:
    """Run every problem under every variant and tabulate (the Chapter 4 comparison).

    Parameters
    ----------
    problems : iterable of Problem or path
        ``event_triggered`` problems (e.g. ``problems/thesis/ch4-example1.toml``).
    variants : sequence of str
        Names of :data:`VARIANTS`.
    print_table : bool
        Print :func:`format_table` of the rows.
    keep_runs : bool
        Add ``"_result"`` and ``"_controller"`` to each row.
    controller_options : dict, optional
        Extra keywords of :class:`EventTriggeredController` for every run
        (e.g. ``{"stuck_draws": 8}``).

    Returns
    -------
    list of dict
        One row per (problem, variant): :func:`event_summary` plus
        ``problem`` and ``events_vs_time_triggered`` (this variant's mean
        events per agent over the time-triggered run's, when it ran).
    """
    rows = []
    for pr in problems:
        if isinstance(pr, (str, Path)):
            pr = load_problem(pr)
        block = []
        for v in variants:
            res, ctrl = run_variant(pr, v, progress=progress, controller_options=controller_options)
            row = {"problem": pr.name, **event_summary(res, ctrl)}
            row["variant"] = v
            if keep_runs:
                row["_result"], row["_controller"] = res, ctrl
            block.append(row)
        tt = next((r for r in block if r["variant"] == "time-triggered"), None)
        for r in block:
            r["time_triggered_events_mean"] = tt["events_mean"] if tt else None
            r["events_vs_time_triggered"] = (r["events_mean"] / tt["events_mean"]) if tt and tt["events_mean"] else None
        rows.extend(block)
    if print_table:
        print(format_table(rows))
    return rows


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """A plain-text table of :func:`compare_variants` rows."""
    head = ("problem", "variant", "events/agent", "vs time-trig.", "dist start", "dist end", "min clearance",
            "steps", "converged", "collisions", "gamma>bound")
    lines = []
    for r in rows:
        ev = r["events_per_agent"]
        ratio = r.get("events_vs_time_triggered")
        lines.append((
            str(r["problem"]), str(r["variant"]),
            f"{r['events_mean']:.1f} [{min(ev)}-{max(ev)}]" if ev else "-",
            f"{100 * ratio:.1f}%" if ratio is not None else "-",
            f"{r['distance_start']:.2f}", f"{r['distance_end']:.2e}", f"{r['min_clearance']:.3f}",
            str(r["steps"]), "yes" if r["converged"] else "no", str(r["n_collisions"]),
            f"{r['events_gamma_above_bound']}/{r['events']}",
        ))
    widths = [max(len(h), *(len(l[k]) for l in lines)) if lines else len(h) for k, h in enumerate(head)]
    fmt = "  ".join("{:<%d}" % w for w in widths)
    out = [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
    out += [fmt.format(*l) for l in lines]
    return "\n".join(out)


def run_problem(problem: Any, out_dir: str | Path, *, progress: bool = True, animate: bool = False,
                baseline: bool = True) -> dict:
    """Run an ``event_triggered`` problem and write its outputs (the runner of ``optformation run``).

    Runs the problem as written (:func:`run_variant`, variant ``"thesis"``)
    and, with ``baseline``, the time-triggered run with the same step, and
    writes into ``out_dir``: ``result.json`` (the simulation's summary plus
    :func:`event_summary` and the comparison with the time-triggered run),
    ``trajectory.npz``, ``events.npz`` (the event matrix, held controls,
    Timers and per-event records) and the figures of
    :func:`optformation.plotting.event_triggered.save_figures` (like thesis
    Figures 4.2-4.12).

    Returns
    -------
    dict
        The summary; ``"collided": True`` when the audit found a collision.
    """
    kind = getattr(problem, "kind", None)
    if kind != "event_triggered":
        raise ValidationError("problem.kind", kind, "must be 'event_triggered'")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result, ctrl = run_variant(problem, "thesis", progress=progress)
    ev = event_summary(result, ctrl)
    base = None
    if baseline:
        bres, bctrl = run_variant(problem, "time-triggered", progress=progress)
        base = event_summary(bres, bctrl)
        ev["time_triggered"] = {k: base[k] for k in ("steps", "converged", "collided", "events_per_agent",
                                                      "events_total", "events_mean", "distance_end", "min_clearance")}
        ev["communication_saved"] = (1.0 - ev["events_total"] / base["events_total"]) if base["events_total"] else None
    from .._io import figures_or_warn, writing_results

    summary = result.summary()
    summary.update({k: v for k, v in ev.items() if k in ("events_total", "events_mean", "distance_start",
                                                           "distance_end", "communication_saved", "stuck_events",
                                                           "gamma_bound_min", "events_gamma_above_bound")})
    summary["events_per_agent"] = ev["events_per_agent"]
    summary["event_triggered"] = ev
    summary["figures"] = []
    # the outcome first (before any write can fail), then the results, then the figures
    if result.collided:
        s, i, j, d = result.collisions[0]
        print(f"WARNING: COLLISION in {problem.name}: {len(result.collisions)} collision(s); first: agents "
              f"{i + 1} and {j + 1} during step {s} (distance {d:.3g})", file=sys.stderr)
    extra = {"figures": [], "event_triggered": ev}
    with writing_results(summary):
        result.save(out, extra=extra)
        save_event_log(ctrl, out / "events.npz")

    def _figures():
        from ..plotting.event_triggered import save_figures

        ref = getattr(getattr(problem, "reference", None), "distance", None)
        return save_figures(result, ctrl, out, title=getattr(problem, "title", "") or problem.name,
                            reference_distance=ref, baseline=(bres, bctrl) if baseline else None, animate=animate)

    figures = figures_or_warn(_figures)
    if figures:
        summary["figures"] = extra["figures"] = [p.name for p in figures]
        figures_or_warn(lambda: [result.save(out, extra=extra, trajectory=False)],
                        what="the figure list of result.json")
    return summary


def save_event_log(controller: EventTriggeredController, path: str | Path) -> Path:
    """Write the controller's :class:`EventLog` to ``path`` (``.npz``, atomically)."""
    log = controller.log
    recs = log.records
    keys = ("step", "agent", "theta", "stuck", "tau_col", "collision_distance", "partner", "t_dev", "timer", "q",
            "gamma_bound", "gamma_bound_exact")
    arrays = {
        "steps": np.asarray(log.steps, dtype=np.int64),
        "events": log.event_matrix(),
        "u": np.asarray(log.u, dtype=float),
        "timer": np.asarray(log.timer, dtype=float),
        "T_ref": np.asarray(controller.T_ref, dtype=float),
    }
    for k in keys:
        arrays["record_" + k] = np.asarray([r[k] for r in recs], dtype=float)
    from .._io import savez

    return savez(Path(path), **arrays)


def solve(problem: Any, *, progress: bool = False) -> dict:
    """Run an ``event_triggered`` problem as written, in memory; return the summary with :func:`event_summary`."""
    result, ctrl = run_variant(problem, "thesis", progress=progress)
    summary = result.summary()
    ev = event_summary(result, ctrl)
    summary.update({k: v for k, v in ev.items() if k not in summary})
    return summary
