r"""The thesis's random mappings measured against exact assignment.

The thesis looks for the mapping of least total moving distance
:math:`L = \sum_i |p_i - f_{\pi(i)}|` (eqs. 2.22, 3.21, 5.9) by drawing
mappings at random (Algorithm 4; Section 3.4; Section 5.2) or agent by agent
(Algorithm 8).  That minimum is a linear assignment problem, solved exactly by
:func:`optformation.assignment.assign`.  :func:`compare_mapping` runs every
mapper on the same random instances and reports, per mapper, number of agents
``n`` and mappings per round ``eta``:

- the optimality gap :math:`L_{mapper} / L_{exact} - 1`;
- the rounds until the cost had not improved for ``patience`` rounds (and the
  round of the last improvement);
- wall time, cost evaluations and mapping changes (the thesis's
  "communication times", Figure 2.22).

It also lays our rounds and times next to the thesis's Tables 2.1 and 2.2,
which are labelled as the thesis's: their rounds are control rounds of a whole
formation simulation, their times include the whole simulation, on another
machine.

One run (a mapper on one instance) is :func:`run_record`; :func:`compare_mapping`
runs them in this process, one after another, and
:meth:`MappingComparison.from_records` aggregates them.  The command
``optformation compare-mapping`` (:mod:`optformation.commands.compare_mapping`)
runs the same records as tasks of the sweep engine (the ``mapping`` task kind,
:mod:`optformation.sweep.kind_mapping`: in this process by default, or on a
dask cluster with ``--workers``/``--scheduler``), aggregates them the same
way, prints the Markdown table and writes ``compare-mapping.md``,
``compare-mapping.csv``, ``compare-mapping-runs.csv`` and ``compare-mapping.png``.

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Tables 2.1-2.2
   and Sections 2.4, 3.4, 4.3 and 5.2 (the mappers compared).
.. [2] R. Burkard, M. Dell'Amico and S. Martello, *Assignment Problems*,
   SIAM, 2009 (the exact reference).
"""

from __future__ import annotations

import csv
import math
import os
import statistics
import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Iterable, Sequence

import numpy as np

from ._validate import as_choice, as_int, as_rng
from ._deprecated import keyword_only, moved
from .assignment import COSTS, ExactMapper, distance_cost, make_mapper
from .errors import ValidationError

__all__ = [
    "DEFAULT_NS",
    "DEFAULT_ETAS",
    "DEFAULT_SEEDS",
    "HEURISTICS",
    "LABELS",
    "THESIS_TABLE_2_1",
    "THESIS_TABLE_2_2",
    "random_instance",
    "compare_mapping",
    "comparison_settings",
    "mapper_runs",
    "run_record",
    "record",
    "seeded_rng",
    "warm_up",
    "MappingComparison",
]

DEFAULT_NS: tuple[int, ...] = (3, 5, 7, 10, 20, 50, 100, 1000)
DEFAULT_ETAS: tuple[int, ...] = (0, 3, 5, 10, 20, 30)
DEFAULT_SEEDS = 5
DEFAULT_PATIENCE = 20
DEFAULT_MAX_ROUNDS = 2000
DEFAULT_OUT = os.path.join(".", "optformation-out", "compare-mapping")

#: The heuristics compared (names of :func:`optformation.assignment.make_mapper`).
HEURISTICS: tuple[str, ...] = ("random", "adaptive", "ch5-random", "nearest")
#: Mappers that take no ``eta``.
_ETA_FREE = frozenset({"nearest", "exact"})

LABELS = MappingProxyType(
    {
        "random": "random (Alg. 4)",
        "adaptive": "adaptive (Sec. 3.4)",
        "ch5-random": "ch5 random (Sec. 5.2)",
        "nearest": "nearest (Alg. 8)",
        "exact": "exact (assignment)",
    }
)

#: Thesis Table 2.1 (Section 2.4), five agents: eta -> (rounds, time in s).
#: **The thesis's numbers**: rounds of the whole formation simulation until the
#: formation is established, time of the whole simulation (average of five
#: executions) on the thesis's machine.  Thesis note: the table sits in
#: Example 3 (ten agents) but is for five agents: "eta = 5 is optimal for 5
#: elliptical agents", and its times are Table 2.2's n = 5 row.
THESIS_TABLE_2_1 = MappingProxyType({0: (345, 122.34), 5: (96, 102.24), 10: (88, 152.83), 20: (81, 250.02)})

#: Thesis Table 2.2 (Section 2.4): n -> {eta -> time in s} ("-" cells absent).
#: **The thesis's numbers**: time of the whole simulation, thesis's machine.
THESIS_TABLE_2_2 = MappingProxyType(
    {
        3: MappingProxyType({3: 32.52, 5: 43.66}),
        5: MappingProxyType({5: 102.24, 10: 152.83, 20: 250.02}),
        7: MappingProxyType({10: 427.89, 20: 567.24, 30: 846.61}),
        10: MappingProxyType({10: 1255.36, 20: 3176.27, 30: 8400.27}),
    }
)
_T22_ETAS = (3, 5, 10, 20, 30)


def seeded_rng(*keys: int) -> np.random.Generator:
    """A generator for a tuple of integer keys (independent streams per key).

    ``numpy.random.default_rng(SeedSequence(keys))`` through
    :func:`~optformation._validate.as_rng`: the instances are
    ``seeded_rng(seed, n, m)`` (:func:`random_instance`), the mapper of a run
    ``seeded_rng(seed, n, HEURISTICS.index(mapper), 0 if eta is None else eta + 1)``
    (:func:`run_record`), so every run's randomness depends on its own
    inputs only (not on which other runs are made, nor where).
    """
    return as_rng(np.random.default_rng(np.random.SeedSequence([int(k) for k in keys])))


@keyword_only
def random_instance(n: int, *, seed: int = 0, m: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    r"""A random mapping instance: ``n`` agents and ``m`` (default ``n``) slots.

    Agents and slots are drawn independently and uniformly in the square
    :math:`[0, 10\sqrt{n}]^2` (constant density, so distances between
    neighbours stay of order 10 as in the thesis's examples).  The same
    ``(n, seed, m)`` gives the same instance.
    """
    n = as_int("n", n, low=1)
    seed = as_int("seed", seed, low=0)
    m = n if m is None else as_int("m", m, low=n)
    rng = seeded_rng(seed, n, m)
    side = 10.0 * math.sqrt(n)
    positions = rng.uniform(0.0, side, size=(n, 2))
    formation = rng.uniform(0.0, side, size=(m, 2))
    return positions, formation


# ---------------------------------------------------------------------------
# the comparison
# ---------------------------------------------------------------------------


@dataclass
class MappingComparison:
    """Result of :func:`compare_mapping`.

    Attributes
    ----------
    rows : list of dict
        One row per (mapper, n, eta) (``eta`` is None for the mappers without
        one): ``mapper``, ``label``, ``n``, ``eta``, ``runs``, ``gap_mean``,
        ``gap_median``, ``gap_max``, ``optimal`` (fraction of runs with gap
        <= 1e-9), ``rounds_mean``, ``rounds_to_best_mean``, ``changes_mean``,
        ``evaluations_mean``, ``time_ms_mean``, ``capped`` (runs stopped by
        ``max_rounds``).
    records : list of dict
        One record per run (mapper, n, eta, seed) with its ``cost``,
        ``exact_cost``, ``gap``, ``rounds``, ``rounds_to_best``, ``changes``,
        ``evaluations``, ``time_s``, ``capped``.
    settings : dict
        The arguments of the run.
    """

    rows: list[dict]
    records: list[dict]
    settings: dict = field(default_factory=dict)

    @classmethod
    def from_records(cls, records: Iterable[dict], settings: dict) -> "MappingComparison":
        """The comparison of ``records`` (:func:`record` dicts, in any order) under ``settings``.

        ``settings`` is :func:`comparison_settings`' dict.  The records are
        put in the order :func:`compare_mapping` makes them (``n``, seed,
        exact first then ``settings["mappers"]``, ``eta``) and aggregated
        per (mapper, n, eta) into :attr:`rows`, so the result does not depend
        on where or in which order the runs were made.
        """
        records = sorted(records, key=_record_order(settings))
        return cls(rows=_aggregate(records, ["exact"] + list(settings["mappers"])), records=records,
                   settings=dict(settings))

    # -- tables --------------------------------------------------------------
    def row(self, mapper: str, n: int, eta: int | None = None) -> dict | None:
        """The row of ``mapper`` at ``n`` (and ``eta``), or None."""
        for r in self.rows:
            if r["mapper"] == mapper and r["n"] == n and r["eta"] == (None if mapper in _ETA_FREE else eta):
                return r
        return None

    def to_markdown(self) -> str:
        """The report: settings, the headline gap table, all figures, the thesis tables."""
        s = self.settings
        ns = s["ns"]
        lines = [
            "## Mapping: the thesis's heuristics against exact assignment",
            "",
            f"Cost: `{s['cost']}` (`sum` is the thesis's total moving distance L, eqs. 2.22, 3.21, 5.9). "
            f"{s['seeds']} random instances per n: n agents and n slots uniform in a square of side 10 sqrt(n). "
            f"Every heuristic starts from the identity mapping and stops when its cost has not improved for "
            f"{s['patience']} rounds, capped at {s['max_rounds']} rounds (column `capped`: runs stopped by the cap). "
            f"Adaptive mapping kappa = {s['kappa_adaptive']}, Chapter 5 mapping kappa = {s['kappa_ch5']}, "
            f"r_min = {'ceil(n/4)' if s['r_min'] is None else s['r_min']}. "
            "gap = cost / exact - 1; time is the wall time of one mapper run (this machine); "
            "changes = rounds in which the mapping changed (the thesis's communication times).",
            "",
            "### Mean optimality gap (%)",
            "",
            self._cap_note(),
            "",
            "| mapper | eta | " + " | ".join(f"n = {n}" for n in ns) + " |",
            "| --- | ---: | " + " | ".join("---:" for _ in ns) + " |",
        ]
        for mapper, eta in self._series():
            cells = []
            for n in ns:
                r = self.row(mapper, n, eta)
                cells.append("-" if r is None else _pct(r["gap_mean"]))
            lines.append(f"| {LABELS[mapper]} | {'-' if eta is None else eta} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "### All figures (means over the instances)",
            "",
            "| mapper | n | eta | gap mean | gap median | gap max | optimal | rounds | last improvement | changes | cost evaluations | time (ms) | capped |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for r in self.rows:
            lines.append(
                f"| {r['label']} | {r['n']} | {'-' if r['eta'] is None else r['eta']} | {_pct(r['gap_mean'])} | "
                f"{_pct(r['gap_median'])} | {_pct(r['gap_max'])} | {r['optimal'] * 100:.0f}% | {r['rounds_mean']:.1f} | "
                f"{r['rounds_to_best_mean']:.1f} | {r['changes_mean']:.1f} | {r['evaluations_mean']:.0f} | "
                f"{_num(r['time_ms_mean'])} | {r['capped']}/{r['runs']} |"
            )
        lines += ["", self.thesis_tables_markdown()]
        return "\n".join(lines) + "\n"

    def _cap_note(self) -> str:
        capped = [r for r in self.records if r["capped"]]
        total = sum(1 for r in self.records if r["mapper"] != "exact")
        text = f"Every heuristic run is capped at {self.settings['max_rounds']} rounds; runs stopped by the cap: {len(capped)} of {total}"
        if capped:
            where = sorted({(r["mapper"], r["n"]) for r in capped})
            text += " (" + ", ".join(f"{LABELS[m]} at n = {n}" for m, n in where) + ")"
        return text + "."

    def _series(self) -> list[tuple[str, int | None]]:
        seen: list[tuple[str, int | None]] = []
        for r in self.rows:
            key = (r["mapper"], r["eta"])
            if key not in seen:
                seen.append(key)
        return seen

    def thesis_tables_markdown(self) -> str:
        """Tables 2.1 and 2.2 of the thesis next to our random mapper (Algorithm 4)."""
        lines = [
            "### Table 2.1 analogue: random mapping (Algorithm 4), n = 5",
            "",
            "Ours: mapping rounds on a fixed instance until no improvement for "
            f"{self.settings['patience']} rounds, and the mapper's wall time. "
            "**Thesis (Table 2.1)**: control rounds of the whole formation simulation until the formation is "
            "established, and the time of the whole simulation (average of five runs, the thesis's machine); "
            "the numbers are the thesis's, not reproduced.",
            "",
            "| eta | ours: rounds | ours: last improvement | ours: gap | ours: time (ms) | thesis: rounds | thesis: time (s) |",
            "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        etas = sorted(set(self.settings["etas"]) | set(THESIS_TABLE_2_1))
        for eta in etas:
            r = self.row("random", 5, eta)
            th = THESIS_TABLE_2_1.get(eta)
            ours = (
                ["not run"] * 4
                if r is None
                else [f"{r['rounds_mean']:.1f}", f"{r['rounds_to_best_mean']:.1f}", _pct(r["gap_mean"]), _num(r["time_ms_mean"])]
            )
            thesis = ["-", "-"] if th is None else [str(th[0]), f"{th[1]:.2f}"]
            lines.append(f"| {eta} | " + " | ".join(ours + thesis) + " |")
        lines += [
            "",
            "### Table 2.2 analogue: time against n and eta, random mapping (Algorithm 4)",
            "",
            "Each cell: ours (mapper wall time, ms) / **thesis (Table 2.2, whole simulation, s, the thesis's machine)**; "
            "`-`: not in the thesis's table, `n/r`: not run here.",
            "",
            "| n | " + " | ".join(f"eta = {e}" for e in _T22_ETAS) + " |",
            "| ---: | " + " | ".join("---:" for _ in _T22_ETAS) + " |",
        ]
        for n in sorted(THESIS_TABLE_2_2):
            cells = []
            for eta in _T22_ETAS:
                r = self.row("random", n, eta)
                ours = "n/r" if r is None else f"{_num(r['time_ms_mean'])} ms"
                th = THESIS_TABLE_2_2[n].get(eta)
                cells.append(f"{ours} / {'-' if th is None else f'{th:.2f} s'}")
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | os.PathLike, *, raw: bool = False) -> None:
        """Write the rows (or, with ``raw``, the per-run records) as CSV."""
        data = self.records if raw else self.rows
        if not data:
            raise ValidationError("rows", data, "nothing to write")
        with open(path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(data[0]))
            writer.writeheader()
            for r in data:
                writer.writerow({k: ("" if v is None else v) for k, v in r.items()})

    def figure(self, path: str | os.PathLike | None = None, **kwargs):
        """Deprecated: use :func:`optformation.plotting.mapping.plot_mapping_gap` (figures live in the plotting layer)."""
        import importlib
        import warnings

        warnings.warn("MappingComparison.figure() is deprecated: use optformation.plotting.mapping.plot_mapping_gap",
                      DeprecationWarning, stacklevel=2)
        return importlib.import_module("optformation.plotting.mapping").plot_mapping_gap(self, path, **kwargs)


def _pct(x: float) -> str:
    if x is None or not math.isfinite(x):
        return "inf"
    if x == 0:
        return "0"
    if abs(x) < 1e-9:
        return "0.00%"
    return f"{x * 100:.3g}%" if abs(x) < 0.1 else f"{x * 100:.1f}%"


def _num(x: float) -> str:
    if x >= 100:
        return f"{x:.0f}"
    return f"{x:.3g}"


def _seed_list(seeds: Any) -> list[int]:
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        count = as_int("seeds", seeds, low=1)
        return list(range(count))
    try:
        values = list(seeds)
    except TypeError:
        raise ValidationError("seeds", seeds, "must be a number of seeds or a sequence of seeds") from None
    if not values:
        raise ValidationError("seeds", seeds, "must not be empty")
    return [as_int("seeds", v, low=0) for v in values]


def _int_list(name: str, values: Any, low: int) -> list[int]:
    if isinstance(values, (int, np.integer)) and not isinstance(values, bool):
        values = [values]
    try:
        out = [as_int(name, v, low=low) for v in values]
    except TypeError:
        raise ValidationError(name, values, "must be a sequence of integers") from None
    if not out:
        raise ValidationError(name, values, "must not be empty")
    return sorted(set(out))


def comparison_settings(
    ns: Sequence[int] = DEFAULT_NS,
    etas: Sequence[int] = DEFAULT_ETAS,
    seeds: int | Iterable[int] = DEFAULT_SEEDS,
    cost: str = "sum",
    patience: int = DEFAULT_PATIENCE,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    *,
    mappers: Sequence[str] = HEURISTICS,
    kappa_adaptive: int = 6,
    kappa_ch5: int = 10,
    r_min: int | None = None,
) -> dict:
    """The validated settings of a comparison (the arguments of :func:`compare_mapping`).

    Returns the dict kept as :attr:`MappingComparison.settings`: ``ns`` and
    ``etas`` sorted without repeats, ``seeds`` (their number), ``seed_list``,
    ``cost``, ``patience``, ``max_rounds``, ``mappers``, ``kappa_adaptive``,
    ``kappa_ch5``, ``r_min``.

    Raises
    ------
    ValidationError
        Naming the argument (``ns``, ``etas``, ``seeds``, ``cost``, ...).
    """
    ns_ = _int_list("ns", ns, 1)
    etas_ = _int_list("etas", etas, 0)
    seeds_ = _seed_list(seeds)
    cost = as_choice("cost", cost, COSTS)
    patience = as_int("patience", patience, low=1)
    max_rounds = as_int("max_rounds", max_rounds, low=1)
    if isinstance(mappers, str):
        mappers = [mappers]
    mappers_ = [as_choice("mappers", m, HEURISTICS) for m in mappers]
    kappa_adaptive = as_int("kappa_adaptive", kappa_adaptive, low=1)
    kappa_ch5 = as_int("kappa_ch5", kappa_ch5, low=1)
    if r_min is not None:
        r_min = as_int("r_min", r_min, low=1)
    return {
        "ns": ns_,
        "etas": etas_,
        "seeds": len(seeds_),
        "seed_list": seeds_,
        "cost": cost,
        "patience": patience,
        "max_rounds": max_rounds,
        "mappers": mappers_,
        "kappa_adaptive": kappa_adaptive,
        "kappa_ch5": kappa_ch5,
        "r_min": r_min,
    }


def mapper_runs(name: str, etas: Sequence[int]) -> list[int | None]:
    r"""The values of ``eta`` a mapper runs with: ``[None]`` for those without one
    (``nearest``, ``exact``), every ``eta`` for Algorithm 4 (``eta = 0`` keeps the
    initial mapping), :math:`\eta \ge 1` for the adaptive and Chapter 5 mappers."""
    if name in _ETA_FREE:
        return [None]
    if name == "random":
        return list(etas)
    return [e for e in etas if e >= 1]


_WARM: set = set()


def warm_up(cost: str = "sum") -> None:
    """One exact assignment on a tiny instance, once per process and cost (lazy imports stay out of the timings)."""
    if cost not in _WARM:
        ExactMapper(cost=cost).solve(*random_instance(3, seed=0), patience=1, max_rounds=1)
        _WARM.add(cost)


def run_record(
    mapper: str,
    n: int,
    eta: int | None,
    seed: int,
    *,
    cost: str = "sum",
    patience: int = DEFAULT_PATIENCE,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    kappa_adaptive: int = 6,
    kappa_ch5: int = 10,
    r_min: int | None = None,
    instance: tuple[np.ndarray, np.ndarray] | None = None,
    exact_cost: float | None = None,
) -> dict:
    r"""One run of the comparison: ``mapper`` on the instance ``(n, seed)``, as a :func:`record`.

    The instance is :func:`random_instance` ``(n, seed=seed)`` (or
    ``instance``).  The exact cost :math:`L_{exact}` comes from
    :class:`~optformation.assignment.ExactMapper` (or ``exact_cost``, when
    the caller computed it for this instance).  A heuristic starts from the
    identity mapping with the generator
    :func:`seeded_rng` ``(seed, n, HEURISTICS.index(mapper), 0 if eta is None else eta + 1)``
    and stops when :math:`L` has not improved for ``patience`` rounds (or
    after ``max_rounds``); ``mapper = "exact"`` records the exact run itself.
    The time is the wall time of the mapper's run, its cost callable
    (eqs. 2.22, 3.21, 5.9 under ``cost``) built inside the timing.

    Both :func:`compare_mapping` and the sweep's ``mapping`` task kind (hence
    ``optformation compare-mapping``) compute their records here, so a run
    gives the same numbers wherever it is made.
    """
    if instance is None:
        instance = random_instance(n, seed=seed)
    P, F = instance
    if mapper == "exact" or exact_cost is None:
        # each run builds its own cost callable inside its timing (the callable
        # caches the distance matrix for large batches)
        t0 = time.perf_counter()
        exact = ExactMapper(cost=cost).solve(P, F, cost=distance_cost(P, F, cost=cost), patience=1, max_rounds=1)
        t_exact = time.perf_counter() - t0
        if mapper == "exact":
            return record("exact", n, None, seed, exact, exact.cost, t_exact)
        exact_cost = exact.cost
    opts: dict[str, Any] = {}
    if mapper == "adaptive":
        opts["kappa"] = kappa_adaptive
    elif mapper == "ch5-random":
        opts["kappa"] = kappa_ch5
        opts["r_min"] = r_min
    rng = seeded_rng(seed, n, HEURISTICS.index(mapper), 0 if eta is None else eta + 1)
    m = make_mapper(mapper, eta=eta, seed=rng, **opts)
    t0 = time.perf_counter()
    res = m.solve(P, F, cost=distance_cost(P, F, cost=cost), patience=patience, max_rounds=max_rounds)
    dt = time.perf_counter() - t0
    return record(mapper, n, eta, seed, res, exact_cost, dt)


def compare_mapping(
    ns: Sequence[int] = DEFAULT_NS,
    etas: Sequence[int] = DEFAULT_ETAS,
    seeds: int | Iterable[int] = DEFAULT_SEEDS,
    cost: str = "sum",
    patience: int = DEFAULT_PATIENCE,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    *,
    mappers: Sequence[str] = HEURISTICS,
    kappa_adaptive: int = 6,
    kappa_ch5: int = 10,
    r_min: int | None = None,
    progress: bool = False,
) -> MappingComparison:
    r"""Run the thesis's mappers and the exact assignment on the same instances (in this process).

    For each ``n`` and seed an instance is drawn (:func:`random_instance`); the
    exact mapping is computed (:class:`~optformation.assignment.ExactMapper`)
    and each heuristic is run with :meth:`~optformation.assignment.Mapper.solve`
    from the identity mapping until its cost has not improved for ``patience``
    rounds (or ``max_rounds``), for each ``eta`` where it takes one
    (:func:`run_record`).  The optimality gap of a run is
    :math:`L / L_{exact} - 1` under ``cost``.  ``optformation compare-mapping``
    makes the same runs as tasks of the sweep engine (possibly on a cluster)
    and gives the same result.

    Parameters
    ----------
    ns : sequence of int
        Numbers of agents (>= 1); default 3, 5, 7, 10, 20, 50, 100, 1000.
    etas : sequence of int
        Random mappings per round (>= 0); default 0, 3, 5, 10, 20, 30.
        ``eta = 0`` is the fixed initial mapping for Algorithm 4 and is
        skipped for the adaptive and Chapter 5 mappers (they need
        :math:`\eta \ge 1`).
    seeds : int or iterable of int
        Number of instances per ``n`` (seeds ``0..seeds-1``) or the seeds.
    cost : {"sum", "sumsq", "bottleneck"}
        Cost minimised by all mappers (the heuristics through the vectorised
        context cost, the exact mapper through :func:`assign`).
    patience : int
        Rounds without improvement before a heuristic stops.
    max_rounds : int
        Cap on the rounds of a run (reported as ``capped``).
    mappers : sequence of str
        Heuristics to run, from ``HEURISTICS``; the exact mapper always runs.
        A heuristic's random stream depends on its name, ``n``, ``eta`` and
        the seed only, so a subset gives the same runs as the full list.
    kappa_adaptive, kappa_ch5 : int
        :math:`\kappa` of Section 3.4 (thesis: 6) and Section 5.2 (thesis: 10).
    r_min : int, optional
        ``r_min`` of :class:`~optformation.thesis.mappers.Ch5RandomMapper`.
    progress : bool
        Show a progress bar (on a terminal).

    Returns
    -------
    MappingComparison
    """
    settings = comparison_settings(ns, etas, seeds, cost, patience, max_rounds, mappers=mappers,
                                   kappa_adaptive=kappa_adaptive, kappa_ch5=kappa_ch5, r_min=r_min)
    cost = settings["cost"]
    opts = {k: settings[k] for k in ("cost", "patience", "max_rounds", "kappa_adaptive", "kappa_ch5", "r_min")}

    from .progress import progress as _progress

    # warm-up, so that the first timed run does not pay for lazy imports
    warm_up(cost)

    records: list[dict] = []
    tasks = [(n, s) for n in settings["ns"] for s in settings["seed_list"]]
    bar = _progress(tasks, enabled=progress, desc="compare-mapping", unit="instance")
    for n, seed in bar:
        if hasattr(bar, "set_postfix"):
            bar.set_postfix(n=n)
        instance = random_instance(n, seed=seed)
        exact = run_record("exact", n, None, seed, instance=instance, **opts)
        records.append(exact)
        for name in settings["mappers"]:
            for eta in mapper_runs(name, settings["etas"]):
                records.append(run_record(name, n, eta, seed, instance=instance, exact_cost=exact["exact_cost"],
                                          **opts))
    return MappingComparison.from_records(records, settings)


def record(name: str, n: int, eta: int | None, seed: int, res, exact_cost: float, dt: float) -> dict:
    r"""The record of one run: the mapper's result ``res`` against ``exact_cost``, timed ``dt`` seconds.

    Keys: ``mapper``, ``n``, ``eta``, ``seed``, ``cost`` (:math:`L` of the
    mapper's answer), ``exact_cost``, ``gap`` :math:`= L / L_{exact} - 1`
    (0 when both are 0, infinite when only :math:`L_{exact}` is),
    ``rounds``, ``rounds_to_best``, ``changes`` (rounds in which the mapping
    changed: the thesis's communication times), ``evaluations`` (cost
    evaluations), ``time_s``, ``capped`` (stopped by ``max_rounds``).
    """
    if exact_cost > 0:
        gap = res.cost / exact_cost - 1.0
    else:
        gap = 0.0 if res.cost <= 0 else math.inf
    return {
        "mapper": name,
        "n": n,
        "eta": eta,
        "seed": seed,
        "cost": res.cost,
        "exact_cost": exact_cost,
        "gap": gap,
        "rounds": res.rounds,
        "rounds_to_best": res.rounds_to_best,
        "changes": res.stats.changes,
        "evaluations": res.stats.cost_evaluations,
        "time_s": dt,
        "capped": res.capped,
    }


def _record_order(settings: dict):
    """Sort key of records in the order :func:`compare_mapping` makes them (n, seed, mapper, eta)."""
    ns = {n: k for k, n in enumerate(settings["ns"])}
    seeds = {s: k for k, s in enumerate(dict.fromkeys(settings["seed_list"]))}
    mappers = {m: k + 1 for k, m in enumerate(settings["mappers"])}
    mappers["exact"] = 0
    etas = {e: k for k, e in enumerate(settings["etas"])}

    def key(r):
        return (ns[r["n"]], seeds[r["seed"]], mappers[r["mapper"]], -1 if r["eta"] is None else etas[r["eta"]])

    return key


def _aggregate(records: list[dict], order: list[str]) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["mapper"], r["n"], r["eta"]), []).append(r)
    rank = {m: i for i, m in enumerate(order)}
    keys = sorted(groups, key=lambda k: (rank[k[0]], -1 if k[2] is None else k[2], k[1]))
    rows = []
    for key in keys:
        g = groups[key]
        gaps = [r["gap"] for r in g]
        rows.append(
            {
                "mapper": key[0],
                "label": LABELS[key[0]],
                "n": key[1],
                "eta": key[2],
                "runs": len(g),
                "gap_mean": float(np.mean(gaps)),
                "gap_median": float(statistics.median(gaps)),
                "gap_max": float(np.max(gaps)),
                "optimal": float(np.mean([x <= 1e-9 for x in gaps])),
                "rounds_mean": float(np.mean([r["rounds"] for r in g])),
                "rounds_to_best_mean": float(np.mean([r["rounds_to_best"] for r in g])),
                "changes_mean": float(np.mean([r["changes"] for r in g])),
                "evaluations_mean": float(np.mean([r["evaluations"] for r in g])),
                "time_ms_mean": float(np.mean([r["time_s"] for r in g]) * 1e3),
                "capped": int(sum(bool(r["capped"]) for r in g)),
            }
        )
    return rows


__getattr__ = moved(__name__, {
    "plot_comparison": "optformation.plotting.mapping:plot_mapping_gap",
    "add_arguments": "optformation.commands.compare_mapping:add_arguments",
    "run": "optformation.commands.compare_mapping:run",
})
