"""The thesis's mapping strategy (Algorithm 8): nearest desired position per agent."""

from optformation.assignment import make_mapper

TASK = "mapping"
NAME = "nearest (Alg. 8)"
ROLE = "thesis baseline"


def solve(positions, formation, seed):
    m = make_mapper("nearest", seed=seed)
    return m.solve(positions, formation, patience=1, max_rounds=10).permutation
