"""The QP safety filter (exact-distance barrier, every step verified) around the thesis's controller.

The nominal controller is the problem's thesis controller (eqs. 2.18-2.19 or
3.5-3.6), so that the comparison with the thesis's avoidance is like for like.
"""

import dataclasses

from optformation.params import Ch2Params, Ch3Params, SafetyFilterParams
from optformation.runs.formation import simulate_problem

TASK = "avoidance"
NAME = "safety filter (thesis nominal)"
ROLE = "optimisation"


def solve(problem):
    m = problem.method
    if isinstance(m, (Ch2Params, Ch3Params)):
        nominal = dataclasses.replace(m, distance="fast")
        m = SafetyFilterParams(nominal=problem.method_name, nominal_params=nominal, dt=m.dt)
    elif not isinstance(m, SafetyFilterParams):
        m = SafetyFilterParams(nominal="thesis-ch2", nominal_params=Ch2Params(distance="fast"))
    elif m.nominal == "proportional":
        m = dataclasses.replace(m, nominal="thesis-ch2", nominal_params=Ch2Params(distance="fast"))
    return simulate_problem(dataclasses.replace(problem, method=m))
