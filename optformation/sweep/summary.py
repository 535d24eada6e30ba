r"""The summary of a sweep: statistics grouped over seeds, as Markdown, CSV and plots.

Rows are grouped by the sweep's ``group_by`` axes (default: every axis), so
each group collects the seeds of one cell.  For every summarised metric the
finite values of the group's successful rows give

.. math::

    \bar x = \frac1n\sum_i x_i, \qquad
    s = \sqrt{\frac{1}{n-1}\sum_i (x_i - \bar x)^2}, \qquad
    \bar x \pm t_{0.975,\,n-1}\,\frac{s}{\sqrt n}

(mean, sample standard deviation, Student-t 95 % confidence interval of the
mean; ``n = 1`` has no spread and no interval).  Every group also counts its
runs, its failed rows and, for each counted boolean metric (``collided``,
``stalled``, ...), the successful runs where it is true.

Files: ``summary.md`` (a counts table and one table per metric),
``summary.csv`` (one line per group and metric: the grouping axes, then
:data:`SUMMARY_COLUMNS`, ``values`` being the number of finite values) and ``plots/<metric>.png``
(mean with its 95 % interval against the first axis that varies, one series
per combination of the other grouping axes) plus ``plots/counts.png``.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .kinds import SUMMARY_COLUMNS
from .spec import Sweep

__all__ = ["SUMMARY_COLUMNS", "MetricStats", "GroupStats", "summarise", "markdown", "write_summary", "plot_summary", "mean_ci"]


@functools.lru_cache(maxsize=None)
def _t_quantile(p: float, dof: int) -> float:
    from scipy import stats

    return float(stats.t.ppf(p, dof))


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float, float]:
    """``(mean, std, low, high)`` of the finite ``values`` (Student-t interval of the mean).

    Empty input gives NaNs; one value gives its mean and NaN spread/interval.
    """
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return math.nan, math.nan, math.nan, math.nan
    m = float(x.mean())
    if n == 1:
        return m, math.nan, math.nan, math.nan
    s = float(x.std(ddof=1))
    half = _t_quantile(0.5 + level / 2, n - 1) * s / math.sqrt(n)
    return m, s, m - half, m + half


@dataclass(frozen=True)
class MetricStats:
    """Statistics of one metric in one group (over the finite values of its ok rows)."""

    n: int
    mean: float
    std: float
    ci_low: float
    ci_high: float
    min: float
    max: float


@dataclass(frozen=True)
class GroupStats:
    """One group (a cell of the grouping axes) of a sweep's table."""

    labels: tuple
    runs: int
    failed: int
    counts: dict
    metrics: dict


def summarise(sweep: Sweep, table) -> list[GroupStats]:
    """The groups of ``table`` (a results table of ``sweep``), in order of first appearance."""
    rows = table.to_pylist() if table.num_rows else []
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(a) for a in sweep.group_by), []).append(r)
    out = []
    for labels, rs in groups.items():
        ok = [r for r in rs if r.get("status") == "ok"]
        counts = {c: sum(1 for r in ok if r.get(c) is True) for c in sweep.counts}
        metrics = {}
        for m in sweep.summary:
            # numbers (bools as 0/1); None and strings are left out
            vals = [float(v) for v in (r.get(m) for r in ok) if isinstance(v, (int, float))]
            arr = np.asarray(vals, dtype=float)
            arr = arr[np.isfinite(arr)]
            mean, std, lo, hi = mean_ci(arr)
            metrics[m] = MetricStats(
                n=int(arr.size), mean=mean, std=std, ci_low=lo, ci_high=hi,
                min=float(arr.min()) if arr.size else math.nan,
                max=float(arr.max()) if arr.size else math.nan,
            )
        out.append(GroupStats(labels=labels, runs=len(rs), failed=len(rs) - len(ok), counts=counts, metrics=metrics))
    return out


def _fmt(x: float) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.4g}"


def _label(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v).replace("|", "\\|")


def markdown(sweep: Sweep, groups: Sequence[GroupStats], *, expected: int, rows: int, missing: int) -> str:
    """The Markdown summary (counts table, then one table per summarised metric)."""
    from .._version import __version__

    failed = sum(g.failed for g in groups)
    lines = [f"# Sweep `{sweep.name}`: {sweep.title}", ""]
    if sweep.description:
        lines += [sweep.description.strip(), ""]
    lines += [
        f"Task kind `{sweep.kind}`; {sweep.n_tasks} tasks ({len(sweep.seeds)} seeds x {sweep.n_cells} cells)"
        + ("" if expected == sweep.n_tasks else f", the first {expected} run (--limit)")
        + f"; {rows} rows, {failed} failed, {missing} missing; optformation {__version__}.",
        "Statistics over the seeds of each group, from its successful runs: mean, sample standard deviation,"
        " Student-t 95 % confidence interval of the mean.",
        "",
    ]
    keys = list(sweep.group_by)
    head = keys + ["runs", "failed"] + [f"{c} (count)" for c in sweep.counts]
    lines += ["## Counts", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        cells = [_label(v) for v in g.labels] + [str(g.runs), str(g.failed)] + [str(g.counts[c]) for c in sweep.counts]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for m in sweep.summary:
        head = keys + ["values", "mean", "std", "95 % CI", "min", "max"]
        lines += [f"## {m}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for g in groups:
            s = g.metrics[m]
            ci = "-" if not math.isfinite(s.ci_low) else f"[{_fmt(s.ci_low)}, {_fmt(s.ci_high)}]"
            cells = [_label(v) for v in g.labels] + [str(s.n), _fmt(s.mean), _fmt(s.std), ci, _fmt(s.min), _fmt(s.max)]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _summary_table(sweep: Sweep, groups: Sequence[GroupStats]):
    from .rows import to_table

    recs = []
    for g in groups:
        base = dict(zip(sweep.group_by, g.labels))
        base.update(runs=g.runs, failed=g.failed)
        base.update({f"{c}_count": g.counts[c] for c in sweep.counts})
        if not sweep.summary:
            recs.append(dict(base))
        for m in sweep.summary:
            s = g.metrics[m]
            recs.append({**base, "metric": m, "values": s.n, "mean": s.mean, "std": s.std, "ci_low": s.ci_low,
                         "ci_high": s.ci_high, "min": s.min, "max": s.max})
    return to_table(recs)


def plot_summary(sweep: Sweep, groups: Sequence[GroupStats], plots_dir: str | os.PathLike) -> list[Path]:
    """``plots_dir/<metric>.png`` per summarised metric, and ``counts.png``; returns the paths.

    The x axis is ``record.plot_x`` (default: the first grouping axis with
    more than one value), one panel per value of ``record.plot_panels``
    (default: none), one series per combination of the other grouping axes;
    each point is a group's mean with its 95 % interval.
    """
    from matplotlib.figure import Figure

    from .._io import atomic_path

    plots_dir = Path(plots_dir)
    plots_dir.mkdir(parents=True, exist_ok=True)
    keys = list(sweep.group_by)
    if sweep.plot_x is not None:
        xi = keys.index(sweep.plot_x)
    else:
        xi = next((k for k in range(len(keys)) if len({g.labels[k] for g in groups}) > 1), None)
    pi = keys.index(sweep.plot_panels) if sweep.plot_panels is not None else None
    panels: dict[Any, dict[tuple, list[GroupStats]]] = {}
    for g in groups:
        pkey = g.labels[pi] if pi is not None else None
        skey = tuple(v for k, v in enumerate(g.labels) if k not in (xi, pi))
        panels.setdefault(pkey, {}).setdefault(skey, []).append(g)
    xs_all = list(dict.fromkeys(g.labels[xi] for g in groups)) if xi is not None else [""]
    numeric = xi is not None and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs_all)
    others = [keys[k] for k in range(len(keys)) if k not in (xi, pi)]

    def xpos(g, j, nser):
        if xi is None:
            return 0.0
        if numeric:
            return float(g.labels[xi])
        width = 0.8 / max(nser, 1)
        return xs_all.index(g.labels[xi]) - 0.4 + width * (j + 0.5)

    def name(skey):
        return ", ".join(f"{k}={_label(v)}" for k, v in zip(others, skey)) or sweep.name

    paths = []
    npan = len(panels)
    cols = min(npan, 3)
    rows_ = math.ceil(npan / cols)
    for m in sweep.summary:
        fig = Figure(figsize=(6.5 * cols, 4.2 * rows_), layout="constrained")
        axes = fig.subplots(rows_, cols, squeeze=False)
        for ax, (pkey, series) in zip(axes.flat, panels.items()):
            for j, (skey, gs) in enumerate(series.items()):
                x = np.array([xpos(g, j, len(series)) for g in gs])
                y = np.array([g.metrics[m].mean for g in gs])
                lo = np.array([g.metrics[m].ci_low for g in gs])
                hi = np.array([g.metrics[m].ci_high for g in gs])
                err = np.vstack([np.where(np.isfinite(lo), y - lo, 0.0), np.where(np.isfinite(hi), hi - y, 0.0)])
                ax.errorbar(x, y, yerr=err, marker="o", capsize=3, linestyle="-" if numeric else "none",
                            label=name(skey))
            if xi is not None:
                ax.set_xlabel(keys[xi])
                if not numeric:
                    ax.set_xticks(range(len(xs_all)), [_label(v) for v in xs_all], rotation=30, ha="right",
                                  fontsize="small")
            else:
                ax.set_xticks([])
            ax.set_ylabel(f"{m} (mean, 95 % CI)")
            ax.set_title(f"{sweep.name}: {m}" + ("" if pi is None else f" ({keys[pi]}={_label(pkey)})"))
            ax.grid(alpha=0.3)
            if len(series) > 1:
                ax.legend(fontsize="small")
        for ax in list(axes.flat)[npan:]:
            ax.set_visible(False)
        p = plots_dir / f"{m}.png"
        with atomic_path(p) as tmp:
            fig.savefig(tmp, dpi=110)
        paths.append(p)
    if groups and (sweep.counts or any(g.failed for g in groups)):
        fig = Figure(figsize=(max(6, 0.5 * len(groups) + 3), 4.2), layout="constrained")
        ax = fig.add_subplot()
        names = ["failed"] + list(sweep.counts)
        width = 0.8 / len(names)
        idx = np.arange(len(groups))
        for j, c in enumerate(names):
            vals = [g.failed if c == "failed" else g.counts[c] for g in groups]
            ax.bar(idx - 0.4 + width * (j + 0.5), vals, width=width, label=c)
        ax.set_xticks(idx, [", ".join(_label(v) for v in g.labels) or sweep.name for g in groups], rotation=30,
                      ha="right", fontsize="small")
        ax.set_ylabel("runs")
        ax.set_title(f"{sweep.name}: counts per group ({', '.join(keys) or 'all'})")
        ax.legend(fontsize="small")
        p = plots_dir / "counts.png"
        with atomic_path(p) as tmp:
            fig.savefig(tmp, dpi=110)
        paths.append(p)
    return paths


def write_summary(sweep: Sweep, table, out_dir: str | os.PathLike, *, expected: int, missing: int = 0) -> dict:
    """Write ``summary.md``, ``summary.csv`` and (if ``sweep.plots``) the plots; returns name -> path."""
    import pyarrow.csv as pacsv

    from .._io import atomic_path, write_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    groups = summarise(sweep, table)
    md = markdown(sweep, groups, expected=expected, rows=table.num_rows, missing=missing)
    files = {"summary.md": write_text(out / "summary.md", md)}
    p = out / "summary.csv"
    with atomic_path(p) as tmp:
        pacsv.write_csv(_summary_table(sweep, groups), tmp)
    files["summary.csv"] = p
    if sweep.plots and groups:
        for q in plot_summary(sweep, groups, out / "plots"):
            files[f"plots/{q.name}"] = q
    return files
