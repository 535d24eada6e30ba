"""The thesis's random mapping (Algorithm 4), eta = 5, until 50 rounds without improvement."""

from optformation.assignment import make_mapper

TASK = "mapping"
NAME = "random (Alg. 4, eta=5)"
ROLE = "thesis baseline"


def solve(positions, formation, seed):
    m = make_mapper("random", eta=5, seed=seed)
    return m.solve(positions, formation, patience=50, max_rounds=5000).permutation
