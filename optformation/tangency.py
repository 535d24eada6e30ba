r"""Common tangents of two disjoint ellipses, the collision angle and the midline.

Two disjoint ellipses :math:`E_1, E_2` have four common tangent lines: two
*inner* ("intersect", cross) tangents, which separate them, and two *outer*
tangents, which leave both on the same side (thesis Figure 2.1, Section
2.2.3).  Every line is written :math:`\{x : n\cdot x = o\}` with a unit
normal :math:`n`.

Math
----
With :math:`r = c_2 - c_1` and the support functions of the centred ellipses
:math:`h_i'(n) = \sqrt{n^\top Q_i n}` (evaluated in factored form, see
below; so :math:`h_i(n) = n\cdot c_i +
h_i'(n)`):

*Inner tangents* are the lines :math:`n\cdot x = h_1(n) = -h_2(-n)`: the
line supports :math:`E_1` from the side :math:`n` points to and :math:`E_2`
from the other side.  Their normals are the zeros of the dual function of
:mod:`optformation.separation`,

.. math::

    g(n) = n\cdot r - h_1'(n) - h_2'(n),

which is concave and positively homogeneous on :math:`\mathbb R^2`, so that
:math:`\{g \ge 0\}` is a convex cone and on the unit circle
:math:`n = (\cos\theta, \sin\theta)` the set :math:`\{g > 0\}` is one open
arc containing the maximiser :math:`\theta^*` (the kernel's
:attr:`~optformation.separation.DistanceBatch.normal`).  Because
:math:`g(\theta^* \pm \pi) = -n^*\cdot r - h_1' - h_2' < 0`, each of the
brackets :math:`[\theta^*, \theta^* + \pi]` and :math:`[\theta^* - \pi,
\theta^*]` contains exactly one zero: the two ends of the arc of separating
normals.  The tangent points are the support points :math:`s_1(n)` on
:math:`E_1` and :math:`s_2(-n)` on :math:`E_2`.

*Outer tangents* are the lines :math:`n\cdot x = h_1(n) = h_2(n)` (both
ellipses on the side :math:`n\cdot x \le o`); their normals are the zeros of

.. math::

    f(n) = h_2(n) - h_1(n) = n\cdot r + h_2'(n) - h_1'(n).

From :math:`g(n^*) > 0`: :math:`f(n^*) > h_1' + h_2' + h_2' - h_1' > 0` and
:math:`f(-n^*) = -n^*\cdot r + h_2' - h_1' < -2h_1' < 0`.  Two disjoint
strictly convex sets have exactly two outer common tangents, so :math:`f`
has exactly two zeros on the circle, one in each of the same two brackets.
The tangent points are :math:`s_1(n)` and :math:`s_2(n)`.

All four zeros are found by a vectorised safeguarded Newton iteration in the
angle (Newton steps kept inside a shrinking sign-change bracket, bisection
otherwise; the derivatives :math:`\tfrac{d}{d\theta}h_i' = t^\top Q_i n /
h_i'` with :math:`t = dn/d\theta` are exact), then verified: each residual
:math:`|g|`, :math:`|f|` must be at round-off level of the pair's scale.

Conventions (orientation of :math:`l_2`, :math:`l_3`)
-----------------------------------------------------
``inner[0]`` is the thesis's :math:`l_2`: its normal is the zero of
:math:`g` in :math:`(\theta^*, \theta^* + \pi)`, the counter-clockwise end of
the arc of separating normals.  ``inner[1]`` is :math:`l_3`, the zero in
:math:`(\theta^* - \pi, \theta^*)`.  ``outer[0]`` and ``outer[1]`` are the
zeros of :math:`f` in the same two brackets.  With the direction
:math:`u = (p_2 - p_1)/|p_2 - p_1|` of each line (from its tangent point on
:math:`E_1` to its tangent point on :math:`E_2`), one has for every disjoint
pair

.. math::

    u = R(-\tfrac{\pi}{2})\, n \ \text{for } l_2 \text{ and } \texttt{outer[0]},
    \qquad
    u = R(+\tfrac{\pi}{2})\, n \ \text{for } l_3 \text{ and } \texttt{outer[1]},

so, walking along :math:`u`, ``outer[0]`` has both ellipses on its right,
``outer[1]`` both on its left, :math:`l_2` has :math:`E_1` on its right and
:math:`E_2` on its left, :math:`l_3` the reverse (for two circles side by
side, :math:`c_2` to the right of :math:`c_1`, :math:`l_2` touches
:math:`E_1` above the centre line and :math:`E_2` below it).  The inner tangents cross at a point :math:`X`
between the agents; :math:`u_2` and :math:`u_3` both run from :math:`X`
into the wedge that contains :math:`E_2`, so the collision angle (2.23)

.. math::

    \psi = \angle(u_2, u_3) = \arccos\frac{u_2\cdot u_3}{|u_2||u_3|} \in (0, \pi)

is the opening of that wedge (computed as :math:`\operatorname{atan2}(|u_2
\times u_3|, u_2\cdot u_3)`, the same angle, accurate when it is tiny), and
the midline (2.25) :math:`m = u_2/|u_2| + u_3/|u_3|` is its bisector, of
length :math:`2\cos(\psi/2)`, pointing from :math:`E_1` towards :math:`E_2`.
Swapping the two ellipses swaps the tangent points, negates the inner
normals, exchanges ``outer[0]`` and ``outer[1]``, keeps :math:`\psi` and
negates :math:`m`.

Numerics and domain
-------------------
Each pair is translated to its first centre and scaled by a power of two
(exactly), and the support functions are evaluated in the factored form
:math:`h(n) = \sqrt{a^2 (n\cdot u)^2 + b^2 (n\cdot v)^2}`, so that the
tangents are exact at any magnitude and at large aspect ratios.  The pair
must be disjoint as certified by :func:`optformation.separation.distances`:
a pair touching to within round-off raises :class:`OverlapError`, a pair
beyond double precision a :class:`ValidationError` naming the ratio (see
"Domain" in :mod:`optformation.separation`).

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Section 2.2.3
   (tangents, Figure 2.1, found there by the searches of Algorithms 2-3, kept
   as :func:`optformation.thesis.search.search_tangents`) and Section 2.3.4
   (the collision angle (2.23) and the midline (2.25)).
.. [2] S. Boyd and L. Vandenberghe, *Convex Optimization*, Cambridge
   University Press, 2004, Sections 2.5 and 3.2 (separating hyperplanes and
   support functions).
.. [3] W. H. Press et al., *Numerical Recipes*, 3rd ed., Section 9.4
   (``rtsafe``, the safeguarded Newton iteration used for the zeros).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import OverlapError, SolverError, ValidationError
from ._kernels import Unresolved, _support_offset, distance_kernel, dual_terms, normalise
from .geometry import Ellipse, EllipseArray, broadcast_pair

__all__ = [
    "OverlapError",
    "TangentLine",
    "Tangents",
    "TangentBatch",
    "tangents",
    "tangents_batch",
]

#: relative residual (of |g| or |f| against the pair's length scale) above
#: which a computed tangent is rejected as unverified
_VERIFY_RTOL = 1e-9


@dataclass(frozen=True)
class TangentLine:
    """One common tangent line :math:`\\{x : n\\cdot x = o\\}` of two ellipses.

    Attributes
    ----------
    point1, point2 : ndarray, shape (2,)
        Tangent points on ``e1`` and ``e2``.
    normal : ndarray, shape (2,)
        Unit normal :math:`n`.  For an inner line ``e1`` lies in
        :math:`n\\cdot x \\le o` and ``e2`` in :math:`n\\cdot x \\ge o`; for an
        outer line both lie in :math:`n\\cdot x \\le o`.
    offset : float
        :math:`o`.
    kind : str
        ``"inner"`` (separates ``e1`` and ``e2``) or ``"outer"``.
    """

    point1: np.ndarray
    point2: np.ndarray
    normal: np.ndarray
    offset: float
    kind: str

    @property
    def direction(self) -> np.ndarray:
        """Unit vector from ``point1`` to ``point2``."""
        d = np.asarray(self.point2, dtype=float) - np.asarray(self.point1, dtype=float)
        return d / math.hypot(d[0], d[1])

    def signed_distance(self, points: Any) -> np.ndarray:
        """:math:`n\\cdot x - o` for points of shape ``(..., 2)``."""
        p = np.asarray(points, dtype=float)
        return p[..., 0] * self.normal[0] + p[..., 1] * self.normal[1] - self.offset


@dataclass(frozen=True)
class Tangents:
    """The four common tangents of two disjoint ellipses (see the module docstring).

    Attributes
    ----------
    inner : tuple of TangentLine
        The thesis's :math:`l_2, l_3` (Section 2.3.4), in that order.
    outer : tuple of TangentLine
    psi : float
        Collision angle (2.23) in radians, in :math:`(0, \\pi)`.
    midline : ndarray, shape (2,)
        :math:`m_{ij}` of (2.25): the sum of the two unit inner directions
        (``point1 -> point2``).
    info : dict
        Method details (``{"method": "exact"}``, or the search results of
        :func:`optformation.thesis.search.search_tangents`).
    """

    inner: tuple
    outer: tuple
    psi: float
    midline: np.ndarray
    info: dict = field(default_factory=dict, compare=False)

    @property
    def lines(self) -> tuple:
        """All four lines: ``inner + outer``."""
        return tuple(self.inner) + tuple(self.outer)


@dataclass(frozen=True)
class TangentBatch:
    """Common tangents of many pairs (see :func:`tangents_batch`).

    Arrays are indexed ``[pair, line, ...]`` with ``line`` 0 for :math:`l_2` /
    ``outer[0]`` and 1 for :math:`l_3` / ``outer[1]``.  Entries of pairs that
    overlap or touch (``valid`` False) are NaN.

    Attributes
    ----------
    inner_point1, inner_point2, inner_normal : ndarray, shape (n, 2, 2)
    inner_offset : ndarray, shape (n, 2)
    outer_point1, outer_point2, outer_normal : ndarray, shape (n, 2, 2)
    outer_offset : ndarray, shape (n, 2)
    psi : ndarray, shape (n,)
    midline : ndarray, shape (n, 2)
    valid : ndarray of bool, shape (n,)
    distance : ndarray, shape (n,)
        Exact minimum distance of each pair (0 where not valid).
    """

    inner_point1: np.ndarray
    inner_point2: np.ndarray
    inner_normal: np.ndarray
    inner_offset: np.ndarray
    outer_point1: np.ndarray
    outer_point2: np.ndarray
    outer_normal: np.ndarray
    outer_offset: np.ndarray
    psi: np.ndarray
    midline: np.ndarray
    valid: np.ndarray
    distance: np.ndarray

    def __len__(self) -> int:
        return self.psi.shape[0]

    def __getitem__(self, k: int) -> Tangents:
        """The :class:`Tangents` of pair ``k`` (raises :class:`OverlapError` if not valid)."""
        k = int(k)
        if not self.valid[k]:
            raise OverlapError(f"<pair {k}: e1>", f"<pair {k}: e2>", float(self.distance[k]))
        return _tangents_from_batch(self, k)


def _tangents_from_batch(tb: TangentBatch, k: int, info: dict | None = None) -> Tangents:
    inner = tuple(
        TangentLine(
            tb.inner_point1[k, m].copy(), tb.inner_point2[k, m].copy(), tb.inner_normal[k, m].copy(),
            float(tb.inner_offset[k, m]), "inner",
        )
        for m in (0, 1)
    )
    outer = tuple(
        TangentLine(
            tb.outer_point1[k, m].copy(), tb.outer_point2[k, m].copy(), tb.outer_normal[k, m].copy(),
            float(tb.outer_offset[k, m]), "outer",
        )
        for m in (0, 1)
    )
    return Tangents(inner, outer, float(tb.psi[k]), tb.midline[k].copy(), info if info is not None else {"method": "exact"})


# ---------------------------------------------------------------------------
# Kernel
# ---------------------------------------------------------------------------

def _centred_support(nx, ny, a, b, co, si):
    r""":math:`h(\theta) = \sqrt{a^2\alpha^2 + b^2\beta^2}` and :math:`dh/d\theta = \alpha\beta(b^2 - a^2)/h`,
    :math:`\alpha = n\cdot u`, :math:`\beta = n\cdot v` (factored: exact on thin ellipses)."""
    al = nx * co + ny * si
    be = ny * co - nx * si
    p = a * al
    q = b * be
    h = np.sqrt(p * p + q * q)
    return h, al * be * ((b - a) * (b + a)) / h


def _root_values(theta, rx, ry, a, b, s2):
    """Value and derivative of ``n.r - h1(n) + s2 h2(n)`` at ``theta``: ``g`` for
    ``s2 = -1`` (inner tangents), ``f`` for ``s2 = +1`` (outer tangents); ``a``,
    ``b`` are the factors ``(a, b, cos, sin)`` of the two normalised ellipses."""
    nx = np.cos(theta)
    ny = np.sin(theta)
    h1, d1 = _centred_support(nx, ny, *a)
    h2, d2 = _centred_support(nx, ny, *b)
    val = nx * rx + ny * ry - h1 + s2 * h2
    der = nx * ry - ny * rx - d1 + s2 * d2
    return val, der


def _bracketed_newton(pos, neg, x0, rx, ry, a, b, s2, max_iter: int = 100):
    r"""Zeros of ``g``/``f`` between angles ``pos`` (value > 0) and ``neg`` (value < 0).

    Safeguarded Newton in the manner of ``rtsafe`` (Numerical Recipes) from
    ``x0`` (inside the bracket): the Newton step is taken when it lands
    strictly inside the current sign-change bracket and shrinks faster than
    bisection would; otherwise the bracket is bisected.  The bracket always
    contains the zero, so the iteration cannot escape it; near a simple zero
    it converges quadratically.  An entry stops when its Newton correction
    falls below round-off of the angle; converged entries are compacted away.
    """
    lo = np.array(pos, dtype=float)  # value > 0 end
    hi = np.array(neg, dtype=float)  # value < 0 end
    x = np.array(x0, dtype=float)
    out = x.copy()
    dxold = np.abs(hi - lo)
    dx = dxold.copy()
    idx = np.arange(x.shape[0])
    w = [rx, ry, *a, *b, s2]
    eps2 = 2.0 * np.finfo(float).eps
    for _ in range(max_iter):
        val, der = _root_values(x, w[0], w[1], tuple(w[2:6]), tuple(w[6:10]), w[10])
        positive = val > 0
        lo = np.where(positive, x, lo)
        hi = np.where(positive, hi, x)
        corr = val / der
        step = x - corr
        tiny = eps2 * np.maximum(1.0, np.abs(x))
        left = np.minimum(lo, hi)
        right = np.maximum(lo, hi)
        finished = (val == 0.0) | (np.abs(corr) <= tiny) | (right - left <= tiny)
        bisect = ~np.isfinite(step) | (step <= left) | (step >= right) | (np.abs(2.0 * val) > np.abs(dxold * der))
        new = np.where(bisect, 0.5 * (lo + hi), step)
        new = np.where(finished, np.where(np.isfinite(step) & (val != 0.0), step, x), new)
        dxold = dx
        dx = np.abs(new - x)
        x = new
        if np.any(finished):
            out[idx[finished]] = x[finished]
            keep = ~finished
            if not np.any(keep):
                return out
            idx = idx[keep]
            x, lo, hi, dx, dxold = x[keep], lo[keep], hi[keep], dx[keep], dxold[keep]
            w = [v[keep] for v in w]
    out[idx] = x
    return out


_TAN_CHUNK = 4096


def _tangent_chunk(P, nrm):
    """Tangents of disjoint normalised pairs ``P`` (one cache-sized chunk), starting from
    the kernel's separating normals; returns the four lines' normalised tangent-point
    offsets (from each ellipse's centre), normals and the directions ``P2 - P1`` with
    shapes ``(m, 4, 2)``, in the order inner[0], inner[1], outer[0], outer[1]."""
    m = P.rx.shape[0]
    rx, ry = P.rx, P.ry
    a = (P.a1, P.b1, P.co1, P.si1)
    b = (P.a2, P.b2, P.co2, P.si2)
    nx0, ny0 = nrm[:, 0], nrm[:, 1]
    theta_star = np.arctan2(ny0, nx0)
    # start for the inner zeros from the quadratic model of g at its maximum,
    # g(theta* + s) ~ g* - k s^2 / 2 with k = -g'' (exact in the limit of contact)
    g, _, k, *_ = dual_terms(nx0, ny0, rx, ry, *a, *b)
    s0 = np.sqrt(2.0 * g / np.where(k > 0, k, np.inf))
    s0 = np.where(np.isfinite(s0) & (s0 > 0) & (s0 < 0.5 * np.pi), s0, 0.5 * np.pi)
    # four problems per pair: (inner, ccw), (inner, cw), (outer, ccw), (outer, cw)
    turn = np.repeat([1.0, -1.0, 1.0, -1.0], m)
    T = np.tile(theta_star, 4)
    x0 = T + turn * np.concatenate([s0, s0, np.full(2 * m, 0.5 * np.pi)])
    s2 = np.repeat([-1.0, -1.0, 1.0, 1.0], m)
    R4x, R4y = np.tile(rx, 4), np.tile(ry, 4)
    A4 = tuple(np.tile(q, 4) for q in a)
    B4 = tuple(np.tile(q, 4) for q in b)
    # two circles: the zeros in closed form, D cos(theta - theta0) = r1 -/+ r2 (the support function of
    # a circle is its radius), in the same brackets; the verification below checks them as it does Newton's
    circ = np.tile((P.a1 == P.b1) & (P.a2 == P.b2), 4)
    theta = np.empty(4 * m)
    if np.any(circ):
        D = np.hypot(R4x[circ], R4y[circ])
        level = (A4[0][circ] - s2[circ] * B4[0][circ]) / D
        theta[circ] = np.arctan2(R4y[circ], R4x[circ]) + turn[circ] * np.arccos(np.clip(level, -1.0, 1.0))
    rest = ~circ
    if np.any(rest):
        theta[rest] = _bracketed_newton(T[rest], (T + turn * np.pi)[rest], x0[rest], R4x[rest], R4y[rest],
                                        tuple(q[rest] for q in A4), tuple(q[rest] for q in B4), s2[rest])
    val, _ = _root_values(theta, R4x, R4y, A4, B4, s2)
    # verification: residual at round-off level of the pair's length scale
    scale = np.abs(R4x) + np.abs(R4y) + np.maximum(A4[0], A4[1]) + np.maximum(B4[0], B4[1])
    bad = ~(np.abs(val) <= _VERIFY_RTOL * scale)
    if np.any(bad):
        j = int(np.nonzero(bad)[0][0])
        raise SolverError(
            "tangents",
            "unverified",
            f"common tangent residual {abs(val[j]):.3g} exceeds {_VERIFY_RTOL:g} x scale {scale[j]:.3g} (normalised)",
        )
    nx = np.cos(theta)
    ny = np.sin(theta)
    # support points s(n) - c = Q n / h(n), factored
    o1 = np.stack(_support_offset(nx, ny, *A4), -1)
    o2 = np.stack(_support_offset(s2 * nx, s2 * ny, *B4), -1)  # inner: s2(-n); outer: s2(n)
    N = np.stack([nx, ny], -1)
    U = np.stack([R4x, R4y], -1) + o2 - o1  # P2 - P1, normalised

    def per_pair(x):  # (4 m, ...) -> (m, 4, ...)
        return np.moveaxis(x.reshape((4, m) + x.shape[1:]), 0, 1)

    return per_pair(o1), per_pair(o2), per_pair(N), per_pair(U)


def _tangent_kernel(c1, f1, c2, f2, pair=None):
    """All four tangents of equal-length arrays of pairs (factors ``(a, b, cos, sin)``, no validation).

    Returns a dict of the arrays of :class:`TangentBatch`.  A pair beyond
    double precision raises :class:`ValidationError` (``pair(k)`` names it).
    """
    n = c1.shape[0]
    try:
        kr = distance_kernel(c1, f1, c2, f2, details=True)
    except Unresolved as err:
        raise ValidationError("e1, e2", pair(err.index) if pair else err.index, str(err)) from None
    dist, ov, nrm = kr.distance, kr.overlap, kr.normal
    valid = (~ov) & (dist > 0)
    out = {
        name: np.full(shape, np.nan)
        for name, shape in (
            ("inner_point1", (n, 2, 2)), ("inner_point2", (n, 2, 2)), ("inner_normal", (n, 2, 2)),
            ("inner_offset", (n, 2)),
            ("outer_point1", (n, 2, 2)), ("outer_point2", (n, 2, 2)), ("outer_normal", (n, 2, 2)),
            ("outer_offset", (n, 2)),
            ("psi", (n,)), ("midline", (n, 2)),
        )
    }
    out["valid"] = valid
    out["distance"] = np.where(valid, dist, 0.0)
    iv = np.nonzero(valid)[0]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
        for s in range(0, iv.size, _TAN_CHUNK):
            k = iv[s : s + _TAN_CHUNK]
            P = normalise(c1[k], tuple(q[k] for q in f1), c2[k], tuple(q[k] for q in f2))
            o1, o2, N, U = _tangent_chunk(P, nrm[k])
            e = P.e[:, None, None]
            P1 = c1[k][:, None, :] + np.ldexp(o1, e)
            P2 = c2[k][:, None, :] + np.ldexp(o2, e)
            # n . x on the line: the mean over its two tangent points
            off = 0.5 * ((P1 * N).sum(-1) + (P2 * N).sum(-1))
            for kind, sl in (("inner", slice(0, 2)), ("outer", slice(2, 4))):
                out[f"{kind}_point1"][k] = P1[:, sl]
                out[f"{kind}_point2"][k] = P2[:, sl]
                out[f"{kind}_normal"][k] = N[:, sl]
                out[f"{kind}_offset"][k] = off[:, sl]
            u = U[:, :2] / np.sqrt((U[:, :2] ** 2).sum(-1))[..., None]
            u2, u3 = u[:, 0], u[:, 1]
            cross = u2[:, 0] * u3[:, 1] - u2[:, 1] * u3[:, 0]
            dot = u2[:, 0] * u3[:, 0] + u2[:, 1] * u3[:, 1]
            out["psi"][k] = np.arctan2(np.abs(cross), dot)  # (2.23)
            out["midline"][k] = u2 + u3  # (2.25)
    return out


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

def tangents(e1: Ellipse, e2: Ellipse) -> Tangents:
    r"""The four common tangents of two disjoint ellipses, exactly.

    Parameters
    ----------
    e1, e2 : Ellipse
        Disjoint ellipses (the thesis's :math:`E_i`, :math:`E_j`).

    Returns
    -------
    Tangents
        ``inner`` (:math:`l_2, l_3`), ``outer``, the collision angle
        :math:`\psi` (2.23) and the midline :math:`m` (2.25).  Orientation and
        sign conventions are in the module docstring of
        :mod:`optformation.tangency`.

    Raises
    ------
    ValidationError
        If an argument is not an :class:`~optformation.geometry.Ellipse`.
    OverlapError
        (a :class:`ValidationError`) if the ellipses overlap or touch: they
        have no inner tangents.  The message names both ellipses and the
        distance.
    SolverError
        If a computed tangent fails verification (should not happen).

    Notes
    -----
    Root finding on the support functions (see the module docstring), to
    machine precision.  Thesis Section 2.2.3 finds the same lines by a search
    (Algorithms 2-3), kept as the baseline
    :func:`optformation.thesis.search.search_tangents`.

    Examples
    --------
    >>> from optformation.geometry import Circle
    >>> t = tangents(Circle((0, 0), 1.0), Circle((4, 0), 1.0))
    >>> round(t.psi, 6) == round(2 * math.asin(0.5), 6)
    True
    """
    for name, e in (("e1", e1), ("e2", e2)):
        if not isinstance(e, Ellipse):
            raise ValidationError(name, e, "must be an Ellipse")
    A = EllipseArray.from_ellipses([e1])
    B = EllipseArray.from_ellipses([e2])
    out = _tangent_kernel(A.centers, A.factors, B.centers, B.factors, lambda k: (e1, e2))
    if not out["valid"][0]:
        raise OverlapError(e1, e2, float(out["distance"][0]))
    tb = TangentBatch(**out)
    return _tangents_from_batch(tb, 0, {"method": "exact", "distance": float(out["distance"][0])})


def tangents_batch(e1s, e2s) -> TangentBatch:
    """Common tangents of corresponding pairs of two arrays of ellipses, vectorised.

    Parameters
    ----------
    e1s, e2s : EllipseArray, Ellipse or sequence of Ellipse
        Of equal length, or one of length 1 (broadcast).

    Returns
    -------
    TangentBatch
        Pairs that overlap or touch have ``valid`` False and NaN entries
        (no error is raised for them).

    Raises
    ------
    ValidationError
        For arguments that are not ellipses or of incompatible lengths.
    SolverError
        If a computed tangent fails verification.
    """
    A, B = broadcast_pair(e1s, e2s)
    out = _tangent_kernel(A.centers, A.factors, B.centers, B.factors, lambda k: (A[k], B[k]))
    return TangentBatch(**out)
