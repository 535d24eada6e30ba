"""Figures of the geometry core: separation, closest points and common tangents.

:func:`plot_separation` draws one pair in the manner of thesis Figure 2.1
(the minimum distance and the four tangents); :func:`plot_pairs_grid` draws a
small grid of example pairs (:func:`example_pairs`: disjoint, near-touching,
high aspect ratio, overlapping, nested).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from . import agent_color, draw_ellipses, new_axes, plt, save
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


def plot_separation(e1: Ellipse, e2: Ellipse, ax=None, *, show_tangents: bool = True, title: str | None = None):
    """Draw two ellipses, their closest points and segment, and their four common tangents.

    Parameters
    ----------
    e1, e2 : Ellipse
    ax : matplotlib Axes, optional
        Drawn on a new figure (house style) when omitted.
    show_tangents : bool
        Draw the two inner (solid) and two outer (dashed) common tangents when
        the ellipses are disjoint (overlapping pairs have none).
    title : str, optional
        Defaults to the distance and, for disjoint pairs, the collision
        angle :math:`\\psi` (2.23).

    Returns
    -------
    matplotlib Axes
    """
    from ..separation import min_distance, relation
    from ..tangency import tangents

    for name, e in (("e1", e1), ("e2", e2)):
        if not isinstance(e, Ellipse):
            raise ValidationError(name, e, "must be an Ellipse")
    if ax is None:
        _, ax = new_axes()
    draw_ellipses(ax, [e1, e2], labels=[1, 2], fill=True)
    res = min_distance(e1, e2)
    text = f"{relation(e1, e2)}, d = {res.distance:.3g}"
    if res.overlap:
        ax.plot(*res.point1, "k*", markersize=9, label="common point")
    else:
        seg = np.array([res.point1, res.point2])
        ax.plot(seg[:, 0], seg[:, 1], "k-", linewidth=1.5, label="minimum distance")
        ax.plot(seg[:, 0], seg[:, 1], "ko", markersize=4)
        if show_tangents:
            t = tangents(e1, e2)
            pts = np.concatenate(
                [e1.boundary_points(np.linspace(0, 2 * np.pi, 64)), e2.boundary_points(np.linspace(0, 2 * np.pi, 64))]
            )
            extend = 0.15 * float(np.ptp(pts, axis=0).max())
            for k, line in enumerate(t.lines):
                p, q = _line_segment(line, pts, extend)
                style = "-" if line.kind == "inner" else "--"
                name = ("$l_2$", "$l_3$", "outer 1", "outer 2")[k]
                ax.plot([p[0], q[0]], [p[1], q[1]], style, color=agent_color(k + 2), linewidth=0.9, label=name)
                ax.plot([line.point1[0], line.point2[0]], [line.point1[1], line.point2[1]], ".", color=agent_color(k + 2))
            text += f", psi = {np.degrees(t.psi):.1f} deg"
    ax.set_title(text if title is None else title, fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.autoscale_view()
    return ax


def plot_pairs_grid(pairs: Sequence | None = None, path: str | Path | None = None, *, ncols: int = 3):
    """A grid of :func:`plot_separation` panels, one per pair.

    Parameters
    ----------
    pairs : sequence of (label, Ellipse, Ellipse) or of (Ellipse, Ellipse), optional
        Defaults to :func:`example_pairs`.
    path : str or Path, optional
        Where to save the figure (then closed and the path returned);
        otherwise the figure is returned.
    ncols : int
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
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.6 * nrows), squeeze=False)
    for ax in axes.ravel()[len(norm):]:
        ax.set_visible(False)
    for ax, (label, e1, e2) in zip(axes.ravel(), norm):
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        plot_separation(e1, e2, ax)
        if label:
            ax.set_title(f"{label}: " + ax.get_title(), fontsize=9)
    fig.tight_layout()
    if path is not None:
        return save(fig, path)
    return fig
