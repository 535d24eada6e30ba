"""An independent exact reference for the distance between two ellipses, in mpmath.

Nothing here uses optformation's kernels.  The doubles of the input are exact
in mpmath; every computation runs at ``DPS`` significant digits.

Sign: the Perram-Wertheim function
``f(lam) = lam (1 - lam) r^T [(1 - lam) Q1 + lam Q2]^{-1} r`` (with
``Q = R diag(a^2, b^2) R^T`` built in mpmath) is concave on [0, 1], so a
golden-section search finds its maximum ``F`` with no start: ``F > 1``
disjoint, ``F < 1`` overlapping.

Distance (``F > 1``): the support-function dual
``g(t) = n.r - h1(n) - h2(n)``, ``n = (cos t, sin t)``, is positive and
concave exactly on one arc of directions.  The contact normal
``w = M^{-1} r`` at the maximiser of ``f`` lies in it; the two ends of the
arc are found by bisection on the sign of ``g`` (``g(t_w +- pi) < 0``), and
``g`` is maximised over the arc by golden-section search.  The closest
points are the support points; their distance is an upper bound and ``g``
a lower bound, both returned.
"""

from __future__ import annotations

import mpmath as mp

DPS = 40
_INVPHI = None


def _setup():
    global _INVPHI
    mp.mp.dps = DPS
    _INVPHI = (mp.sqrt(5) - 1) / 2


def _shape(e):
    c, s = mp.cos(mp.mpf(e.heading)), mp.sin(mp.mpf(e.heading))
    a2, b2 = mp.mpf(e.a) ** 2, mp.mpf(e.b) ** 2
    return mp.matrix([[a2 * c * c + b2 * s * s, (a2 - b2) * c * s], [(a2 - b2) * c * s, a2 * s * s + b2 * c * c]])


def _golden_max(fun, lo, hi, iters):
    x1 = hi - _INVPHI * (hi - lo)
    x2 = lo + _INVPHI * (hi - lo)
    f1, f2 = fun(x1), fun(x2)
    for _ in range(iters):
        if f1 < f2:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + _INVPHI * (hi - lo)
            f2 = fun(x2)
        else:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - _INVPHI * (hi - lo)
            f1 = fun(x1)
    x = (lo + hi) / 2
    return x, fun(x)


class Reference:
    """``Reference(e1, e2)``: ``F``, ``lam``, ``disjoint``, ``distance``, ``lower``, ``upper``, ``normal``."""

    def __init__(self, e1, e2, iters: int = 110):
        _setup()
        self.e1, self.e2 = e1, e2
        self.c1 = mp.matrix([mp.mpf(float(e1.center[0])), mp.mpf(float(e1.center[1]))])
        self.c2 = mp.matrix([mp.mpf(float(e2.center[0])), mp.mpf(float(e2.center[1]))])
        self.r = self.c2 - self.c1
        self.Q1, self.Q2 = _shape(e1), _shape(e2)
        if self.r[0] == 0 and self.r[1] == 0:
            self.F, self.lam, self.disjoint = mp.mpf(0), mp.mpf("0.5"), False
            self.distance = self.lower = self.upper = mp.mpf(0)
            self.normal = None
            return
        self.lam, self.F = _golden_max(self._f, mp.mpf(0), mp.mpf(1), iters)
        self.disjoint = self.F > 1
        self.normal = None
        if not self.disjoint:
            self.distance = self.lower = self.upper = mp.mpf(0)
            return
        M = (1 - self.lam) * self.Q1 + self.lam * self.Q2
        w = mp.lu_solve(M, self.r)
        tw = mp.atan2(w[1], w[0])
        assert self.g(tw) > 0, "the contact normal must separate a disjoint pair"
        left = self._arc_end(tw, tw - mp.pi, iters)
        right = self._arc_end(tw, tw + mp.pi, iters)
        t, g = _golden_max(self.g, left, right, iters)
        self.theta = t
        self.normal = (mp.cos(t), mp.sin(t))
        self.lower = g
        p, q = self.support_points(t)
        self.upper = mp.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2)
        self.distance = g

    # -- pieces ------------------------------------------------------------------
    def _f(self, lam):
        if lam <= 0 or lam >= 1:
            return mp.mpf(0)
        mu = 1 - lam
        m11 = mu * self.Q1[0, 0] + lam * self.Q2[0, 0]
        m12 = mu * self.Q1[0, 1] + lam * self.Q2[0, 1]
        m22 = mu * self.Q1[1, 1] + lam * self.Q2[1, 1]
        rx, ry = self.r[0], self.r[1]
        # r^T M^{-1} r = r^T adj(M) r / det M
        return lam * mu * (m22 * rx * rx - 2 * m12 * rx * ry + m11 * ry * ry) / (m11 * m22 - m12 * m12)

    def _h(self, Q, n):
        return mp.sqrt(n[0] * (Q[0, 0] * n[0] + Q[0, 1] * n[1]) + n[1] * (Q[1, 0] * n[0] + Q[1, 1] * n[1]))

    def g(self, t):
        """The dual at the direction angle ``t`` (mpf)."""
        n = (mp.cos(t), mp.sin(t))
        return n[0] * self.r[0] + n[1] * self.r[1] - self._h(self.Q1, n) - self._h(self.Q2, n)

    def _arc_end(self, inside, outside, iters):
        for _ in range(iters):
            mid = (inside + outside) / 2
            if self.g(mid) > 0:
                inside = mid
            else:
                outside = mid
        return inside

    def support_points(self, t):
        n = (mp.cos(t), mp.sin(t))
        out = []
        for c, Q, sgn in ((self.c1, self.Q1, 1), (self.c2, self.Q2, -1)):
            m = (sgn * n[0], sgn * n[1])
            h = self._h(Q, m)
            out.append((c[0] + (Q[0, 0] * m[0] + Q[0, 1] * m[1]) / h, c[1] + (Q[1, 0] * m[0] + Q[1, 1] * m[1]) / h))
        return out

    # -- checks of a claimed answer ----------------------------------------------------
    def level(self, which: int, point) -> mp.mpf:
        """``(x - c)^T Q^{-1} (x - c)`` of a (double) point in ellipse ``which`` (1 or 2), exactly."""
        _setup()
        c, Q = (self.c1, self.Q1) if which == 1 else (self.c2, self.Q2)
        d = mp.matrix([mp.mpf(float(point[0])) - c[0], mp.mpf(float(point[1])) - c[1]])
        y = mp.lu_solve(Q, d)
        return d[0] * y[0] + d[1] * y[1]

    def dual_at(self, normal) -> mp.mpf:
        """The dual at a (double) direction, normalised exactly: a lower bound on the distance."""
        _setup()
        nx, ny = mp.mpf(float(normal[0])), mp.mpf(float(normal[1]))
        nn = mp.sqrt(nx * nx + ny * ny)
        n = (nx / nn, ny / nn)
        return n[0] * self.r[0] + n[1] * self.r[1] - self._h(self.Q1, n) - self._h(self.Q2, n)
