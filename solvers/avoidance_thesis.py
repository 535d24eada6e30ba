"""The thesis's avoidance: Algorithm 5 (Ch. 2) or eqs. 3.7-3.11 (Ch. 3), with its controller.

On the thesis's examples the problem file's own method; on other problems
(generated families) the Chapter 2 method with its defaults.  The exact
distance kernel replaces the thesis's search (same steps, much faster; the
search itself is benchmarked in the "distance" task).
"""

import dataclasses

from optformation.params import Ch2Params, Ch3Params
from optformation.runs.formation import simulate_problem

TASK = "avoidance"
NAME = "thesis (Alg. 5 / eqs. 3.7-3.11)"
ROLE = "thesis baseline"


def solve(problem):
    m = problem.method
    if isinstance(m, (Ch2Params, Ch3Params)):
        m = dataclasses.replace(m, distance="fast")
    else:
        m = Ch2Params(distance="fast", dt=getattr(m, "dt", 0.1))
    return simulate_problem(dataclasses.replace(problem, method=m))
