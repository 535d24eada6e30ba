"""Exact vectorised kernel (contact-function start, safeguarded dual Newton)."""

from optformation.separation import distances

TASK = "distance"
NAME = "fast kernel"
ROLE = "optimisation"


def solve(e1s, e2s):
    return distances(e1s, e2s).distance
