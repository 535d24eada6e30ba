"""The decentralised safety filter: one QP per agent (reciprocal split), every step verified exactly."""

import optformation as of

TASK = "navigation"
NAME = "safety filter (decentralised)"
ROLE = "optimisation"


def solve(instance):
    res = of.simulate(instance["agents"], instance["goals"], filter="decentralised", v_max=instance["v_max"],
                      d_safe=instance["d_safe"], dt=instance["dt"], arrival_tol=instance["arrival_tol"],
                      max_time=instance["max_time"], max_wall_s=instance.get("max_wall_s"))
    return res.positions, res.headings
