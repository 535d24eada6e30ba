"""Driver of ``formation`` problems: problem -> parts -> :class:`~optformation.simulation.Simulation` -> files.

The parts are found by name in :mod:`optformation.registry` (the controller,
the avoidance step or safety filter, the rotation step, the mapper), so that
this driver, like the library modules below it, never imports the thesis's
baselines directly.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Any

from .. import registry
from ..assignment import make_mapper
from ..errors import CollisionWarning, ValidationError
from ..simulation import Simulation, SimulationResult

__all__ = ["build_components", "run_problem", "simulate_problem"]

#: formation methods -> (controller name, avoidance name, whether the thesis's rotation step applies)
_THESIS = {"thesis-ch2": "thesis-ch2", "thesis-ch3": "thesis-ch3"}
#: nominal controllers of the safety filter, and whether their formation is up to translation
_NOMINAL = {"proportional": False, "thesis-ch2": True, "thesis-ch3": True}


def _nominal_controller(name: str, params: Any, tol: float):
    if name not in _NOMINAL:
        raise ValidationError("method.nominal", name, f"must be one of {', '.join(map(repr, _NOMINAL))}")
    cls = registry.get("controller", name)
    controller = cls(params) if name == "proportional" else cls(params, tol=tol)
    return controller, _NOMINAL[name]


def build_components(problem: Any) -> dict[str, Any]:
    """The parts of a ``formation`` problem, by the names of its method and mapping.

    ============================  =================================================================
    method                        parts (names of :mod:`optformation.registry`)
    ============================  =================================================================
    ``"thesis-ch2"``              controller ``thesis-ch2`` (2.18-2.19) + avoidance ``thesis-ch2``
                                  (Algorithm 5) + rotation ``self-centre`` (Section 2.3.5, when
                                  ``rotation``)
    ``"thesis-ch3"``              controller ``thesis-ch3`` + avoidance ``thesis-ch3``
                                  (eqs. 3.7-3.12) + rotation ``self-centre`` (when ``rotation``)
    ``"safety-filter"``           the nominal controller (``proportional``, ``thesis-ch2`` or
                                  ``thesis-ch3``, without their avoidance) + the safety filter
    ``"proportional"``            controller ``proportional`` alone
    ============================  =================================================================

    The mapping: ``"fixed"`` -> no mapper (the initial mapping throughout);
    the others -> :func:`optformation.assignment.make_mapper` (``"exact"``
    with ``free_translation`` for displacement formations).

    Returns
    -------
    dict
        ``controller``, ``mapper``, ``avoidance``, ``rotation``, ``dt``,
        ``displacement``.
    """
    m = problem.method
    name = type(m).method_name
    tol = float(problem.stop.tol)
    avoidance = rotation = None
    if name in _THESIS:
        controller, displacement = _nominal_controller(name, m, tol)
        avoidance = registry.get("avoidance", _THESIS[name])(m)
        if m.rotation:
            rotation = registry.get("rotation", "self-centre")(m)
        dt = m.dt
    elif name == "safety-filter":
        controller, displacement = _nominal_controller(m.nominal, m.nominal_params, tol)
        avoidance = registry.get("filter", m.filter)(m)  # "central" or "decentralised"
        dt = m.dt
    elif name == "proportional":
        controller, displacement = _nominal_controller("proportional", m, tol)
        dt = float(getattr(m, "dt", 0.1))
    else:
        raise ValidationError("method.name", name, "is not a formation method ('thesis-ch2', 'thesis-ch3', 'safety-filter', 'proportional')")
    mp = problem.mapping
    mapper = None
    if mp.name != "fixed":
        options = {"free_translation": displacement} if mp.name == "exact" else {}
        mapper = make_mapper(mp.name, eta=mp.eta, kappa=mp.kappa, seed=problem.seed, **options)
    return {"controller": controller, "mapper": mapper, "avoidance": avoidance, "rotation": rotation,
            "dt": float(dt), "displacement": bool(displacement)}


def simulate_problem(problem: Any, *, progress: bool = False) -> SimulationResult:
    """Simulate a ``formation`` problem (no files written) and return the :class:`SimulationResult`.

    The parts come from :func:`build_components`; the stop rules, initial
    mapping and seed from the problem.
    """
    kind = getattr(problem, "kind", None)
    if kind != "formation":
        raise ValidationError("problem.kind", kind, "must be 'formation' to be simulated")
    if getattr(problem, "goals", None) is not None:
        # goal navigation ([goals] table): optformation.navigation
        from ..navigation import simulate_goal_problem

        return simulate_goal_problem(problem, progress=progress)
    comps = build_components(problem)
    agents = problem.agents.ellipses()
    n = problem.n
    meta = {"problem": problem.name, "method": problem.method_name, "mapping_name": problem.mapping.name}
    d_safe = getattr(problem.method, "d_safe", None)
    if d_safe is not None:
        meta["d_safe"] = float(d_safe)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CollisionWarning)  # reported by the caller, once
        sim = Simulation(
            agents,
            problem.formation,
            controller=comps["controller"],
            mapper=comps["mapper"],
            avoidance=comps["avoidance"],
            rotation=comps["rotation"],
            dt=comps["dt"],
            max_steps=problem.stop.max_steps,
            tol=problem.stop.tol,
            max_time=problem.stop.max_time,
            max_wall_s=problem.stop.max_wall_s,
            stall_window=problem.stop.stall_window,
            stall_ratio=problem.stop.stall_ratio,
            initial_mapping=problem.mapping.initial_array(n),
            seed=problem.seed,
            progress=progress,
            displacement=comps["displacement"],
            meta=meta,
            remap_every=problem.mapping.every,
        )
        return sim.run()


def solve(problem: Any, *, progress: bool = False) -> dict:
    """Simulate a ``formation`` problem in memory and return its summary (no files)."""
    result = simulate_problem(problem, progress=progress)
    return result.summary()


def run_problem(problem: Any, out_dir: str | Path, *, progress: bool = True, animate: bool = False) -> dict:
    """Simulate a ``formation`` problem and write its outputs (the runner of ``optformation run``).

    Builds the parts with :func:`build_components`, runs :class:`Simulation`
    with the problem's stop rules, initial mapping and seed, and writes into
    ``out_dir``: ``result.json`` (the summary), ``trajectory.npz``, the PNG
    figures of :func:`optformation.plotting.formation.save_figures` and, with
    ``animate``, ``animation.gif``.

    Returns
    -------
    dict
        The summary (also in ``result.json``) with ``problem``, ``method``,
        ``mapping`` and ``figures``.  A run that collided has
        ``"collided": True``; a warning line is printed on standard error and
        ``optformation run`` exits with status 3.
    """
    from .._io import figures_or_warn, writing_results

    result = simulate_problem(problem, progress=progress)
    out = Path(out_dir)
    summary = result.summary()
    summary["figures"] = []
    # the outcome first (before any write can fail), then the results, then the figures
    if result.collided:
        s, i, j, d = result.collisions[0]
        print(
            f"WARNING: COLLISION in {problem.name}: {len(result.collisions)} collision(s) "
            f"between {summary['collided_pairs']} pair(s); first: agents {i + 1} and {j + 1} during step {s} "
            f"(distance {d:.3g})",
            file=sys.stderr,
        )
    with writing_results(summary):
        out.mkdir(parents=True, exist_ok=True)
        result.save(out, extra={"figures": []})

    def _figures():
        from ..plotting.formation import save_figures

        return save_figures(result, out, animate=animate, title=getattr(problem, "title", "") or problem.name)

    figures = figures_or_warn(_figures)
    if figures:
        summary["figures"] = [p.name for p in figures]
        figures_or_warn(lambda: [result.save(out, extra={"figures": summary["figures"]}, trajectory=False)],
                        what="the figure list of result.json")
    return summary
