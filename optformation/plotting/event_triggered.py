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
ran it (its ``log`` has the event sequences).  Agents are numbered from 1;
slots are labelled :math:`f_s`.  The house style of
:mod:`optformation.plotting.style` applies (labelled axes, colour-blind-safe
colours, legends outside the data on the figures written to files).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import plt, save
from . import formation as _fm
from .marks import place_labels
from .style import (LENGTH_UNIT, SERIES_COLORS, agent_color, figure_legend, log_scale, new_figure, panel_title,
                    series_style, styled, tex, time_label)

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


def _axes(ax, title: str, aspect: float = 0.68):
    """(figure, axes, owned)."""
    return _fm._axes(ax, title, equal=False, aspect=aspect)


@styled
def plot_trajectories(result, *, title: str = "Trajectories", ax=None, legend="auto"):
    """Figures 4.2 / 4.7: paths, initial poses (dashed) and final poses (filled), slots labelled :math:`f_s`."""
    fig = _fm.plot_trajectories(result, title=title, ax=ax, legend=legend)
    axx = ax if ax is not None else fig.axes[0]
    F = result.formation
    if F.shape[0] <= _fm.LABEL_LIMIT:
        avoid = np.concatenate([result.positions[0], result.positions[-1], F])
        place_labels(axx, [f"$f_{{{s + 1}}}$" for s in range(F.shape[0])], points=F, colors=["0.35"] * F.shape[0],
                     avoid=avoid, avoid_artists=list(axx.texts), fontweight="normal", fontsize=6.5)
    return fig


@styled
def plot_distance_to_formation(result, *, reference: float | None = None, title: str = "Distance to reach the desired formation",
                               log: bool = True, ax=None, label: str | None = None, legend="auto"):
    r"""Figures 4.3 / 4.8: :math:`L(t) = \sum_i |f_i^{F^s} - p_i^c|` (4.30) over time, on a log scale by default;
    the thesis's read-off initial value (``reference``) as a dotted line."""
    fig, ax, owned = _axes(ax, title)
    y = np.asarray(result.formation_error, dtype=float)
    ax.plot(result.t, np.where(y > 0, y, np.nan) if log else y, linewidth=1.3, color=SERIES_COLORS[0],
            label=label or "$L(t)$, this run")
    if reference is not None:
        ax.axhline(float(reference), color="k", linestyle=":", linewidth=1.0,
                   label=f"thesis, initial $L$ (read off): about {float(reference):g}")
    time_label(ax)
    ax.set_ylabel(f"sum of distances to the slots ({LENGTH_UNIT})")
    if log and np.isfinite(np.where(y > 0, y, np.nan)).any():
        log_scale(ax)
    _fm._legend(ax, owned, legend, ncol=1)
    return fig


@styled
def plot_controls(result, controller, component: str = "x", *, title: str | None = None, ax=None, markers: bool = True,
                  legend="auto"):
    r"""Figures 4.4-4.5 / 4.9-4.10: :math:`u_x` or :math:`u_y` of each agent as a step
    function, with each agent's event instants marked (dots)."""
    from matplotlib.lines import Line2D

    from ..errors import ValidationError

    if component not in ("x", "y"):
        raise ValidationError("component", component, "must be 'x' or 'y'")
    c = 0 if component == "x" else 1
    fig, ax, owned = _axes(ax, title if title is not None else f"Control signal $u_{component}$ (dots: events)")
    S = result.steps
    t = result.t[:S]
    u = result.controls[:, :, c]
    E = controller.log.event_matrix()
    steps = np.asarray(controller.log.steps)
    for i in range(result.n):
        col = agent_color(i)
        ax.step(np.append(t, result.t[S]), np.append(u[:, i], u[-1, i] if S else np.nan), where="post",
                color=col, linewidth=0.8, label=f"{i + 1}")
        if markers and E.size:
            ks = steps[E[:, i]]
            ks = ks[ks < S]
            ax.plot(result.t[ks], u[ks, i], "o", color=col, markersize=2.2, label="_nolegend_")
    time_label(ax)
    ax.set_ylabel(f"$u_{component}$ ({LENGTH_UNIT} per time unit)")
    extra = [Line2D([], [], color="0.3", marker="o", markersize=2.5, linestyle="none", label="event")] if markers else []
    _fm._agent_legend(ax, result.n, owned, legend, extra=extra)
    return fig


@styled
def plot_min_distance(result, *, title: str = "Minimum distance to the other agents", ax=None, legend="auto"):
    """Figures 4.6 / 4.11: exact distance of each agent to its nearest agent (the audit's records)."""
    return _fm.plot_min_distance(result, title=title, ax=ax, legend=legend)


@styled
def plot_headings(result, *, title: str = "Heading angles", ax=None, legend="auto"):
    """Figure 4.12: heading of each agent, degrees."""
    return _fm.plot_headings(result, title=title, ax=ax, legend=legend)


@styled
def plot_events(result, controller, *, title: str = "Event instants, Timers and Theorem 2"):
    r"""Each agent's event instants (a), its Timer against :math:`T_i^{ref}`
    (b) and the bound (4.28) of Theorem 2 at each event against the
    :math:`\gamma` used (c)."""
    fig, (a1, a2, a3) = new_figure("single", 1.55, nrows=3, sharex=True)
    log = controller.log
    E = log.event_matrix()
    steps = np.asarray(log.steps)
    dt = float(result.dt)
    n = result.n
    counts = E.sum(axis=0) if E.size else np.zeros(n, int)
    for i in range(n):
        ks = steps[E[:, i]] if E.size else np.zeros(0)
        a1.vlines(ks * dt, i + 0.6, i + 1.4, color=agent_color(i), linewidth=0.7)
    a1.set_yticks(np.arange(1, n + 1))
    a1.set_yticklabels([f"{i + 1} ({counts[i]})" for i in range(n)], fontsize=6)
    a1.set_ylabel("agent (events)")
    panel_title(a1, "a", "event instants")
    fig.suptitle(tex(title))
    if log.timer:
        T = np.asarray(log.timer, dtype=float)
        T = np.where(np.isfinite(T), T, np.nan)
        for i in range(n):
            a2.plot(steps * dt, T[:, i], color=agent_color(i), linewidth=0.7)
            a2.axhline(controller.T_ref[i], color=agent_color(i), linestyle=":", linewidth=0.6)
    a2.set_ylabel("Timer (time units)")
    panel_title(a2, "b", r"Timers (dotted: $T_i^{ref}$)")
    recs = log.records
    if recs:
        t = np.array([r["t"] for r in recs])
        g = np.array([r["gamma_bound"] for r in recs], dtype=float)
        ag = np.array([r["agent"] for r in recs])
        for i in range(n):
            m = (ag == i) & np.isfinite(g)
            a3.plot(t[m], g[m], ".", color=agent_color(i), markersize=2.5)
        a3.axhline(controller.params.gamma, color="k", linewidth=1.0, label=rf"$\gamma$ = {controller.params.gamma:g}")
        if np.isfinite(g).any() and (g[np.isfinite(g)] > 0).any():
            log_scale(a3)
        a3.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    time_label(a3)
    a3.set_ylabel("bound (4.28)")
    panel_title(a3, "c", "Theorem 2's bound at the events")
    return fig


@styled
def plot_collision_distance(result, controller, *, title: str = "Collision distance (4.10) at the events", legend="auto"):
    """The collision distance of each agent's nearest threat along the relative velocity, at its events
    (finite values only: an event with no collision before the deviation time has none)."""
    fig, ax, owned = _axes(None, title)
    recs = controller.log.records
    t = np.array([r["t"] for r in recs])
    d = np.array([r["collision_distance"] for r in recs], dtype=float)
    ag = np.array([r["agent"] for r in recs])
    for i in range(result.n):
        m = (ag == i) & np.isfinite(d)
        if m.any():
            ax.plot(t[m], d[m], "o-", color=agent_color(i), markersize=2.2, linewidth=0.6, label=f"{i + 1}")
    time_label(ax)
    ax.set_ylabel(f"collision distance ({LENGTH_UNIT})")
    _fm._agent_legend(ax, result.n, owned, legend)
    return fig


@styled
def plot_comparison(runs: Sequence[tuple[str, Any, Any]], *, title: str = "", reference: float | None = None):
    """(a) Distance to formation over time (log scale) and (b) events per agent of several runs, one legend below.

    ``runs`` is a sequence of ``(label, result, controller)``.
    """
    fig, (a1, a2) = new_figure("double", 0.4, ncols=2)
    handles = []
    for k, (label, res, ctrl) in enumerate(runs):
        if res.collided:
            label = f"{label} ({len(res.collisions)} colliding steps)"
        st = series_style(k)
        (h,) = a1.plot(res.t, np.maximum(res.formation_error, 1e-12), linewidth=1.2, color=st["color"],
                       linestyle=st["linestyle"], label=label)
        handles.append(h)
    if reference is not None:
        handles.append(a1.axhline(float(reference), color="k", linestyle=":", linewidth=1.0,
                                  label=f"thesis, initial (read off): about {float(reference):g}"))
    log_scale(a1)
    time_label(a1)
    a1.set_ylabel(f"sum of distances to the slots ({LENGTH_UNIT})")
    panel_title(a1, "a", "distance to the formation")
    width = 0.8 / max(1, len(runs))
    n = runs[0][1].n if runs else 0
    x = np.arange(1, n + 1)
    for k, (label, res, ctrl) in enumerate(runs):
        counts = ctrl.event_counts()
        a2.bar(x + (k - (len(runs) - 1) / 2) * width, counts, width=width, color=series_style(k)["color"],
               label=label)
    if runs and any(np.asarray(r[2].event_counts()).max(initial=0) > 0 for r in runs):
        log_scale(a2)
    a2.set_xlabel("agent")
    a2.set_ylabel("events (control updates)")
    a2.set_xticks(x)
    a2.grid(False, axis="x")
    panel_title(a2, "b", "events per agent")
    if title:
        fig.suptitle(tex(title))
    figure_legend(fig, handles, ncol=min(len(handles), 4))
    return fig


def save_figures(result, controller, out_dir: str | Path, *, title: str = "", reference_distance: float | None = None,
                 baseline: tuple | None = None, animate: bool = False, prefix: str = "",
                 mp4: bool | None = None) -> list[Path]:
    """Write the Chapter 4 figures of one run into ``out_dir``; return their paths.

    Files: ``trajectories.png`` (4.2/4.7), ``distance_to_formation.png``
    (4.3/4.8), ``controls_x.png``, ``controls_y.png`` (4.4-4.5/4.9-4.10),
    ``min_distance.png`` (4.6/4.11), ``headings.png`` (4.12),
    ``events.png``, ``collision_distance.png``; with ``baseline = (result, controller)`` of the
    time-triggered run, ``comparison.png``; with ``animate``,
    ``animation.gif`` and, when ffmpeg is present (``mp4=None``), ``animation.mp4``.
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
        paths += _fm.save_animation(result, out / f"{prefix}animation.gif", mp4=mp4, title=title)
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
