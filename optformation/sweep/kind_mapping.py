r"""Task kind ``mapping``: one thesis mapper (or the exact assignment) on one random instance.

The analogue of the thesis's Tables 2.1 and 2.2 (Section 2.4), one run per
task: the instance is :func:`optformation.mapping_compare.random_instance`
``(n, seed)`` (``n`` agents and slots uniform in a square of side
:math:`10\sqrt n`); the mapper starts from the identity mapping and stops when
its cost

.. math:: L(\pi) = \sum_i \lVert p_i - f_{\pi(i)} \rVert \qquad \text{(eqs. 2.22, 3.21, 5.9; or ``sumsq``, ``bottleneck``)}

has not improved for ``patience`` rounds (or after ``max_rounds``); the
optimality gap is :math:`L_{mapper}/L_{exact} - 1` against the exact linear
assignment (:class:`optformation.assignment.ExactMapper`).

The run is exactly one record of :func:`optformation.mapping_compare.compare_mapping`,
made by the same function (:func:`optformation.mapping_compare.run_record`:
same instance, same mapper stream, keyed by the mapper's name, ``n``, ``eta``
and the seed), so a sweep, :func:`~optformation.mapping_compare.compare_mapping`
and ``optformation compare-mapping`` give the same numbers.
``optformation compare-mapping`` itself is a sweep of this kind built in memory
(:func:`comparison_sweep`) and aggregated from its table
(:func:`comparison_from_table`).

Parameters: ``n``, ``mapper`` (``random`` Algorithm 4, ``adaptive`` Section
3.4, ``ch5-random`` Section 5.2, ``nearest`` Algorithm 8, ``exact``), ``eta``
(random mappings per round; ignored by ``nearest`` and ``exact``, >= 1 for
``adaptive`` and ``ch5-random``), ``cost``, ``patience``, ``max_rounds``,
``kappa_adaptive`` (thesis: 6), ``kappa_ch5`` (thesis: 10), ``r_min`` (0:
the default :math:`\lceil n/4 \rceil`).

Metrics: ``mapper_cost`` (the mapper's :math:`L`), ``exact_cost``, ``gap``, ``optimal`` (gap <= 1e-9),
``rounds``, ``rounds_to_best``, ``changes`` (the thesis's communication
times), ``evaluations``, ``capped``, ``time_s`` (the mapper's wall time).

References
----------
Y. Liu, *Formation Control and Reconfiguration Strategy of Multi-Agent
Systems*, PhD thesis, University of Adelaide: Algorithm 4, Section 3.4,
Algorithm 8, Section 5.2, Tables 2.1-2.2.
"""

from __future__ import annotations

from .kinds import Param, TaskKind, choice, integer

__all__ = ["MAPPING", "run_mapping", "MAPPERS", "comparison_sweep", "comparison_from_table"]

#: The mappers a task can run: the thesis's heuristics and the exact assignment.
MAPPERS: tuple[str, ...] = ("random", "adaptive", "ch5-random", "nearest", "exact")
_ETA_FREE = ("nearest", "exact")
_GAP_TOL = 1e-9


def _prepare(ctx, params: dict, where) -> dict:
    name = params["mapper"]
    p = dict(params)
    if name in _ETA_FREE:
        p["eta"] = None
        p["patience"] = None if name == "exact" else p["patience"]
        p["max_rounds"] = None if name == "exact" else p["max_rounds"]
    elif name != "random" and p["eta"] < 1:
        ctx.fail(where.get("eta", "eta"), p["eta"], f"mapper {name!r} needs eta >= 1")
    # keep only the parameters the mapper reads, so that the others do not change the task's hash
    p["kappa_adaptive"] = p["kappa_adaptive"] if name == "adaptive" else None
    p["kappa_ch5"] = p["kappa_ch5"] if name == "ch5-random" else None
    p["r_min"] = p["r_min"] if name == "ch5-random" else None
    return p


def run_mapping(*, n: int, mapper: str, eta, cost: str, patience, max_rounds, kappa_adaptive, kappa_ch5, r_min,
                seed: int) -> dict:
    """One record of :func:`~optformation.mapping_compare.compare_mapping`: :func:`~optformation.mapping_compare.run_record`."""
    from ..mapping_compare import run_record, warm_up

    warm_up(cost)  # once per worker process: the first task's time does not include lazy imports
    rec = run_record(mapper, n, eta, seed, cost=cost, patience=patience, max_rounds=max_rounds,
                     kappa_adaptive=kappa_adaptive, kappa_ch5=kappa_ch5, r_min=r_min or None)
    return {
        "mapper_cost": rec["cost"],
        "exact_cost": rec["exact_cost"],
        "gap": rec["gap"],
        "optimal": bool(rec["gap"] <= _GAP_TOL),
        "rounds": rec["rounds"],
        "rounds_to_best": rec["rounds_to_best"],
        "changes": rec["changes"],
        "evaluations": rec["evaluations"],
        "capped": bool(rec["capped"]),
        "time_s": rec["time_s"],
    }


def comparison_sweep(settings: dict, *, name: str = "compare-mapping"):
    """The in-memory sweep of ``optformation compare-mapping``: one ``mapping`` task per run of the comparison.

    ``settings`` is :func:`optformation.mapping_compare.comparison_settings`'
    dict.  The tasks are exactly the runs of
    :func:`~optformation.mapping_compare.compare_mapping` with those settings:
    per seed and ``n``, the exact assignment and every mapper of
    ``settings["mappers"]`` at each of its ``eta``
    (:func:`~optformation.mapping_compare.mapper_runs`), as three ``[[axes]]``
    blocks (Algorithm 4 with every ``eta``; the adaptive and Chapter 5
    mappers with ``eta >= 1``; the nearest mapping and the exact assignment
    without ``eta``).

    Raises
    ------
    ValidationError
        ``seeds`` repeated (a sweep runs each task once).
    """
    from ..errors import ValidationError
    from ..mapping_compare import mapper_runs
    from .spec import sweep_from_dict

    seeds = list(settings["seed_list"])
    if len(set(seeds)) != len(seeds):
        raise ValidationError("seeds", seeds, "must not repeat a seed")
    ns, etas, mappers = list(settings["ns"]), list(settings["etas"]), list(settings["mappers"])
    blocks = []
    if "random" in mappers:
        blocks.append({"mapper": ["random"], "n": ns, "eta": mapper_runs("random", etas)})
    with_eta = [m for m in mappers if m in ("adaptive", "ch5-random")]
    if with_eta and mapper_runs("adaptive", etas):
        blocks.append({"mapper": with_eta, "n": ns, "eta": mapper_runs("adaptive", etas)})
    blocks.append({"mapper": [m for m in mappers if m == "nearest"] + ["exact"], "n": ns})
    fixed = {k: settings[k] for k in ("cost", "patience", "max_rounds", "kappa_adaptive", "kappa_ch5")}
    fixed["r_min"] = settings["r_min"] or 0
    return sweep_from_dict({
        "sweep": {"name": name, "kind": "mapping", "seeds": seeds,
                  "title": "the thesis's mappers against exact assignment"},
        "axes": blocks,
        "fixed": fixed,
        "record": {"plots": False},
    }, path=f"<{name}>")


def comparison_from_table(table, settings: dict, *, what: str = "compare-mapping"):
    """The :class:`~optformation.mapping_compare.MappingComparison` of a finished :func:`comparison_sweep`.

    ``table`` is the sweep's table (:attr:`optformation.sweep.SweepRun.table`,
    or ``results.parquet`` read back); its rows become
    :func:`~optformation.mapping_compare.record` dicts and are aggregated by
    :meth:`~optformation.mapping_compare.MappingComparison.from_records`,
    as :func:`~optformation.mapping_compare.compare_mapping` does.

    Raises
    ------
    RuntimeError
        A task failed (a mapper raised: a bug), naming the run and its error.
    OptformationError
        Some runs of ``settings`` have no row (lost by the cluster).
    """
    from ..errors import OptformationError
    from ..mapping_compare import MappingComparison, mapper_runs

    records = []
    for r in table.to_pylist():
        if r["status"] != "ok":
            raise RuntimeError(f"{what}: the run of {r['mapper']} (n = {r['n']}, eta = {r['eta']}, seed {r['seed']}) "
                               f"failed: {r['error']}")
        records.append({"mapper": r["mapper"], "n": r["n"], "eta": r["eta"], "seed": r["seed"],
                        "cost": r["mapper_cost"], "exact_cost": r["exact_cost"], "gap": r["gap"],
                        "rounds": r["rounds"], "rounds_to_best": r["rounds_to_best"], "changes": r["changes"],
                        "evaluations": r["evaluations"], "time_s": r["time_s"], "capped": r["capped"]})
    expected = len(settings["ns"]) * len(settings["seed_list"]) * sum(
        len(mapper_runs(m, settings["etas"])) for m in ["exact", *settings["mappers"]])
    if len(records) != expected:
        raise OptformationError(f"{what}: {expected - len(records)} of {expected} runs have no result "
                                "(lost by the cluster); run the command again")
    return MappingComparison.from_records(records, settings)


MAPPING = TaskKind(
    name="mapping",
    run=run_mapping,
    params=(
        Param("n", integer(low=1), doc="agents (= formation slots)"),
        Param("mapper", choice(MAPPERS), doc="random | adaptive | ch5-random | nearest | exact"),
        Param("eta", integer(low=0), 5, "random mappings per round (random, adaptive, ch5-random)"),
        Param("cost", choice(("sum", "sumsq", "bottleneck")), "sum", "cost minimised"),
        Param("patience", integer(low=1), 20, "stop after this many rounds without improvement"),
        Param("max_rounds", integer(low=1), 2000, "cap on the rounds of a run"),
        Param("kappa_adaptive", integer(low=1), 6, "kappa of the adaptive mapping (Section 3.4)"),
        Param("kappa_ch5", integer(low=1), 10, "kappa of the Chapter 5 mapping (Section 5.2)"),
        Param("r_min", integer(low=0), 0, "r_min of the Chapter 5 mapping (0: ceil(n/4))"),
    ),
    prepare=_prepare,
    metrics=("mapper_cost", "exact_cost", "gap", "optimal", "rounds", "rounds_to_best", "changes", "evaluations",
             "capped", "time_s"),
    deterministic=("mapper_cost", "exact_cost", "gap", "optimal", "rounds", "rounds_to_best", "changes", "evaluations",
                   "capped"),
    counts=("optimal", "capped"),
    summary=("gap", "rounds", "rounds_to_best", "changes", "time_s"),
    doc="a thesis mapper against the exact assignment on a random instance (Tables 2.1-2.2 analogue)",
)
