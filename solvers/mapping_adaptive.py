"""The thesis's adaptive random mapping (Section 3.4), eta = 5, kappa = 6."""

from optformation.assignment import make_mapper

TASK = "mapping"
NAME = "adaptive random (Sec. 3.4)"
ROLE = "thesis baseline"


def solve(positions, formation, seed):
    m = make_mapper("adaptive", eta=5, kappa=6, seed=seed)
    return m.solve(positions, formation, patience=50, max_rounds=5000).permutation
