"""The problem's own method: on the thesis examples, Algorithm 5 (Ch. 2) or eqs. 3.7-3.11 (Ch. 3)."""

from optformation.simulation import simulate_problem

TASK = "avoidance"
NAME = "as in the problem file (thesis on thesis examples)"
ROLE = "thesis baseline"


def solve(problem):
    return simulate_problem(problem)
