r"""Distance and overlap between elliptical agents.

Three ways to the minimum distance
:math:`d(E_1, E_2) = \min\{\|x - y\| : x \in E_1,\ y \in E_2\}` share one
interface, :func:`min_distance`:

``method="fast"`` (default)
    An exact kernel (:func:`distances`; the mathematics and the
    rounding-error analysis are in :mod:`optformation._kernels`): a scalar
    kernel compiled by numba for single pairs and batches of up to a few
    thousand, vectorised numpy beyond (and wherever numba is absent).  By
    convex duality (separating hyperplanes),

    .. math::

        d(E_1, E_2) = \max\Bigl(0,\ \max_{\|n\| = 1}\; g(n)\Bigr),\qquad
        g(n) = n\cdot(c_2 - c_1) - h_1(n) - h_2(n),

    where :math:`h_i(n) = \sqrt{a_i^2 (n\cdot u_i)^2 + b_i^2 (n\cdot v_i)^2}`
    is the support function of :math:`E_i - c_i` (:math:`u_i, v_i` its axes;
    computed in this factored form, never as :math:`\sqrt{n^\top Q n}`, which
    cancellation ruins on thin ellipses).  :math:`g` is concave and
    positively homogeneous, so on the unit circle it is strictly concave
    wherever it is positive.  Each pair is first translated to its first
    centre and scaled by a power of two (exactly), so that the solve sees
    lengths near 1 whatever the input's magnitude.  The kernel starts from the
    centre line, certifies the sign -- a separating line :math:`n` with
    :math:`g(n)` above its round-off bound, or a common point inside both
    ellipses by more than the round-off of its position -- and climbs the dual
    with safeguarded Halley steps; the closest points are the support points
    at the maximiser.  Pairs not settled that way go to a scalar path that
    maximises the Perram-Wertheim contact function to machine precision,
    brackets the dual maximum and tries further certificates.

``method="qp"``
    The convex program :math:`\min \|x - y\|` over :math:`x = c_1 + L_1 p`,
    :math:`y = c_2 + L_2 q`, :math:`\|p\|, \|q\| \le 1`
    (:math:`L_i = R_i\,\mathrm{diag}(a_i, b_i)`), on the normalised pair,
    written once with cvxpy parameters (DPP) and re-solved with clarabel
    (:class:`DistanceQP`).  It reports a certified bracket.

``method="search"``
    The thesis's Algorithm 1 (:func:`optformation.thesis.search.search_min_distance`),
    kept as a baseline.

The contact function of Perram and Wertheim (1985),

.. math::

    F(E_1, E_2) = \max_{0 \le \lambda \le 1}\;
    \lambda(1-\lambda)\, r^\top \bigl[(1-\lambda) Q_1 + \lambda Q_2\bigr]^{-1} r,
    \qquad r = c_2 - c_1,

is the square of the common factor by which both ellipses must be scaled
about their centres to touch: :math:`F < 1` overlap, :math:`F = 1` contact,
:math:`F > 1` disjoint (see :func:`contact_function`; the same construction
as the pw85 library).  It is smooth in the centres and is the overlap measure
the reconfiguration NLP can use as a constraint.

Domain
------
Every finite input: sizes and coordinates anywhere in the floating-point
range, aspect ratios of 1e6 and beyond.  A pair is answered exactly (to the
``resolution`` reported with it, a few units of round-off of the pair's
extent) whenever the sign of its gap is determined by double precision.  A
pair whose gap lies within round-off is reported as touching (distance 0,
``overlap`` and ``touching`` True) when its ratio :math:`\rho` -- its extent,
or its coordinates, over its thinnest semi-axis -- is at most
:data:`~optformation._kernels.RATIO_LIMIT` (1e12, where the round-off band
is below a hundredth of the thinnest semi-axis).  Beyond that the sign of such
a gap is not determined by the input (the gap is below the round-off of the
coordinates or of the sizes), and :class:`~optformation.errors.ValidationError`
says so, naming the ratio -- never a wrong sign, never NaN.  Distances beyond
the float range are ``inf``.

References
----------
.. [1] J. W. Perram and M. S. Wertheim, "Statistical mechanics of hard
   ellipsoids. I. Overlap algorithm and the contact function", J. Comput.
   Phys. 58 (1985) 409-416.
.. [2] S. Boyd and L. Vandenberghe, *Convex Optimization*, Cambridge
   University Press, 2004, Section 8.2 (the distance between convex sets and
   its dual by separating hyperplanes).
.. [3] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide: Section 2.2.2
   and Algorithm 1 (the search this module's exact kernel replaces, kept as
   ``method="search"``), Section 5.4 (the cases of :func:`relation`).

Examples
--------
>>> from optformation.geometry import Circle, Ellipse
>>> r = min_distance(Circle((0, 0), 1.0), Circle((4, 0), 1.0))
>>> round(r.distance, 12), r.overlap
(2.0, False)
>>> needle = Ellipse((0, 0), 1e6, 1e-6, heading=0.3)
>>> round(min_distance(needle, Circle((0, 5), 1.0)).distance, 9)
3.776681446
>>> min_distance(Circle((0, 0), 1e-27), Circle((3e-27, 0), 1e-27)).distance
1e-27
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import registry
from ._deprecated import keyword_only
from ._validate import as_choice, as_float
from .errors import SolverError, ValidationError
from .geometry import Ellipse, EllipseArray, as_ellipse_array, broadcast_pair
from ._kernels import (
    EPS,
    GAUGE_SHAPE_RATIO,
    RATIO_LIMIT,
    Unresolved,
    _ldexp_inf,
    common_point,
    pair_scalar,
    contact_gauge,
    contact_kernel,
    describe_unresolved,
    distance_kernel,
    distance_scalar,
    normalise,
    dual_scalar,
    normalise_scalar,
    shape_factors_scalar,
)

__all__ = [
    "DistanceResult",
    "DistanceBatch",
    "ContactResult",
    "min_distance",
    "distances",
    "pairwise_distances",
    "distance_matrix",
    "contact_function",
    "relation",
    "DistanceQP",
]


# ---------------------------------------------------------------------------
# Result types
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class DistanceResult:
    """Minimum distance between two ellipses.

    Attributes
    ----------
    distance : float
        :math:`\\min \\|x - y\\|` over :math:`x \\in E_1, y \\in E_2`; 0 when they overlap.
    point1, point2 : ndarray, shape (2,)
        Closest points on (in) each ellipse; when they overlap, both are one
        common point.
    overlap : bool
        True when the closed ellipses intersect (distance 0).
    method : str
        ``"fast"``, ``"qp"`` or ``"search"``.
    info : dict
        Method details (solver status, iterations, ...).
    """

    distance: float
    point1: np.ndarray
    point2: np.ndarray
    overlap: bool
    method: str
    info: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class DistanceBatch:
    """Elementwise distances between two arrays of ellipses (see :func:`distances`).

    Attributes
    ----------
    distance : ndarray, shape (n,)
    point1, point2 : ndarray, shape (n, 2)
    overlap : ndarray of bool, shape (n,)
    normal : ndarray, shape (n, 2)
        Unit normal of the optimal separating line (from ellipse 1 to
        ellipse 2); for overlapping pairs, a direction that separates them
        soonest: the maximiser of the dual :math:`g` (the scalar kernel) or,
        on the vectorised path, the contact-function normal.
    touching : ndarray of bool, shape (n,)
        Pairs certified neither separated nor overlapping: their gap lies
        within the round-off band ``resolution``; they are reported as
        contact (``overlap`` True, distance 0).
    resolution : ndarray, shape (n,)
        Bound on the absolute error of ``distance`` (for touching pairs: on
        the distance itself), in the input's length unit.
    """

    distance: np.ndarray
    point1: np.ndarray
    point2: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    touching: np.ndarray | None = None
    resolution: np.ndarray | None = None

    def __len__(self) -> int:
        return self.distance.shape[0]

    def __getitem__(self, k: int) -> DistanceResult:
        info = {"normal": self.normal[k].copy()}
        if self.touching is not None:
            info["touching"] = bool(self.touching[k])
        if self.resolution is not None:
            info["resolution"] = float(self.resolution[k])
        return DistanceResult(
            float(self.distance[k]),
            self.point1[k].copy(),
            self.point2[k].copy(),
            bool(self.overlap[k]),
            "fast",
            info,
        )


@dataclass(frozen=True)
class ContactResult:
    r"""Perram-Wertheim contact function (see :func:`contact_function`).

    Attributes
    ----------
    F : float or ndarray
        :math:`F = \mu^2` where :math:`\mu` is the common scale factor at
        contact; ``< 1`` overlap, ``1`` contact, ``> 1`` disjoint.
    lam : float or ndarray
        The maximiser :math:`\lambda^* \in [0, 1]`.
    point : ndarray
        The contact point of the scaled ellipses.
    normal : ndarray
        Unit normal at the contact point, pointing from ellipse 1 to ellipse 2.
    """

    F: Any
    lam: Any
    point: np.ndarray
    normal: np.ndarray

    @property
    def overlap(self):
        """``F <= 1``: the closed ellipses intersect."""
        return self.F <= 1.0

    @property
    def scale(self):
        r"""The common scale factor at contact, :math:`\mu = \sqrt F`."""
        return np.sqrt(self.F)


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

def _kernel(c1, f1, c2, f2, pair, name="e1, e2", *, details=True):
    """:func:`distance_kernel` with a pair beyond double precision reported as a
    :class:`ValidationError` (``pair(k)`` gives the offending pair for the message)."""
    try:
        return distance_kernel(c1, f1, c2, f2, details=details)
    except Unresolved as err:
        raise ValidationError(name, pair(err.index), f"pair {err.index}: {err}") from None


def distances(e1, e2) -> DistanceBatch:
    r"""Exact minimum distances between corresponding ellipses of two arrays.

    Parameters
    ----------
    e1, e2 : EllipseArray, Ellipse or sequence of Ellipse
        Of equal length, or one of them of length 1 (broadcast).

    Returns
    -------
    DistanceBatch
        Distances (0 for overlapping pairs), closest points, overlap flags,
        and for each pair whether it was certified or only touches to within
        round-off (``touching``, ``resolution``).

    Raises
    ------
    ValidationError
        For arguments that are not ellipses, of incompatible lengths, or for
        a pair beyond double precision (see "Domain" in the module
        docstring): its message names the pair and the ratio.

    Notes
    -----
    The fast kernel described in the module docstring: each pair normalised,
    a Perram-Wertheim start, a certified sign, then safeguarded Newton ascent
    of the support-function dual
    :math:`g(n) = n\cdot(c_2 - c_1) - h_1(n) - h_2(n)`.  Batches of up to
    :data:`~optformation._kernels.COMPILED_BELOW` pairs go pair by pair
    through the scalar kernel compiled by numba (about a microsecond per
    pair); longer ones through vectorised numpy in cache-sized chunks, where
    the few pairs that the vectorised certificates do not settle take the
    scalar exhaustive path.

    Examples
    --------
    >>> from optformation.geometry import Circle
    >>> b = distances([Circle((0, 0), 1.0)], [Circle((3, 0), 1.0)])
    >>> float(b.distance[0]), bool(b.overlap[0])
    (1.0, False)
    """
    A, B = broadcast_pair(e1, e2)
    r = _kernel(A.centers, A.factors, B.centers, B.factors, lambda k: (A[k], B[k]))
    return DistanceBatch(r.distance, r.point1, r.point2, r.overlap, r.normal, r.touching, r.resolution)


def _arrays_distances(c1, a1, b1, h1, c2, a2, b2, h2):
    """:func:`distances` of ``EllipseArray(c1, a1, b1, h1)`` and ``EllipseArray(c2, a2, b2, h2)``
    (equal lengths) without building them, as ``(distance, point1, point2, overlap, normal)``.

    The same factors and the same kernel; the values are checked as the
    arrays would check them (finite, semi-axes > 0; otherwise the arrays are
    built and raise, naming the field).  For the callers that run several
    times a step: the proximity cache's pair distances, the rotation step's
    candidate headings.
    """
    every = np.concatenate((c1.ravel(), c2.ravel(), a1, b1, h1, a2, b2, h2))
    if every.size and not (np.abs(every).max() < np.inf and min(a1.min(), b1.min(), a2.min(), b2.min()) > 0):
        res = distances(EllipseArray(c1, a1, b1, h1), EllipseArray(c2, a2, b2, h2))
        return res.distance, res.point1, res.point2, res.overlap, res.normal
    f1 = (a1, b1, np.cos(h1), np.sin(h1))
    f2 = (a2, b2, np.cos(h2), np.sin(h2))
    return _kernel(c1, f1, c2, f2, lambda k: (Ellipse(c1[k], a1[k], b1[k], h1[k]), Ellipse(c2[k], a2[k], b2[k], h2[k])),
                   details=False)


def pairwise_distances(ellipses) -> np.ndarray:
    """Symmetric ``(n, n)`` matrix of exact minimum distances (fast kernel).

    The diagonal and overlapping pairs are 0.  Raises
    :class:`ValidationError` for a pair beyond double precision (see
    :func:`distances`).

    Examples
    --------
    >>> from optformation.geometry import Circle
    >>> pairwise_distances([Circle((0, 0), 1), Circle((4, 0), 1)]).tolist()
    [[0.0, 2.0], [2.0, 0.0]]
    """
    E = as_ellipse_array(ellipses)
    n = len(E)
    out = np.zeros((n, n))
    if n < 2:
        return out
    i, j = np.triu_indices(n, 1)
    f = E.factors
    r = _kernel(E.centers[i], tuple(x[i] for x in f), E.centers[j], tuple(x[j] for x in f),
                lambda k: (E[int(i[k])], E[int(j[k])]), "ellipses", details=False)
    out[i, j] = r[0]
    out[j, i] = r[0]
    return out


def distance_matrix(e1, e2) -> np.ndarray:
    """``(len(e1), len(e2))`` matrix of exact minimum distances (fast kernel).

    Raises :class:`ValidationError` for a pair beyond double precision (see
    :func:`distances`).
    """
    A = as_ellipse_array(e1, "e1")
    B = as_ellipse_array(e2, "e2")
    i, j = np.meshgrid(np.arange(len(A)), np.arange(len(B)), indexing="ij")
    i = i.ravel()
    j = j.ravel()
    fa, fb = A.factors, B.factors
    r = _kernel(A.centers[i], tuple(x[i] for x in fa), B.centers[j], tuple(x[j] for x in fb),
                lambda k: (A[int(i[k])], B[int(j[k])]), details=False)
    return r[0].reshape(len(A), len(B))


@keyword_only
def min_distance(e1: Ellipse, e2: Ellipse, *, method: str = "fast", **options) -> DistanceResult:
    r"""Minimum distance between two ellipses, with closest points.

    Parameters
    ----------
    e1, e2 : Ellipse
    method : {"fast", "qp", "search"}
        ``"fast"``: the exact vectorised kernel (see :func:`distances`).
        ``"qp"``: the convex program :math:`\min\|x-y\|,\ x\in E_1,\ y\in E_2`
        re-solved with clarabel (:class:`DistanceQP`); options ``tol``.
        ``"search"``: the thesis's Algorithm 1, a baseline; options ``seed``,
        ``delta``, ``max_iter`` (see
        :func:`optformation.thesis.search.search_min_distance`).

    Returns
    -------
    DistanceResult

    Raises
    ------
    ValidationError
        If an argument is not an Ellipse or the method is unknown.
    SolverError
        If the convex program does not solve (carries clarabel's status).
    """
    _check_ellipses(e1, e2)
    func = registry.get("distance", as_choice("method", method, registry.names("distance")))
    return func(e1, e2, **options)


def _check_ellipses(e1, e2) -> None:
    for name, e in (("e1", e1), ("e2", e2)):
        if not isinstance(e, Ellipse):
            raise ValidationError(name, e, "must be an Ellipse")


def distance_fast(e1: Ellipse, e2: Ellipse, **options) -> DistanceResult:
    """``min_distance(e1, e2, method="fast")``: the exact scalar kernel (no options).

    ``info`` holds the separating ``normal``, ``touching`` (the gap lies
    within round-off; reported as contact) and ``resolution`` (the bound on
    the distance's absolute error).
    """
    _check_ellipses(e1, e2)
    if options:
        raise ValidationError("options", sorted(options), "method 'fast' takes no options")
    try:
        d, p1, p2, ov, nrm, touch, res = distance_scalar(
            e1.center.tolist(), shape_factors_scalar(e1), e2.center.tolist(), shape_factors_scalar(e2)
        )
    except Unresolved as err:
        raise ValidationError("e1, e2", (e1, e2), str(err)) from None
    info = {"normal": np.array(nrm), "touching": bool(touch), "resolution": float(res)}
    return DistanceResult(float(d), np.array(p1), np.array(p2), bool(ov), "fast", info)


def distance_qp(e1: Ellipse, e2: Ellipse, *, tol: float | None = None, **options) -> DistanceResult:
    """``min_distance(e1, e2, method="qp")``: the convex program (:class:`DistanceQP`); option ``tol``."""
    _check_ellipses(e1, e2)
    if options:
        raise ValidationError("options", sorted(options), "method 'qp' takes only 'tol'")
    return _default_qp(tol).solve(e1, e2)


def contact_function(e1, e2) -> ContactResult:
    r"""Perram-Wertheim contact function of two ellipses (or arrays of pairs).

    .. math::

        F = \max_{0\le\lambda\le 1} \lambda(1-\lambda)\, r^\top
        \bigl[(1-\lambda)Q_1 + \lambda Q_2\bigr]^{-1} r,\qquad r = c_2 - c_1.

    :math:`\sqrt F` is the factor by which both ellipses, scaled about their
    centres, touch; so :math:`F < 1` means overlap, :math:`F = 1` contact and
    :math:`F > 1` disjoint.  The function of :math:`\lambda` is concave
    (Perram & Wertheim, J. Comput. Phys. 58, 1985); in 2-D it is a ratio of a
    cubic and a quadratic whose coefficients are sums of non-negative terms
    of the factored shapes (:mod:`optformation._kernels`), so that :math:`F`
    has a few units of round-off *relative* error at every aspect ratio.
    :math:`\ln f` is maximised by safeguarded Newton to machine precision on
    the normalised pair (translated and scaled by a power of two, so any
    magnitude works).  The contact point is
    :math:`x_c = c_1 + (1-\lambda^*) Q_1 M^{-1} r` with
    :math:`M = (1-\lambda^*)Q_1 + \lambda^* Q_2`, and the common normal there
    is :math:`M^{-1} r`.

    Parameters
    ----------
    e1, e2 : Ellipse, or arrays of ellipses (broadcast as in :func:`distances`)

    Returns
    -------
    ContactResult
        Scalars for two Ellipse arguments, arrays otherwise.  Concentric
        ellipses give ``F = 0``; ``F`` is ``inf`` when :math:`\sqrt F`
        exceeds the float range.

    Raises
    ------
    ValidationError
        For a pair beyond double precision: ``F`` within round-off of 1 and
        the pair's ratio above :data:`~optformation._kernels.RATIO_LIMIT`
        (see "Domain" in the module docstring).

    Examples
    --------
    >>> from optformation.geometry import Circle
    >>> c = contact_function(Circle((0, 0), 1.0), Circle((4, 0), 1.0))
    >>> round(c.F, 12), round(c.lam, 12)
    (4.0, 0.5)
    """
    scalar = isinstance(e1, Ellipse) and isinstance(e2, Ellipse)
    A, B = broadcast_pair(e1, e2)
    n = len(A)
    F = np.zeros(n)
    lam = np.zeros(n)
    point = np.zeros((n, 2))
    normal = np.zeros((n, 2))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
        for s0 in range(0, n, 16384):
            sl = slice(s0, min(n, s0 + 16384))
            P = normalise(A.centers[sl], [x[sl] for x in A.factors], B.centers[sl], [x[sl] for x in B.factors])
            lm, f, F_low, F_up, nx, ny, x, y = contact_kernel(P)
            # extreme shape ratios: the gauge form (no fourth powers of lengths)
            for k in np.nonzero(~(P.shape_ratio <= GAUGE_SHAPE_RATIO) | ~np.isfinite(f))[0].tolist():
                if P.rx[k] == 0 and P.ry[k] == 0:
                    continue
                Fk, lk, nxk, nyk, xk, yk = contact_gauge(*(float(v[k]) for v in P[:10]))
                f[k], lm[k], nx[k], ny[k], x[k], y[k] = Fk, lk, nxk, nyk, xk, yk
                F_low[k] = Fk * (1.0 - 64.0 * EPS)
                F_up[k] = Fk * (1.0 + 64.0 * EPS)
            # beyond RATIO_LIMIT the sign of F - 1 is what the certified distance
            # kernel says: a pair it cannot settle is beyond double precision
            for k in np.nonzero(P.ratio > RATIO_LIMIT)[0].tolist():
                kind, *_, res = pair_scalar(*(v[k].item() for v in P))
                if kind == "unresolved" or kind == "touch":
                    raise ValidationError("e1, e2", (A[s0 + k], B[s0 + k]), ("" if scalar else f"pair {s0 + k}: ")
                                          + describe_unresolved(float(P.ratio[k]), _ldexp_inf(res, int(P.e[k]))))
                if (kind == "sep") != (f[k] > 1.0):
                    raise SolverError("contact function", "inconsistent",
                                      f"F = {f[k]!r} disagrees with the certified distance kernel ({kind}) on pair {s0 + k}")
            F[sl] = f
            lam[sl] = lm
            point[sl] = A.centers[sl] + np.ldexp(np.stack([x, y], -1), P.e[:, None])
            normal[sl, 0] = nx
            normal[sl, 1] = ny
    if scalar:
        return ContactResult(float(F[0]), float(lam[0]), point[0], normal[0])
    return ContactResult(F, lam, point, normal)


def _max_level_on(e_outer: Ellipse, e_inner: Ellipse) -> tuple[float, float]:
    r"""Global maximum of the level :math:`(x-c_o)^\top Q_o^{-1}(x-c_o)` over :math:`x \in E_{in}`, and its round-off.

    On the normalised pair (translated to :math:`c_o`, scaled by a power of
    two: the level is invariant).  With :math:`x = c_{in} + L u`,
    :math:`\|u\| \le 1`, the level is :math:`\|M u + w\|^2` with, in the outer
    ellipse's frame, :math:`M = \mathrm{diag}(1/a_o, 1/b_o)\,R(\phi_{in} -
    \phi_o)\,\mathrm{diag}(a_{in}, b_{in})` and :math:`w =
    \mathrm{diag}(1/a_o, 1/b_o) R(\phi_o)^\top (c_{in} - c_o)` (factored: no
    cancellation on thin ellipses): the maximum of a convex quadratic over
    the unit disc, a trust-region problem solved exactly by the secular
    equation.  With :math:`S = M^\top M = V\,\mathrm{diag}(s_1, s_2)V^\top`
    and :math:`\beta = V^\top M^\top w`, the maximiser is
    :math:`u = (\mu I - S)^{-1}\beta` for the unique root :math:`\mu > s_{\max}`
    of :math:`\sum_k \beta_k^2/(\mu - s_k)^2 = 1` (or the hard case
    :math:`\mu = s_{\max}`).  The second value bounds the round-off of the
    computed level, :math:`32\epsilon(1 + \|M\|_F + \|w\|)^2`.
    """
    # normalise by the outer ellipse's size (a power of two): an inner
    # ellipse too small to represent becomes a point, one too large or too
    # far becomes infinite (not contained)
    e = math.frexp(max(e_outer.a, e_outer.b))[1]
    ao, bo = math.ldexp(e_outer.a, -e), math.ldexp(e_outer.b, -e)
    ai, bi = _ldexp_inf(e_inner.a, -e), _ldexp_inf(e_inner.b, -e)
    dx = float(e_inner.center[0]) - float(e_outer.center[0])
    dy = float(e_inner.center[1]) - float(e_outer.center[1])
    if not (math.isfinite(dx) and math.isfinite(dy)):
        return math.inf, 0.0
    rx, ry = _ldexp_inf(dx, -e), _ldexp_inf(dy, -e)
    # a contained ellipse has both semi-axes, and its centre's distance, below
    # the outer major semi-axis (here <= 1)
    if not max(ai, bi, abs(rx), abs(ry)) <= 1.0:
        return math.inf, 0.0
    if ao == 0.0 or bo == 0.0:
        return (0.0 if ai == bi == rx == ry == 0.0 else math.inf), 0.0
    _, _, co, so = e_outer.factors
    _, _, ci, si = e_inner.factors
    cd = co * ci + so * si
    sd = co * si - so * ci
    M = np.array([[cd * ai / ao, -sd * bi / ao], [sd * ai / bo, cd * bi / bo]])
    w = np.array([(co * rx + so * ry) / ao, (co * ry - so * rx) / bo])
    size = 1.0 + math.hypot(*M.ravel()) + math.hypot(*w)
    err = 32.0 * EPS * size * size
    S = M.T @ M
    bvec = M.T @ w
    s, V = np.linalg.eigh(S)  # ascending
    beta = V.T @ bvec
    smax = s[-1]
    ww = float(w @ w)

    def value(u):
        v = M @ u + w
        return float(v @ v)

    bnorm = float(np.hypot(*beta))
    scale = max(smax, bnorm, 1e-300)
    best = -np.inf
    if abs(beta[-1]) <= 1e-14 * scale:
        # hard case candidates: mu = smax, u = sum over k with s_k < smax
        cands = []
        if s[0] < smax - 1e-14 * scale:
            u0 = beta[0] / (smax - s[0])
            if u0 * u0 <= 1.0:
                r = math.sqrt(1.0 - u0 * u0)
                for sign in (1.0, -1.0):
                    cands.append(V @ np.array([u0, sign * r]))
        for t in np.linspace(0, 2 * np.pi, 9)[:-1]:
            cands.append(np.array([math.cos(t), math.sin(t)]))
        for u in cands:
            best = max(best, value(u))
        if abs(beta[-1]) == 0.0:
            return best, err
    # secular equation phi(mu) = sum beta_k^2/(mu - s_k)^2 - 1, decreasing on (smax, inf)
    lo = smax
    hi = smax + bnorm + 1.0
    while sum(bk * bk / (hi - sk) ** 2 for bk, sk in zip(beta, s)) > 1.0:
        hi = smax + 2 * (hi - smax)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if sum(bk * bk / (mid - sk) ** 2 for bk, sk in zip(beta, s)) > 1.0:
            lo = mid
        else:
            hi = mid
    mu = hi
    u = V @ (beta / (mu - s))
    nu = np.hypot(*u)
    if nu > 0:
        u = u / nu
    return max(value(u), best, ww), err


def relation(e1: Ellipse, e2: Ellipse, *, tol: float = 1e-12) -> str:
    r"""Exact relative position of two closed ellipses (the cases of thesis Section 5.4).

    Returns
    -------
    str
        ``"disjoint"`` (minimum distance > 0), ``"contains"`` (``e1``
        contains ``e2``), ``"inside"`` (``e1`` lies inside ``e2``) or
        ``"intersecting"`` (they overlap or touch and neither contains the
        other).  Identical ellipses are reported as ``"contains"``.

    Raises
    ------
    ValidationError
        For non-ellipses, a negative ``tol``, or a pair beyond double
        precision (see :func:`distances`).

    Notes
    -----
    Distance by the exact kernel (a pair touching to within round-off is not
    disjoint); containment :math:`E_2 \subseteq E_1` iff
    :math:`\max_{x\in E_2} (x-c_1)^\top Q_1^{-1}(x-c_1) \le 1`, a trust-region
    problem solved exactly on the normalised pair (see :func:`_max_level_on`).
    ``tol`` is a relative tolerance on that level, added to the level's own
    round-off bound, so that containment with boundary contact is recognised.

    Thesis note: Section 5.4 decides the four cases from the real solutions of
    the quartic system (5.40) and from signs of the quadratic form at boundary
    points; that test needs a polynomial root finder and a sign check "for all
    points".  Distances and the trust-region maximum decide the same four
    cases exactly.

    Examples
    --------
    >>> from optformation.geometry import Circle
    >>> relation(Circle((0, 0), 2.0), Circle((1, 0), 1.0))
    'contains'
    >>> relation(Circle((0, 0), 1.0), Circle((1.5, 0), 1.0))
    'intersecting'
    """
    for name, e in (("e1", e1), ("e2", e2)):
        if not isinstance(e, Ellipse):
            raise ValidationError(name, e, "must be an Ellipse")
    tol = as_float("tol", tol, nonnegative=True)
    res = distance_fast(e1, e2)
    if not res.overlap:
        return "disjoint"
    level, err = _max_level_on(e1, e2)
    if level <= 1.0 + tol + err:
        return "contains"
    level, err = _max_level_on(e2, e1)
    if level <= 1.0 + tol + err:
        return "inside"
    return "intersecting"


# ---------------------------------------------------------------------------
# The convex program
# ---------------------------------------------------------------------------

_QP_CACHE: dict = {}


def _default_qp(tol):
    key = None if tol is None else float(tol)
    if key not in _QP_CACHE:
        _QP_CACHE[key] = DistanceQP() if tol is None else DistanceQP(tol=as_float("tol", tol, positive=True))
    return _QP_CACHE[key]


class DistanceQP:
    r"""Minimum distance between two ellipses as a small convex program.

    On the normalised pair (translated to :math:`c_1`, scaled by the power of
    two :math:`2^{-e}` near its extent, exactly, so that clarabel sees data
    near 1 whatever the input's magnitude),

    .. math::

        \min_{s,\,p,\,q}\ s \quad\text{s.t.}\quad
        \|(c_1 - c_2) + L_1 p - L_2 q\| \le \|c_1 - c_2\| + s,\quad
        \|p\| \le 1,\quad \|q\| \le 1,

    with :math:`L_i = R_i\,\mathrm{diag}(a_i, b_i)` (the factors of
    :math:`Q_i = L_i L_i^\top`), the points :math:`x = c_1 + L_1 p`,
    :math:`y = c_2 + L_2 q` and the distance :math:`\|c_1 - c_2\| + s^*`.
    This is the convex program :math:`\min \|x - y\|^2,\ x\in E_1,\ y\in E_2`
    with rewritings that matter numerically: the norm rather than its square
    (same minimiser; the value stays accurate when it is tiny), the
    variables in each ellipse's unit disc (no entry :math:`1/b` of
    :math:`Q^{-1/2}`, which ruins the conditioning on thin ellipses), and the
    objective as the excess over the centre distance.

    The problem is written once with cvxpy parameters :math:`L_1, L_2,
    c_1 - c_2, \|c_1 - c_2\|` (it is DPP).  For re-solving, the affine map
    from parameter values to the conic data that cvxpy compiles is read off
    once (by evaluating it at the zero and unit parameter vectors); each
    solve then only fills the data and calls clarabel directly through
    ``solver.update``.  ``backend="cvxpy"`` solves through ``Problem.solve``.

    The answer is a certified bracket.  The multiplier of the distance cone
    is the normal :math:`n` of the optimal separating line and
    :math:`g(n) = n\cdot(c_2 - c_1) - h_1(n) - h_2(n)` is a lower bound
    (also at the direction between the primal points; the larger is kept);
    the primal points pulled into their discs give an upper bound
    :math:`\|x - y\|`.  ``distance`` is the lower bound,
    ``info["lower"]``/``info["upper"]`` the bracket in the input's unit
    (``info["dual"]`` the dual value itself, negative for overlapping pairs),
    ``info["certified_gap"]`` its width.  ``overlap`` is claimed only
    when the upper bound vanishes to the tolerance, and separation only when
    the lower bound is positive; ``info["touching"]`` says whether that
    overlap is proven (a centre, a primal point or their midpoint lies in
    both ellipses beyond round-off) or only a contact to within the bracket.

    Parameters
    ----------
    tol : float
        clarabel's ``tol_gap_abs``, ``tol_gap_rel`` and ``tol_feas`` on the
        normalised pair (default 1e-10).
    backend : {"compiled", "cvxpy"}
    max_iter : int
        clarabel's iteration limit (default 200).
    time_limit : float
        clarabel's wall-time limit per solve in seconds (default 10).
    retries : int
        An attempt is accepted when clarabel reports ``Solved`` (or
        ``AlmostSolved``) *and* its bracket is conclusive: separated with a
        width at most ``max(1e-9, 10 tol)`` (normalised), or overlapping.
        Otherwise the same program is re-solved through the other backend,
        then with the tolerance relaxed tenfold, up to ``retries`` times; the
        tolerance used is ``info["tol"]``.

    Raises
    ------
    SolverError
        When no attempt is accepted; carries the last status and bracket.
    """

    def __init__(self, tol: float = 1e-10, backend: str = "compiled", retries: int = 2, max_iter: int = 200,
                 time_limit: float = 10.0):
        import cvxpy as cp

        self.tol = as_float("tol", tol, positive=True)
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise ValidationError("max_iter", max_iter, "must be an integer >= 1")
        self.max_iter = max_iter
        self.time_limit = as_float("time_limit", time_limit, positive=True)
        self.backend = as_choice("backend", backend, ("compiled", "cvxpy"))
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValidationError("retries", retries, "must be an integer >= 0")
        self.retries = retries
        self._p = cp.Variable(2, name="p")
        self._q = cp.Variable(2, name="q")
        self._s = cp.Variable(name="s")
        self._L1 = cp.Parameter((2, 2), name="L1")
        self._L2 = cp.Parameter((2, 2), name="L2")
        self._d = cp.Parameter(2, name="c1_minus_c2")
        self._dn = cp.Parameter(name="center_distance")
        one = cp.Constant(1.0)
        self.problem = cp.Problem(
            cp.Minimize(self._s),
            [
                cp.SOC(self._dn + self._s, self._d + self._L1 @ self._p - self._L2 @ self._q),
                cp.SOC(one, self._p),
                cp.SOC(one, self._q),
            ],
        )
        assert self.problem.is_dcp(dpp=True)
        self._maps = None
        self._solvers: dict = {}

    # -- data ---------------------------------------------------------------
    @staticmethod
    def _normalised(e1: Ellipse, e2: Ellipse):
        """The normalised pair (fields of :class:`~optformation._kernels.Pairs`) and the parameter vector."""
        P = normalise_scalar(e1.center, e1.factors, e2.center, e2.factors)
        rx, ry, a1, b1, co1, si1, a2, b2, co2, si2 = P[:10]
        L1 = np.array([[a1 * co1, -b1 * si1], [a1 * si1, b1 * co1]])
        L2 = np.array([[a2 * co2, -b2 * si2], [a2 * si2, b2 * co2]])
        vec = np.concatenate([L1.ravel(order="F"), L2.ravel(order="F"), [-rx, -ry], [math.hypot(rx, ry)]])
        return P, vec

    def _set_parameters(self, vec: np.ndarray) -> None:
        self._L1.value = vec[0:4].reshape(2, 2, order="F")
        self._L2.value = vec[4:8].reshape(2, 2, order="F")
        self._d.value = vec[8:10]
        self._dn.value = float(vec[10])

    def _compile(self):
        """Read off the affine parameter -> conic data map that cvxpy compiled."""
        import cvxpy as cp

        def data_at(vec):
            self._set_parameters(vec)
            data, _, _ = self.problem.get_problem_data(cp.CLARABEL)
            return data

        total = 11
        base = data_at(np.zeros(total))
        A0 = base["A"].toarray()
        b0 = np.asarray(base["b"], dtype=float)
        dA, db = [], []
        for k in range(total):
            e = np.zeros(total)
            e[k] = 1.0
            dk = data_at(e)
            dA.append(dk["A"].toarray() - A0)
            db.append(np.asarray(dk["b"], dtype=float) - b0)
        dA = np.stack(dA, -1)  # (m, n, P)
        pattern = (A0 != 0) | np.any(dA != 0, axis=-1)
        cols, rows = np.nonzero(pattern.T)  # column-major (CSC) order
        var_cols = base["param_prob"].var_id_to_col
        self._maps = {
            "c": np.asarray(base["c"], dtype=float),
            "shape": A0.shape,
            "rows": rows,
            "cols": cols,
            "A_const": A0[rows, cols],
            "A_lin": dA[rows, cols, :],
            "b_const": b0,
            "b_lin": np.stack(db, -1),
            "soc": [int(k) for k in base["dims"].soc],
            "s_col": var_cols[self._s.id],
            "p_col": var_cols[self._p.id],
            "q_col": var_cols[self._q.id],
        }

    def _solver_for(self, tol: float):
        import clarabel
        import scipy.sparse as sp

        if tol in self._solvers:
            return self._solvers[tol]
        M = self._maps
        m, n = M["shape"]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = tol
        settings.tol_gap_rel = tol
        settings.tol_feas = tol
        settings.max_iter = self.max_iter
        settings.time_limit = self.time_limit
        # explicit zeros keep the sparsity pattern fixed across updates
        A = sp.csc_matrix((np.ones(M["rows"].size), (M["rows"], M["cols"])), shape=(m, n))
        A.data[:] = M["A_const"]
        cones = [clarabel.SecondOrderConeT(k) for k in M["soc"]]
        solver = clarabel.DefaultSolver(sp.csc_matrix((n, n)), M["c"], A, M["b_const"].copy(), cones, settings)
        self._solvers[tol] = solver
        return solver

    # -- solving ------------------------------------------------------------
    def solve(self, e1: Ellipse, e2: Ellipse) -> DistanceResult:
        """Solve for the pair ``(e1, e2)``; see the class docstring."""
        for name, e in (("e1", e1), ("e2", e2)):
            if not isinstance(e, Ellipse):
                raise ValidationError(name, e, "must be an Ellipse")
        P, vec = self._normalised(e1, e2)
        other = "cvxpy" if self.backend == "compiled" else "compiled"
        attempts = []
        tol = self.tol
        status = "not run"
        for _ in range(self.retries + 1):
            for backend in (self.backend, other):
                status, sol = (self._solve_compiled if backend == "compiled" else self._solve_cvxpy)(vec, tol)
                if sol is None:
                    attempts.append(f"{backend}@{tol:g}:{status}")
                    continue
                res, lower, upper, points = self._result(e1, e2, P, sol, status, tol, backend, attempts)
                width = max(1e-9, 10.0 * tol)
                conclusive = (lower > 0 and upper - lower <= width) or (lower <= 0 and upper <= width)
                attempts.append(f"{backend}@{tol:g}:{status}" + ("" if conclusive else f" [bracket {lower:.3g}, {upper:.3g}]"))
                if conclusive:
                    if P[12] > RATIO_LIMIT:
                        self._check_precision(e1, e2, P, lower, points)
                    return res
            tol = float(f"{tol * 10.0:.1e}")
        raise SolverError("clarabel", status, "minimum-distance program; attempts " + ", ".join(attempts))

    def _solve_compiled(self, p, tol):
        if self._maps is None:
            self._compile()
        M = self._maps
        solver = self._solver_for(tol)
        solver.update(A=M["A_const"] + M["A_lin"] @ p, b=M["b_const"] + M["b_lin"] @ p)
        sol = solver.solve()
        status = str(sol.status)
        if status not in ("Solved", "AlmostSolved"):
            return status, None
        x = np.asarray(sol.x)
        pv = x[M["p_col"] : M["p_col"] + 2].copy()
        qv = x[M["q_col"] : M["q_col"] + 2].copy()
        z = np.asarray(sol.z)[1:3].copy()  # vector part of the distance cone's multiplier
        return status, (float(x[M["s_col"]]), pv, qv, z, int(sol.iterations))

    def _solve_cvxpy(self, p, tol):
        import warnings

        import cvxpy as cp

        self._set_parameters(p)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(
                    solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, max_iter=self.max_iter,
                    time_limit=self.time_limit,
                )
        except cp.error.SolverError:
            return "SolverError", None
        status = self.problem.status
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self._p.value is None:
            return status, None
        z = np.asarray(self.problem.constraints[0].dual_value[1], dtype=float).ravel()
        return status, (float(self._s.value), np.asarray(self._p.value).copy(), np.asarray(self._q.value).copy(), z, None)

    @staticmethod
    def _check_precision(e1, e2, P, lower, points):
        """Beyond :data:`RATIO_LIMIT`, a separation must clear the coordinates' round-off and an
        overlap must have its common point certified; otherwise the pair is beyond double precision."""
        d, bc = P[:10], P[11]
        S = abs(d[0]) + abs(d[1]) + max(d[2], d[3]) + max(d[6], d[7])
        tau = 16.0 * EPS * S + bc
        if lower > tau:
            return
        if lower <= 0 and DistanceQP._common(P, points):
            return
        raise ValidationError("e1, e2", (e1, e2), describe_unresolved(P[12], _ldexp_inf(tau, P[10])))

    @staticmethod
    def _result(e1, e2, P, sol, status, tol, backend, attempts):
        """The certified bracket of a solution, in normalised units, and the :class:`DistanceResult`."""
        s, pv, qv, z, iterations = sol
        rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, e = P[:11]
        d = P[:10]
        # pull the disc variables into their discs: the points are then in the ellipses
        pv = pv / max(1.0, float(np.hypot(*pv)))
        qv = qv / max(1.0, float(np.hypot(*qv)))
        x = np.array([a1 * co1 * pv[0] - b1 * si1 * pv[1], a1 * si1 * pv[0] + b1 * co1 * pv[1]])
        y = np.array([a2 * co2 * qv[0] - b2 * si2 * qv[1], a2 * si2 * qv[0] + b2 * co2 * qv[1]])
        gap = np.array([rx, ry]) + y - x  # (c2 + y) - (c1 + x)
        upper = float(np.hypot(*gap))
        lower = -math.inf
        # two candidate normals: the dual multiplier (accurate when the pair
        # nearly touches) and the direction between the primal points
        # (accurate when the pair is far apart); any unit n gives a valid
        # lower bound, so the larger one is kept
        for w in (z, gap):
            wn = float(np.hypot(*w))
            if wn > 0.0 and np.all(np.isfinite(w)):
                n = w / wn
                if n[0] * rx + n[1] * ry < 0:
                    n = -n
                lower = max(lower, dual_scalar(float(n[0]), float(n[1]), d)[0])
        info = {
            "status": status,
            "iterations": iterations,
            "objective": _ldexp_inf(s + math.hypot(rx, ry), e),
            "lower": _ldexp_inf(max(lower, 0.0), e),
            "dual": _ldexp_inf(lower, e) if math.isfinite(lower) else lower,
            "upper": _ldexp_inf(upper, e),
            "certified_gap": _ldexp_inf(upper - max(lower, 0.0), e),
            "tol": tol,
            "backend": backend,
            "attempts": attempts,
        }
        p1 = e1.center + np.ldexp(x, e)
        p2 = e2.center + np.ldexp(y, e)
        overlap = not lower > 0.0
        dist = 0.0 if overlap else _ldexp_inf(lower, e)
        mid = ((float(x[0]), float(x[1])), (float(y[0]) + rx, float(y[1]) + ry))  # both offsets from c1
        # an overlap is proven by a common point; otherwise the pair touches to
        # within the bracket (its distance is at most ``upper``)
        info["touching"] = overlap and not DistanceQP._common(P, mid)
        return DistanceResult(dist, p1, p2, overlap, "qp", info), lower, upper, mid

    @staticmethod
    def _common(P, points) -> bool:
        """Whether a centre, a primal point or their midpoint is certified in both ellipses."""
        d, bc = P[:10], P[11]
        (x0, x1), (y0, y1) = points
        cands = [(0.0, 0.0, 0), (d[0], d[1], 1), (x0, x1, 2), (y0, y1, 2), (0.5 * (x0 + y0), 0.5 * (x1 + y1), 2)]
        return any(common_point(px, py, d, bc, kind) for px, py, kind in cands)
