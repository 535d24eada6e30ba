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

Agents are numbered from 1 in every figure, as in the thesis.  Each
``plot_*`` function returns a :class:`matplotlib.figure.Figure` (pass ``ax``
to draw into existing axes); :func:`animate` and :func:`save_figures` write
files and return their paths.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import agent_color, draw_ellipses, new_axes, plt, save

__all__ = [
    "plot_trajectories",
    "plot_min_distance",
    "plot_headings",
    "plot_formation_error",
    "plot_controls",
    "plot_communication",
    "plot_info",
    "animate",
    "save_figures",
]

#: above this many agents, per-agent legends and ellipse labels are left out
LABEL_LIMIT = 20


def _axes(ax, title: str, *, equal: bool, figsize=(6.4, 4.4)):
    if ax is not None:
        if title:
            ax.set_title(title)
        return ax.figure, ax
    return new_axes(title, equal=equal, figsize=figsize)


def _ellipse_segments(result, k: int, n_points: int = 73) -> np.ndarray:
    E = result.ellipses(k)
    theta = np.linspace(0.0, 2.0 * np.pi, n_points)
    return E.boundary_points(np.broadcast_to(theta, (len(E), n_points)))


def _colors(n: int) -> list:
    return [agent_color(i) for i in range(n)]


def _agent_legend(ax, n: int) -> None:
    if n <= LABEL_LIMIT:
        ax.legend(fontsize=7, ncol=2 if n > 5 else 1, loc="best")


def plot_trajectories(result, *, every: int | None = None, ax=None, title: str = "Trajectories",
                      show_formation: bool = True, show_snapshots: bool = True):
    """Centre paths with the ellipses at the start (dashed), the end (solid) and every ``every`` steps.

    Initial centres are marked with triangles (the thesis's legend
    :math:`\\triangle`), agent numbers (1-based) are written at the start and
    end ellipses, and the formation slots the agents are mapped to at the end
    (translated, for displacement formations) are crosses.
    """
    from matplotlib.collections import LineCollection

    fig, ax = _axes(ax, title, equal=True, figsize=(6.6, 6.0))
    n, S = result.n, result.steps
    colors = _colors(n)
    P = result.positions
    for i in range(n):
        ax.plot(P[:, i, 0], P[:, i, 1], color=colors[i], linewidth=1.0, alpha=0.8)
    ax.scatter(P[0, :, 0], P[0, :, 1], marker="^", s=22, c=colors, zorder=3, label="initial position")
    if show_snapshots and S > 1:
        every = max(1, S // 8) if every is None else max(1, int(every))
        for k in range(every, S, every):
            segs = _ellipse_segments(result, k)
            ax.add_collection(LineCollection(segs, colors=colors, linewidths=0.5, alpha=0.3))
    if n <= 60:
        draw_ellipses(ax, result.ellipses(0), colors=colors, linestyle="--", linewidth=0.9, alpha=0.8)
        draw_ellipses(ax, result.ellipses(-1), colors=colors, linewidth=1.4)
    else:
        ax.add_collection(LineCollection(_ellipse_segments(result, 0), colors=colors, linewidths=0.6, linestyles="--"))
        ax.add_collection(LineCollection(_ellipse_segments(result, -1), colors=colors, linewidths=1.0))
    if n <= LABEL_LIMIT:  # agent numbers (1-based) beside the start and end centres
        for k in (0, -1):
            for i in range(n):
                ax.annotate(str(i + 1), P[k, i], xytext=(4, 4), textcoords="offset points", fontsize=8,
                            color=colors[i], fontweight="bold" if k == -1 else "normal")
    if show_formation:
        tgt = result.targets(-1)
        ax.scatter(tgt[:, 0], tgt[:, 1], marker="x", s=28, c="k", linewidths=1.0, zorder=4, label="formation slot")
    ax.autoscale_view()
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.legend(fontsize=7, loc="best")
    return fig


def plot_min_distance(result, *, ax=None, title: str = "Minimum distance to the nearest agent", d_safe: float | None = None):
    """Exact distance of each agent to its nearest neighbour over time (with 0 and ``d_safe`` marked)."""
    fig, ax = _axes(ax, title, equal=False)
    n = result.n
    md = np.where(np.isfinite(result.min_distance), result.min_distance, np.nan)
    for i in range(n):
        ax.plot(result.t, md[:, i], color=agent_color(i), linewidth=1.0, label=f"agent {i + 1}")
    ax.axhline(0.0, color="r", linewidth=0.8)
    d_safe = d_safe if d_safe is not None else result.meta.get("d_safe")
    if d_safe is not None:
        ax.axhline(float(d_safe), color="k", linestyle="--", linewidth=0.8, label=f"d_safe = {float(d_safe):g}")
    for s, i, j, d in result.collisions[:50]:
        ax.plot(result.t[min(s + 1, result.steps)], 0.0, "rx", markersize=6)
    ax.set_xlabel("t")
    ax.set_ylabel("minimum distance")
    ax.grid(True, alpha=0.3)
    _agent_legend(ax, n)
    return fig


def plot_headings(result, *, ax=None, title: str = "Heading angles"):
    """Heading of each agent over time, in degrees."""
    fig, ax = _axes(ax, title, equal=False)
    for i in range(result.n):
        ax.plot(result.t, np.degrees(result.headings[:, i]), color=agent_color(i), linewidth=1.0, label=f"agent {i + 1}")
    ax.set_xlabel("t")
    ax.set_ylabel("heading (deg)")
    ax.grid(True, alpha=0.3)
    _agent_legend(ax, result.n)
    return fig


def plot_formation_error(result, *, ax=None, title: str = "Distance to the formation", log: bool = False):
    r"""The formation error (:func:`~optformation.simulation.formation_error`) and the stop error :math:`\sum_i|g_i - p_i|` over time."""
    fig, ax = _axes(ax, title, equal=False)
    kind = "up to translation" if result.displacement else "to the mapped slots"
    ax.plot(result.t, result.formation_error, color="C0", linewidth=1.3, label=f"formation error ({kind})")
    ax.plot(result.t, result.stop_error, color="C1", linewidth=1.0, linestyle="--", label=r"$\sum_i |g_i - p_i|$")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("t")
    ax.set_ylabel("distance")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_controls(result, component: str = "x", *, ax=None, title: str | None = None, nominal: bool = False):
    """Control signal ``u_x`` or ``u_y`` (``component``), or ``"phi"`` (the heading rate), of each agent."""
    if component not in ("x", "y", "phi"):
        from ..errors import ValidationError

        raise ValidationError("component", component, "must be 'x', 'y' or 'phi'")
    label = {"x": "u_x", "y": "u_y", "phi": "u_phi"}[component]
    fig, ax = _axes(ax, title if title is not None else f"Control signal {label}", equal=False)
    t = result.t[:-1]
    if component == "phi":
        data = result.nominal_heading_rates if nominal else result.heading_rates
    else:
        c = 0 if component == "x" else 1
        data = (result.nominal_controls if nominal else result.controls)[:, :, c]
    for i in range(result.n):
        ax.step(t, data[:, i], where="post", color=agent_color(i), linewidth=0.9, label=f"agent {i + 1}")
    ax.set_xlabel("t")
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    _agent_legend(ax, result.n)
    return fig


def plot_communication(result, *, ax=None, title: str = "Communication times"):
    """Agents whose mapped slot changed at each state (the thesis's communications), and the running total."""
    fig, ax = _axes(ax, title, equal=False)
    ax.step(result.t, result.communications, where="mid", color="C0", linewidth=1.0, label="per step")
    ax2 = ax.twinx()
    ax2.plot(result.t, np.cumsum(result.communications), color="C3", linewidth=1.0, label="total")
    ax.set_xlabel("t")
    ax.set_ylabel("communications per step")
    ax2.set_ylabel("total")
    ax.grid(True, alpha=0.3)
    return fig


def plot_info(result, key: str, *, ax=None, title: str | None = None):
    """A recorded diagnostic (``result.info[key]``, e.g. ``"avoidance.zeta"``): one line per agent for ``(T|S, N)``
    arrays, one line for ``(T|S,)``."""
    from ..errors import ValidationError

    if key not in result.info:
        raise ValidationError("key", key, "is not a recorded diagnostic; recorded: " + ", ".join(sorted(result.info)))
    data = np.asarray(result.info[key], dtype=float)
    fig, ax = _axes(ax, title if title is not None else key, equal=False)
    t = result.t[: data.shape[0]]
    if data.ndim == 2 and data.shape[1] == result.n:
        for i in range(result.n):
            ax.plot(t, data[:, i], color=agent_color(i), linewidth=1.0, label=f"agent {i + 1}")
        _agent_legend(ax, result.n)
    else:
        ax.plot(t, data.reshape(data.shape[0], -1), linewidth=1.0)
    ax.set_xlabel("t")
    ax.set_ylabel(key.split(".")[-1])
    ax.grid(True, alpha=0.3)
    return fig


def animate(result, path: str | Path, *, fps: int = 12, max_frames: int = 80, dpi: int = 72, trail: bool = True) -> Path:
    """Write an animated GIF of the run (matplotlib's PillowWriter) and return its path.

    At most ``max_frames`` states are shown (evenly spaced, always including
    the first and the last).
    """
    from matplotlib.animation import PillowWriter
    from matplotlib.collections import LineCollection

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    T = result.t.shape[0]
    frames = np.unique(np.linspace(0, T - 1, min(T, max(2, int(max_frames)))).round().astype(int))
    n = result.n
    colors = _colors(n)
    fig, ax = new_axes("", figsize=(5.6, 5.0))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xticks([])  # tick labels would dominate the time per frame
    ax.set_yticks([])
    # fixed limits: everything the agents visit
    segs_all = np.concatenate([_ellipse_segments(result, 0), _ellipse_segments(result, -1)], axis=0).reshape(-1, 2)
    pts = np.concatenate([segs_all, result.positions.reshape(-1, 2), result.targets(-1)], axis=0)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * float(max(hi - lo)) + 1e-9
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    tgt = result.targets(-1)
    ax.scatter(tgt[:, 0], tgt[:, 1], marker="x", s=20, c="k", linewidths=0.8)
    coll = LineCollection(_ellipse_segments(result, 0), colors=colors, linewidths=1.2)
    ax.add_collection(coll)
    trails = [ax.plot([], [], color=colors[i], linewidth=0.7, alpha=0.6)[0] for i in range(n)] if trail else []
    labels = [ax.text(0, 0, str(i + 1), fontsize=7, ha="center", va="center", color=colors[i]) for i in range(n)] if n <= LABEL_LIMIT else []
    stamp = ax.set_title("")

    def draw(k):
        coll.set_segments(_ellipse_segments(result, int(k)))
        for i, line in enumerate(trails):
            line.set_data(result.positions[: k + 1, i, 0], result.positions[: k + 1, i, 1])
        for i, lab in enumerate(labels):
            lab.set_position(result.positions[k, i])
        stamp.set_text(f"t = {result.t[k]:.3g}  (step {k})")
        return [coll, *trails, *labels, stamp]

    writer = PillowWriter(fps=int(fps))
    try:
        with writer.saving(fig, str(path), dpi):
            for k in frames:
                draw(int(k))
                writer.grab_frame()
    finally:
        plt.close(fig)
    return path


_write_animation = animate


def save_figures(result, out_dir: str | Path, *, animate: bool = False, title: str = "", prefix: str = "",
                 every: int | None = None) -> list[Path]:
    """Write every figure of this module as PNG (and the GIF with ``animate``) into ``out_dir``.

    Files: ``trajectories.png``, ``min_distance.png``, ``headings.png``,
    ``formation_error.png``, ``controls_x.png``, ``controls_y.png``,
    ``communication.png``, one ``info_<key>.png`` per recorded per-agent
    diagnostic whose name contains ``zeta`` (Figure 3.7), and
    ``animation.gif``; each name prefixed by ``prefix``.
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
        paths.append(_write_animation(result, out / f"{prefix}animation.gif"))
    return paths
