r"""Sweep files (TOML) -> validated :class:`Sweep` values.

A sweep file says what to run, as a product of axes, and what to record::

    [sweep]
    name = "mapping-gap"          # required: letters, digits, _ . + -
    kind = "mapping"              # required: a task kind (optformation sweep --kinds)
    title = "..."                 # optional
    description = "..."           # optional
    seeds = 200                   # 200 -> 0..199; or [3, 7, 11]; or {start = 100, count = 50}
    retries = 3                   # re-runs of a task whose worker died (dask), default 3

    [axes]                        # each key a parameter of the kind, each value a non-empty array
    n = [10, 20, 50]
    mapper = ["random", "adaptive"]

    [fixed]                       # parameters shared by every task
    patience = 20

    [record]                      # all optional
    metrics = ["gap", "rounds"]   # metrics kept in the rows (default: all of the kind's)
    summary = ["gap"]             # numeric metrics summarised and plotted (default: the kind's)
    counts = ["collided"]         # boolean metrics counted per group (default: the kind's)
    group_by = ["n", "mapper"]    # axes the summary groups over seeds by (default: all axes)
    plots = true                  # write DIR/plots/*.png (default true)
    plot_x = "n"                  # x axis of the plots (default: the first grouping axis that varies)
    plot_panels = "mapper"        # one panel per value of this grouping axis (default: one panel)

The tasks are the product of the seeds and the axes.  Where one product does
not fit (a mapper that takes no ``eta``), ``[[axes]]`` blocks give a *union*
of products, each block its own axes; an axis a block does not vary is blank
(null) in that block's rows, and its parameter takes the ``[fixed]`` value or
the kind's default::

    [[axes]]
    mapper = ["random", "adaptive"]
    eta = [3, 5, 10]
    [[axes]]
    mapper = ["nearest", "exact"]

The order of the tasks is stable: seeds vary slowest, then the blocks in file
order, then the axes of a block in file order, the last fastest; so
``--limit K`` runs the first seeds of every cell first.

Everything is checked when the file is read, before any cluster starts: a bad
file raises :class:`optformation.errors.ProblemFileError` whose one-line
message names the file and the dotted key (``axes.n[2]``, ``record.metrics``).
Each task's parameters are also handed to its kind's ``prepare`` (e.g. the
problem kind loads and validates every problem file with its method and
overrides), so a sweep that loads is a sweep whose every task has valid input.
"""

from __future__ import annotations

import numbers
import os
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from .._files import FileContext, parse_toml, read_text
from .._validate import did_you_mean
from ..errors import ValidationError
from .kinds import REQUIRED, TaskKind, get_kind
from .tasks import canonical, expand

__all__ = ["Axis", "Sweep", "SweepContext", "load_sweep", "loads_sweep", "sweep_from_dict", "DEFAULT_RETRIES"]

#: Default bound on re-runs of a task after its worker died (dask's
#: ``allowed-failures``) or it raised outside the kind's function (``retries=``).
DEFAULT_RETRIES = 3

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
_TABLES = ("sweep", "axes", "fixed", "record")
_SWEEP_KEYS = ("name", "kind", "title", "description", "seeds", "retries")
_RECORD_KEYS = ("metrics", "summary", "counts", "group_by", "plots", "plot_x", "plot_panels")


class SweepContext(FileContext):
    """Carries the sweep file's path (for messages) and directory (for relative paths).

    The checks (``fail``, ``table``, ``keys``, ``string``, ``number``,
    ``integer``, ``resolve``) are those of problem files
    (:class:`optformation._files.FileContext`).
    """

    def __init__(self, path: str, base_dir: str):
        super().__init__(path, base_dir)


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep.

    Attributes
    ----------
    name : str
        The kind's parameter it varies.
    values : tuple
        The checked values, in file order.
    labels : tuple
        One scalar per value for the rows (ints, floats, bools or strings; a
        non-scalar value is labelled by its canonical JSON).
    """

    name: str
    values: tuple
    labels: tuple


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file (see the module docstring for the format)."""

    path: str
    name: str
    kind: str
    title: str
    description: str
    seeds: tuple[int, ...]
    retries: int
    blocks: tuple[tuple[Axis, ...], ...]
    fixed: Mapping[str, Any]
    metrics: tuple[str, ...]
    summary: tuple[str, ...]
    counts: tuple[str, ...]
    group_by: tuple[str, ...]
    plots: bool
    plot_x: str | None = None
    plot_panels: str | None = None
    text: str = field(repr=False, default="")
    base_dir: str = field(repr=False, default=".")
    _tasks: dict = field(repr=False, compare=False, default_factory=dict)

    @property
    def task_kind(self) -> TaskKind:
        """The :class:`~optformation.sweep.kinds.TaskKind` of the sweep."""
        return get_kind(self.kind)

    @property
    def axes(self) -> tuple[Axis, ...]:
        """The axes of the first (often the only) block."""
        return self.blocks[0]

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Names of the axes of all blocks, in order of first appearance (the row's label columns)."""
        return tuple(dict.fromkeys(a.name for block in self.blocks for a in block))

    @property
    def n_cells(self) -> int:
        """Tasks per seed: the sum over the blocks of the product of their axis lengths."""
        total = 0
        for block in self.blocks:
            n = 1
            for a in block:
                n *= len(a.values)
            total += n
        return total

    @property
    def n_tasks(self) -> int:
        """Number of tasks: seeds times :attr:`n_cells`."""
        return len(self.seeds) * self.n_cells

    def context(self) -> SweepContext:
        return SweepContext(self.path, self.base_dir)


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------

def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file (every task's input included).

    Raises
    ------
    ProblemFileError
        Unreadable, too large (more than :data:`optformation._files.MAX_FILE_BYTES`)
        or too deeply nested file, TOML syntax error, or any invalid content;
        the one-line message names the file and the key.
    """
    path_s = os.fspath(path)
    text = read_text(path_s, what="sweep file")
    return loads_sweep(text, path=path_s, base_dir=os.path.dirname(os.path.abspath(path_s)))


def loads_sweep(text: str, path: str = "<string>", *, base_dir: str | None = None) -> Sweep:
    """Parse and validate the text of a sweep file.

    ``path`` names it in messages; relative paths inside it are taken from
    ``base_dir`` (default: the current directory).
    """
    data = parse_toml(text, path, what="sweep file")
    ctx = SweepContext(path, base_dir if base_dir is not None else os.getcwd())
    sweep = _parse(ctx, data, text)
    expand(sweep)  # every task's input is validated now, before any cluster starts
    return sweep


def _seeds(ctx: SweepContext, v: Any) -> tuple[int, ...]:
    key = "sweep.seeds"
    if isinstance(v, dict):
        for k in v:
            if k not in ("start", "count"):
                ctx.fail(f"{key}.{k}", v[k], "unknown key; allowed keys: start, count")
        if "count" not in v:
            ctx.fail(f"{key}.count", None, "missing required key")
        start = ctx.integer(f"{key}.start", v.get("start", 0), low=0)
        count = ctx.integer(f"{key}.count", v["count"], low=1)
        return tuple(range(start, start + count))
    if isinstance(v, list):
        if not v:
            ctx.fail(key, v, "must not be empty")
        seeds = tuple(ctx.integer(f"{key}[{k}]", s, low=0) for k, s in enumerate(v))
        seen: dict[int, int] = {}
        for k, s in enumerate(seeds):
            if s in seen:
                ctx.fail(f"{key}[{k}]", s, f"repeats seeds[{seen[s]}]")
            seen[s] = k
        return seeds
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        ctx.fail(key, v, "must be a count (200 -> seeds 0..199), a list of seeds or {start, count}")
    return tuple(range(ctx.integer(key, v, low=1)))


def sweep_from_dict(data: Mapping[str, Any], *, path: str = "<in-memory sweep>", base_dir: str | None = None) -> Sweep:
    """A validated :class:`Sweep` from the tables of a sweep file given as a dict (no TOML file).

    What the commands that run on the sweep engine build in memory
    (``compare-mapping``: :func:`optformation.sweep.kind_mapping.comparison_sweep`;
    ``bench``: :func:`optformation.commands.bench.bench_sweep`).  The same
    checks as :func:`loads_sweep`, every task's input included; ``path``
    names the sweep in messages.  The sweep has no text (``run_sweep`` writes
    no ``sweep.toml`` for it).
    """
    ctx = SweepContext(path, base_dir if base_dir is not None else os.getcwd())
    if not isinstance(data, Mapping):
        ctx.fail("file", None, "must be a mapping of the sweep file's tables")
    sweep = _parse(ctx, dict(data), "")
    expand(sweep)
    return sweep


def _labels(values: Sequence[Any]) -> tuple:
    """Scalar row labels of one axis's values, of one type per axis."""
    if all(isinstance(v, bool) for v in values):
        return tuple(values)
    if all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in values):
        return tuple(int(v) for v in values)
    if all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values):
        return tuple(float(v) for v in values)
    out = []
    for v in values:
        if isinstance(v, str):
            out.append(v)
        elif isinstance(v, dict) and isinstance(v.get("label"), str):
            out.append(v["label"])
        else:
            out.append(canonical(v))
    return tuple(out)


def _name_list(ctx, record, key, allowed, *, what, default):
    if key not in record:
        return tuple(default)
    v = record[key]
    where = f"record.{key}"
    if not isinstance(v, list) or any(not isinstance(x, str) for x in v):
        ctx.fail(where, v, f"must be an array of {what} names")
    seen = set()
    for k, x in enumerate(v):
        if x not in allowed:
            ctx.fail(f"{where}[{k}]", x, f"is not one of the {what}s: " + (", ".join(allowed) or "(none)"))
        if x in seen:
            ctx.fail(f"{where}[{k}]", x, "is repeated")
        seen.add(x)
    return tuple(v)


def _parse_axes(ctx: SweepContext, kind: TaskKind, where: str, table: dict) -> list[Axis]:
    """The axes of one ``[axes]`` table or ``[[axes]]`` block."""
    params = kind.param_names
    allowed_params = ", ".join(params) or "(none)"
    axes = []
    for pname, values in table.items():
        key = f"{where}.{pname}"
        if pname == "seed" or pname == "seeds":
            ctx.fail(key, values, "seeds are given by [sweep] seeds, not as an axis")
        if pname not in params:
            ctx.fail(key, values, f"kind {kind.name!r} takes no parameter {pname!r}; it takes: {allowed_params}")
        if not isinstance(values, list):
            ctx.fail(key, values, "must be an array of values (one task per value)")
        if not values:
            ctx.fail(key, values, "must not be empty")
        check = kind.param(pname).check
        checked = [check(ctx, f"{key}[{k}]", v) for k, v in enumerate(values)]
        seen: dict[str, int] = {}
        for k, v in enumerate(checked):
            c = canonical(v)
            if c in seen:
                ctx.fail(f"{key}[{k}]", values[k], f"repeats {key}[{seen[c]}]")
            seen[c] = k
        labels = _labels(checked)
        seen_l: dict[Any, int] = {}
        for k, lab in enumerate(labels):
            if lab in seen_l:
                ctx.fail(f"{key}[{k}]", values[k], f"has the same label {lab!r} as {key}[{seen_l[lab]}]")
            seen_l[lab] = k
        axes.append(Axis(pname, tuple(checked), labels))
    return axes


def _parse(ctx: SweepContext, data: dict, text: str) -> Sweep:
    for k, v in data.items():
        if k not in _TABLES:
            ctx.fail(k, v if not isinstance(v, (dict, list)) else None,
                     "unknown table" + did_you_mean(k, _TABLES) + "; allowed tables: "
                     + ", ".join(f"[{t}]" for t in _TABLES))
    head = ctx.table(data, "sweep", required=True)
    ctx.keys(head, "sweep", _SWEEP_KEYS)
    name = ctx.string(head, "sweep", "name", required=True)
    if not _NAME_RE.match(name):
        ctx.fail("sweep.name", name, "must start with a letter or digit and contain only letters, digits, _ . + -")
    kind_name = ctx.string(head, "sweep", "kind", required=True)
    try:
        kind = get_kind(kind_name)
    except ValidationError as exc:
        ctx.fail("sweep.kind", kind_name, exc.reason)
    title = ctx.string(head, "sweep", "title", default=name)
    description = ctx.string(head, "sweep", "description", default="")
    seeds = _seeds(ctx, head["seeds"]) if "seeds" in head else (0,)
    retries = ctx.integer("sweep.retries", head["retries"], low=0) if "retries" in head else DEFAULT_RETRIES

    params = kind.param_names
    allowed_params = ", ".join(params) or "(none)"

    raw_axes = data.get("axes", {})
    if isinstance(raw_axes, dict):
        raw_blocks = [("axes", raw_axes)]
    elif isinstance(raw_axes, list) and raw_axes and all(isinstance(b, dict) for b in raw_axes):
        raw_blocks = [(f"axes[{i}]", b) for i, b in enumerate(raw_axes)]
    else:
        ctx.fail("axes", raw_axes, "must be a table [axes] or one or more [[axes]] blocks")
    blocks = [_parse_axes(ctx, kind, where, table) for where, table in raw_blocks]
    in_axes = {a.name for block in blocks for a in block}

    fixed_t = ctx.table(data, "fixed", required=False) or {}
    fixed: dict[str, Any] = {}
    for pname, v in fixed_t.items():
        key = f"fixed.{pname}"
        if pname not in params:
            ctx.fail(key, v, f"kind {kind.name!r} takes no parameter {pname!r}; it takes: {allowed_params}")
        if pname in in_axes:
            ctx.fail(key, v, f"is also an axis ([axes] {pname})")
        fixed[pname] = kind.param(pname).check(ctx, key, v)
    for p in kind.params:
        if p.default is REQUIRED and p.name not in fixed:
            for (where, _), block in zip(raw_blocks, blocks):
                if p.name not in {a.name for a in block}:
                    ctx.fail(f"{where}.{p.name}", None,
                             f"kind {kind.name!r} needs parameter {p.name!r} (in [fixed] or in every axes block)")

    record = ctx.table(data, "record", required=False) or {}
    ctx.keys(record, "record", _RECORD_KEYS)
    metrics = _name_list(ctx, record, "metrics", kind.metrics, what="metric", default=kind.metrics)
    summary = _name_list(ctx, record, "summary", metrics, what="recorded metric",
                         default=[m for m in kind.summary if m in metrics])
    counts = _name_list(ctx, record, "counts", metrics, what="recorded metric",
                        default=[m for m in kind.counts if m in metrics])
    axis_names = list(dict.fromkeys(a.name for block in blocks for a in block))
    group_by = _name_list(ctx, record, "group_by", axis_names, what="axis", default=axis_names)
    plots = True
    if "plots" in record:
        plots = record["plots"]
        if not isinstance(plots, bool):
            ctx.fail("record.plots", plots, "must be true or false")
    plot_axes = {}
    for key in ("plot_x", "plot_panels"):
        v = record.get(key)
        if v is not None and (not isinstance(v, str) or v not in group_by):
            ctx.fail(f"record.{key}", v, "must be one of the grouping axes: " + (", ".join(group_by) or "(none)"))
        plot_axes[key] = v
    if plot_axes["plot_x"] is not None and plot_axes["plot_x"] == plot_axes["plot_panels"]:
        ctx.fail("record.plot_panels", plot_axes["plot_panels"], "must differ from record.plot_x")

    return Sweep(
        path=ctx.path,
        name=name,
        kind=kind.name,
        title=title,
        description=description,
        seeds=seeds,
        retries=retries,
        blocks=tuple(tuple(b) for b in blocks),
        fixed=fixed,
        metrics=metrics,
        summary=summary,
        counts=counts,
        group_by=group_by,
        plots=plots,
        plot_x=plot_axes["plot_x"],
        plot_panels=plot_axes["plot_panels"],
        text=text,
        base_dir=ctx.base_dir,
    )
