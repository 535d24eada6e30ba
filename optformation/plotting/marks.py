r"""Marks shared by the figures: agents, formation slots and their numbers.

- :func:`draw_agents`: each agent a filled ellipse with an edge in its colour
  (:class:`matplotlib.patches.Ellipse`, the exact conic, not a polyline);
- :func:`draw_slots`: formation slots as hollow black markers;
- :func:`place_labels`: agent (or slot) numbers placed inside the ellipse
  when it is large enough on screen and nothing is marked there, otherwise
  just outside its boundary, in the direction (of eight) that collides least
  with the markers to avoid and with the numbers already placed.

The outside position uses the support point of the ellipse: for the shape
matrix :math:`A = R(\phi)\,\mathrm{diag}(a^2, b^2)\,R(\phi)^T` the boundary
point farthest in the unit direction :math:`u` is

.. math::  s(u) = c + \frac{A u}{\sqrt{u^T A u}},

the same support point as :meth:`optformation.geometry.Ellipse.support_point`;
the number is written a few points beyond :math:`s(u)` along :math:`u`
(``annotate`` with an offset in points, so it stays beside the boundary when
the figure is resized).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .style import SLOT_STYLE, agent_color

__all__ = ["draw_agents", "draw_slots", "place_labels", "DIRECTIONS"]

#: candidate directions of an outside label, most preferred first (NE, NW, SE, SW, E, N, W, S)
DIRECTIONS = np.array(
    [[1, 1], [-1, 1], [1, -1], [-1, -1], [1, 0], [0, 1], [-1, 0], [0, -1]], dtype=float
)
DIRECTIONS /= np.linalg.norm(DIRECTIONS, axis=1, keepdims=True)


def _as_ellipses(ellipses):
    from ..geometry import as_ellipse_array

    return as_ellipse_array(ellipses)


def draw_agents(ax, ellipses, colors: Sequence | None = None, *, fill: bool = True, alpha: float = 0.35,
                linestyle: Any = "-", linewidth: float = 1.0, zorder: float = 3.0, label: str | None = None):
    """Draw agents as ellipses: filled (face ``alpha``) with an opaque edge in the agent's colour.

    Parameters
    ----------
    ax : matplotlib Axes
    ellipses : EllipseArray or sequence of Ellipse
    colors : sequence of colours, optional
        One per agent (default :func:`~optformation.plotting.style.agent_color`).
    fill : bool
        Fill the ellipse (False: the outline only, e.g. an initial pose).
    label : str, optional
        Legend label, given to the first patch only.

    Returns
    -------
    list of matplotlib.patches.Ellipse
    """
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Ellipse as _Patch

    E = _as_ellipses(ellipses)
    patches = []
    for k in range(len(E)):
        c = colors[k] if colors is not None else agent_color(k)
        face = to_rgba(c, alpha) if fill else "none"
        p = _Patch(tuple(E.centers[k]), 2.0 * float(E.a[k]), 2.0 * float(E.b[k]), angle=float(np.degrees(E.headings[k])),
                   facecolor=face, edgecolor=c, linewidth=linewidth, linestyle=linestyle, zorder=zorder,
                   label=label if k == 0 else "_nolegend_")
        ax.add_patch(p)
        patches.append(p)
    ax.update_datalim(_extent_points(E))
    return patches


def _extent_points(E) -> np.ndarray:
    """The four axis-aligned extreme points of each ellipse, ``(4N, 2)`` (for data limits)."""
    u = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    return np.concatenate([_support(E, d) for d in u], axis=0)


def _support(E, u: np.ndarray) -> np.ndarray:
    r"""Support points :math:`c + Au/\sqrt{u^TAu}` of every ellipse in direction ``u`` (2,), ``(N, 2)``."""
    c, s = np.cos(E.headings), np.sin(E.headings)
    # u in the body frame, scaled by the semi-axes: A u = R diag(a^2, b^2) R^T u
    ub = np.stack([c * u[0] + s * u[1], -s * u[0] + c * u[1]], axis=-1)
    w = ub * np.stack([E.a ** 2, E.b ** 2], axis=-1)
    Au = np.stack([c * w[:, 0] - s * w[:, 1], s * w[:, 0] + c * w[:, 1]], axis=-1)
    norm = np.sqrt(np.maximum(np.einsum("ij,ij->i", Au, np.broadcast_to(u, Au.shape)), 1e-300))
    return E.centers + Au / norm[:, None]


def draw_slots(ax, points, *, label: str | None = "formation slot", zorder: float = 4.0, **style):
    """Formation slots as hollow markers (default: black circles, :data:`~optformation.plotting.style.SLOT_STYLE`)."""
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    kw = dict(SLOT_STYLE)
    kw.update(style)
    (line,) = ax.plot(P[:, 0], P[:, 1], zorder=zorder, label=label if label is not None else "_nolegend_", **kw)
    return line


def _box(center: np.ndarray, wh: np.ndarray) -> np.ndarray:
    return np.array([center[0] - wh[0] / 2, center[1] - wh[1] / 2, center[0] + wh[0] / 2, center[1] + wh[1] / 2])


def _overlap(b: np.ndarray, others: np.ndarray) -> float:
    if len(others) == 0:
        return 0.0
    w = np.clip(np.minimum(b[2], others[:, 2]) - np.maximum(b[0], others[:, 0]), 0, None)
    h = np.clip(np.minimum(b[3], others[:, 3]) - np.maximum(b[1], others[:, 1]), 0, None)
    return float((w * h).sum())


def place_labels(ax, texts: Sequence[str], *, ellipses=None, points=None, colors: Sequence | None = None,
                 avoid=None, inside: bool = True, pad: float = 2.0, fontsize: float | None = None,
                 fontweight: str = "bold", zorder: float = 6.0, draw: bool = True, avoid_artists=(),
                 **text_kw) -> list:
    """Write ``texts[k]`` beside ellipse ``k`` (or point ``k``) without covering markers or each other.

    Call it after everything else of the axes (and its legend) is drawn: it
    lays the figure out once (``draw_without_rendering``) to measure texts
    and the data-to-screen transform.

    Parameters
    ----------
    ax : matplotlib Axes
    texts : sequence of str
    ellipses : EllipseArray or sequence of Ellipse, optional
        The marks to label (numbers go inside when the ellipse is large
        enough on screen and no ``avoid`` point is under the number, else
        outside its boundary).
    points : (K, 2) array, optional
        Point marks instead (numbers outside, at ``pad`` plus 3 points).
    colors : sequence of colours, optional
        Text colours of the numbers outside (default the agents' colours);
        numbers inside an ellipse are dark grey.
    avoid : (M, 2) array, optional
        Data points carrying markers that no number may cover.
    avoid_artists : sequence of artists, optional
        Texts (or other artists) already drawn that no number may cover.
    inside : bool or sequence of bool
        Allow numbers inside large ellipses (per label with a sequence, e.g.
        only inside the filled final poses).
    pad : float
        Gap between the mark and the number, in points.
    draw : bool
        Lay the figure out first (False when the caller just did, e.g. for
        several axes of one figure).

    Returns
    -------
    list of matplotlib.text.Annotation
        One per text, in order.
    """
    import matplotlib.patheffects as pe

    fig = ax.figure
    if ellipses is not None:
        E = _as_ellipses(ellipses)
        anchors = E.centers
    elif points is not None:
        E = None
        anchors = np.asarray(points, dtype=float).reshape(-1, 2)
    else:
        from ..errors import ValidationError

        raise ValidationError("ellipses", None, "give ellipses or points to label")
    texts = [str(t) for t in texts]
    if len(texts) != len(anchors):
        from ..errors import ValidationError

        raise ValidationError("texts", texts, f"must have one text per mark ({len(anchors)})")
    if draw:
        fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    to_px = ax.transData.transform
    px_per_pt = fig.dpi / 72.0
    avoid_px = to_px(np.asarray(avoid, dtype=float).reshape(-1, 2)) if avoid is not None and len(avoid) else np.zeros((0, 2))
    marker_r = 4.0 * px_per_pt  # half size of the markers to keep clear
    avoid_boxes = np.column_stack([avoid_px - marker_r, avoid_px + marker_r]) if len(avoid_px) else np.zeros((0, 4))
    axbox = ax.get_window_extent(renderer)
    fs = fontsize if fontsize is not None else max(6.0, float(__import__("matplotlib").rcParams["font.size"]))
    kw = dict(fontsize=fs, fontweight=fontweight, ha="center", va="center", zorder=zorder, annotation_clip=False)
    kw.update(text_kw)
    # support points of every ellipse in the eight directions (data), (8, N, 2)
    sup = np.stack([_support(E, d) for d in DIRECTIONS]) if E is not None else None
    inside_k = np.broadcast_to(np.asarray(inside, dtype=bool), (len(texts),))
    placed = np.array([[b.x0, b.y0, b.x1, b.y1] for b in (a.get_window_extent(renderer) for a in list(avoid_artists))]
                      ).reshape(-1, 4)
    out = []
    for k, text in enumerate(texts):
        col = colors[k] if colors is not None else agent_color(k)
        probe = ax.text(0, 0, text, fontsize=fs, fontweight=fontweight)
        bb = probe.get_window_extent(renderer)
        probe.remove()
        wh = np.array([bb.width, bb.height]) + 1.0
        c_px = to_px(anchors[k])
        choice = None
        if E is not None and inside_k[k]:
            # inside when the number fits well within the ellipse on screen and covers no marker
            scale = float(np.min(np.abs(to_px(anchors[k] + np.eye(2)) - c_px).sum(axis=1)))
            minor_px = 2.0 * float(min(E.a[k], E.b[k])) * scale
            box = _box(c_px, wh)
            if minor_px >= 1.3 * float(max(wh)) and _overlap(box, avoid_boxes) == 0 and _overlap(box, placed) == 0:
                choice = (anchors[k], np.zeros(2), box)
        if choice is None:
            best = None
            for d, u in enumerate(DIRECTIONS):
                s_data = sup[d, k] if sup is not None else anchors[k]
                s_px = to_px(s_data)
                gap = (pad + (0.0 if sup is not None else 3.0)) * px_per_pt
                off = np.array([u[0] * (gap + wh[0] / 2.0), u[1] * (gap + wh[1] / 2.0)])
                box = _box(s_px + off, wh)
                score = 5.0 * _overlap(box, avoid_boxes) + 3.0 * _overlap(box, placed)
                outside = (max(0.0, axbox.x0 - box[0]) + max(0.0, box[2] - axbox.x1)) * wh[1] + \
                          (max(0.0, axbox.y0 - box[1]) + max(0.0, box[3] - axbox.y1)) * wh[0]
                score += 2.0 * outside + 0.01 * d
                if best is None or score < best[0]:
                    best = (score, s_data, off, box)
            choice = (best[1], best[2], best[3])
        xy, off_px, box = choice
        if not off_px.any():  # inside a filled ellipse: dark text reads better than the agent's colour
            col = "0.1"
        ann = ax.annotate(text, xy=tuple(xy), xytext=tuple(off_px / px_per_pt), textcoords="offset points",
                          color=col, **kw)
        ann.set_path_effects([pe.withStroke(linewidth=2.0, foreground="white")])
        ann.set_in_layout(False)  # numbers never move the axes
        placed = np.vstack([placed, box])
        out.append(ann)
    return out
