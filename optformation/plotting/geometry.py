r"""Figures of the geometry core: separation, closest points and common tangents.

:func:`plot_separation` draws one pair in the manner of thesis Figure 2.1
(the minimum distance and the four common tangents): the two ellipses filled
and numbered, the closest points joined by the minimum-distance segment with
its value :math:`d` written beside it, the inner ("intersect") tangents
:math:`l_2, l_3` solid and the outer ones dashed, the collision angle
:math:`\psi` of (2.23) in the title.  :func:`plot_pairs_grid` draws a grid
of example pairs (:func:`example_pairs`: disjoint, near-touching, high
aspect ratio, overlapping, nested) with one legend below all panels.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from . import plt, save
from .marks import draw_agents, place_labels
from .style import SERIES_COLORS, agent_color, figure_legend, legend_outside, new_figure, styled, tex, xy_labels
from ..errors import ValidationError
from ..geometry import Ellipse

__all__ = ["plot_separation", "plot_pairs_grid", "example_pairs"]


def example_pairs() -> list[tuple[str, Ellipse, Ellipse]]:
    """Labelled example pairs: disjoint, near-touching, high aspect, overlapping, nested."""
    return [
        ("disjoint", Ellipse((0.0, 0.0), 2.0, 1.0, 0.3), Ellipse((4.5, 1.5), 1.2, 0.6, -0.8)),
        ("near-touching", Ellipse((0.0, 0.0), 2.0, 1.0, 0.0), Ellipse((3.0 + 1e-3, 0.0), 1.0, 0.5, 0.0)),
        ("aspect 100:1", Ellipse((0.0, 0.0), 5.0, 0.05, 0.2), Ellipse((1.0, 2.0), 1.0, 0.8, 0.0)),
        ("overlapping", Ellipse((0.0, 0.0), 2.0, 1.0, 0.0), Ellipse((2.2, 0.8), 1.5, 0.7, 1.0)),
        ("nested", Ellipse((0.0, 0.0), 3.0, 2.0, 0.2), Ellipse((0.4, 0.2), 1.0, 0.5, 1.1)),
    ]


def _line_segment(line, pts: np.ndarray, extend: float):
    """End points of the part of ``line`` spanned by ``pts``'s projection, extended."""
    u = line.direction
    s = pts @ u
    lo, hi = s.min() - extend, s.max() + extend
    base = line.normal * line.offset
    return base + lo * u, base + hi * u


_INNER_STYLE = dict(color="0.15", linewidth=0.9, linestyle="-")
_OUTER_STYLE = dict(color="0.45", linewidth=0.9, linestyle="--")
_SEGMENT_COLOR = SERIES_COLORS[1]  # vermillion: the minimum distance stands out from both ellipses


def _legend_handles():
    """Proxy artists of the legend of :func:`plot_separation` (one entry per kind of mark)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    return [
        Patch(facecolor=(0.5, 0.5, 0.5, 0.3), edgecolor="0.3", label="ellipses $E_1$, $E_2$"),
        Line2D([], [], color=_SEGMENT_COLOR, linewidth=1.6, marker="o", markersize=3, label="minimum distance $d$"),
        Line2D([], [], label="inner tangents $l_2$, $l_3$", **_INNER_STYLE),
        Line2D([], [], label="outer tangents", **_OUTER_STYLE),
        Line2D([], [], color="0.15", marker=".", linestyle="none", label="tangent points"),
        Line2D([], [], color="k", marker="*", markersize=7, linestyle="none", label="common point (overlap)"),
    ]


@styled
def plot_separation(e1: Ellipse, e2: Ellipse, ax=None, *, show_tangents: bool = True, title: str | None = None,
                    legend: bool = True, numbers: bool = True):
    r"""Draw two ellipses, their closest points and segment, and their four common tangents (thesis Figure 2.1).

    The minimum distance :math:`d = \min_{x\in E_1, y\in E_2}|x - y|`
    (:func:`~optformation.separation.min_distance`, exact) is written beside
    its segment; the inner (solid, :math:`l_2`, :math:`l_3`) and outer
    (dashed) common tangents of :func:`~optformation.tangency.tangents` are
    drawn for disjoint pairs, and the title gives the relation and the
    collision angle :math:`\psi = \angle(l_2, l_3)` of (2.23).

    Parameters
    ----------
    e1, e2 : Ellipse
    ax : matplotlib Axes, optional
        Drawn on a new single-column figure when omitted.
    show_tangents : bool
        Draw the two inner (solid) and two outer (dashed) common tangents when
        the ellipses are disjoint (overlapping pairs have none).
    title : str, optional
        Defaults to the relation and, for disjoint pairs, :math:`\psi`.
    legend : bool
        A legend to the right of the axes, outside the data
        (:func:`plot_pairs_grid` draws one for all panels instead).
    numbers : bool
        Number the ellipses 1 and 2 (inside when there is room, else beside them).

    Returns
    -------
    matplotlib Axes
        Its lines carry the labels ``"minimum distance"``, ``"$l_2$"``,
        ``"$l_3$"``, ``"outer 1"``, ``"outer 2"`` (or ``"common point"``).
    """
    from ..separation import min_distance, relation
    from ..tangency import tangents

    for name, e in (("e1", e1), ("e2", e2)):
        if not isinstance(e, Ellipse):
            raise ValidationError(name, e, "must be an Ellipse")
    if ax is None:
        _, ax = new_figure("single", 0.9, equal=True)
    else:
        ax.set_aspect("equal", adjustable="datalim")
    draw_agents(ax, [e1, e2], colors=[agent_color(0), agent_color(1)])
    res = min_distance(e1, e2)
    rel = relation(e1, e2)
    text = rel
    pts = np.concatenate([e1.boundary_points(np.linspace(0, 2 * np.pi, 64)), e2.boundary_points(np.linspace(0, 2 * np.pi, 64))])
    avoid, texts = [], []
    if res.overlap:
        ax.plot(*res.point1, "k*", markersize=8, label="common point", zorder=7, linestyle="none")
        avoid.append(res.point1)
        texts.append(ax.annotate("$d = 0$ (overlap)", res.point1, xytext=(6, -10), textcoords="offset points", fontsize=7))
    else:
        seg = np.array([res.point1, res.point2])
        ax.plot(seg[:, 0], seg[:, 1], "-", color=_SEGMENT_COLOR, linewidth=1.6, label="minimum distance", zorder=6)
        ax.plot(seg[:, 0], seg[:, 1], "o", color=_SEGMENT_COLOR, markersize=3, zorder=6, label="_nolegend_")
        avoid += [res.point1, res.point2]
        texts.append(_label_segment(ax, seg, f"$d$ = {res.distance:.3g}"))
        if show_tangents:
            t = tangents(e1, e2)
            extend = 0.15 * float(np.ptp(pts, axis=0).max())
            names = ("$l_2$", "$l_3$", "outer 1", "outer 2")
            for k, line in enumerate(t.lines):
                p, q = _line_segment(line, pts, extend)
                style = _INNER_STYLE if line.kind == "inner" else _OUTER_STYLE
                ax.plot([p[0], q[0]], [p[1], q[1]], label=names[k], zorder=2, **style)
                ax.plot([line.point1[0], line.point2[0]], [line.point1[1], line.point2[1]], ".", color="0.15",
                        markersize=4, zorder=5, label="_nolegend_")
                avoid += [line.point1, line.point2]
                if line.kind == "inner":
                    texts.append(ax.annotate(names[k], q, xytext=(2, 2), textcoords="offset points", fontsize=7,
                                             color="0.15"))
            text += f", $\\psi$ = {np.degrees(t.psi):.1f}$\\degree$"
    ax.set_title(text if title is None else tex(title))
    xy_labels(ax)
    ax.autoscale_view()
    if legend:
        h = {x.get_label().split(" ")[0]: x for x in _legend_handles()}
        if res.overlap:
            keys = ["ellipses", "common"]
        elif show_tangents:
            keys = ["ellipses", "minimum", "inner", "outer", "tangent"]
        else:
            keys = ["ellipses", "minimum"]
        legend_outside(ax, [h[k] for k in keys])
    if numbers:
        place_labels(ax, ["1", "2"], ellipses=[e1, e2], colors=[agent_color(0), agent_color(1)],
                     avoid=np.array(avoid).reshape(-1, 2), avoid_artists=texts)
    return ax


def _label_segment(ax, seg: np.ndarray, text: str):
    """Write ``text`` beside the middle of the segment ``seg`` (2, 2), on the side of its left normal."""
    mid = seg.mean(axis=0)
    d = seg[1] - seg[0]
    n = np.array([-d[1], d[0]])
    n = n / (np.linalg.norm(n) or 1.0)
    if n[1] < 0 or (n[1] == 0 and n[0] < 0):
        n = -n
    import matplotlib.patheffects as pe

    ann = ax.annotate(text, mid, xytext=tuple(9.0 * n), textcoords="offset points", fontsize=7, color=_SEGMENT_COLOR,
                      ha="center", va="center", zorder=8, fontweight="bold")
    ann.set_path_effects([pe.withStroke(linewidth=2.0, foreground="white")])
    return ann


@styled
def plot_pairs_grid(pairs: Sequence | None = None, path: str | Path | None = None, *, ncols: int = 3,
                    title: str | None = None):
    """A grid of :func:`plot_separation` panels, one per pair, with one legend below the panels.

    Parameters
    ----------
    pairs : sequence of (label, Ellipse, Ellipse) or of (Ellipse, Ellipse), optional
        Defaults to :func:`example_pairs`.
    path : str or Path, optional
        Where to save the figure (then closed and the path returned);
        otherwise the figure is returned.
    ncols : int
    title : str, optional
        A title over the grid.

    Returns
    -------
    Path or matplotlib Figure
        The path when ``path`` is given (the figure is saved and closed),
        else the figure (save it with :func:`optformation.plotting.save`).
    """
    items = list(example_pairs() if pairs is None else pairs)
    if not items:
        raise ValidationError("pairs", pairs, "must not be empty")
    norm = []
    for k, item in enumerate(items):
        if len(item) == 3:
            label, e1, e2 = item
        elif len(item) == 2:
            (e1, e2), label = item, None
        else:
            raise ValidationError(f"pairs[{k}]", item, "must be (label, e1, e2) or (e1, e2)")
        norm.append((label, e1, e2))
    ncols = max(1, min(int(ncols), len(norm)))
    nrows = -(-len(norm) // ncols)
    from .style import DOUBLE_COLUMN

    fig, axes = plt.subplots(nrows, ncols, figsize=(DOUBLE_COLUMN, 2.35 * nrows + 0.5), squeeze=False, layout="constrained")
    for ax in axes.ravel()[len(norm):]:
        ax.set_visible(False)
    letters = "abcdefghijklmnopqrstuvwxyz"
    for k, (ax, (label, e1, e2)) in enumerate(zip(axes.ravel(), norm)):
        plot_separation(e1, e2, ax, legend=False, numbers=False)
        head = f"({letters[k % 26]}) " + (f"{label}: " if label else "")
        text = ax.get_title()
        ax.set_title("")
        ax.set_title(head + text, loc="left", fontsize=8)
    handles = _legend_handles()
    figure_legend(fig, handles, ncol=3)
    if title:
        fig.suptitle(tex(title))
    fig.draw_without_rendering()
    for ax, (label, e1, e2) in zip(axes.ravel(), norm):
        avoid = [ln.get_xydata() for ln in ax.get_lines() if ln.get_marker() in ("o", ".", "*")]
        place_labels(ax, ["1", "2"], ellipses=[e1, e2], colors=[agent_color(0), agent_color(1)],
                     avoid=np.concatenate(avoid) if avoid else None, avoid_artists=ax.texts, draw=False)
    if path is not None:
        return save(fig, path)
    return fig

