"""The QP safety filter around a proportional nominal controller (u = k (f - p), displacement form)."""

import dataclasses

from optformation.params import SafetyFilterParams
from optformation.runs.formation import simulate_problem

TASK = "avoidance"
NAME = "safety filter (proportional nominal)"
ROLE = "optimisation"


def solve(problem):
    m = problem.method
    if not (isinstance(m, SafetyFilterParams) and m.nominal == "proportional"):
        m = SafetyFilterParams(nominal="proportional", dt=getattr(m, "dt", 0.1))
    return simulate_problem(dataclasses.replace(problem, method=m))
