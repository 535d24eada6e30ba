"""The thesis's Algorithm 1 (minimum distance searching, delta = 0.01), seeded."""

import numpy as np

from optformation.thesis.search import search_min_distance

TASK = "distance"
NAME = "thesis search (Alg. 1)"
ROLE = "thesis baseline"


def solve(e1s, e2s):
    return np.array([search_min_distance(a, b, seed=k).distance for k, (a, b) in enumerate(zip(e1s, e2s))])
