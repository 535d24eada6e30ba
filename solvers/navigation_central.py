"""The central safety filter: one QP (clarabel, |u| <= v_max as second-order cones) over the constrained agents."""

import optformation as of
from optformation.navigation import SkipInstance

TASK = "navigation"
NAME = "safety filter (central)"
ROLE = "optimisation"

#: one QP over a jam of hundreds of agents per step: beyond this the bench skips it (minutes per instance)
MAX_N = 128


def solve(instance):
    if instance["n"] > MAX_N:
        raise SkipInstance(f"N > {MAX_N}: one joint QP per step is too slow for the bench")
    res = of.simulate(instance["agents"], instance["goals"], filter="central", v_max=instance["v_max"],
                      d_safe=instance["d_safe"], dt=instance["dt"], arrival_tol=instance["arrival_tol"],
                      max_time=instance["max_time"], max_wall_s=instance.get("max_wall_s"))
    return res.positions, res.headings
