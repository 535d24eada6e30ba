"""Record (or re-run) the trajectories of the thesis's controllers that guard the vectorisation.

``tests/data/thesis_trajectories.npz`` was written by this script *before* the
thesis controllers' steps were vectorised (issue 13), from the tree at commit
d20cbe4 (optformation/control/displacement.py, optformation/thesis/avoidance.py,
optformation/thesis/rotation.py and optformation/neighbourhood.py as they were
there, with their Python loops over agents and networkx graphs built each
step)::

    python tests/data/thesis_trajectories_make.py --write

``tests/test_thesis_examples.py::test_trajectories_as_before_vectorisation``
re-runs every case with the current code (:func:`run_case`) and compares the
positions, headings and mappings, and the avoidance and rotation decisions,
with the recorded arrays: the same
decisions give the same trajectories (to 1e-12, round-off of a reordered sum).

The cases: the four examples of Sections 2.4 and 3.5 from their problem
files (Chapter 2 with ``dt = 0.1`` as in the tests; the exact kernel, and the
Chapter 3 example also with the thesis's searches, ``distance = "search"``,
whose random stream must be consumed in the same order), the printed reading
of both avoidance steps on Example 3 / the Section 3.5 example, and members
of the generated families ``generate_problem("formation", 20, seed=seed, shape=shape)``
(circles and ellipses, both controllers; the exact mapper every 5 states, its
cost, not under test here, would dominate).  Step caps keep the file small and
the test short; each case stops at its cap or at convergence.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parent / "thesis_trajectories.npz"
FAST = 'method.distance="fast"'
#: the exact mapping (cvxpy's geometric median each call) every 5 states: the mapping part is not under test
EVERY = "mapping.every=5"

#: name -> (source, overrides, max_steps, reading)
CASES: dict[str, tuple[str, tuple[str, ...], int, str]] = {
    "ch2-example1": ("ch2-example1", ("method.dt=0.1", FAST), 400, "safe"),
    "ch2-example2": ("ch2-example2", ("method.dt=0.1", FAST), 400, "safe"),
    "ch2-example3": ("ch2-example3", ("method.dt=0.1", FAST), 400, "safe"),
    "ch3-example": ("ch3-example", (FAST,), 400, "safe"),
    "ch3-example-search": ("ch3-example", (), 40, "safe"),
    "ch2-example3-printed": ("ch2-example3", ("method.dt=0.1", FAST), 150, "printed"),
    "ch3-example-printed": ("ch3-example", (FAST,), 150, "printed"),
    "gen-ch2-circle-n20": ("gen:thesis-ch2:circle:20:3", (FAST, EVERY), 200, "safe"),
    "gen-ch2-ellipse-n20": ("gen:thesis-ch2:ellipse:20:4", (FAST, EVERY), 200, "safe"),
    "gen-ch3-circle-n20": ("gen:thesis-ch3:circle:20:5", (FAST, EVERY), 200, "safe"),
    "gen-ch3-ellipse-n20": ("gen:thesis-ch3:ellipse:20:6", (FAST, EVERY), 200, "safe"),
    "gen-ch2-ellipse-n20-search": ("gen:thesis-ch2:ellipse:20:7", (EVERY,), 12, "safe"),
}

#: recorded arrays of the result, and of its ``info`` (the decisions of the avoidance and rotation steps)
FIELDS = ("positions", "headings", "mapping")
INFO = ("avoidance.corrected", "avoidance.partner", "avoidance.tangent", "rotation.rotated")


def load(source: str, overrides):
    from optformation.problem import apply_overrides, generate_problem, load_problem, problem_from_dict, problem_to_dict

    if source.startswith("gen:"):
        _, method, shape, n, seed = source.split(":")
        pb = generate_problem("formation", int(n), seed=int(seed), shape=shape, method=method)
        if overrides:
            pb = problem_from_dict(apply_overrides(problem_to_dict(pb), overrides=list(overrides), path=source), path=source)
        return pb
    return load_problem(ROOT / "problems" / "thesis" / f"{source}.toml", overrides=list(overrides))


def run_case(name: str):
    """Simulate case ``name`` with the code in the tree; the :class:`SimulationResult`."""
    from optformation.runs.formation import build_components
    from optformation.simulation import Simulation

    source, overrides, max_steps, reading = CASES[name]
    problem = load(source, overrides)
    comps = build_components(problem)
    avoidance = comps["avoidance"]
    if reading != "safe":
        avoidance = type(avoidance)(problem.method, reading=reading)
    sim = Simulation(
        problem.agents.ellipses(), problem.formation,
        controller=comps["controller"], mapper=comps["mapper"], avoidance=avoidance, rotation=comps["rotation"],
        dt=comps["dt"], max_steps=max_steps, tol=problem.stop.tol / 10,
        initial_mapping=problem.mapping.initial_array(problem.n), seed=problem.seed,
        displacement=comps["displacement"], remap_every=problem.mapping.every,
    )
    return sim.run()


def main(argv) -> int:
    import time

    out = {}
    for name in CASES:
        t = time.perf_counter()
        r = run_case(name)
        print(f"{name}: {r.steps} steps, converged={r.converged}, collided={r.collided}, {time.perf_counter() - t:.1f} s")
        for f in FIELDS:
            out[f"{name}/{f}"] = getattr(r, f)
        for f in INFO:
            out[f"{name}/{f}"] = r.info[f]
    if "--write" in argv:
        np.savez_compressed(DATA, **out)
        print("wrote", DATA)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main(sys.argv[1:]))
