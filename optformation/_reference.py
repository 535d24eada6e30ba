r"""An independent high-accuracy distance, for benchmarks and tests only.

The dual :math:`d = \max(0, \max_{|n| = 1} g(n))`,
:math:`g(n) = n\cdot(c_2 - c_1) - h_1(n) - h_2(n)`, computed without any
code of the fast kernel: the support functions are evaluated in their
factored form :math:`h(n) = |\mathrm{diag}(a, b) R(\phi)^\top n|` (exact on
thin ellipses, where :math:`\sqrt{n^\top Q n}` cancels) on the pair
translated to :math:`c_1` and scaled by its extent; :math:`g` is sampled at
4096 angles, and around the best sample (where :math:`g` is unimodal if it
is positive) its derivative is solved to full precision with
:func:`scipy.optimize.brentq`; a pair is overlapping when the maximum is not
positive.  Scalar and slow (about a millisecond a pair); the bench
(``optformation bench``) and ``benchmarks/bench_geometry.py`` use it as the
reference every method is measured against.  It can miss a positive arc
narrower than its sampling (pairs touching to within 1e-7 of their size at
aspect ratios beyond 1e3); the test suite's exact reference is
``tests/_mp_reference.py`` (mpmath).

Examples
--------
>>> from optformation.geometry import Circle
>>> round(reference_distance(Circle((0, 0), 1.0), Circle((3, 0), 1.0)), 12)
1.0
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

__all__ = ["reference_distance", "reference_distances"]


def reference_distance(e1, e2, samples: int = 4096) -> float:
    """Independent high-accuracy distance between two :class:`~optformation.geometry.Ellipse`."""
    r = (e2.center - e1.center).astype(float)
    L = max(float(np.abs(r).max()), e1.a, e1.b, e2.a, e2.b)
    r = r / L
    axes = [(e.a / L, e.b / L, math.cos(e.heading), math.sin(e.heading)) for e in (e1, e2)]

    def h(n, a, b, c, s):
        return math.hypot(a * (n[0] * c + n[1] * s), b * (n[1] * c - n[0] * s))

    def dh(n, a, b, c, s):
        al, be = n[0] * c + n[1] * s, n[1] * c - n[0] * s
        return al * be * (b * b - a * a) / h(n, a, b, c, s)

    def g(t):
        n = (math.cos(t), math.sin(t))
        return n[0] * r[0] + n[1] * r[1] - sum(h(n, *ax) for ax in axes)

    def dg(t):
        n = (math.cos(t), math.sin(t))
        return n[0] * r[1] - n[1] * r[0] - sum(dh(n, *ax) for ax in axes)

    th = np.linspace(-math.pi, math.pi, samples, endpoint=False)
    ct, st = np.cos(th), np.sin(th)
    vals = ct * r[0] + st * r[1]
    for a, b, c, s in axes:
        vals = vals - np.hypot(a * (ct * c + st * s), b * (st * c - ct * s))
    k = int(np.argmax(vals))
    step = 2 * math.pi / samples
    lo, hi = th[k] - step, th[k] + step
    best = float(vals[k])
    if dg(lo) > 0 > dg(hi):
        t = brentq(dg, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
        best = max(best, g(t))
    return max(0.0, best) * L


def reference_distances(e1s, e2s) -> np.ndarray:
    """:func:`reference_distance` for corresponding pairs of two ellipse arrays."""
    return np.array([reference_distance(a, b) for a, b in zip(e1s, e2s)])
