r"""Thesis-style figures of Chapter 5 (Figures 5.1-5.12).

The predefined formations :math:`F^s` are hollow markers, one shape per
formation (never an agent's colour), labelled with their probability
:math:`q^s` when given; the current positions :math:`P` are hollow
triangles (with the agents' outlines, dashed, when shaped); the special
formation is the agents themselves: filled ellipses (shaped agents) or
filled discs (point agents) in the agent colours, numbered without covering a
marker.  Each panel states its costs: the expected total moving distance
:math:`\mathbb{E}[\sum_j |p_j - f^s_{\sigma^s(j)}|] = \sum_s q^s \sum_j |\cdot|`
and the expected bottleneck cost (eq. 5.9 and its bottleneck variant,
:func:`~optformation.reconfiguration.expected_cost`, exact assignments), and
for shaped agents the minimum exact clearance
(:func:`~optformation.reconfiguration.min_clearance`).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from . import plt
from .marks import draw_agents, place_labels
from .style import (FORMATION_MARKERS, agent_color, figure_legend, new_figure, styled, tex, wrap, xy_labels)

__all__ = ["plot_special_formation", "plot_comparison", "panel_costs", "format_costs"]

#: markers of the extra position sets (e.g. the thesis's printed positions)
_EXTRA_MARKERS = ("X", "P", "d", "*")


def _formation_label(names, s: int, probabilities) -> str:
    nm = names[s] if names is not None else f"F{s + 1}"
    lab = f"$F^{{{nm[1:]}}}$" if nm[:1] == "F" and nm[1:].isdigit() else nm
    if probabilities is not None:
        lab += f" ($q$ = {float(probabilities[s]):g})"
    return lab


def panel_costs(positions, formations, probabilities, *, a=None, b=None, headings=None) -> dict:
    """The costs a special-formation panel states: expected ``sum`` and ``bottleneck`` (exact assignments) and,
    for shaped agents, the exact ``min_clearance``."""
    from ..reconfiguration import expected_cost, min_clearance

    X = np.asarray(positions, dtype=float)
    out = {
        "sum": float(expected_cost(X, formations, probabilities, objective="sum")),
        "bottleneck": float(expected_cost(X, formations, probabilities, objective="bottleneck")),
    }
    if a is not None:
        from ..geometry import EllipseArray

        bb = a if b is None else b
        h = np.zeros(X.shape[0]) if headings is None else np.asarray(headings, dtype=float)
        out["min_clearance"] = float(min_clearance(EllipseArray(X, a, bb, h)))
    return out


def format_costs(costs: dict) -> str:
    """``E[sum] = 123.4, E[max] = 45.6`` and, on a second line, ``min clearance = 0.200``.

    ``E[max]`` is the expected bottleneck cost (the longest single move); the
    old keys ``makespan`` and ``clearance`` are read too.
    """
    names = {"sum": "E[sum]", "sumsq": "E[sum sq.]", "bottleneck": "E[max]", "makespan": "E[max]",
             "min_clearance": "min clearance", "clearance": "min clearance"}
    first, second = [], []
    for k, v in costs.items():
        if v is None:
            continue
        v = float(v)
        if k in ("clearance", "min_clearance"):
            second.append(f"{names[k]} = {v:.3f}")
        else:
            first.append(f"{names.get(k, k)} = {v:.4g}")
    return "\n".join(x for x in (", ".join(first), ", ".join(second)) if x)


@styled
def plot_special_formation(
    formations: Sequence[Any],
    current: Any,
    special: Any,
    *,
    a: Any = None,
    b: Any = None,
    headings: Any = None,
    current_headings: Any = None,
    names: Sequence[str] | None = None,
    title: str = "",
    ax=None,
    label: str = "special formation",
    extra: dict | None = None,
    probabilities: Any = None,
    costs: dict | None = None,
    legend="auto",
    numbers: bool = True,
):
    r"""One figure like the thesis's Figures 5.1-5.12, with its costs in the title.

    Parameters
    ----------
    formations : sequence of (N, 2) arrays
        Hollow markers, one shape per formation.
    current : (N, 2) array
        Current positions (hollow triangles).
    special : (N, 2) array
        The special formation (the agents: filled ellipses with ``a``/``b``,
        else filled discs).
    a, b, headings : arrays, optional
        Semi-axes and headings of shaped agents (``a == b``: circles).
    current_headings : array, optional
        Headings at the current positions (default ``headings``).
    names : sequence of str, optional
        Formation labels (default ``F1 ... Fq``, drawn :math:`F^1 \dots F^q`).
    title : str
        The thesis's notation (``F^2``, ``P_1(e)``) is written as math.
    ax : matplotlib Axes, optional
        Draw on it instead of a new figure (the legend then goes inside).
    label : str
        Legend label of the special formation.
    extra : dict, optional
        ``{label: (N, 2) positions}`` drawn with other markers (e.g. the
        thesis's printed positions), dashed ellipses when shaped.
    probabilities : (q,) array, optional
        :math:`q^s`: shown in the legend and, with ``costs`` None, used to
        compute the costs written under the title (:func:`panel_costs`).
    costs : dict, optional
        ``{"sum": ..., "bottleneck": ..., "min_clearance": ...}`` to write instead.
    legend : "auto", "outside", "inside" or False
    numbers : bool
        Number the agents (1-based).

    Returns
    -------
    matplotlib Figure
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from ..geometry import EllipseArray

    owned = ax is None
    if owned:
        fig, ax = new_figure("single", 1.0, equal=True)
    else:
        fig = ax.figure
        ax.set_aspect("equal", adjustable="datalim")
    current = np.asarray(current, dtype=float)
    special = np.asarray(special, dtype=float)
    n = current.shape[0]
    handles = []
    form_pts = []
    for s, F in enumerate(formations):
        F = np.asarray(F, dtype=float)
        form_pts.append(F)
        (h,) = ax.plot(F[:, 0], F[:, 1], linestyle="none", marker=FORMATION_MARKERS[s % len(FORMATION_MARKERS)],
                       markersize=5.5, markerfacecolor="none", markeredgecolor="0.15", markeredgewidth=0.9,
                       label=_formation_label(names, s, probabilities), zorder=4)
        handles.append(h)
    shaped = a is not None
    h = np.zeros(n) if headings is None else np.asarray(headings, dtype=float)
    hc = h if current_headings is None else np.asarray(current_headings, dtype=float)
    colors = [agent_color(j) for j in range(n)]
    bb = (a if b is None else b) if shaped else None
    if shaped:
        draw_agents(ax, EllipseArray(current, a, bb, hc), colors, fill=False, linestyle="--", linewidth=0.6, alpha=0.6)
        draw_agents(ax, EllipseArray(special, a, bb, h), colors, fill=True, linewidth=1.0)
        handles.append(Patch(facecolor=(0.5, 0.5, 0.5, 0.35), edgecolor="0.3", label=tex(label)))
    else:
        ax.scatter(special[:, 0], special[:, 1], s=28, c=colors, edgecolors="k", linewidths=0.6, zorder=5)
        handles.append(Line2D([], [], marker="o", color="0.5", markeredgecolor="k", linestyle="none", label=tex(label)))
    (hp,) = ax.plot(current[:, 0], current[:, 1], "^", color="0.15", mfc="none", ms=5.5, mew=0.8,
                    label="current positions $P$", zorder=4)
    handles.append(hp)
    for k, (lab, X) in enumerate((extra or {}).items()):
        X = np.asarray(X, dtype=float)
        (he,) = ax.plot(X[:, 0], X[:, 1], _EXTRA_MARKERS[k % len(_EXTRA_MARKERS)], color="0.25", ms=5, linestyle="none",
                        label=tex(lab), zorder=6)
        handles.append(he)
        form_pts.append(X)
        if shaped:
            draw_agents(ax, EllipseArray(X, a, bb, h), ["0.25"] * n, fill=False, linestyle=":", linewidth=0.8)
    xy_labels(ax)
    ax.autoscale_view()
    if costs is None and probabilities is not None:
        costs = panel_costs(special, formations, probabilities, a=a, b=b, headings=h)
    head = tex(title) if title else ""
    if owned and head:
        head = wrap(head, 56)
    if costs:
        line = format_costs(costs)
        head = f"{head}\n{line}" if head else line
    if head:
        ax.set_title(head, fontsize=8)
    if legend:
        if owned or legend == "outside":
            figure_legend(fig, handles, ncol=2) if owned else ax.legend(handles=handles, loc="upper left",
                                                                        bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
        else:
            ax.legend(handles=handles, loc="best", fontsize=6)
    if numbers:
        avoid = np.concatenate(form_pts + [current] + ([] if shaped else [special]))
        place_labels(ax, [str(j + 1) for j in range(n)],
                     **({"ellipses": EllipseArray(special, a, bb, h)} if shaped else {"points": special}),
                     colors=colors, avoid=avoid)
    return fig


@styled
def plot_comparison(formations, current, results: dict, *, a=None, b=None, headings=None, title: str = "",
                    probabilities=None, costs: dict | None = None, names=None, current_headings=None):
    """Side-by-side special formations (e.g. ``{"thesis": X1, "NLP sum": X2}``), one panel each, with each
    panel's costs under its title and one legend below the panels.

    ``costs`` maps a label of ``results`` to its cost dict (:func:`format_costs`);
    with ``probabilities`` the missing ones are computed (:func:`panel_costs`).
    """
    k = len(results)
    from .style import DOUBLE_COLUMN

    width = min(DOUBLE_COLUMN, 2.5 * k + 0.3) if k > 1 else 3.5
    fig, axes = plt.subplots(1, k, figsize=(width, 3.3), squeeze=False, layout="constrained")
    letters = "abcdefghijklmnopqrstuvwxyz"
    for i, (ax, (lab, X)) in enumerate(zip(axes[0], results.items())):
        c = (costs or {}).get(lab)
        plot_special_formation(formations, current, X, a=a, b=b, headings=headings, current_headings=current_headings,
                               ax=ax, title=f"({letters[i % 26]}) {lab}", label="special formation", names=names,
                               probabilities=probabilities, costs=c, legend=False, numbers=False)
        text = ax.get_title()
        ax.set_title("")
        ax.set_title(text, loc="left", fontsize=7.5)
    # one legend for all panels, from the first panel's marks
    handles, labels = axes[0][0].get_legend_handles_labels()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    shaped = a is not None
    agent_h = (Patch(facecolor=(0.5, 0.5, 0.5, 0.35), edgecolor="0.3", label="special formation (agents)") if shaped
               else Line2D([], [], marker="o", color="0.5", markeredgecolor="k", linestyle="none",
                           label="special formation (agents)"))
    handles = handles + [agent_h]
    figure_legend(fig, handles, ncol=min(len(handles), 4))
    if title:
        fig.suptitle(tex(title))
    fig.draw_without_rendering()
    from ..geometry import EllipseArray

    n = np.asarray(current).shape[0]
    h = np.zeros(n) if headings is None else np.asarray(headings, dtype=float)
    bb = (a if b is None else b) if shaped else None
    avoid = np.concatenate([np.asarray(F, dtype=float) for F in formations] + [np.asarray(current, dtype=float)])
    for ax, X in zip(axes[0], results.values()):
        X = np.asarray(X, dtype=float)
        marks = {"ellipses": EllipseArray(X, a, bb, h)} if shaped else {"points": X}
        place_labels(ax, [str(j + 1) for j in range(n)], colors=[agent_color(j) for j in range(n)], avoid=avoid,
                     draw=False, **marks)
    return fig
