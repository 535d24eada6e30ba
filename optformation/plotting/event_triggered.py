r"""Figures of the event-triggered control of thesis Chapter 4 (Figures 4.2-4.12).

=====================================  ==========================================================
function                               thesis figures
=====================================  ==========================================================
:func:`plot_trajectories`              4.2, 4.7 (trajectories; :math:`\triangle` initial
                                       positions, crosses the slots, agent numbers)
:func:`plot_distance_to_formation`     4.3, 4.8 (total distance to the mapped formation, 4.30;
                                       the thesis's read-off value as a dotted line)
:func:`plot_controls`                  4.4-4.5, 4.9-4.10 (:math:`u_x`, :math:`u_y` as steps, with
                                       each agent's event instants marked)
:func:`plot_min_distance`              4.6, 4.11 (exact distance of each agent to its nearest agent)
:func:`plot_headings`                  4.12 (heading angles)
:func:`plot_events`                    the event sequence of every agent (raster), the Timers and
                                       Theorem 2's bound (4.28) at each event
:func:`plot_collision_distance`        the collision distance (4.10) at the events
:func:`plot_comparison`                distance to formation and events per agent of several runs
=====================================  ==========================================================

Inputs are a :class:`~optformation.simulation.SimulationResult` and the
:class:`~optformation.control.event_triggered.EventTriggeredController` that
ran it (its ``log`` has the event sequences).  Agents are numbered from 1.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import agent_color, plt, save
from . import formation as _fm

__all__ = [
    "plot_trajectories",
    "plot_distance_to_formation",
    "plot_controls",
    "plot_min_distance",
    "plot_headings",
    "plot_events",
    "plot_collision_distance",
    "plot_comparison",
    "save_figures",
    "save_comparison_figures",
]


def _axes(ax, title: str, figsize=(6.8, 4.4)):
    if ax is not None:
        if title:
            ax.set_title(title)
        return ax.figure, ax
    fig, ax = plt.subplots(figsize=figsize)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    return fig, ax


def _legend(ax, n: int):
    if n <= 20:
        ax.legend(fontsize=7, ncol=2, loc="best")


def plot_trajectories(result, *, title: str = "Trajectories", ax=None):
    """Figures 4.2 / 4.7: paths, ellipses at start (dashed) and end, initial positions, slots."""
    fig = _fm.plot_trajectories(result, title=title, ax=ax)
    axx = fig.axes[0]
    F = result.formation
    for s in range(F.shape[0]):  # slot numbers in black, as in the thesis
        axx.annotate(str(s + 1), F[s], xytext=(-10, -10), textcoords="offset points", fontsize=7, color="k")
    return fig


def plot_distance_to_formation(result, *, reference: float | None = None, title: str = "Distance to reach the desired formation",
                               log: bool = False, ax=None, label: str | None = None):
    r"""Figures 4.3 / 4.8: :math:`L(t) = \sum_i |f_i^{F^s} - p_i^c|` (4.30) over time."""
    fig, ax = _axes(ax, title)
    ax.plot(result.t, result.formation_error, linewidth=1.4, label=label or "L(t)")
    if reference is not None:
        ax.axhline(float(reference), color="k", linestyle=":", linewidth=1.0,
                   label=f"thesis, initial (read off): about {float(reference):g}")
    ax.set_xlabel("t")
    ax.set_ylabel("sum of distances to the mapped slots")
    if log:
        ax.set_yscale("log")
    ax.legend(fontsize=8)
    return fig


def plot_controls(result, controller, component: str = "x", *, title: str | None = None, ax=None, markers: bool = True):
    r"""Figures 4.4-4.5 / 4.9-4.10: :math:`u_x` or :math:`u_y` of each agent as a step
    function, with each agent's event instants marked (dots)."""
    from ..errors import ValidationError

    if component not in ("x", "y"):
        raise ValidationError("component", component, "must be 'x' or 'y'")
    c = 0 if component == "x" else 1
    fig, ax = _axes(ax, title if title is not None else f"Control signal u_{component} (dots: events)")
    S = result.steps
    t = result.t[:S]
    u = result.controls[:, :, c]
    E = controller.log.event_matrix()
    steps = np.asarray(controller.log.steps)
    for i in range(result.n):
        col = agent_color(i)
        ax.step(np.append(t, result.t[S]), np.append(u[:, i], u[-1, i] if S else np.nan), where="post",
                color=col, linewidth=0.9, label=f"agent {i + 1}")
        if markers and E.size:
            ks = steps[E[:, i]]
            ks = ks[ks < S]
            ax.plot(result.t[ks], u[ks, i], "o", color=col, markersize=2.5)
    ax.set_xlabel("t")
    ax.set_ylabel(f"u_{component}")
    _legend(ax, result.n)
    return fig


def plot_min_distance(result, *, title: str = "Minimum distance to the other agents", ax=None):
    """Figures 4.6 / 4.11: exact distance of each agent to its nearest agent (the audit's records)."""
    return _fm.plot_min_distance(result, title=title, ax=ax)


def plot_headings(result, *, title: str = "Heading angles", ax=None):
    """Figure 4.12: heading of each agent, degrees."""
    return _fm.plot_headings(result, title=title, ax=ax)


def plot_events(result, controller, *, title: str = "Event instants, Timers and Theorem 2"):
    r"""Each agent's event instants (top), its Timer against :math:`T_i^{ref}`
    (middle) and the bound (4.28) of Theorem 2 at each event against the
    :math:`\gamma` used (bottom)."""
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(6.8, 8.0), sharex=True)
    log = controller.log
    E = log.event_matrix()
    steps = np.asarray(log.steps)
    dt = float(result.dt)
    n = result.n
    counts = E.sum(axis=0) if E.size else np.zeros(n, int)
    for i in range(n):
        ks = steps[E[:, i]] if E.size else np.zeros(0)
        a1.vlines(ks * dt, i + 0.6, i + 1.4, color=agent_color(i), linewidth=0.8)
    a1.set_yticks(np.arange(1, n + 1))
    a1.set_yticklabels([f"{i + 1} ({counts[i]})" for i in range(n)], fontsize=7)
    a1.set_ylabel("agent (events)")
    a1.set_title(title)
    a1.grid(True, alpha=0.3)
    if log.timer:
        T = np.asarray(log.timer, dtype=float)
        T = np.where(np.isfinite(T), T, np.nan)
        for i in range(n):
            a2.plot(steps * dt, T[:, i], color=agent_color(i), linewidth=0.8)
            a2.axhline(controller.T_ref[i], color=agent_color(i), linestyle=":", linewidth=0.6)
    a2.set_ylabel("Timer (dotted: T_ref)")
    a2.grid(True, alpha=0.3)
    recs = log.records
    if recs:
        t = np.array([r["t"] for r in recs])
        g = np.array([r["gamma_bound"] for r in recs], dtype=float)
        ag = np.array([r["agent"] for r in recs])
        for i in range(n):
            m = (ag == i) & np.isfinite(g)
            a3.plot(t[m], g[m], ".", color=agent_color(i), markersize=3)
        a3.axhline(controller.params.gamma, color="k", linewidth=1.0, label=f"gamma = {controller.params.gamma:g}")
        a3.set_yscale("log")
        a3.legend(fontsize=7)
    a3.set_xlabel("t")
    a3.set_ylabel("bound (4.28) at events")
    a3.grid(True, alpha=0.3)
    return fig


def plot_collision_distance(result, controller, *, title: str = "Collision distance (4.10) at the events"):
    """The collision distance of each agent's nearest threat along the relative velocity, at its events
    (finite values only: an event with no collision before the deviation time has none)."""
    fig, ax = _axes(ax=None, title=title)
    recs = controller.log.records
    t = np.array([r["t"] for r in recs])
    d = np.array([r["collision_distance"] for r in recs], dtype=float)
    ag = np.array([r["agent"] for r in recs])
    for i in range(result.n):
        m = (ag == i) & np.isfinite(d)
        if m.any():
            ax.plot(t[m], d[m], "o-", color=agent_color(i), markersize=2.5, linewidth=0.7, label=f"agent {i + 1}")
    ax.set_xlabel("t")
    ax.set_ylabel("collision distance")
    _legend(ax, result.n)
    return fig


def plot_comparison(runs: Sequence[tuple[str, Any, Any]], *, title: str = "", reference: float | None = None):
    """Distance to formation over time (log scale) and events per agent for several runs.

    ``runs`` is a sequence of ``(label, result, controller)``.
    """
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.0, 4.2))
    for k, (label, res, ctrl) in enumerate(runs):
        if res.collided:
            label = f"{label} ({len(res.collisions)} colliding steps)"
        a1.plot(res.t, np.maximum(res.formation_error, 1e-12), linewidth=1.2, label=label, color=f"C{k}")
    if reference is not None:
        a1.axhline(float(reference), color="k", linestyle=":", linewidth=1.0, label=f"thesis initial ~{float(reference):g}")
    a1.set_yscale("log")
    a1.set_xlabel("t")
    a1.set_ylabel("sum of distances to the mapped slots")
    a1.grid(True, alpha=0.3)
    a1.legend(fontsize=7)
    a1.set_title(("Distance to formation" + (f": {title}" if title else "")))
    width = 0.8 / max(1, len(runs))
    n = runs[0][1].n if runs else 0
    x = np.arange(1, n + 1)
    for k, (label, res, ctrl) in enumerate(runs):
        counts = ctrl.event_counts()
        a2.bar(x + (k - (len(runs) - 1) / 2) * width, counts, width=width, label=label, color=f"C{k}")
    a2.set_yscale("log")
    a2.set_xlabel("agent")
    a2.set_ylabel("events (control updates)")
    a2.set_xticks(x)
    a2.grid(True, alpha=0.3, axis="y")
    a2.legend(fontsize=7)
    a2.set_title("Events per agent")
    fig.tight_layout()
    return fig


def save_figures(result, controller, out_dir: str | Path, *, title: str = "", reference_distance: float | None = None,
                 baseline: tuple | None = None, animate: bool = False, prefix: str = "") -> list[Path]:
    """Write the Chapter 4 figures of one run into ``out_dir``; return their paths.

    Files: ``trajectories.png`` (4.2/4.7), ``distance_to_formation.png``
    (4.3/4.8), ``controls_x.png``, ``controls_y.png`` (4.4-4.5/4.9-4.10),
    ``min_distance.png`` (4.6/4.11), ``headings.png`` (4.12),
    ``events.png``, ``collision_distance.png``; with ``baseline = (result, controller)`` of the
    time-triggered run, ``comparison.png``; with ``animate``,
    ``animation.gif``.
    """
    out = Path(out_dir)
    suffix = f": {title}" if title else ""
    paths = [
        save(plot_trajectories(result, title="Trajectories" + suffix), out / f"{prefix}trajectories.png"),
        save(plot_distance_to_formation(result, reference=reference_distance), out / f"{prefix}distance_to_formation.png"),
    ]
    if result.steps > 0:
        paths.append(save(plot_controls(result, controller, "x"), out / f"{prefix}controls_x.png"))
        paths.append(save(plot_controls(result, controller, "y"), out / f"{prefix}controls_y.png"))
    paths.append(save(plot_min_distance(result), out / f"{prefix}min_distance.png"))
    paths.append(save(plot_headings(result), out / f"{prefix}headings.png"))
    paths.append(save(plot_events(result, controller), out / f"{prefix}events.png"))
    paths.append(save(plot_collision_distance(result, controller), out / f"{prefix}collision_distance.png"))
    if baseline is not None:
        runs = [("event-triggered", result, controller), ("time-triggered", baseline[0], baseline[1])]
        paths.append(save(plot_comparison(runs, title=title, reference=reference_distance), out / f"{prefix}comparison.png"))
    if animate:
        paths.append(_fm.animate(result, out / f"{prefix}animation.gif"))
    return paths


def save_comparison_figures(rows: Sequence[dict], out_dir: str | Path, *, reference: dict | None = None) -> list[Path]:
    """``comparison_<problem>.png`` for :func:`~optformation.control.event_triggered.compare_variants`
    rows kept with ``keep_runs=True``; ``reference`` maps a problem name to the thesis's distance."""
    out = Path(out_dir)
    paths = []
    for name in dict.fromkeys(r["problem"] for r in rows):
        runs = [(r["variant"], r["_result"], r["_controller"]) for r in rows if r["problem"] == name and "_result" in r]
        if runs:
            ref = (reference or {}).get(name)
            paths.append(save(plot_comparison(runs, title=name, reference=ref), out / f"comparison_{name}.png"))
    return paths
