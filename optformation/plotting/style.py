r"""The house style of every figure: sizes, palette, marks, labels, legends.

One place decides how a figure of this package looks, so that the figures
of the demo, of ``optformation run``, of the bench and of the mapping
comparison can sit side by side in a paper:

- **sizes** for a single and a double column (:data:`SINGLE_COLUMN`,
  :data:`DOUBLE_COLUMN`, :func:`figsize`), PNGs at :data:`DPI`;
- a **colour-blind-safe palette**: the Okabe-Ito colours for series
  (methods, heuristics, contenders: :data:`SERIES_COLORS`, each with its own
  marker and line style, :func:`series_style`) and for agents
  (:data:`AGENT_COLORS`, Okabe-Ito first, then three of Paul Tol's muted
  colours for the ten agents of the thesis's largest examples);
- **agents and formation slots in distinct marks**: an agent is a filled
  ellipse with an edge in its colour (:func:`optformation.plotting.marks.draw_agents`);
  a formation slot is a hollow black marker (:data:`SLOT_STYLE`), a
  special formation's predefined formations hollow markers of distinct shapes
  (:data:`FORMATION_MARKERS`), never an agent's colour;
- **labelled axes with units** (:func:`xy_labels`, :func:`time_label`,
  :data:`LENGTH_UNIT`: the thesis's lengths carry no unit, so the axes say
  "units");
- **legends outside the data** (:func:`legend_outside`);
- **math in titles**: :func:`tex` writes the thesis's ``F^2``, ``P_1(e)``
  and Greek parameter names as mathtext.

Every figure function of :mod:`optformation.plotting` runs inside
:func:`styled` (a :func:`matplotlib.rc_context` with :data:`RC`), so the
style does not leak into the caller's own figures.

References
----------
M. Okabe and K. Ito, "Color Universal Design (CUD): how to make figures and
presentations that are friendly to colorblind people", 2008.
P. Tol, "Colour schemes", SRON/EPS/TN/09-002, 2021 (the "muted" scheme).
"""

from __future__ import annotations

import functools
import re
from typing import Any, Sequence

from ._backend import plt

__all__ = [
    "SINGLE_COLUMN",
    "DOUBLE_COLUMN",
    "DPI",
    "GIF_WIDTH_PX",
    "OKABE_ITO",
    "SERIES_COLORS",
    "SERIES_MARKERS",
    "SERIES_LINESTYLES",
    "AGENT_COLORS",
    "SLOT_STYLE",
    "FORMATION_MARKERS",
    "LENGTH_UNIT",
    "TIME_UNIT",
    "RC",
    "styled",
    "figsize",
    "new_figure",
    "series_style",
    "agent_color",
    "xy_labels",
    "time_label",
    "legend_outside",
    "figure_legend",
    "log_scale",
    "tex",
    "wrap",
    "panel_title",
    "MICRO",
]

#: width of one column of a two-column paper (IEEE: 3.5 in), inches
SINGLE_COLUMN = 3.5
#: width of a figure over both columns (IEEE: 7.16 in), inches
DOUBLE_COLUMN = 7.16
#: resolution of the PNGs (pixels per inch)
DPI = 200
#: width of the animations (GIF and MP4), pixels
GIF_WIDTH_PX = 720
#: the micro sign, for "µs"
MICRO = "\u00b5"

#: Okabe and Ito's colour-blind-safe palette
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "bluish green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish purple": "#CC79A7",
}

#: colours of series (methods, heuristics, contenders), in order; yellow last (weak on white)
SERIES_COLORS: tuple[str, ...] = tuple(
    OKABE_ITO[k] for k in ("blue", "vermillion", "bluish green", "orange", "reddish purple", "sky blue", "black", "yellow")
)
#: one marker per series (filled; hollow markers are the formation slots')
SERIES_MARKERS: tuple[str, ...] = ("o", "s", "^", "D", "v", "P", "X", "*")
#: one line style per series
SERIES_LINESTYLES: tuple = ("-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)), (0, (1, 1)), "-")

#: one colour per agent (cycled): Okabe-Ito without black, then Tol's indigo, wine and olive, then grey
AGENT_COLORS: tuple[str, ...] = (
    OKABE_ITO["blue"],
    OKABE_ITO["orange"],
    OKABE_ITO["bluish green"],
    OKABE_ITO["vermillion"],
    OKABE_ITO["reddish purple"],
    OKABE_ITO["sky blue"],
    "#332288",
    "#882255",
    "#999933",
    "#777777",
)

#: formation slots: hollow black circles
SLOT_STYLE = {"marker": "o", "markersize": 5.0, "markerfacecolor": "none", "markeredgecolor": "k",
              "markeredgewidth": 0.9, "linestyle": "none"}
#: hollow markers of the predefined formations F^1, F^2, ... of Chapter 5 (one shape each)
FORMATION_MARKERS: tuple[str, ...] = ("s", "D", "p", "h", "v", "^", "<", ">")

#: the thesis's lengths have no unit
LENGTH_UNIT = "units"
#: nor its times
TIME_UNIT = "time units"

#: rcParams of every figure (fonts for a printed column: 8 pt text, 7 pt ticks and legends)
RC: dict[str, Any] = {
    "font.size": 8.0,
    "axes.titlesize": 9.0,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 7.0,
    "legend.title_fontsize": 7.0,
    "legend.frameon": False,
    "legend.handlelength": 1.6,
    "legend.columnspacing": 1.0,
    "figure.titlesize": 10.0,
    "lines.linewidth": 1.2,
    "lines.markersize": 4.5,
    "axes.linewidth": 0.7,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "axes.titlelocation": "center",
    "axes.spines.top": False,
    "axes.spines.right": False,
    "savefig.dpi": DPI,
    "figure.dpi": 100,
    "mathtext.fontset": "dejavusans",
}


def styled(fn):
    """Decorator: run a figure function inside ``matplotlib.rc_context(RC)``."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with plt.rc_context(RC):
            return fn(*args, **kwargs)

    return wrapper


def figsize(width: str | float = "single", aspect: float = 0.72) -> tuple[float, float]:
    """``(width, height)`` in inches: ``width`` is ``"single"``, ``"double"`` or inches; height = width * aspect."""
    w = {"single": SINGLE_COLUMN, "double": DOUBLE_COLUMN}.get(width, width) if isinstance(width, str) else float(width)
    if isinstance(w, str):
        from ..errors import ValidationError

        raise ValidationError("width", width, "must be 'single', 'double' or a width in inches")
    return (float(w), float(w) * float(aspect))


def new_figure(width: str | float = "single", aspect: float = 0.72, *, nrows: int = 1, ncols: int = 1,
               equal: bool = False, **kwargs):
    """A figure with constrained layout and ``nrows x ncols`` axes (``squeeze`` as in :func:`plt.subplots`)."""
    fig, axes = plt.subplots(nrows, ncols, figsize=figsize(width, aspect), layout="constrained", **kwargs)
    if equal:
        import numpy as np

        for ax in np.atleast_1d(axes).ravel():
            ax.set_aspect("equal", adjustable="datalim")
    return fig, axes


def series_style(k: int) -> dict:
    """Colour, marker and line style of series ``k`` (0-based), for ``ax.plot(..., **series_style(k))``."""
    return {
        "color": SERIES_COLORS[k % len(SERIES_COLORS)],
        "marker": SERIES_MARKERS[k % len(SERIES_MARKERS)],
        "linestyle": SERIES_LINESTYLES[k % len(SERIES_LINESTYLES)],
    }


def agent_color(i: int) -> str:
    """Colour of agent ``i`` (0-based)."""
    return AGENT_COLORS[i % len(AGENT_COLORS)]


def xy_labels(ax) -> None:
    """Label a map's axes ``x (units)``, ``y (units)``."""
    ax.set_xlabel(f"$x$ ({LENGTH_UNIT})")
    ax.set_ylabel(f"$y$ ({LENGTH_UNIT})")


def time_label(ax) -> None:
    """Label the x axis as time."""
    ax.set_xlabel(f"time $t$ ({TIME_UNIT})")


def legend_outside(ax, handles: Sequence | None = None, labels: Sequence[str] | None = None, *,
                   where: str = "right", ncol: int = 1, title: str | None = None, **kwargs):
    """A legend of ``ax`` outside its data area: to the right (``"right"``) or above the title (``"above"``).

    The legend is anchored to the axes, so it stays outside the data in any
    layout; with constrained layout the figure makes room for it.  Returns
    the :class:`~matplotlib.legend.Legend` (None when there is nothing to show).
    """
    if handles is None:
        handles, auto = ax.get_legend_handles_labels()
        labels = auto if labels is None else labels
    elif labels is None:
        labels = [h.get_label() for h in handles]
    if not handles:
        return None
    if where == "right":
        kw = dict(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    elif where == "above":
        kw = dict(loc="lower left", bbox_to_anchor=(0.0, 1.12 if ax.get_title() else 1.02), borderaxespad=0.0)
    else:
        from ..errors import ValidationError

        raise ValidationError("where", where, "must be 'right' or 'above'")
    kw.update(kwargs)
    return ax.legend(handles, labels, ncol=ncol, title=title, **kw)


def figure_legend(fig, handles: Sequence, labels: Sequence[str] | None = None, *, where: str = "lower center",
                  ncol: int | None = None, **kwargs):
    """One legend for a whole (constrained-layout) figure, outside every axes (``loc="outside <where>"``)."""
    if not handles:
        return None
    labels = [h.get_label() for h in handles] if labels is None else labels
    ncol = min(len(handles), 4) if ncol is None else max(1, int(ncol))
    handles, labels = _row_major(list(handles), list(labels), ncol)
    return fig.legend(handles, labels, loc=f"outside {where}", ncol=ncol, **kwargs)


def _row_major(handles: list, labels: list, ncol: int):
    """Reorder entries so that matplotlib's column-by-column filling reads row by row."""
    n = len(handles)
    nrow = -(-n // ncol)
    if nrow <= 1:
        return handles, labels
    order = []
    for c in range(ncol):
        order += [r * ncol + c for r in range(nrow) if r * ncol + c < n]
    return [handles[i] for i in order], [labels[i] for i in order]


def wrap(text: str, width: int = 56) -> str:
    """``text`` wrapped at ``width`` characters (titles of a single-column figure), mathtext kept whole."""
    import textwrap

    if not text or len(text) <= width or "\n" in text:
        return text
    return "\n".join(textwrap.wrap(text, width=width, break_long_words=False, break_on_hyphens=False))


def log_scale(ax, axis: str = "y") -> None:
    """A logarithmic ``axis`` whose ticks read as plain numbers (``200``, ``0.01``) rather than ``2 x 10^2``."""
    getattr(ax, f"set_{axis}scale")("log")
    a = ax.yaxis if axis == "y" else ax.xaxis
    a.set_major_formatter(_plain_log_formatter()(labelOnlyBase=False))
    a.set_minor_formatter(_plain_log_formatter()(labelOnlyBase=False, minor_thresholds=(1.2, 0.6)))


def _plain_log_formatter():
    """matplotlib's LogFormatter (which decides which ticks get a label) writing ``0.2``, ``300``, ``1e-05``."""
    from matplotlib.ticker import LogFormatter

    class PlainLogFormatter(LogFormatter):
        def __call__(self, x, pos=None):
            s = super().__call__(x, pos)
            return f"{x:g}" if s else s

    return PlainLogFormatter


_GREEK = ("alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "kappa", "lambda", "mu", "sigma",
          "tau", "phi", "psi", "rho")
_GREEK_RE = re.compile(r"(?<![\\$A-Za-z])(" + "|".join(_GREEK) + r")(?![A-Za-z])")
_SUPSUB_RE = re.compile(r"(?<![\\$A-Za-z])([A-Za-z])([\^_])(\{[^}$]*\}|[A-Za-z0-9]+)(\([a-z]\))?")


def tex(text: str) -> str:
    r"""The thesis's plain notation as mathtext: ``F^2`` -> :math:`F^{2}`, ``P_1(e)`` -> :math:`P_{1}(e)`,
    ``eta = 5`` -> :math:`\eta` = 5.  Text already holding ``$`` is returned as it is."""
    if not text or "$" in text:
        return text

    def supsub(m):
        body = m.group(3)
        body = body[1:-1] if body.startswith("{") else body
        tail = m.group(4) or ""
        return f"${m.group(1)}{m.group(2)}{{{body}}}{tail}$"

    out = _SUPSUB_RE.sub(supsub, text)
    return _GREEK_RE.sub(lambda m: f"$\\{'lambda' if m.group(1) == 'lambda' else m.group(1)}$", out)


def panel_title(ax, letter: str, text: str, **kwargs):
    """``(a) text`` as the title of a panel, left-aligned so that neighbouring titles cannot collide."""
    return ax.set_title(f"({letter}) {text}", loc="left", **kwargs)
