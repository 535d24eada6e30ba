r"""Task kind ``special_formation``: Section 5.5 under a random perturbation of an example's formations.

One task takes a special-formation problem file (``problems/thesis/ch5-example*-F*.toml``),
perturbs its predefined formations and solves the perturbed instance twice,
as :func:`optformation.runs.special_formation.reproduce_section_5_5` does for
the printed instance:

- the thesis's two-stage heuristic (Algorithm 10 with Theorem 3 or 4; the
  file's ``[method]`` parameters, seeded by the task's seed), its expected
  cost read under ``objective``;
- the NLP (:func:`optformation.reconfiguration.special_formation`,
  ``method="nlp"``, exact non-overlap with the gap ``d_safe``) for
  ``objective`` (``sum``, ``sumsq`` or ``bottleneck``).

The perturbation moves every point of every formation by an independent
:math:`\mathcal N(0, \sigma^2)` offset per coordinate,

.. math:: \tilde f^s_j = f^s_j + \sigma\,\xi^s_j, \qquad \xi^s_j \sim \mathcal N(0, I_2),

drawn from its own stream of the task's seed; agents *located in* a formation
(their centres on its points, as in every example of Section 5.5) move with
it.  A draw that makes two agents overlap or two points of a formation
coincide is redrawn (``redraws`` counts them; at most 100).  With
``sigma = 0`` and the file's seed, a task is exactly one row of
``reproduce_section_5_5``.

Metrics: ``thesis_cost``, ``thesis_min_clearance``, ``thesis_converged``,
``thesis_collided``, ``thesis_time_s``, ``nlp_cost``, ``nlp_min_clearance``,
``nlp_status``, ``nlp_failed`` (no verified answer: :class:`SolverError`),
``nlp_time_s``, ``improvement`` :math:`= (c_{thesis} - c_{nlp}) / c_{thesis}`,
``nlp_not_worse``, ``collided`` (the NLP's answer overlaps: never, it is
verified), ``redraws``, ``shape``.

References
----------
Y. Liu, *Formation Control and Reconfiguration Strategy of Multi-Agent
Systems*, PhD thesis, University of Adelaide: Chapter 5, Algorithm 10,
Theorems 3-4, Section 5.5 (Examples 1-3).
"""

from __future__ import annotations

import numpy as np

from ..params import SPECIAL_OBJECTIVES, SpecialNLPParams
from .kinds import Param, TaskKind, choice, number, string

__all__ = ["SPECIAL", "run_special", "perturbed_problem", "MAX_REDRAWS"]

#: Draws tried before a perturbation gives up.
MAX_REDRAWS = 100
#: The NLP is "not worse" than the thesis up to this relative tolerance.
_NOT_WORSE_RTOL = 1e-9


def _prepare(ctx, params: dict, where) -> dict:
    from ..errors import ProblemFileError
    from ..problem import loads_problem

    spec = params["problem"]
    key = where.get("problem", "problem")
    path = ctx.resolve(spec)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except FileNotFoundError:
        ctx.fail(key, spec, f"no such problem file ({path})")
    except (OSError, UnicodeDecodeError) as exc:
        ctx.fail(key, spec, f"cannot be read ({exc})")
    try:
        pb = loads_problem(text, path=path)
    except ProblemFileError as exc:
        ctx.fail(key, spec, str(exc))
    if pb.kind != "special_formation":
        ctx.fail(key, spec, f"is a {pb.kind!r} problem, not 'special_formation'")
    return {"problem": text, "objective": params["objective"], "sigma": params["sigma"], "d_safe": params["d_safe"]}


def perturbed_problem(text: str, sigma: float, seed: int):
    """The problem of ``text`` with its formations perturbed (see the module docstring); ``(problem, redraws)``."""
    from .._validate import as_rng
    from ..errors import ProblemFileError, ValidationError
    from ..problem import loads_problem, problem_from_dict, problem_to_dict

    pb = loads_problem(text, path="<sweep task>")
    if sigma == 0:
        return pb, 0
    forms = [np.asarray(f, dtype=float) for f in pb.formations]
    pos = pb.agents.positions
    located = next((k for k, f in enumerate(forms) if f.shape == pos.shape and np.allclose(f, pos, atol=1e-9)), None)
    # a stream of its own (not the solvers' as_rng(seed)), keyed by the seed
    rng = as_rng(np.random.default_rng(np.random.SeedSequence([int(seed), 5, 5])))
    base = problem_to_dict(pb)
    for redraw in range(MAX_REDRAWS):
        new = [f + sigma * rng.standard_normal(f.shape) for f in forms]
        data = dict(base)
        data["formations"] = [dict(t, points=new[k].tolist()) for k, t in enumerate(base["formations"])]
        if located is not None:
            data["agents"] = dict(base["agents"], x=new[located][:, 0].tolist(), y=new[located][:, 1].tolist())
        try:
            return problem_from_dict(data, path="<perturbed>"), redraw
        except (ProblemFileError, ValidationError):
            continue
    raise ValidationError("sigma", sigma, f"no valid perturbation in {MAX_REDRAWS} draws (agents overlap)")


def run_special(*, problem: str, objective: str, sigma: float, d_safe: float, seed: int) -> dict:
    """Perturb, then solve by the thesis heuristic and by the NLP (see the module docstring)."""
    from ..errors import SolverError
    from ..params import SpecialThesisParams
    from ..reconfiguration import special_formation

    pb, redraws = perturbed_problem(problem, sigma, seed)
    tparams = pb.method if isinstance(pb.method, SpecialThesisParams) else SpecialThesisParams()
    thesis = special_formation(pb.agents, pb.formations, pb.probabilities, params=tparams, seed=int(seed))
    out = {
        "thesis_cost": float(thesis.costs[objective]),
        "thesis_min_clearance": float(thesis.min_clearance),
        "thesis_converged": bool(thesis.converged),
        "thesis_collided": bool(thesis.collided),
        "thesis_time_s": float(thesis.solve_time),
        "redraws": int(redraws),
        "shape": thesis.shape,
    }
    try:
        nlp = special_formation(pb.agents, pb.formations, pb.probabilities, objective=objective, method="nlp",
                                d_safe=d_safe, seed=int(seed))
    except SolverError as exc:
        out.update(nlp_cost=None, nlp_min_clearance=None, nlp_status=f"error: {exc.status}", nlp_failed=True,
                   nlp_time_s=None, improvement=None, nlp_not_worse=False, collided=False)
        return out
    c_t, c_n = out["thesis_cost"], float(nlp.expected_cost)
    out.update(
        nlp_cost=c_n,
        nlp_min_clearance=float(nlp.min_clearance),
        nlp_status=nlp.status,
        nlp_failed=False,
        nlp_time_s=float(nlp.solve_time),
        improvement=(c_t - c_n) / c_t if c_t > 0 else 0.0,
        nlp_not_worse=bool(c_n <= c_t * (1 + _NOT_WORSE_RTOL)),
        collided=bool(nlp.collided),
    )
    return out


SPECIAL = TaskKind(
    name="special_formation",
    run=run_special,
    params=(
        Param("problem", string(), doc="a special_formation problem file (Section 5.5 examples)"),
        Param("objective", choice(SPECIAL_OBJECTIVES), "sum", "objective of the NLP and of the costs"),
        Param("sigma", number(low=0.0), 0.0, "standard deviation of the perturbation of the formation points"),
        Param("d_safe", number(positive=True), SpecialNLPParams().d_safe,
              "the gap the NLP keeps between agents (default that of SpecialNLPParams: the thesis's epsilon)"),
    ),
    prepare=_prepare,
    metrics=("thesis_cost", "thesis_min_clearance", "thesis_converged", "thesis_collided", "thesis_time_s",
             "nlp_cost", "nlp_min_clearance", "nlp_status", "nlp_failed", "nlp_time_s", "improvement",
             "nlp_not_worse", "collided", "redraws", "shape"),
    deterministic=("thesis_cost", "thesis_min_clearance", "thesis_converged", "thesis_collided", "nlp_cost",
                   "nlp_min_clearance", "nlp_status", "nlp_failed", "improvement", "nlp_not_worse", "collided",
                   "redraws", "shape"),
    counts=("nlp_not_worse", "thesis_collided", "thesis_converged", "nlp_failed", "collided"),
    summary=("improvement", "thesis_cost", "nlp_cost", "thesis_min_clearance", "nlp_min_clearance", "nlp_time_s"),
    doc="Section 5.5: thesis heuristic vs NLP on a perturbed example (Chapter 5)",
)
