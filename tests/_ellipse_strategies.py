"""Shared hypothesis strategies and constructions for the geometry-core tests.

The key construction is :func:`place_at_gap`: given ``e1``, a shape for
``e2``, a unit direction ``n`` and a signed gap ``d``, it puts ``e2`` so that
its support point in direction ``-n`` is ``s1(n) + d n``.  For ``d > 0`` the
segment between ``s1(n)`` and ``s2(-n)`` is parallel to ``n``, the outward
normal of ``e1`` at ``s1(n)`` and the inward normal of ``e2`` at ``s2(-n)``:
these are the optimality conditions of the convex program
``min |x - y|, x in E1, y in E2``, so the distance is exactly ``d`` (up to
the round-off of the construction).  For ``d < 0`` the ellipses overlap.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from optformation.geometry import Ellipse

__all__ = [
    "ellipses",
    "well_conditioned_ellipses",
    "place_at_gap",
    "disjoint_pairs",
    "random_pairs",
    "boundary_samples",
    "rigid",
]


def _log_uniform(lo: float, hi: float):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda x: 10.0**x)


@st.composite
def ellipses(draw, *, max_aspect: float = 100.0, scale=(0.1, 5.0), box: float = 10.0):
    """Ellipses with centre in ``[-box, box]^2``, size log-uniform in ``scale``,
    aspect ratio log-uniform up to ``max_aspect`` (either axis the longer one)."""
    c = (draw(st.floats(-box, box)), draw(st.floats(-box, box)))
    size = draw(_log_uniform(*scale))
    aspect = draw(_log_uniform(1.0, max_aspect)) if max_aspect > 1 else 1.0
    heading = draw(st.floats(-math.pi, math.pi))
    if draw(st.booleans()):
        return Ellipse(c, size, size / aspect, heading)
    return Ellipse(c, size / aspect, size, heading)


def well_conditioned_ellipses(**kw):
    """Ellipses of aspect ratio at most 10."""
    kw.setdefault("max_aspect", 10.0)
    return ellipses(**kw)


def place_at_gap(e1: Ellipse, a2: float, b2: float, h2: float, theta: float, gap: float) -> Ellipse:
    """``e2`` with axes ``a2, b2``, heading ``h2``, placed at signed ``gap`` from ``e1`` along angle ``theta``."""
    n = np.array([math.cos(theta), math.sin(theta)])
    s1 = e1.support_point(n)
    s2 = Ellipse((0.0, 0.0), a2, b2, h2).support_point(-n)
    return Ellipse(s1 + gap * n - s2, a2, b2, h2)


@st.composite
def disjoint_pairs(draw, *, gaps=(1e-6, 10.0), max_aspect: float = 100.0):
    """``(e1, e2, gap)`` with the exact distance ``gap`` (see :func:`place_at_gap`)."""
    e1 = draw(ellipses(max_aspect=max_aspect))
    shape = draw(ellipses(max_aspect=max_aspect))
    theta = draw(st.floats(-math.pi, math.pi))
    gap = draw(_log_uniform(*gaps))
    return e1, place_at_gap(e1, shape.a, shape.b, shape.heading, theta, gap), gap


@st.composite
def random_pairs(draw, *, max_aspect: float = 100.0):
    """Two independent ellipses (may overlap)."""
    return draw(ellipses(max_aspect=max_aspect, box=6.0)), draw(ellipses(max_aspect=max_aspect, box=6.0))


def boundary_samples(e: Ellipse, k: int = 4096) -> np.ndarray:
    """``k`` boundary points of eq. (2.2), computed here independently of the library."""
    t = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    cp, sp = math.cos(e.heading), math.sin(e.heading)
    x = e.a * np.cos(t) * cp - e.b * np.sin(t) * sp + e.center[0]
    y = e.a * np.cos(t) * sp + e.b * np.sin(t) * cp + e.center[1]
    return np.stack([x, y], -1)


def rigid(e: Ellipse, angle: float, shift) -> Ellipse:
    """``e`` moved by the rigid motion ``x -> R(angle) x + shift``."""
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return Ellipse(R @ e.center + np.asarray(shift, dtype=float), e.a, e.b, e.heading + angle)
