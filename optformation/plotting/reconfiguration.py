"""Thesis-style figures of Chapter 5 (Figures 5.1-5.12).

The predefined formations are drawn with ``*`` (one colour per formation),
the current positions :math:`P` with triangles and the special formation
with circles; shaped agents are drawn as their ellipses at the special
formation (and faintly at the current positions).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from . import agent_color, draw_ellipses, new_axes, plt

__all__ = ["plot_special_formation", "plot_comparison"]

_FORMATION_COLORS = plt.get_cmap("Set1").colors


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
):
    """One figure like the thesis's Figures 5.1-5.12.

    Parameters
    ----------
    formations : sequence of (N, 2) arrays
        Drawn with ``*`` markers, one colour per formation.
    current : (N, 2) array
        Current positions (triangles).
    special : (N, 2) array
        The special formation (circles; with ``a``/``b`` the agents' ellipses).
    a, b, headings : arrays, optional
        Semi-axes and headings of shaped agents (``a == b``: circles).
    current_headings : array, optional
        Headings at the current positions (default ``headings``).
    names : sequence of str, optional
        Formation labels (default ``F1 ... Fq``).
    title : str
    ax : matplotlib Axes, optional
        Draw on it instead of a new figure.
    label : str
        Legend label of the special formation.
    extra : dict, optional
        ``{label: (N, 2) positions}`` drawn with other markers (e.g. the
        thesis's printed positions), dashed ellipses when shaped.

    Returns
    -------
    matplotlib Figure
    """
    from ..geometry import EllipseArray

    if ax is None:
        fig, ax = new_axes(title)
    else:
        fig = ax.figure
        if title:
            ax.set_title(title)
    current = np.asarray(current, dtype=float)
    special = np.asarray(special, dtype=float)
    n = current.shape[0]
    for s, F in enumerate(formations):
        F = np.asarray(F, dtype=float)
        nm = names[s] if names is not None else f"F{s + 1}"
        ax.plot(F[:, 0], F[:, 1], "*", color=_FORMATION_COLORS[s % len(_FORMATION_COLORS)], ms=9,
                label=f"${nm[0]}^{{{nm[1:]}}}$" if nm[:1] == "F" and nm[1:].isdigit() else nm)
    shaped = a is not None
    h = np.zeros(n) if headings is None else np.asarray(headings, dtype=float)
    hc = h if current_headings is None else np.asarray(current_headings, dtype=float)
    if shaped:
        bb = a if b is None else b
        draw_ellipses(ax, EllipseArray(current, a, bb, hc), alpha=0.25, linewidth=0.8)
        draw_ellipses(ax, EllipseArray(special, a, bb, h), fill=True)
    ax.plot(current[:, 0], current[:, 1], "^", color="k", mfc="none", ms=8, label="current positions $P$")
    ax.plot(special[:, 0], special[:, 1], "o", color="k", mfc="none", ms=7, label=label)
    for j in range(n):
        ax.annotate(str(j + 1), special[j], textcoords="offset points", xytext=(4, 4), fontsize=8, color=agent_color(j))
    markers = ["s", "D", "v", "P"]
    for k, (lab, X) in enumerate((extra or {}).items()):
        X = np.asarray(X, dtype=float)
        ax.plot(X[:, 0], X[:, 1], markers[k % len(markers)], mfc="none", ms=7, label=lab)
        if shaped:
            bb = a if b is None else b
            draw_ellipses(ax, EllipseArray(X, a, bb, h), linestyle="--", linewidth=0.8, alpha=0.7)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.legend(loc="best", fontsize=7)
    return fig


def plot_comparison(formations, current, results: dict, *, a=None, b=None, headings=None, title: str = ""):
    """Side-by-side special formations (e.g. ``{"thesis": X1, "NLP sum": X2}``), one panel each."""
    k = len(results)
    fig, axes = plt.subplots(1, k, figsize=(5.2 * k, 5.0), squeeze=False)
    for ax, (lab, X) in zip(axes[0], results.items()):
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        plot_special_formation(formations, current, X, a=a, b=b, headings=headings, ax=ax, title=lab, label=lab)
    if title:
        fig.suptitle(title)
    return fig
