r"""The figure of the mapping comparison (:func:`optformation.mapping_compare.compare_mapping`).

:func:`plot_mapping_gap` draws four panels of a
:class:`~optformation.mapping_compare.MappingComparison`:

(a) the optimality gap :math:`100\,(L_{mapper}/L_{exact} - 1)` in per cent
    against the number of agents :math:`n`, one colour, marker and line
    style per heuristic (random mapping, Algorithm 4; adaptive, Section 3.4;
    Chapter 5 random, Section 5.2; nearest, Algorithm 8) at one
    :math:`\eta`, the mean over the instances with the range (min to max)
    as error bars, on a log axis (a run that found the optimum, gap 0,
    cannot sit on it: such means are drawn as open triangles on the bottom
    edge and say so in the legend);
(b) the wall time of one mapper run against :math:`n`, the **median** over
    the instances with the range as error bars (few instances make the
    mean noisy), the exact assignment included;
(c) the mapping rounds until ``patience`` rounds without improvement (ours:
    mapping rounds on a fixed instance): Algorithm 4's against :math:`\eta`,
    one line per :math:`n`, or, when one :math:`\eta` was run, every
    heuristic's against :math:`n`;
(d) **the thesis's** Table 2.1 on its own panel: control rounds of a whole
    formation simulation with five agents until the formation is
    established, and its time, on the thesis's machine; not comparable with
    (c), which is why it is not on (c)'s axis.

References
----------
M. Okabe and K. Ito, "Color Universal Design", 2008 (the palette, via
:mod:`optformation.plotting.style`).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from . import save
from .style import SERIES_COLORS, figure_legend, log_scale, new_figure, panel_title, series_style, styled

__all__ = ["plot_mapping_gap", "HEURISTIC_ORDER"]

#: the heuristics in the order (and so the colours and markers) of every panel
HEURISTIC_ORDER = ("random", "adaptive", "ch5-random", "nearest", "exact")


def _style(mapper: str) -> dict:
    k = HEURISTIC_ORDER.index(mapper) if mapper in HEURISTIC_ORDER else len(HEURISTIC_ORDER)
    st = series_style(k)
    if mapper == "exact":
        st = {"color": SERIES_COLORS[6], "marker": "*", "linestyle": "-"}
    return st


def _records(result, mapper: str, eta, key: str) -> dict[int, list[float]]:
    out: dict[int, list[float]] = {}
    for r in result.records:
        if r["mapper"] == mapper and r["eta"] == eta:
            out.setdefault(int(r["n"]), []).append(float(r[key]))
    return out


@styled
def plot_mapping_gap(result: Any, path: str | os.PathLike | None = None, *, eta_ref: int | None = None):
    """The mapping comparison in four panels (module docstring); saved to ``path`` when given.

    Parameters
    ----------
    result : MappingComparison
    path : str or PathLike, optional
    eta_ref : int, optional
        The :math:`\\eta` of the heuristics in (a) and (b) (default 5 when run,
        else the largest positive one).

    Returns
    -------
    matplotlib Figure
        Returned also when saved (then closed for pyplot, still inspectable).
    """
    from matplotlib.lines import Line2D
    from matplotlib.transforms import blended_transform_factory

    from ..errors import ValidationError
    from ..mapping_compare import _ETA_FREE, LABELS, THESIS_TABLE_2_1, MappingComparison

    if not isinstance(result, MappingComparison):
        raise ValidationError("result", result, "must be a MappingComparison")
    etas = result.settings["etas"]
    pos = [e for e in etas if e >= 1]
    if eta_ref is None:
        eta_ref = 5 if 5 in pos else (max(pos) if pos else (etas[0] if etas else None))
    fig, axes = new_figure("double", 0.72, nrows=2, ncols=2)
    ax_gap, ax_time, ax_rounds, ax_thesis = axes.ravel()
    mappers = [m for m in HEURISTIC_ORDER if any(r["mapper"] == m for r in result.rows)]
    handles: list = []
    zero_seen = any_positive = False
    tr = blended_transform_factory(ax_gap.transData, ax_gap.transAxes)
    for mapper in mappers:
        eta = None if mapper in _ETA_FREE else eta_ref
        label = LABELS[mapper] + ("" if eta is None else f", $\\eta$ = {eta}")
        st = _style(mapper)
        # (b) time: median and range over the instances
        times = _records(result, mapper, eta, "time_s")
        ns = sorted(times)
        if ns:
            med = np.array([np.median(times[n]) for n in ns]) * 1e3
            lo = med - np.array([min(times[n]) for n in ns]) * 1e3
            hi = np.array([max(times[n]) for n in ns]) * 1e3 - med
            cont = ax_time.errorbar(ns, med, yerr=[lo, hi], capsize=2, linewidth=1.1, markersize=4, label=label,
                                    **st)
        if mapper == "exact":
            if ns:
                handles.append(Line2D([], [], linewidth=1.1, markersize=4, label=label, **st))
            continue
        # (a) gap: mean and range over the instances, in per cent
        gaps = _records(result, mapper, eta, "gap")
        ns = sorted(gaps)
        if not ns:
            continue
        mean = np.array([np.mean(gaps[n]) for n in ns]) * 100.0
        gmin = np.array([min(gaps[n]) for n in ns]) * 100.0
        gmax = np.array([max(gaps[n]) for n in ns]) * 100.0
        ok = mean > 0
        x = np.asarray(ns, dtype=float)
        if ok.any():
            any_positive = True
            low = np.where(gmin[ok] > 0, mean[ok] - gmin[ok], 0.0)
            (line,) = ax_gap.plot(x[ok], mean[ok], linewidth=1.1, markersize=4, label=label, **st)
            ax_gap.errorbar(x[ok], mean[ok], yerr=[low, gmax[ok] - mean[ok]], fmt="none", ecolor=st["color"],
                            elinewidth=0.8, capsize=2)
        else:
            line = Line2D([], [], linewidth=1.1, markersize=4, label=label, **st)
        handles.append(line)
        if (~ok).any():
            zero_seen = True
            ax_gap.plot(x[~ok], np.full((~ok).sum(), 0.02), marker="v", markersize=5, linestyle="none",
                        markerfacecolor="none", markeredgecolor=st["color"], transform=tr, clip_on=False)
    if zero_seen:
        handles.append(Line2D([], [], marker="v", markersize=5, linestyle="none", markerfacecolor="none",
                              markeredgecolor="0.3", label="gap 0 (optimal), bottom edge"))
    log_scale(ax_gap, "x")
    if any_positive:
        log_scale(ax_gap, "y")
    ax_gap.set_xlabel("agents $n$")
    ax_gap.set_ylabel("optimality gap (%)")
    panel_title(ax_gap, "a", f"gap to the exact assignment, cost = {result.settings['cost']}")
    log_scale(ax_time, "x")
    log_scale(ax_time, "y")
    ax_time.set_xlabel("agents $n$")
    ax_time.set_ylabel("wall time per run (ms)")
    panel_title(ax_time, "b", f"time: median of {result.settings['seeds']} instances (bars: range)")

    ns_all = result.settings["ns"]
    eta_values = sorted({r["eta"] for r in result.rows if r["mapper"] == "random"})
    if len(eta_values) > 1:  # Alg. 4's rounds against eta, one line per n
        from matplotlib import colormaps

        seq = colormaps["cividis"]  # sequential and colour-blind safe: n is ordered, not a category
        for i, n in enumerate(ns_all):
            pts = sorted((r["eta"], r["rounds_mean"]) for r in result.rows if r["mapper"] == "random" and r["n"] == n)
            if pts:
                ax_rounds.plot([p[0] for p in pts], [p[1] for p in pts], linewidth=1.0, markersize=3.5,
                               label=f"$n$ = {n}", color=seq(0.9 * i / max(len(ns_all) - 1, 1)), marker="o")
        ax_rounds.set_xlabel(r"$\eta$ (random mappings per round)")
        if ax_rounds.lines:
            ax_rounds.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, title="ours")
        panel_title(ax_rounds, "c", "ours: Alg. 4, rounds on one instance")
    else:  # one eta: every heuristic's rounds against n, in the heuristics' styles
        for mapper in mappers:
            if mapper == "exact":
                continue
            eta = None if mapper in _ETA_FREE else eta_ref
            pts = sorted((r["n"], r["rounds_mean"]) for r in result.rows if r["mapper"] == mapper and r["eta"] == eta)
            if pts:
                ax_rounds.plot([p[0] for p in pts], [p[1] for p in pts], linewidth=1.0, markersize=4, **_style(mapper))
        log_scale(ax_rounds, "x")
        ax_rounds.set_xlabel("agents $n$")
        panel_title(ax_rounds, "c", "ours: rounds on one instance")
    if ax_rounds.lines:
        log_scale(ax_rounds, "y")
    ax_rounds.set_ylabel(f"mapping rounds (to {result.settings['patience']} without gain)")

    th = sorted(THESIS_TABLE_2_1.items())
    ex = [e for e, _ in th]
    ax_thesis.plot(ex, [v[0] for _, v in th], color="k", marker="x", linestyle="--", markersize=6,
                   label="thesis, Table 2.1")
    for e, (rounds, secs) in th:
        ax_thesis.annotate(f"{secs:.0f} s", (e, rounds), xytext=(4, 4), textcoords="offset points", fontsize=6.5,
                           color="0.3")
    ax_thesis.set_xlabel(r"$\eta$ (random mappings per round)")
    ax_thesis.set_ylabel("control rounds of the whole simulation")
    ax_thesis.set_ylim(bottom=0)
    panel_title(ax_thesis, "d", "the thesis's Table 2.1 ($n$ = 5; its times)")
    figure_legend(fig, handles, ncol=min(len(handles), 3))
    if path is not None:
        save(fig, path)
    return fig
