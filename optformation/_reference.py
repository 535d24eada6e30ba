r"""An independent high-accuracy distance, for benchmarks and tests only.

The dual :math:`d = \max(0, \max_{|n| = 1} g(n))`,
:math:`g(n) = n\cdot(c_2 - c_1) - \sqrt{n^\top Q_1 n} - \sqrt{n^\top Q_2 n}`,
computed without any code of the fast kernel: g is sampled at 4096 angles,
and around the best sample (where g is unimodal if it is positive) its
derivative is solved to full precision with :func:`scipy.optimize.brentq`; a
pair is overlapping when the maximum is not positive.  Scalar and slow (about
a millisecond a pair); the bench and ``benchmarks/bench_geometry.py`` use it as
the reference every method is measured against.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

__all__ = ["reference_distance", "reference_distances"]


def reference_distance(e1, e2, samples: int = 4096) -> float:
    """Independent high-accuracy distance between two :class:`~optformation.geometry.Ellipse`."""
    r = e2.center - e1.center
    Q1, Q2 = e1.shape_matrix, e2.shape_matrix

    def g(t):
        n = np.array([math.cos(t), math.sin(t)])
        return float(n @ r - math.sqrt(n @ Q1 @ n) - math.sqrt(n @ Q2 @ n))

    def dg(t):
        n = np.array([math.cos(t), math.sin(t)])
        tt = np.array([-n[1], n[0]])
        return float(tt @ r - (tt @ Q1 @ n) / math.sqrt(n @ Q1 @ n) - (tt @ Q2 @ n) / math.sqrt(n @ Q2 @ n))

    th = np.linspace(-math.pi, math.pi, samples, endpoint=False)
    N = np.stack([np.cos(th), np.sin(th)], -1)
    vals = N @ r - np.sqrt(np.einsum("ij,jk,ik->i", N, Q1, N)) - np.sqrt(np.einsum("ij,jk,ik->i", N, Q2, N))
    k = int(np.argmax(vals))
    step = 2 * math.pi / samples
    lo, hi = th[k] - step, th[k] + step
    best = float(vals[k])
    if dg(lo) > 0 > dg(hi):
        t = brentq(dg, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
        best = max(best, g(t))
    return max(0.0, best)


def reference_distances(e1s, e2s) -> np.ndarray:
    """:func:`reference_distance` for corresponding pairs of two ellipse arrays."""
    return np.array([reference_distance(a, b) for a, b in zip(e1s, e2s)])
