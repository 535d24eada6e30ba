r"""Thesis-style figures of a formation simulation (:class:`~optformation.simulation.SimulationResult`).

=====================================  =============================================
function                               thesis figures
=====================================  =============================================
:func:`plot_trajectories`              2.10, 2.16, 2.23, 3.4 (trajectories, ellipses
                                       at start, end and every ``every`` steps,
                                       agent numbers, initial positions as triangles)
:func:`plot_min_distance`              2.11, 2.17, 2.24, 3.5 (distance of each agent
                                       to its nearest neighbour)
:func:`plot_headings`                  2.12, 2.18, 2.25 (heading angles, degrees)
:func:`plot_formation_error`           2.13, 2.19, 2.26 (distance to the formation)
:func:`plot_controls`                  2.14-2.15, 2.20-2.21, 2.27-2.28, 3.6 (:math:`u_x`, :math:`u_y`)
:func:`plot_communication`             2.22, 3.8 (communication times)
:func:`plot_info`                      3.7 (e.g. the adaptive :math:`\zeta`), any per-agent diagnostic
:func:`animate`                        an animated GIF of the run
:func:`save_figures`                   all of the above into a directory
=====================================  =============================================

Agents are numbered from 1 in every figure, as in the thesis.  The house
style of :mod:`optformation.plotting.style` applies: agents are filled
ellipses (final pose) or dashed outlines (initial pose) in the agent colours,
formation slots hollow black circles, numbers placed so that they cover no
marker (:func:`~optformation.plotting.marks.place_labels`), axes labelled
with units, legends outside the data.  Each ``plot_*`` function returns a
:class:`matplotlib.figure.Figure` (pass ``ax`` to draw into existing axes;
then the legend goes inside, unless ``legend="outside"``); :func:`animate`,
:func:`save_animation` and :func:`save_figures` write files and return
their paths.

The formation error is drawn on a log scale with the states at which the
mapping changed marked: the error is measured against the slots of the
*current* mapping, so a mapping change makes it jump (up, when the thesis's
random mapping picks a mapping by its neighbourhood cost (2.18) that is
worse for this measure); the error under the final mapping, drawn dotted, has
no such jumps.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from . import plt, save
from .marks import draw_agents, draw_slots, place_labels
from .style import (GIF_WIDTH_PX, LENGTH_UNIT, RC, SERIES_COLORS, agent_color, figure_legend, legend_outside,
                    log_scale, new_figure, styled, tex, time_label, wrap, xy_labels)

__all__ = [
    "plot_trajectories",
    "plot_min_distance",
    "plot_headings",
    "plot_formation_error",
    "plot_controls",
    "plot_communication",
    "plot_info",
    "animate",
    "save_animation",
    "save_figures",
    "mapping_changes",
]

#: above this many agents, per-agent legends and agent numbers are left out
LABEL_LIMIT = 20


def _axes(ax, title: str, *, equal: bool, width="single", aspect: float = 0.68):
    """(figure, axes, owned): a new styled figure unless ``ax`` is given."""
    if ax is not None:
        if title:
            ax.set_title(tex(title))
        if equal:
            ax.set_aspect("equal", adjustable="datalim")
        return ax.figure, ax, False
    fig, ax = new_figure(width, aspect, equal=equal)
    if title:
        ax.set_title(wrap(tex(title), 56 if width == "single" else 110))
    return fig, ax, True


def _legend(ax, owned: bool, legend, handles=None, labels=None, **kwargs):
    """The legend of a figure of this module.

    ``legend``: ``"auto"`` (or True) puts it outside the data, below the axes,
    on our own figure and inside (``loc="best"``) on a caller's axes, whose
    layout the caller owns; ``"outside"`` puts it outside in both cases
    (below ours, to the right of a caller's axes); ``"right"`` to the right;
    ``"inside"`` inside; False: none.
    """
    if legend is False or legend is None:
        return None
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    labels = [h.get_label() for h in handles] if labels is None else labels
    where = legend if isinstance(legend, str) else "auto"
    if where == "auto":
        where = "below" if owned else "inside"
    elif where == "outside":
        where = "below" if owned else "right"
    if where == "below":
        ncol = kwargs.pop("ncol", None)
        ncol = ncol if ncol is not None else (2 if len(handles) > 3 else len(handles))
        return figure_legend(ax.figure, handles, labels, where="lower center", ncol=ncol, **kwargs)
    if where == "right":
        return legend_outside(ax, handles, labels, **kwargs)
    if where == "inside":
        return ax.legend(handles, labels, loc="best", **kwargs)
    from ..errors import ValidationError

    raise ValidationError("legend", legend, "must be 'auto', 'outside', 'right', 'inside' or False")


def _colors(n: int) -> list:
    return [agent_color(i) for i in range(n)]


def _agent_legend(ax, n: int, owned: bool = False, legend="auto", extra=()):
    """Per-agent legend (numbers only, titled "agent") plus ``extra`` handles."""
    if n > LABEL_LIMIT:
        handles, labels = list(extra), [h.get_label() for h in extra]
        return _legend(ax, owned, legend, handles, labels) if handles else None
    handles, labels = ax.get_legend_handles_labels()
    handles, labels = handles + list(extra), labels + [h.get_label() for h in extra]
    return _legend(ax, owned, legend, handles, labels, title="agent", ncol=_agent_ncol(owned, legend, len(handles)))


def _agent_ncol(owned: bool, legend, count: int) -> int:
    """Columns of a per-agent legend: one row below our own figures, one or two columns elsewhere."""
    if owned and legend in ("auto", True, "outside"):
        return min(count, 6)
    return 1 if count <= 10 else 2


def _ellipse_segments(result, k: int, n_points: int = 73) -> np.ndarray:
    E = result.ellipses(k)
    theta = np.linspace(0.0, 2.0 * np.pi, n_points)
    return E.boundary_points(np.broadcast_to(theta, (len(E), n_points)))


def mapping_changes(result) -> np.ndarray:
    """States ``k >= 1`` whose mapping differs from the previous state's (where the formation error may jump)."""
    if result.mapping.shape[0] < 2:
        return np.zeros(0, dtype=int)
    changed = np.any(result.mapping[1:] != result.mapping[:-1], axis=1)
    return np.flatnonzero(changed) + 1


@styled
def plot_trajectories(result, *, every: int | None = None, ax=None, title: str = "Trajectories",
                      show_formation: bool = True, show_snapshots: bool = True, legend="auto",
                      numbers: bool = True):
    r"""Centre paths with the initial poses (dashed outlines, :math:`\triangle` at the centre) and the final
    poses (filled), like thesis Figures 2.10, 2.16, 2.23 and 3.4.

    Agent numbers (1-based) are written beside the initial and the final
    ellipses without covering a marker; the formation slots of the final
    mapping (translated, for displacement formations) are hollow circles.
    The legend says which mark is which (dashed = initial, filled = final).

    Parameters
    ----------
    result : SimulationResult
    every : int, optional
        Also draw faint outlines every ``every`` steps (none by default: they
        clutter the figure).
    ax : matplotlib Axes, optional
    title : str
    show_formation : bool
        Draw the formation slots.
    show_snapshots : bool
        With ``every``, draw the intermediate outlines.
    legend : "auto", "outside", "inside" or False
        "auto": outside the data on a new figure, inside on the caller's ``ax``.
    numbers : bool
        Write the agent numbers (up to ``LABEL_LIMIT`` agents).

    Returns
    -------
    matplotlib Figure
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig, ax, owned = _axes(ax, title, equal=True, width="single", aspect=1.12)
    n, S = result.n, result.steps
    colors = _colors(n)
    P = result.positions
    for i in range(n):
        ax.plot(P[:, i, 0], P[:, i, 1], color=colors[i], linewidth=0.8, alpha=0.9, zorder=2)
    ax.scatter(P[0, :, 0], P[0, :, 1], marker="^", s=16, c=colors, zorder=5, label="initial position",
               edgecolors="none")
    handles = [Line2D([], [], color="0.3", linewidth=0.8, label="centre path")]
    if show_snapshots and every is not None and S > 1:
        every = max(1, int(every))
        for k in range(every, S, every):
            ax.add_collection(LineCollection(_ellipse_segments(result, k), colors=colors, linewidths=0.4, alpha=0.35))
        handles.append(Line2D([], [], color="0.3", linewidth=0.4, alpha=0.5, label=f"pose every {every} steps"))
    draw_agents(ax, result.ellipses(0), colors, fill=False, linestyle="--", linewidth=0.8)
    draw_agents(ax, result.ellipses(-1), colors, fill=True, linewidth=1.1)
    handles += [
        Line2D([], [], color="0.3", linestyle="--", linewidth=0.8, marker="^", markersize=4, label="initial pose (dashed)"),
        Patch(facecolor=(0.5, 0.5, 0.5, 0.35), edgecolor="0.3", label="final pose (filled)"),
    ]
    avoid = [P[0]]
    if show_formation:
        tgt = result.targets(-1)
        slot = draw_slots(ax, tgt, label="formation slot")
        handles.append(slot)
        avoid.append(tgt)
    ax.autoscale_view()
    xy_labels(ax)
    _legend(ax, owned, legend, handles)
    if numbers and n <= LABEL_LIMIT:
        E0, E1 = result.ellipses(0), result.ellipses(-1)
        from ..geometry import EllipseArray

        both = EllipseArray(np.concatenate([E1.centers, E0.centers]), np.concatenate([E1.a, E0.a]),
                            np.concatenate([E1.b, E0.b]), np.concatenate([E1.headings, E0.headings]))
        anns = place_labels(ax, [str(i + 1) for i in range(n)] * 2, ellipses=both, colors=colors * 2,
                            avoid=np.concatenate(avoid + [E1.centers]), inside=[True] * n + [False] * n)
        for a in anns[n:]:  # numbers at the initial poses in normal weight
            a.set_fontweight("normal")
    return fig


@styled
def plot_min_distance(result, *, ax=None, title: str = "Minimum distance to the nearest agent",
                      d_safe: float | None = None, legend="auto"):
    """Exact distance of each agent to its nearest neighbour over time (Figures 2.11, 2.17, 2.24, 3.5),
    with contact (0) and ``d_safe`` marked and collisions as crosses."""
    from matplotlib.lines import Line2D

    fig, ax, owned = _axes(ax, title, equal=False)
    n = result.n
    md = np.where(np.isfinite(result.min_distance), result.min_distance, np.nan)
    for i in range(n):
        ax.plot(result.t, md[:, i], color=agent_color(i), linewidth=0.9, label=f"{i + 1}")
    ax.axhline(0.0, color="k", linewidth=0.8)
    extra = [Line2D([], [], color="k", linewidth=0.8, label="contact (0)")]
    d_safe = d_safe if d_safe is not None else result.meta.get("d_safe")
    if d_safe is not None:
        ax.axhline(float(d_safe), color="k", linestyle="--", linewidth=0.8, label="_nolegend_")
        extra.append(Line2D([], [], color="k", linestyle="--", linewidth=0.8, label=f"$d_{{safe}}$ = {float(d_safe):g}"))
    if result.collisions:
        ts = [result.t[min(s + 1, result.steps)] for s, i, j, d in result.collisions[:50]]
        ax.plot(ts, np.zeros(len(ts)), "x", color=SERIES_COLORS[1], markersize=6, label="_nolegend_")
        extra.append(Line2D([], [], color=SERIES_COLORS[1], marker="x", linestyle="none", label="collision"))
    time_label(ax)
    ax.set_ylabel(f"distance to the nearest agent ({LENGTH_UNIT})")
    _agent_legend(ax, n, owned, legend, extra=extra)
    return fig


@styled
def plot_headings(result, *, ax=None, title: str = "Heading angles", legend="auto"):
    r"""Heading :math:`\phi_i` of each agent over time, in degrees (Figures 2.12, 2.18, 2.25)."""
    fig, ax, owned = _axes(ax, title, equal=False)
    for i in range(result.n):
        ax.plot(result.t, np.degrees(result.headings[:, i]), color=agent_color(i), linewidth=0.9, label=f"{i + 1}")
    time_label(ax)
    ax.set_ylabel(r"heading $\phi_i$ (deg)")
    _agent_legend(ax, result.n, owned, legend)
    return fig


def _positive(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    return np.where(y > 0, y, np.nan)


@styled
def plot_formation_error(result, *, ax=None, title: str = "Distance to the formation", log: bool = True,
                         legend="auto", final_mapping: bool = True):
    r"""The formation error and the stop error :math:`\sum_i|g_i - p_i|` over time (Figures 2.13, 2.19, 2.26),
    on a log scale so that the convergence shows.

    The formation error :math:`e(t) = \sum_i |p_i - f_{\pi_t(i)} - \bar t|`
    (:func:`~optformation.simulation.formation_error`) is measured against the
    slots of the mapping :math:`\pi_t` in force at :math:`t`; the states at
    which the mapping changed are marked (ticks along the top, and the
    largest upward jump annotated "mapping changed"), and with
    ``final_mapping`` the error under the final mapping :math:`\pi_T`, which
    has no such jumps, is drawn dotted.

    Parameters
    ----------
    result : SimulationResult
    log : bool
        Logarithmic y axis (zeros are left out).
    final_mapping : bool
        Also draw the error under the final mapping when the mapping changed.

    Returns
    -------
    matplotlib Figure
    """
    from matplotlib.lines import Line2D
    from matplotlib.transforms import blended_transform_factory

    from ..simulation import formation_error as _fe

    fig, ax, owned = _axes(ax, title, equal=False)
    kind = "up to translation" if result.displacement else "to the mapped slots"
    fe = np.asarray(result.formation_error, dtype=float)
    y = _positive(fe) if log else fe
    ax.plot(result.t, y, color=SERIES_COLORS[0], linewidth=1.3, label=f"formation error ({kind})")
    ax.plot(result.t, _positive(result.stop_error) if log else result.stop_error, color=SERIES_COLORS[1],
            linewidth=1.0, linestyle="--", label=r"$\sum_i |g_i - p_i|$ (stop rule)")
    changes = mapping_changes(result)
    if changes.size:
        if final_mapping:
            last = result.mapping[-1]
            fin = np.array([_fe(result.positions[k], result.formation, last, displacement=result.displacement)
                            for k in range(result.t.shape[0])])
            ax.plot(result.t, _positive(fin) if log else fin, color=SERIES_COLORS[2], linewidth=1.0, linestyle=":",
                    label="formation error, final mapping")
        tr = blended_transform_factory(ax.transData, ax.transAxes)
        ax.plot(result.t[changes], np.full(changes.size, 0.985), "|", color="0.3", markersize=6, transform=tr,
                clip_on=False, label="_nolegend_")
        jumps = fe[changes] - fe[changes - 1]
        j = int(np.argmax(jumps))
        if jumps[j] > 0:
            k = int(changes[j])
            moved = int(result.communications[k]) if result.communications.size > k else 0
            ax.annotate(f"mapping changed\n({moved} agents re-mapped)" if moved else "mapping changed",
                        (result.t[k], fe[k]), xytext=(0.42, 0.86), textcoords="axes fraction", fontsize=7, va="top",
                        arrowprops=dict(arrowstyle="->", color="0.3", linewidth=0.7), color="0.2")
    if log and np.isfinite(y).any():
        log_scale(ax)
    time_label(ax)
    ax.set_ylabel(f"distance ({LENGTH_UNIT})")
    handles, labels = ax.get_legend_handles_labels()
    if changes.size:
        handles.append(Line2D([], [], color="0.3", marker="|", linestyle="none", markersize=6))
        labels.append(f"mapping changed ({changes.size}x)")
    _legend(ax, owned, legend, handles, labels)
    return fig


@styled
def plot_controls(result, component: str = "x", *, ax=None, title: str | None = None, nominal: bool = False,
                  legend="auto"):
    """Control signal ``u_x`` or ``u_y`` (``component``), or ``"phi"`` (the heading rate), of each agent
    (Figures 2.14-2.15, 2.20-2.21, 2.27-2.28, 3.6)."""
    if component not in ("x", "y", "phi"):
        from ..errors import ValidationError

        raise ValidationError("component", component, "must be 'x', 'y' or 'phi'")
    sym = {"x": "u_x", "y": "u_y", "phi": r"u_\phi"}[component]
    unit = "rad" if component == "phi" else LENGTH_UNIT
    fig, ax, owned = _axes(ax, title if title is not None else f"Control signal ${sym}$", equal=False)
    t = result.t[:-1]
    if component == "phi":
        data = result.nominal_heading_rates if nominal else result.heading_rates
    else:
        c = 0 if component == "x" else 1
        data = (result.nominal_controls if nominal else result.controls)[:, :, c]
    for i in range(result.n):
        ax.step(t, data[:, i], where="post", color=agent_color(i), linewidth=0.8, label=f"{i + 1}")
    time_label(ax)
    ax.set_ylabel(f"${sym}$ ({unit} per time unit)")
    _agent_legend(ax, result.n, owned, legend)
    return fig


@styled
def plot_communication(result, *, ax=None, title: str = "Communication times", legend="auto"):
    """Agents whose mapped slot changed at each state (the thesis's communication times, Figures 2.22, 3.8),
    and the running total on a second axis; one legend for both axes."""
    fig, ax, owned = _axes(ax, title, equal=False)
    comm = np.asarray(result.communications, dtype=float)
    ax.step(result.t, comm, where="mid", color=SERIES_COLORS[0], linewidth=1.0, label="re-mapped agents per step")
    ax2 = ax.twinx()
    ax2.plot(result.t, np.cumsum(comm), color=SERIES_COLORS[1], linewidth=1.0, linestyle="--", label="total (right axis)")
    ax2.grid(False)
    ax2.spines["right"].set_visible(True)
    time_label(ax)
    ax.set_ylabel("re-mapped agents per step", color=SERIES_COLORS[0])
    ax2.set_ylabel("total re-mapped agents", color=SERIES_COLORS[1])
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    if legend in ("outside", "right") and not owned:
        legend_outside(ax, h1 + h2, l1 + l2, bbox_to_anchor=(1.2, 1.0))  # beyond the second axis' labels
    else:
        _legend(ax, owned, legend, h1 + h2, l1 + l2)
    return fig


@styled
def plot_info(result, key: str, *, ax=None, title: str | None = None, legend="auto"):
    """A recorded diagnostic (``result.info[key]``, e.g. ``"avoidance.zeta"``, Figure 3.7): one line per agent for
    ``(T|S, N)`` arrays, one line for ``(T|S,)``."""
    from ..errors import ValidationError

    if key not in result.info:
        raise ValidationError("key", key, "is not a recorded diagnostic; recorded: " + ", ".join(sorted(result.info)))
    data = np.asarray(result.info[key], dtype=float)
    name = key.split(".")[-1]
    fig, ax, owned = _axes(ax, title if title is not None else tex(f"{key.split('.')[0]}: {name}"), equal=False)
    t = result.t[: data.shape[0]]
    if data.ndim == 2 and data.shape[1] == result.n:
        for i in range(result.n):
            ax.plot(t, data[:, i], color=agent_color(i), linewidth=0.9, label=f"{i + 1}")
        _agent_legend(ax, result.n, owned, legend)
    else:
        ax.plot(t, data.reshape(data.shape[0], -1), linewidth=1.0)
    time_label(ax)
    ax.set_ylabel(tex(name))
    return fig


#: rcParams of the animations (720 pixels wide: larger fonts than a printed column)
ANIMATION_RC = dict(RC, **{"font.size": 13.0, "axes.titlesize": 14.0, "axes.labelsize": 13.0, "figure.titlesize": 14.0,
                           "xtick.labelsize": 12.0, "ytick.labelsize": 12.0, "legend.fontsize": 12.0})


def _ffmpeg_available() -> bool:
    import matplotlib

    return shutil.which(str(matplotlib.rcParams["animation.ffmpeg_path"])) is not None


def save_animation(result, path: str | Path, *, fps: int = 12, max_frames: int = 80, width_px: int = GIF_WIDTH_PX,
                   trail: bool = True, mp4: bool | None = None, title: str = "") -> list[Path]:
    """Write the run as an animated GIF ``width_px`` pixels wide and, when ffmpeg is present, an MP4 beside it.

    Parameters
    ----------
    result : SimulationResult
    path : str or Path
        The GIF; the MP4 is ``path`` with the suffix ``.mp4``.
    fps : int
    max_frames : int
        At most this many states (evenly spaced, always the first and the last).
    width_px : int
        Width of the frames (default 720); the height follows the data's
        aspect (even, as H.264 requires).
    trail : bool
        Draw each centre's path so far.
    mp4 : bool, optional
        None (default): write the MP4 when ffmpeg is found
        (``shutil.which`` of matplotlib's ``animation.ffmpeg_path``), skip it
        silently otherwise; True: require it; False: never.
    title : str
        Shown above the time stamp.

    Returns
    -------
    list of Path
        The files written: the GIF, then the MP4 if any.
    """
    from matplotlib.animation import FFMpegWriter

    from ..errors import ValidationError

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    want_mp4 = _ffmpeg_available() if mp4 is None else bool(mp4)
    if mp4 and not _ffmpeg_available():
        raise ValidationError("mp4", mp4, "needs ffmpeg (not found on PATH)")
    T = result.t.shape[0]
    frames = np.unique(np.linspace(0, T - 1, min(T, max(2, int(max_frames)))).round().astype(int))
    n = result.n
    colors = _colors(n)
    # fixed limits: everything the agents cover in the frames shown (axis-aligned half-extents of each ellipse)
    P, H = result.positions[frames], result.headings[frames]
    a, b = result.a[None, :], result.b[None, :]
    hx = np.sqrt((a * np.cos(H)) ** 2 + (b * np.sin(H)) ** 2)
    hy = np.sqrt((a * np.sin(H)) ** 2 + (b * np.cos(H)) ** 2)
    half = np.stack([hx, hy], axis=-1)
    tgt = result.targets(-1)
    lo = np.minimum((P - half).reshape(-1, 2).min(axis=0), tgt.min(axis=0))
    hi = np.maximum((P + half).reshape(-1, 2).max(axis=0), tgt.max(axis=0))
    pad = 0.03 * float(max(hi - lo)) + 1e-9
    lo, hi = lo - pad, hi + pad
    dpi = 100
    w_in = int(width_px) / dpi
    aspect = float((hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-12))
    # axes about 85 % of the width, plus room for the titles, the x label and the legend
    h_px = int(round(int(width_px) * float(np.clip(0.85 * aspect + 0.2, 0.5, 1.3))))
    h_px += h_px % 2
    with plt.rc_context(ANIMATION_RC):
        fig = plt.figure(figsize=(w_in, h_px / dpi), dpi=dpi, layout="constrained")
        ax = fig.add_subplot()
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        xy_labels(ax)
        slots = draw_slots(ax, tgt, label="formation slot (final mapping)", zorder=2, markersize=8, markeredgewidth=1.2)
        patches = draw_agents(ax, result.ellipses(0), colors, fill=True, linewidth=1.4)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        trails = [ax.plot([], [], color=colors[i], linewidth=0.9, alpha=0.7)[0] for i in range(n)] if trail else []
        import matplotlib.patheffects as pe

        labels = []
        if n <= LABEL_LIMIT:
            for i in range(n):
                lab = ax.text(0, 0, str(i + 1), fontsize=13, fontweight="bold", ha="center", va="center",
                              color="0.1", zorder=7)
                lab.set_path_effects([pe.withStroke(linewidth=2.5, foreground="white")])
                labels.append(lab)
        from matplotlib.patches import Patch

        figure_legend(fig, [Patch(facecolor=(0.5, 0.5, 0.5, 0.35), edgecolor="0.3", label="agent"), slots],
                      where="lower center", ncol=2)
        stamp = ax.set_title(" ")
        if title:
            fig.suptitle(tex(title))

        def draw(k):
            k = int(k)
            for i, p in enumerate(patches):
                p.set_center(tuple(result.positions[k, i]))
                p.set_angle(float(np.degrees(result.headings[k, i])))
            for i, line in enumerate(trails):
                line.set_data(result.positions[: k + 1, i, 0], result.positions[: k + 1, i, 1])
            for i, lab in enumerate(labels):
                lab.set_position(tuple(result.positions[k, i]))
            stamp.set_text(f"$t$ = {result.t[k]:.2f}  (step {k})")

        draw(frames[-1])
        fig.draw_without_rendering()
        fig.set_layout_engine("none")  # freeze the layout: no jitter between frames
        moving = [*patches, *trails, *labels, stamp]
        written = []
        try:
            written.append(_write_gif(fig, moving, draw, frames, path, fps))
            if want_mp4:
                for a in moving:
                    a.set_animated(False)
                mp4_path = path.with_suffix(".mp4")
                mw = FFMpegWriter(fps=int(fps), codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
                with mw.saving(fig, str(mp4_path), dpi):
                    for k in frames:
                        draw(k)
                        mw.grab_frame()
                written.append(mp4_path)
        finally:
            plt.close(fig)
    return written


def _write_gif(fig, moving, draw, frames, path: Path, fps: int) -> Path:
    """Render ``frames`` by blitting (the static part is drawn once, matplotlib's ``copy_from_bbox`` /
    ``restore_region`` / ``draw_artist``) and write them with Pillow's GIF writer on one shared palette."""
    from PIL import Image

    canvas = fig.canvas
    for a in moving:
        a.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in frames:
        canvas.restore_region(background)
        draw(k)
        for a in moving:
            a.axes.draw_artist(a) if a.axes is not None else fig.draw_artist(a)
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        images.append(Image.fromarray(np.ascontiguousarray(rgb)))
    palette = images[-1].quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    frames_p = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    frames_p[0].save(path, save_all=True, append_images=frames_p[1:], duration=int(round(1000.0 / max(int(fps), 1))),
                     loop=0, optimize=False)
    return path


def animate(result, path: str | Path, *, fps: int = 12, max_frames: int = 80, dpi: int | None = None,
            trail: bool = True, mp4: bool = False, width_px: int = GIF_WIDTH_PX) -> Path:
    """Write an animated GIF of the run (720 pixels wide, matplotlib's PillowWriter) and return its path.

    At most ``max_frames`` states are shown (evenly spaced, always including
    the first and the last).  ``dpi`` is accepted for compatibility and
    ignored: the width is ``width_px``.  With ``mp4`` an MP4 is written
    beside the GIF as well (see :func:`save_animation`).
    """
    return save_animation(result, path, fps=fps, max_frames=max_frames, width_px=width_px, trail=trail,
                          mp4=mp4)[0]


_write_animation = animate


def save_figures(result, out_dir: str | Path, *, animate: bool = False, title: str = "", prefix: str = "",
                 every: int | None = None, mp4: bool | None = None) -> list[Path]:
    """Write every figure of this module as PNG (and, with ``animate``, the GIF and, when ffmpeg is present,
    the MP4) into ``out_dir``.

    Files: ``trajectories.png``, ``min_distance.png``, ``headings.png``,
    ``formation_error.png``, ``controls_x.png``, ``controls_y.png``,
    ``communication.png``, one ``info_<key>.png`` per recorded per-agent
    diagnostic whose name contains ``zeta`` (Figure 3.7), and
    ``animation.gif`` (``animation.mp4``); each name prefixed by ``prefix``.
    """
    out = Path(out_dir)
    suffix = f": {title}" if title else ""
    paths = [
        save(plot_trajectories(result, every=every, title="Trajectories" + suffix), out / f"{prefix}trajectories.png"),
        save(plot_min_distance(result), out / f"{prefix}min_distance.png"),
        save(plot_headings(result), out / f"{prefix}headings.png"),
        save(plot_formation_error(result), out / f"{prefix}formation_error.png"),
    ]
    if result.steps > 0:
        paths.append(save(plot_controls(result, "x"), out / f"{prefix}controls_x.png"))
        paths.append(save(plot_controls(result, "y"), out / f"{prefix}controls_y.png"))
    paths.append(save(plot_communication(result), out / f"{prefix}communication.png"))
    for key in sorted(result.info):
        if "zeta" in key.split(".")[-1]:
            safe = key.replace(".", "_")
            paths.append(save(plot_info(result, key), out / f"{prefix}info_{safe}.png"))
    if animate:
        paths += save_animation(result, out / f"{prefix}animation.gif", mp4=mp4, title=title)
    return paths
