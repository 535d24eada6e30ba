"""Convex program min |x - y| s.t. x in E1, y in E2 (cvxpy DPP, re-solved with clarabel)."""

import numpy as np

from optformation.separation import DistanceQP

TASK = "distance"
NAME = "convex program"
ROLE = "optimisation"

_QP = DistanceQP()


def solve(e1s, e2s):
    return np.array([_QP.solve(a, b).distance for a, b in zip(e1s, e2s)])
