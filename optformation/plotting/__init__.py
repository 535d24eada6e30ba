"""Thesis-style figures, in one house style.

One module per area: ``formation`` (a simulation, Chapters 2-3),
``event_triggered`` (Chapter 4), ``reconfiguration`` (Chapter 5),
``geometry`` (separation and tangents), ``mapping`` (the mapping
comparison), ``bench`` (``optformation bench``).  :mod:`.style` fixes the
sizes, the colour-blind-safe palette, the labels and the legends;
:mod:`.marks` draws agents (filled ellipses), formation slots (hollow
markers) and numbers that do not collide.  This package keeps the older
primitives (:func:`draw_ellipses`, :func:`new_axes`, :func:`save`).
Matplotlib is imported with the non-interactive Agg backend when no backend
has been chosen, so figures can be written on a machine without a screen.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ._backend import plt
from .style import AGENT_COLORS, DPI, RC, agent_color

__all__ = ["plt", "draw_ellipses", "new_axes", "save", "agent_color", "AGENT_COLORS"]


def new_axes(title: str = "", *, equal: bool = True, figsize=(6.4, 5.2)):
    """A new figure (constrained layout) and axes with the house style (grid, equal aspect)."""
    with plt.rc_context(RC):
        fig, ax = plt.subplots(figsize=figsize, layout="constrained")
        if equal:
            ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        if title:
            ax.set_title(title)
    return fig, ax


def draw_ellipses(
    ax,
    ellipses,
    *,
    labels: Iterable[Any] | None = None,
    colors=None,
    fill: bool = False,
    alpha: float = 1.0,
    linewidth: float = 1.2,
    linestyle: str = "-",
    n: int = 121,
):
    """Draw ellipses (an :class:`~optformation.geometry.EllipseArray` or a
    sequence of :class:`~optformation.geometry.Ellipse`) on ``ax``.

    ``labels`` (e.g. 1-based agent numbers) are written at the centres.
    Returns the list of line artists.
    """
    from ..geometry import as_ellipse_array

    E = as_ellipse_array(ellipses)
    theta = np.linspace(0.0, 2.0 * np.pi, n)
    pts = E.boundary_points(np.broadcast_to(theta, (len(E), n)))
    artists = []
    labels = list(labels) if labels is not None else [None] * len(E)
    for k in range(len(E)):
        c = (colors[k] if colors is not None else agent_color(k))
        if fill:
            artists += ax.fill(pts[k, :, 0], pts[k, :, 1], color=c, alpha=0.25 * alpha, linewidth=0)
        artists += ax.plot(pts[k, :, 0], pts[k, :, 1], color=c, alpha=alpha, linewidth=linewidth, linestyle=linestyle)
        if labels[k] is not None:
            ax.text(E.centers[k, 0], E.centers[k, 1], str(labels[k]), ha="center", va="center", fontsize=8, color=c)
    return artists


def save(fig, path: str | Path, *, dpi: int = DPI) -> Path:
    """Save ``fig`` to ``path`` (parents created; ``dpi`` default :data:`~.style.DPI`), close it, return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight", pad_inches=0.03)
    plt.close(fig)
    return path
