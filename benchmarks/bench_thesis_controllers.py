"""Per-step cost of the thesis's formation controllers (Chapters 2-3), before and after vectorisation.

Issue 13's safety audit runs the thesis's controllers (method ``thesis-ch2``:
eqs. 2.18-2.19 + Algorithm 5 + the self-centre rotation; ``thesis-ch3``:
eqs. 3.5-3.12) on 2000 random scenarios.  This script runs generated
scenarios (``generate_problem("formation", n, seed=seed, shape=shape)``, the exact
kernel ``method.distance = "fast"``) side by side in one process with

- ``old``: the controller, avoidance and rotation steps of commit
  d20cbe4 (``optformation/control/displacement.py``,
  ``optformation/thesis/avoidance.py``, ``optformation/thesis/rotation.py``,
  ``optformation/neighbourhood.py`` read with ``git show`` and loaded under
  other module names: Python loops over the agents, a networkx graph built
  each step), and
- ``new``: the package's current steps,

with the same loop, mapper and audit, and prints per configuration the
milliseconds per step of each part (controller = desired positions and
controls, avoidance, rotation), of the step as a whole, and the ratio
old/new of the three thesis parts together.  It also checks that the two
runs give the same positions (max difference printed; the headings of
circles differ: the old rotation turned circles by round-off).

The exact mapper (``mapping.every``) is the mapper of the scenario files; by
default it runs every 25 states here so that the thesis parts are visible
(``--every 1`` for the scenario as the audit runs it; the mapper's cost per
call is printed separately).

Usage::

    python benchmarks/bench_thesis_controllers.py            # n = 10, 30, 50; circles, ellipses; 300 steps
    python benchmarks/bench_thesis_controllers.py --steps 100 --n 10 30
    python benchmarks/bench_thesis_controllers.py --every 1  # the mapper every state, as in the audit
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

OLD_COMMIT = "d20cbe4"
_OLD = {
    "neighbourhood": "optformation/neighbourhood.py",
    "displacement": "optformation/control/displacement.py",
    "avoidance": "optformation/thesis/avoidance.py",
    "rotation": "optformation/thesis/rotation.py",
}


def _load_old():
    """The four modules of OLD_COMMIT as modules ``optformation.<pkg>._old_<name>`` (wired to each other)."""
    mods = {}
    for name, path in _OLD.items():
        try:
            src = subprocess.run(["git", "-C", str(ROOT), "show", f"{OLD_COMMIT}:{path}"], check=True,
                                 capture_output=True, text=True).stdout
        except (OSError, subprocess.CalledProcessError) as exc:
            raise SystemExit(f"cannot read {path} at {OLD_COMMIT} with git ({exc}); run from a clone with its history")
        pkg = "optformation" if name == "neighbourhood" else ("optformation.control" if name == "displacement" else "optformation.thesis")
        if name == "neighbourhood":
            src = src.replace("from ._validate", "from optformation._validate").replace("from .errors", "from optformation.errors") \
                     .replace("from .geometry", "from optformation.geometry").replace("from .proximity", "from optformation.proximity") \
                     .replace("from .separation", "from optformation.separation")
        src = src.replace("from .. import neighbourhood as nb", "from optformation import _old_neighbourhood as nb")
        src = src.replace("from ..control.displacement import", "from optformation.control._old_displacement import")
        full = f"{pkg}._old_{name}"
        spec = importlib.util.spec_from_loader(full, loader=None)
        mod = importlib.util.module_from_spec(spec)
        mod.__package__ = pkg
        sys.modules[full] = mod
        exec(compile(src, f"<{OLD_COMMIT}:{path}>", "exec"), mod.__dict__)
        mods[name] = mod
    return mods


def _problem(n, shape, method, seed, steps, every):
    from optformation.problem import apply_overrides, generate_problem, problem_from_dict, problem_to_dict

    pb = generate_problem("formation", n, seed=seed, shape=shape, method=method)
    sets = ['method.distance="fast"', f"stop.max_steps={steps}", f"mapping.every={every}"]
    return problem_from_dict(apply_overrides(problem_to_dict(pb), overrides=sets, path="bench"), path="bench")


def _run(problem, parts):
    from optformation.runs.formation import build_components
    from optformation.simulation import Simulation

    comps = build_components(problem)
    m = problem.method
    if parts is not None:
        ctrl_cls, avo_cls, rot_cls = parts
        comps["controller"] = ctrl_cls(m, tol=problem.stop.tol)
        comps["avoidance"] = avo_cls(m)
        comps["rotation"] = rot_cls(m) if m.rotation else None
    sim = Simulation(problem.agents.ellipses(), problem.formation, controller=comps["controller"], mapper=comps["mapper"],
                     avoidance=comps["avoidance"], rotation=comps["rotation"], dt=comps["dt"],
                     max_steps=problem.stop.max_steps, tol=problem.stop.tol,
                     initial_mapping=problem.mapping.initial_array(problem.n), seed=problem.seed,
                     displacement=comps["displacement"], remap_every=problem.mapping.every)
    t0 = time.perf_counter()
    r = sim.run()
    return r, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10, 30, 50])
    ap.add_argument("--steps", type=int, default=300, help="step cap of each run (default 300)")
    ap.add_argument("--every", type=int, default=25, help="mapping.every (default 25; 1 = the audit's scenario)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each side (the best is kept)")
    ap.add_argument("--methods", nargs="+", default=["thesis-ch2", "thesis-ch3"], choices=["thesis-ch2", "thesis-ch3"])
    ap.add_argument("--shapes", nargs="+", default=["circle", "ellipse"], choices=["circle", "ellipse"])
    args = ap.parse_args(argv)

    old = _load_old()
    old_parts = {
        "thesis-ch2": (old["displacement"].Ch2Controller, old["avoidance"].CollisionAngleAvoidance, old["rotation"].SelfCentreRotation),
        "thesis-ch3": (old["displacement"].Ch3Controller, old["avoidance"].AdaptiveAvoidance, old["rotation"].SelfCentreRotation),
    }
    print(f"# thesis controllers per step, old ({OLD_COMMIT}) vs new, one process; {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}, numpy {np.__version__}")
    print(f"# generated scenarios (seed {args.seed}), method.distance = \"fast\", {args.steps}-step cap, mapping.every = {args.every}")
    print("# ms/step: ctrl = controller (desired + controls), avo = avoidance, rot = rotation, thesis = the three, "
          "step = whole loop step (mapper, audit, records included); map = ms per mapper call")
    head = (f"{'method':<11}{'shape':<8}{'n':>4}{'steps':>6} | {'ctrl':>6}{'avo':>6}{'rot':>6}{'thesis':>7}{'step':>7} | "
            f"{'ctrl':>6}{'avo':>6}{'rot':>6}{'thesis':>7}{'step':>7} | {'thesis':>7}{'step':>6} | {'map':>6} {'max |dp|':>9}")
    print(f"{'':<29} | {'old':^32} | {'new':^32} | {'old/new':^13} |")
    print(head)
    print("-" * len(head))
    for method in args.methods:
        for shape in args.shapes:
            for n in args.n:
                pb = _problem(n, shape, method, args.seed, args.steps, args.every)
                best = {}
                for side, parts in (("old", old_parts[method]), ("new", None)):
                    for _ in range(args.repeat):
                        r, wall = _run(pb, parts)
                        if side not in best or wall < best[side][1]:
                            best[side] = (r, wall)
                (ro, _), (rn, _) = best["old"], best["new"]
                S = max(rn.steps, 1)
                row = []
                for r in (ro, rn):
                    t = r.summary()["timing"]
                    c, a, q = (1e3 * t[k] / max(r.steps, 1) for k in ("controller", "avoidance", "rotation"))
                    row.append((c, a, q, c + a + q, 1e3 * t["total"] / max(r.steps, 1), t))
                same = ro.positions.shape == rn.positions.shape
                dp = float(np.max(np.abs(ro.positions - rn.positions))) if same else float("nan")
                calls = -(-(rn.steps + 1) // args.every)
                mp = 1e3 * row[1][5]["mapper"] / max(calls, 1)
                print(f"{method:<11}{shape:<8}{n:>4}{S:>6} | " + " | ".join(f"{c:6.2f}{a:6.2f}{q:6.2f}{th:7.2f}{st:7.2f}" for c, a, q, th, st, _ in row)
                      + f" | {row[0][3] / row[1][3]:6.1f}x{row[0][4] / row[1][4]:5.1f}x | {mp:6.2f} {dp:9.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
