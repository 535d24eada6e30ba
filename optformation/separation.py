r"""Distance and overlap between elliptical agents.

Three ways to the minimum distance
:math:`d(E_1, E_2) = \min\{\|x - y\| : x \in E_1,\ y \in E_2\}` share one
interface, :func:`min_distance`:

``method="fast"`` (default)
    An exact kernel in vectorised numpy (:func:`distances`).  By convex
    duality (separating hyperplanes),

    .. math::

        d(E_1, E_2) = \max\Bigl(0,\ \max_{\|n\| = 1}\; g(n)\Bigr),\qquad
        g(n) = n\cdot(c_2 - c_1) - \sqrt{n^\top Q_1 n} - \sqrt{n^\top Q_2 n},

    where :math:`\sqrt{n^\top Q_i n}` is the support function of
    :math:`E_i - c_i`.  :math:`g` is concave and positively homogeneous on
    :math:`\mathbb R^2`, so on the unit circle its positive super-level sets
    are arcs: wherever :math:`g > 0`, it is unimodal.  The kernel starts from
    the normal of the Perram-Wertheim contact point (:func:`contact_function`),
    which strictly separates disjoint ellipses and so lies in that arc, and
    climbs with a safeguarded Newton method in the angle (backtracking keeps
    every step an ascent step).  The closest points are the support points
    :math:`x = c_1 + Q_1 n/\sqrt{n^\top Q_1 n}` and
    :math:`y = c_2 - Q_2 n/\sqrt{n^\top Q_2 n}` at the maximiser.  Overlap
    is decided by the contact function (:math:`F \le 1`).

``method="qp"``
    The convex program :math:`\min \|x - y\|` subject to :math:`x \in E_1`,
    :math:`y \in E_2` (minimising the norm rather than its square, which has
    the same minimiser and keeps the optimal value accurate when it is tiny),
    written once with cvxpy parameters (DPP) and re-solved with clarabel
    (:class:`DistanceQP`).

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import registry
from ._validate import as_choice, as_float
from .errors import SolverError, ValidationError
from .geometry import Ellipse, EllipseArray, as_ellipse_array, broadcast_pair
from ._kernels import contact_kernel, distance_kernel, distance_scalar, shape_components_scalar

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
        ellipse 2); for overlapping pairs, the contact-function normal.
    """

    distance: np.ndarray
    point1: np.ndarray
    point2: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray

    def __len__(self) -> int:
        return self.distance.shape[0]

    def __getitem__(self, k: int) -> DistanceResult:
        return DistanceResult(
            float(self.distance[k]),
            self.point1[k].copy(),
            self.point2[k].copy(),
            bool(self.overlap[k]),
            "fast",
            {"normal": self.normal[k].copy()},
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

def distances(e1, e2) -> DistanceBatch:
    r"""Exact minimum distances between corresponding ellipses of two arrays.

    Parameters
    ----------
    e1, e2 : EllipseArray, Ellipse or sequence of Ellipse
        Of equal length, or one of them of length 1 (broadcast).

    Returns
    -------
    DistanceBatch
        Distances (0 for overlapping pairs), closest points and overlap flags.

    Notes
    -----
    The fast kernel described in the module docstring: Perram-Wertheim start,
    then safeguarded Newton ascent of the support-function dual
    :math:`g(n) = n\cdot(c_2 - c_1) - h_1(n) - h_2(n)`.  Pure vectorised
    numpy, processed in cache-sized chunks.
    """
    A, B = broadcast_pair(e1, e2)
    dist, p1, p2, ov, nrm = distance_kernel(A.centers, A.q, B.centers, B.q)
    return DistanceBatch(dist, p1, p2, ov, nrm)


def pairwise_distances(ellipses) -> np.ndarray:
    """Symmetric ``(n, n)`` matrix of exact minimum distances (fast kernel).

    The diagonal and overlapping pairs are 0.
    """
    E = as_ellipse_array(ellipses)
    n = len(E)
    out = np.zeros((n, n))
    if n < 2:
        return out
    i, j = np.triu_indices(n, 1)
    q = E.q
    d, *_ = distance_kernel(E.centers[i], tuple(x[i] for x in q), E.centers[j], tuple(x[j] for x in q))
    out[i, j] = d
    out[j, i] = d
    return out


def distance_matrix(e1, e2) -> np.ndarray:
    """``(len(e1), len(e2))`` matrix of exact minimum distances (fast kernel)."""
    A = as_ellipse_array(e1, "e1")
    B = as_ellipse_array(e2, "e2")
    i, j = np.meshgrid(np.arange(len(A)), np.arange(len(B)), indexing="ij")
    i = i.ravel()
    j = j.ravel()
    qa, qb = A.q, B.q
    d, *_ = distance_kernel(A.centers[i], tuple(x[i] for x in qa), B.centers[j], tuple(x[j] for x in qb))
    return d.reshape(len(A), len(B))


def min_distance(e1: Ellipse, e2: Ellipse, method: str = "fast", **options) -> DistanceResult:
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
    """``min_distance(e1, e2, method="fast")``: the exact scalar kernel (no options)."""
    _check_ellipses(e1, e2)
    if options:
        raise ValidationError("options", sorted(options), "method 'fast' takes no options")
    d, p1, p2, ov, nrm = distance_scalar(
        e1.center.tolist(), shape_components_scalar(e1), e2.center.tolist(), shape_components_scalar(e2)
    )
    return DistanceResult(float(d), np.array(p1), np.array(p2), bool(ov), "fast", {"normal": np.array(nrm)})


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
    (Perram & Wertheim, J. Comput. Phys. 58, 1985), and in 2-D a ratio of a
    cubic and a quadratic, maximised here by safeguarded Newton to machine
    precision.  The contact point is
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
        ellipses give ``F = 0``.
    """
    scalar = isinstance(e1, Ellipse) and isinstance(e2, Ellipse)
    A, B = broadcast_pair(e1, e2)
    c1, c2 = A.centers, B.centers
    (a11, a12, a22), (b11, b12, b22) = A.q, B.q
    rx = c2[:, 0] - c1[:, 0]
    ry = c2[:, 1] - c1[:, 1]
    same = (rx == 0) & (ry == 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        lam, F, wx, wy = contact_kernel(rx, ry, a11, a12, a22, b11, b12, b22)
        F = np.where(same, 0.0, F)
        px = c1[:, 0] + (1 - lam) * (a11 * wx + a12 * wy)
        py = c1[:, 1] + (1 - lam) * (a12 * wx + a22 * wy)
        nn = np.hypot(wx, wy)
        normal = np.stack([np.where(same, 1.0, wx / nn), np.where(same, 0.0, wy / nn)], -1)
    point = np.stack([np.where(same, c1[:, 0], px), np.where(same, c1[:, 1], py)], -1)
    if scalar:
        return ContactResult(float(F[0]), float(lam[0]), point[0], normal[0])
    return ContactResult(F, lam, point, normal)


def _max_level_on(e_outer: Ellipse, e_inner: Ellipse) -> float:
    r"""Global maximum of the level :math:`(x-c_o)^\top Q_o^{-1}(x-c_o)` over :math:`x \in E_{in}`.

    With :math:`x = c_{in} + L u`, :math:`\|u\| \le 1`, :math:`L = R_{in}
    \mathrm{diag}(a_{in}, b_{in})`, the level is :math:`\|M u + w\|^2`
    with :math:`M = Q_o^{-1/2} L`, :math:`w = Q_o^{-1/2}(c_{in} - c_o)`: the
    maximum of a convex quadratic over the unit disc, a trust-region problem
    solved exactly by the secular equation.  With :math:`S = M^\top M =
    V\,\mathrm{diag}(s_1, s_2)V^\top` and :math:`\beta = V^\top M^\top w`, the
    maximiser is :math:`u = (\mu I - S)^{-1}\beta` for the unique root
    :math:`\mu > s_{\max}` of :math:`\sum_k \beta_k^2/(\mu - s_k)^2 = 1`
    (or the hard case :math:`\mu = s_{\max}`).
    """
    Ro = e_outer.rotation
    Ri = e_inner.rotation
    Qo_isqrt = Ro @ np.diag([1 / e_outer.a, 1 / e_outer.b]) @ Ro.T
    L = Ri @ np.diag([e_inner.a, e_inner.b])
    M = Qo_isqrt @ L
    w = Qo_isqrt @ (e_inner.center - e_outer.center)
    S = M.T @ M
    bvec = M.T @ w
    s, V = np.linalg.eigh(S)  # ascending
    beta = V.T @ bvec
    smax = s[-1]
    ww = float(w @ w)

    def value(u):
        return float(u @ S @ u + 2 * bvec @ u + ww)

    bnorm = float(np.hypot(*beta))
    scale = max(smax, bnorm, 1e-300)
    if abs(beta[-1]) <= 1e-14 * scale:
        # hard case candidates: mu = smax, u = sum over k with s_k < smax
        best = -np.inf
        cands = []
        if s[0] < smax - 1e-14 * scale:
            u0 = beta[0] / (smax - s[0])
            if u0 * u0 <= 1.0:
                r = math.sqrt(1.0 - u0 * u0)
                for sign in (1.0, -1.0):
                    cands.append(V @ np.array([u0, sign * r]))
        for t in np.linspace(0, 2 * np.pi, 9)[:-1]:
            cands.append(np.array([math.cos(t), math.sin(t)]))
        # also solve the secular equation in case beta[-1] is merely tiny
        for u in cands:
            best = max(best, value(u))
        if abs(beta[-1]) == 0.0:
            return best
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
    val = value(u)
    if abs(beta[-1]) <= 1e-14 * scale:
        val = max(val, best)
    return val


def relation(e1: Ellipse, e2: Ellipse, *, tol: float = 1e-12) -> str:
    r"""Exact relative position of two closed ellipses (the cases of thesis Section 5.4).

    Returns
    -------
    str
        ``"disjoint"`` (minimum distance > 0), ``"contains"`` (``e1``
        contains ``e2``), ``"inside"`` (``e1`` lies inside ``e2``) or
        ``"intersecting"`` (they overlap or touch and neither contains the
        other).  Identical ellipses are reported as ``"contains"``.

    Notes
    -----
    Distance by the exact kernel; containment :math:`E_2 \subseteq E_1` iff
    :math:`\max_{x\in E_2} (x-c_1)^\top Q_1^{-1}(x-c_1) \le 1`, a trust-region
    problem solved exactly (see :func:`_max_level_on`).  ``tol`` is a
    relative tolerance on that level, so that containment with boundary
    contact is recognised despite round-off.

    Thesis note: Section 5.4 decides the four cases from the real solutions of
    the quartic system (5.40) and from signs of the quadratic form at boundary
    points; that test needs a polynomial root finder and a sign check "for all
    points".  Distances and the trust-region maximum decide the same four
    cases exactly.
    """
    for name, e in (("e1", e1), ("e2", e2)):
        if not isinstance(e, Ellipse):
            raise ValidationError(name, e, "must be an Ellipse")
    tol = as_float("tol", tol, nonnegative=True)
    res = distances(e1, e2)
    if not res.overlap[0]:
        return "disjoint"
    if _max_level_on(e1, e2) <= 1.0 + tol:
        return "contains"
    if _max_level_on(e2, e1) <= 1.0 + tol:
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

    .. math::

        \min_{s,\,u,\,v}\ s \quad\text{s.t.}\quad
        \|(c_1 - c_2) + u - v\| \le \|c_1 - c_2\| + s,\quad
        \|A_1 u\| \le 1,\quad \|A_2 v\| \le 1,

    with :math:`A_i = Q_i^{-1/2}`, the closest points :math:`x = c_1 + u`,
    :math:`y = c_2 + v` and the distance :math:`\|c_1 - c_2\| + s^*`.  This
    is the convex program :math:`\min \|x - y\|^2,\ x\in E_1,\ y\in E_2`
    with three equivalent rewritings that matter numerically: the objective
    is the norm rather than its square (same minimiser; the value stays
    accurate when it is tiny), the variables are centred on each ellipse,
    and the objective is the excess :math:`s` over the centre distance (a
    constant), so that the solver's gap tolerances stay meaningful for pairs
    1e4 apart.

    The problem is written once with cvxpy parameters :math:`A_1, A_2,
    c_1 - c_2, \|c_1 - c_2\|` (it is DPP).  For re-solving, the affine map
    from parameter values to the conic data that cvxpy compiles is read off
    once (by evaluating it at the zero and unit parameter vectors); each
    solve then only fills the data and calls clarabel directly through
    ``solver.update``.  ``backend="cvxpy"`` solves through ``Problem.solve``.

    The reported distance is certified from the primal-dual pair: the
    multiplier of the distance cone is the normal :math:`n` of the optimal
    separating line, and :math:`g(n) = n\cdot(c_2 - c_1) - h_1(n) - h_2(n)`
    is a lower bound accurate to second order in the error of :math:`n`;
    the primal points scaled into the ellipses give an upper bound.  Both
    bounds are in ``info``.

    Parameters
    ----------
    tol : float
        clarabel's ``tol_gap_abs``, ``tol_gap_rel`` and ``tol_feas``
        (default 1e-10).
    backend : {"compiled", "cvxpy"}
    max_iter : int
        clarabel's iteration limit (default 200).
    retries : int
        When clarabel does not report ``Solved`` (it can stall with
        ``AlmostSolved``, ``InsufficientProgress`` or ``NumericalError`` on
        nearly touching or far-apart pairs), the same program is re-solved
        through the other backend, then with the tolerance relaxed tenfold,
        up to ``retries`` times.  ``Solved`` is accepted; ``AlmostSolved`` only
        when the certificate brackets the distance to within
        ``max(1e-9, 10 tol) (1 + size)`` (``info["certified_gap"]``).  The
        tolerance used is ``info["tol"]``.

    Raises
    ------
    SolverError
        When no attempt is accepted; carries the last status.
    """

    def __init__(self, tol: float = 1e-10, backend: str = "compiled", retries: int = 2, max_iter: int = 200):
        import cvxpy as cp

        self.tol = as_float("tol", tol, positive=True)
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise ValidationError("max_iter", max_iter, "must be an integer >= 1")
        self.max_iter = max_iter
        self.backend = as_choice("backend", backend, ("compiled", "cvxpy"))
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValidationError("retries", retries, "must be an integer >= 0")
        self.retries = retries
        self._u = cp.Variable(2, name="u")
        self._v = cp.Variable(2, name="v")
        self._s = cp.Variable(name="s")
        self._A1 = cp.Parameter((2, 2), name="A1")
        self._A2 = cp.Parameter((2, 2), name="A2")
        self._d = cp.Parameter(2, name="c1_minus_c2")
        self._dn = cp.Parameter(name="center_distance")
        one = cp.Constant(1.0)
        self.problem = cp.Problem(
            cp.Minimize(self._s),
            [
                cp.SOC(self._dn + self._s, self._d + self._u - self._v),
                cp.SOC(one, self._A1 @ self._u),
                cp.SOC(one, self._A2 @ self._v),
            ],
        )
        assert self.problem.is_dcp(dpp=True)
        self._maps = None
        self._solvers: dict = {}

    # -- data ---------------------------------------------------------------
    @staticmethod
    def _param_vector(e1: Ellipse, e2: Ellipse) -> np.ndarray:
        d = e1.center - e2.center
        return np.concatenate(
            [_inv_sqrt(e1).ravel(order="F"), _inv_sqrt(e2).ravel(order="F"), d, [math.hypot(*d)]]
        )

    def _set_parameters(self, vec: np.ndarray) -> None:
        self._A1.value = vec[0:4].reshape(2, 2, order="F")
        self._A2.value = vec[4:8].reshape(2, 2, order="F")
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
            "u_col": var_cols[self._u.id],
            "v_col": var_cols[self._v.id],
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
        p = self._param_vector(e1, e2)
        other = "cvxpy" if self.backend == "compiled" else "compiled"
        attempts = []
        tol = self.tol
        for _ in range(self.retries + 1):
            for backend in (self.backend, other):
                status, sol = (self._solve_compiled if backend == "compiled" else self._solve_cvxpy)(p, tol)
                attempts.append(f"{backend}@{tol:g}:{status}")
                if sol is not None:
                    s, u, v, z, iters = sol
                    res = self._result(e1, e2, s + p[10], u, v, z, status, iters, tol, backend, attempts)
                    if status in ("Solved", "optimal"):
                        return res
                    # not Solved, but the certificate brackets the distance tightly
                    gap = res.info["upper"] - res.info["lower"]
                    size = max(e1.a, e1.b, e2.a, e2.b)
                    if gap <= max(1e-9, 10.0 * tol) * (1.0 + size):
                        res.info["certified_gap"] = gap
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
        u = x[M["u_col"] : M["u_col"] + 2].copy()
        v = x[M["v_col"] : M["v_col"] + 2].copy()
        z = np.asarray(sol.z)[1:3].copy()  # vector part of the distance cone's multiplier
        return status, (float(x[M["s_col"]]), u, v, z, int(sol.iterations))

    def _solve_cvxpy(self, p, tol):
        import warnings

        import cvxpy as cp

        self._set_parameters(p)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(
                    solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, max_iter=self.max_iter
                )
        except cp.error.SolverError:
            return "SolverError", None
        status = self.problem.status
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return status, None
        z = np.asarray(self.problem.constraints[0].dual_value[1], dtype=float).ravel()
        return status, (float(self._s.value), np.asarray(self._u.value).copy(), np.asarray(self._v.value).copy(), z, None)

    @staticmethod
    def _result(e1, e2, t, u, v, z, status, iterations, tol, backend, attempts):
        x = e1.center + u / max(1.0, float(e1.level(e1.center + u))) ** 0.5
        y = e2.center + v / max(1.0, float(e2.level(e2.center + v))) ** 0.5
        upper = float(np.linalg.norm(x - y))
        r = e2.center - e1.center
        Q1, Q2 = e1.shape_matrix, e2.shape_matrix
        lower = 0.0
        # two candidate normals: the dual multiplier (accurate when the pair
        # nearly touches) and the direction between the primal points
        # (accurate when the pair is far apart); any unit n gives a valid
        # lower bound, so the larger one is kept.
        for w in (z, y - x):
            wn = float(np.hypot(*w))
            if wn > 0.0:
                n = w / wn
                if n @ r < 0:
                    n = -n
                g = float(n @ r - np.sqrt(n @ Q1 @ n) - np.sqrt(n @ Q2 @ n))
                lower = max(lower, g)
        info = {
            "status": status,
            "iterations": iterations,
            "objective": t,
            "lower": lower,
            "upper": upper,
            "tol": tol,
            "backend": backend,
            "attempts": attempts,
        }
        return DistanceResult(lower, x, y, bool(lower <= 0.0), "qp", info)


def _inv_sqrt(e: Ellipse) -> np.ndarray:
    R = e.rotation
    return R @ np.diag([1.0 / e.a, 1.0 / e.b]) @ R.T
