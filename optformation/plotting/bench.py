r"""The figure of ``optformation bench``: quality as the gap to the best contender, and time.

:func:`plot_bench` takes the rows of one task (as written to
``bench-<task>.csv``) and draws two panels over the task's instances, one
colour and marker per contender (a dot plot: absolute costs hide 1 % gaps,
per-cent gaps on a log axis show them):

(a) quality:

    - ``mapping``: the gap to the best contender,
      :math:`100\,(L/L_{best} - 1)` %, of the total moving distance (2.22);
    - ``special_formation``: the gap of the expected cost to the best
      *feasible* (overlap-free) contender; a contender whose answer overlaps
      is drawn hollow and marked in the legend;
    - ``avoidance``: the gap of the total path length to the shortest run that
      converged without collision; a run that collided or did not converge is
      drawn hollow;
    - ``distance``: the largest error against the reference distances (no
      "best" to compare with: the reference is exact);

    a gap of exactly 0 (the best itself) cannot sit on a log axis: it is
    drawn as an open triangle on the bottom edge, "best (gap 0)";
(b) time per call (``µs`` per pair, ``ms`` per mapping, ``s`` per special
    formation or simulation), log axis.

Contenders whose call failed (``status`` not ``ok``) are left out and named
in the legend.
"""

from __future__ import annotations

import math
import os
from typing import Any, Sequence

import numpy as np

from . import save
from .style import MICRO, figure_legend, log_scale, new_figure, panel_title, series_style, styled

__all__ = ["plot_bench", "quality_gaps"]

#: time column of each task and its unit as printed
_TIME = {
    "distance": ("time per pair (us)", f"time per pair ({MICRO}s)"),
    "mapping": ("time (ms)", "time per instance (ms)"),
    "special_formation": ("time (s)", "time per instance (s)"),
    "avoidance": ("time (s)", "time per simulation (s)"),
    "navigation": ("ms per step", "CPU time per step (ms)"),
}


def _finite(v) -> bool:
    try:
        return v is not None and math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _ok(r: dict) -> bool:
    return str(r.get("status", "ok")) == "ok"


def quality_gaps(task: str, rows: Sequence[dict]) -> tuple[list[float], list[bool], str]:
    """Per row: the plotted quality value, whether the row is "good" (feasible, collision-free, converged),
    and the axis label.

    ``mapping`` and ``special_formation`` take the bench's own gap column (in
    per cent); ``avoidance`` computes the path-length gap to the shortest good
    run of the same instance; ``distance`` the largest error.
    """
    if task == "distance":
        return ([float(r.get("max error", float("nan"))) for r in rows],
                [int(r.get("misclassified overlaps", 0)) == 0 for r in rows],
                "largest error against the reference (units)")
    if task == "mapping":
        return ([100.0 * float(r.get("gap to best", float("nan"))) for r in rows], [True] * len(rows),
                "gap to the best contender (%)")
    if task == "special_formation":
        return ([100.0 * float(r.get("gap to best feasible", float("nan"))) for r in rows],
                [int(r.get("overlapping pairs", 0)) == 0 for r in rows],
                "gap to the best feasible contender (%)")
    if task == "avoidance":
        good = [bool(r.get("converged")) and not bool(r.get("collided")) and _ok(r) for r in rows]
        best: dict[Any, float] = {}
        for r, g in zip(rows, good):
            v = r.get("path length")
            if g and _finite(v):
                best[r["instance"]] = min(best.get(r["instance"], math.inf), float(v))
        vals = []
        for r in rows:
            v, b = r.get("path length"), best.get(r["instance"])
            vals.append(100.0 * (float(v) / b - 1.0) if _finite(v) and b and math.isfinite(b) and b > 0 else float("nan"))
        return vals, good, "path length, gap to the shortest good run (%)"
    if task == "navigation":
        good = [bool(r.get("arrived")) and int(r.get("colliding steps") or 0) == 0 and _ok(r) for r in rows]
        best_m: dict[Any, float] = {}
        for r, g in zip(rows, good):
            v = r.get("makespan")
            if g and _finite(v):
                best_m[r["instance"]] = min(best_m.get(r["instance"], math.inf), float(v))
        vals = []
        for r in rows:
            v, b = r.get("makespan"), best_m.get(r["instance"])
            vals.append(100.0 * (float(v) / b - 1.0) if _finite(v) and b and math.isfinite(b) and b > 0 else float("nan"))
        return vals, good, "makespan, gap to the fastest good run (%)"
    from ..errors import ValidationError

    raise ValidationError("task", task, "must be one of distance, mapping, special_formation, avoidance, navigation")


@styled
def plot_bench(task: str, rows: Sequence[dict], path: str | os.PathLike | None = None, *, title: str | None = None):
    """Two panels (module docstring) for the rows of one bench task; saved to ``path`` when given.

    Parameters
    ----------
    task : {"distance", "mapping", "special_formation", "avoidance", "navigation"}
    rows : sequence of dict
        The rows of :func:`optformation.bench.run_bench` (keys ``instance``,
        ``contender``, ``status`` and the task's quality and time columns).
    path : str or PathLike, optional
    title : str, optional
        Default ``"optformation bench: <task>"``.

    Returns
    -------
    matplotlib Figure
    """
    from matplotlib.lines import Line2D
    from matplotlib.transforms import blended_transform_factory

    from ..errors import ValidationError

    if task not in _TIME:
        raise ValidationError("task", task, "must be one of " + ", ".join(_TIME))
    rows = list(rows)
    if not rows:
        raise ValidationError("rows", rows, "nothing to plot")
    values, good, qlabel = quality_gaps(task, rows)
    tkey, tlabel = _TIME[task]
    instances = list(dict.fromkeys(r["instance"] for r in rows))
    names = list(dict.fromkeys(r["contender"] for r in rows))
    if len(instances) <= 5:  # side by side
        fig, (aq, at) = new_figure("double", 0.42, ncols=2)
    else:  # one above the other, the instance names once
        fig, (aq, at) = new_figure("double", 0.62, nrows=2, sharex=True)
    x = np.arange(len(instances), dtype=float)
    w = 0.7 / max(1, len(names))
    tr = blended_transform_factory(aq.transData, aq.transAxes)
    handles, zero_seen, bad_seen, failed = [], False, False, []
    positive = timed = False
    for k, name in enumerate(names):
        st = series_style(k)
        off = (k - (len(names) - 1) / 2.0) * w
        q = np.full(len(instances), np.nan)
        t = np.full(len(instances), np.nan)
        g = np.ones(len(instances), dtype=bool)
        for r, v, ok in zip(rows, values, good):
            if r["contender"] != name:
                continue
            i = instances.index(r["instance"])
            if not _ok(r):
                failed.append(name)
                continue
            q[i] = v
            t[i] = float(r.get(tkey, float("nan")))
            g[i] = ok
        for mask, filled in ((g, True), (~g, False)):
            m = mask & np.isfinite(q) & (q > 0)
            if m.any():
                positive = True
                aq.plot(x[m] + off, q[m], linestyle="none", marker=st["marker"], color=st["color"], markersize=5,
                        markerfacecolor=st["color"] if filled else "none")
            z = mask & np.isfinite(q) & (q <= 0)
            if z.any():
                zero_seen = True
                aq.plot(x[z] + off, np.full(z.sum(), 0.03), linestyle="none", marker="v", markersize=5,
                        color=st["color"], markerfacecolor="none", transform=tr, clip_on=False)
            if (~g).any():
                bad_seen = True
        m = np.isfinite(t) & (t > 0)
        timed = timed or bool(m.any())
        at.plot(x[m] + off, t[m], linestyle="none", marker=st["marker"], color=st["color"], markersize=5)
        role = next((r.get("role") for r in rows if r["contender"] == name), None)
        handles.append(Line2D([], [], linestyle="none", marker=st["marker"], color=st["color"], markersize=5,
                              label=f"{name}" + (f" ({role})" if role and role != "optimisation" else "")
                              + (" - failed on some instances" if name in failed else "")))
    if zero_seen:
        handles.append(Line2D([], [], linestyle="none", marker="v", markersize=5, color="0.3", markerfacecolor="none",
                              label="best (gap 0), bottom edge" if task != "distance" else "error 0, bottom edge"))
    if bad_seen:
        hollow = {"special_formation": "overlapping answer", "avoidance": "collided or not converged",
                  "distance": "misclassified an overlap"}.get(task, "not feasible")
        handles.append(Line2D([], [], linestyle="none", marker="o", markersize=5, color="0.3", markerfacecolor="none",
                              label=f"hollow: {hollow}"))
    if positive:
        log_scale(aq)
    if timed:
        log_scale(at)
    stacked = len(instances) > 5
    for ax in (aq, at):
        ax.set_xticks(x)
        ax.set_xticklabels(instances, rotation=30, ha="right")
        ax.set_xlim(-0.6, len(instances) - 0.4)
        ax.grid(False, axis="x")
        if not (stacked and ax is aq):
            ax.set_xlabel("instance")
    if stacked:
        aq.tick_params(labelbottom=False)
    aq.set_ylabel(qlabel)
    at.set_ylabel(tlabel)
    panel_title(aq, "a", "quality")
    panel_title(at, "b", "time")
    fig.suptitle(title if title is not None else f"optformation bench: {task.replace('_', ' ')}")
    figure_legend(fig, handles, ncol=min(len(handles), 3))
    if path is not None:
        save(fig, path)
    return fig
