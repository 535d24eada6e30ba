"""Thesis-style figures.

One module per area (``formation``, ``reconfiguration``, ``geometry``, ...);
this package holds the shared drawing primitives so that every figure draws
ellipses, agent numbers and axes the same way.  Matplotlib is imported with
the non-interactive Agg backend when no backend has been chosen, so figures
can be written on a machine without a screen.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import numpy as np

__all__ = ["plt", "draw_ellipses", "new_axes", "save", "agent_color", "AGENT_COLORS"]


def _pyplot():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            import matplotlib.pyplot as _p  # noqa: F401
        except Exception:  # pragma: no cover - no display
            matplotlib.use("Agg")
    import matplotlib.pyplot as p

    return p


plt = _pyplot()

#: one colour per agent index (cycled), as in the thesis's figures
AGENT_COLORS = plt.get_cmap("tab10").colors


def agent_color(i: int):
    """Colour of agent ``i`` (0-based)."""
    return AGENT_COLORS[i % len(AGENT_COLORS)]


def new_axes(title: str = "", *, equal: bool = True, figsize=(6.4, 5.2)):
    """A new figure and axes with the house style (grid, equal aspect)."""
    fig, ax = plt.subplots(figsize=figsize)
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


def save(fig, path: str | Path, *, dpi: int = 120) -> Path:
    """Save ``fig`` to ``path`` (parents created), close it, return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path
