"""The QP safety filter (exact-distance barrier, verified step) around the problem's nominal controller."""

import dataclasses

from optformation.params import SafetyFilterParams
from optformation.simulation import simulate_problem

TASK = "avoidance"
NAME = "safety filter"
ROLE = "optimisation"


def solve(problem):
    m = problem.method
    if not isinstance(m, SafetyFilterParams):
        # keep the thesis controller as the nominal, replace its avoidance by the filter
        m = SafetyFilterParams(nominal=problem.method_name, nominal_params=m, dt=getattr(m, "dt", 0.1))
        problem = dataclasses.replace(problem, method=m)
    return simulate_problem(problem)
