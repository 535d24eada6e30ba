"""Exact assignment (scipy's linear_sum_assignment) of total moving distance."""

from optformation.assignment import assign

TASK = "mapping"
NAME = "exact assignment"
ROLE = "optimisation"


def solve(positions, formation, seed):
    return assign(positions, formation, cost="sum").permutation
