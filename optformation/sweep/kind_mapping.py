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

The run is exactly one record of :func:`optformation.mapping_compare.compare_mapping`
(same instance, same mapper seed: the mapper's stream is keyed by its index in
``HEURISTICS``, as ``compare_mapping`` keys it with its default mapper list),
so a sweep and ``optformation compare-mapping`` give the same numbers.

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

import time

from .kinds import Param, TaskKind, choice, integer

__all__ = ["MAPPING", "run_mapping", "MAPPERS"]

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
    """One record of :func:`~optformation.mapping_compare.compare_mapping` (see the module docstring)."""
    from ..assignment import ExactMapper, distance_cost, make_mapper
    from ..mapping_compare import HEURISTICS, _record, _rng, random_instance

    P, F = random_instance(n, seed=seed)
    t0 = time.perf_counter()
    exact = ExactMapper(cost=cost).solve(P, F, cost=distance_cost(P, F, cost=cost), patience=1, max_rounds=1)
    t_exact = time.perf_counter() - t0
    if mapper == "exact":
        rec = _record("exact", n, None, seed, exact, exact.cost, t_exact)
    else:
        opts = {}
        if mapper == "adaptive":
            opts["kappa"] = kappa_adaptive
        elif mapper == "ch5-random":
            opts["kappa"] = kappa_ch5
            opts["r_min"] = r_min or None
        mi = HEURISTICS.index(mapper)
        m = make_mapper(mapper, eta=eta, seed=_rng(seed, n, mi, 0 if eta is None else eta + 1), **opts)
        t0 = time.perf_counter()
        res = m.solve(P, F, cost=distance_cost(P, F, cost=cost), patience=patience, max_rounds=max_rounds)
        rec = _record(mapper, n, eta, seed, res, exact.cost, time.perf_counter() - t0)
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
