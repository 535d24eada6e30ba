r"""Task kind ``problem``: one problem (a file or a generated family member) run by :func:`optformation.runs.solve`.

Parameters
----------
problem
    A problem file (path relative to the sweep file), or a generated family
    as a table ``{generate = "formation", n = 20, shape = "circle", ...}``:
    the keyword arguments of :func:`optformation.problem.generate_problem`
    (``generate`` is its ``kind``; ``label`` names the family in the rows).
    The task's seed is the family's seed, so every seed is a new scenario.
method
    Replace the problem's method (``--method``; ``""`` keeps it).  For a
    generated family it is the family's ``method`` option.
set
    ``--set``-style overrides, an array of ``"KEY=VALUE"`` strings
    (``["method.d_safe=0.3", "stop.max_steps=400"]``).
reseed
    For a file: set its ``problem.seed`` to the task's seed (default true).

The client reads and validates every problem (with its method and
overrides) before any cluster starts; the worker receives the file's
*content*, so the workers need no access to the sweep's files, and the task's
hash covers the problem's content, method, overrides and seed.

Metrics: the flat entries of the run's summary (:meth:`SimulationResult.summary`,
the event-triggered and special-formation summaries), renamed where a name
is a row column (``problem`` -> ``problem_name``, ``kind`` -> ``problem_kind``,
``method`` -> ``method_name``, ``status`` -> ``solver_status``) and with
``timing.total``/``timing.per_step`` as ``timing_total``/``timing_per_step``.
"""

from __future__ import annotations

from typing import Any

from .kinds import Param, TaskKind, anything, boolean, string

__all__ = ["PROBLEM", "run_problem", "build_problem"]

_RENAME = {"problem": "problem_name", "kind": "problem_kind", "method": "method_name", "status": "solver_status"}

_METRICS = (
    "problem_name", "problem_kind", "method_name", "n_agents",
    "converged", "stalled", "collided", "n_collisions", "collided_pairs",
    "min_clearance", "min_clearance_audit", "formation_error", "stop_error",
    "steps", "time", "time_to_formation", "communication", "mapping_changes", "path_length", "path_length_max",
    "events_total", "events_mean", "distance_start", "distance_end", "stuck_events",
    "expected_cost", "solver_status", "iterations", "solve_time",
    "timing_total", "timing_per_step",
)
_TIMING = ("solve_time", "timing_total", "timing_per_step")


def _overrides(ctx, key, v) -> list:
    if not isinstance(v, list) or any(not isinstance(x, str) for x in v):
        ctx.fail(key, v, 'must be an array of "KEY=VALUE" strings, e.g. ["method.alpha=0.7"]')
    for k, x in enumerate(v):
        if "=" not in x:
            ctx.fail(f"{key}[{k}]", x, "must be KEY=VALUE, e.g. method.alpha=0.7")
    return list(v)


def build_problem(problem: dict, method: str, set: list, reseed: bool, seed: int, *, path: str = "<sweep task>"):
    """The validated :class:`~optformation.problem.Problem` of one task (client and worker side)."""
    from ..problem import apply_overrides, generate_problem, loads_problem, problem_from_dict, problem_to_dict

    if "text" in problem:
        overrides = list(set) + ([f"problem.seed={int(seed)}"] if reseed else [])
        return loads_problem(problem["text"], path=path, method=method or None, overrides=overrides)
    options = dict(problem["options"])
    if method:
        options["method"] = method
    pb = generate_problem(problem["generate"], problem["n"], seed=int(seed), **options)
    if set:
        data = apply_overrides(problem_to_dict(pb), overrides=set, path=path)
        pb = problem_from_dict(data, path=path)
    return pb


def _prepare(ctx, params: dict, where) -> dict:
    from ..errors import ProblemFileError, ValidationError

    spec = params["problem"]
    key = where.get("problem", "problem")
    if isinstance(spec, str):
        path = ctx.resolve(spec)
        try:
            with open(path, encoding="utf-8") as fh:
                problem = {"text": fh.read()}
        except FileNotFoundError:
            ctx.fail(key, spec, f"no such problem file ({path})")
        except (OSError, UnicodeDecodeError) as exc:
            ctx.fail(key, spec, f"cannot be read ({exc})")
        label = path
    elif isinstance(spec, dict):
        opts = {k: v for k, v in spec.items() if k not in ("generate", "n", "label")}
        if "generate" not in spec or not isinstance(spec["generate"], str):
            ctx.fail(f"{key}.generate", spec.get("generate"), "must be the kind of problem to generate, e.g. \"formation\"")
        n = spec.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            ctx.fail(f"{key}.n", n, "must be an integer >= 1")
        problem = {"generate": spec["generate"], "n": int(n), "options": opts}
        label = spec.get("label", "")
    else:
        ctx.fail(key, spec, "must be a problem file path or a table {generate = KIND, n = N, ...}")
    method = params["method"]
    keys = " + ".join(where.get(p, p) for p in ("problem", "method", "set") if p == "problem" or params[p])
    try:
        build_problem(problem, method, params["set"], params["reseed"], 0, path=label or "<generated>")
    except ProblemFileError as exc:
        ctx.fail(keys, spec, str(exc))
    except ValidationError as exc:
        ctx.fail(f"{key}.{exc.field}" if isinstance(spec, dict) else keys, spec, str(exc))
    return {"problem": problem, "method": method, "set": list(params["set"]), "reseed": bool(params["reseed"])}


def _flat(summary: dict) -> dict:
    out: dict[str, Any] = {}
    for k, v in summary.items():
        name = _RENAME.get(k, k)
        if k == "timing" and isinstance(v, dict):
            out["timing_total"] = v.get("total")
            out["timing_per_step"] = v.get("per_step")
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[name] = v
    return out


def run_problem(*, problem: dict, method: str, set: list, reseed: bool, seed: int) -> dict:
    """Build the task's problem and run it with :func:`optformation.runs.solve`; the flat summary."""
    from ..runs import solve

    pb = build_problem(problem, method, set, reseed, seed)
    return _flat(solve(pb, progress=False))


PROBLEM = TaskKind(
    name="problem",
    run=run_problem,
    params=(
        Param("problem", anything(), doc="a problem file, or {generate = KIND, n = N, ...options}"),
        Param("method", string(nonempty=False), "", "replace the problem's method ('' keeps it)"),
        Param("set", _overrides, [], "overrides, e.g. [\"method.d_safe=0.3\"]"),
        Param("reseed", boolean(), True, "set a file's problem.seed to the task's seed"),
    ),
    prepare=_prepare,
    metrics=_METRICS,
    deterministic=tuple(m for m in _METRICS if m not in _TIMING),
    counts=("collided", "stalled", "converged"),
    summary=("min_clearance", "formation_error", "steps", "timing_total"),
    doc="a problem file or generated family run by optformation.runs.solve",
)
