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

from ._validate import as_choice, as_float
from .errors import SolverError, ValidationError
from .geometry import Ellipse, EllipseArray, as_ellipse_array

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

_CHUNK = 16384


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
# Raw vectorised kernels (arrays of equal length, no validation)
# ---------------------------------------------------------------------------

def _pw_coefficients(rx, ry, a11, a12, a22, b11, b12, b22):
    r"""Polynomial coefficients of the Perram-Wertheim function in 2-D.

    With :math:`M(\lambda) = Q_1 + \lambda (Q_2 - Q_1)`,
    :math:`\det M = A_0 + A_1\lambda + A_2\lambda^2` and
    :math:`r^\top \mathrm{adj}(M)\, r = B_0 + B_1\lambda`, so that
    :math:`f(\lambda) = \lambda(1-\lambda)(B_0 + B_1\lambda)/\det M(\lambda)`.
    """
    d11 = b11 - a11
    d12 = b12 - a12
    d22 = b22 - a22
    A0 = a11 * a22 - a12 * a12
    A1 = a11 * d22 + d11 * a22 - 2.0 * a12 * d12
    A2 = d11 * d22 - d12 * d12
    rxx = rx * rx
    rxy = rx * ry
    ryy = ry * ry
    B0 = a22 * rxx - 2.0 * a12 * rxy + a11 * ryy
    B1 = d22 * rxx - 2.0 * d12 * rxy + d11 * ryy
    # start: exact for circles, s1 / (s1 + s2) with s_i the support radius along r
    s1 = np.sqrt(a11 * rxx + 2.0 * a12 * rxy + a22 * ryy)
    s2 = np.sqrt(b11 * rxx + 2.0 * b12 * rxy + b22 * ryy)
    tot = s1 + s2
    lam0 = np.where(tot > 0, s1 / np.where(tot > 0, tot, 1.0), 0.5)
    return (A0, A1, A2, B0, B1), (d11, d12, d22), lam0


def _pw_newton(coef, lam, lo, hi, iters: int):
    r"""Safeguarded Newton on :math:`f'(\lambda)` inside the bracket ``[lo, hi]``.

    :math:`f` is concave on [0, 1] with :math:`f'(0) > 0 > f'(1)` for
    :math:`r \ne 0`; a Newton step that leaves the bracket (or meets a
    non-negative curvature) is replaced by bisection.
    """
    A0, A1, A2, B0, B1 = coef
    prev = lam
    done = np.zeros(lam.shape, dtype=bool)
    for _ in range(iters):
        N = lam * (1.0 - lam) * (B0 + B1 * lam)
        N1 = B0 + 2.0 * (B1 - B0) * lam - 3.0 * B1 * lam * lam
        N2 = 2.0 * (B1 - B0) - 6.0 * B1 * lam
        D = A0 + (A1 + A2 * lam) * lam
        D1 = A1 + 2.0 * A2 * lam
        num1 = N1 * D - N * D1
        f2 = (N2 * D - 2.0 * A2 * N) * D - 2.0 * D1 * num1  # f'' * D^3
        pos = num1 > 0
        lo = np.where(pos, lam, lo)
        hi = np.where(pos, hi, lam)
        step = lam - num1 * D / np.where(f2 < 0, f2, -1.0)
        ok = (f2 < 0) & (step >= lo) & (step <= hi)
        lam = np.where(ok, step, 0.5 * (lo + hi))
        done = np.abs(lam - prev) <= 1e-15
        if np.all(done):
            break
        prev = lam
    return lam, lo, hi, done


def _pw_point(rx, ry, a11, a12, a22, dq, lam, coef):
    """Contact value, normal ``w = M^{-1} r`` and scale factors at ``lam``."""
    A0, A1, A2, B0, B1 = coef
    d11, d12, d22 = dq
    D = A0 + (A1 + A2 * lam) * lam
    F = lam * (1.0 - lam) * (B0 + B1 * lam) / D
    m11 = a11 + lam * d11
    m12 = a12 + lam * d12
    m22 = a22 + lam * d22
    wx = (m22 * rx - m12 * ry) / D
    wy = (-m12 * rx + m11 * ry) / D
    return F, wx, wy


def _pw_kernel(rx, ry, a11, a12, a22, b11, b12, b22, iters: int = 60):
    r"""Maximise the Perram-Wertheim function; returns ``(lam, F, wx, wy)``.

    ``w = M(\lambda^*)^{-1} r`` is normal to both scaled ellipses at the
    contact point :math:`c_1 + (1-\lambda^*) Q_1 w`.
    """
    coef, dq, lam = _pw_coefficients(rx, ry, a11, a12, a22, b11, b12, b22)
    lam, _, _, _ = _pw_newton(coef, lam, np.zeros_like(lam), np.ones_like(lam), iters)
    F, wx, wy = _pw_point(rx, ry, a11, a12, a22, dq, lam, coef)
    return lam, F, wx, wy


def _dual_terms(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, ta, tb):
    r"""Value and first two angular derivatives of the dual function.

    For :math:`n = (\cos\theta, \sin\theta)`, :math:`t = n'`,
    :math:`q = n^\top Q n`, :math:`p = t^\top Q n`, :math:`h = \sqrt q`:
    :math:`h' = p/h`, :math:`h'' = (t^\top Q t - q)/h - p^2/h^3` with
    :math:`t^\top Q t = \mathrm{tr}\,Q - q`, and
    :math:`g = n\cdot r - h_1 - h_2`, :math:`g' = t\cdot r - h_1' - h_2'`,
    :math:`g'' = -n\cdot r - h_1'' - h_2''`.
    """
    ax = a11 * nx + a12 * ny
    ay = a12 * nx + a22 * ny
    qa = nx * ax + ny * ay
    ha = np.sqrt(qa)
    pa = nx * ay - ny * ax
    bx = b11 * nx + b12 * ny
    by = b12 * nx + b22 * ny
    qb = nx * bx + ny * by
    hb = np.sqrt(qb)
    pb = nx * by - ny * bx
    nr = nx * rx + ny * ry
    pa_h = pa / ha
    pb_h = pb / hb
    g = nr - ha - hb
    g1 = (nx * ry - ny * rx) - pa_h - pb_h
    g2 = (pa_h * pa_h - ta + 2.0 * qa) / ha + (pb_h * pb_h - tb + 2.0 * qb) / hb - nr
    return g, g1, g2


def _dual_ascent(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, max_iter: int = 80, handoff: int = 0):
    r"""Safeguarded Newton ascent of the dual :math:`g` from unit directions.

    The direction is updated as ``n <- normalise(n + s t)``, which matches a
    rotation by ``s`` to second order, so the Newton step
    :math:`s = -g'/g''` keeps quadratic convergence.  A candidate that does
    not increase :math:`g` is rejected and the step halved (the line search
    is folded into the iteration, so every iteration costs one evaluation).
    Entries that have converged are compacted away; once no more than
    ``handoff`` entries remain active, the iteration stops and flags them
    (numpy's per-call overhead would dominate their last iterations; the
    caller finishes them with the scalar kernel).

    Returns the final unit directions, the dual values there and the
    boolean mask of entries handed off unfinished.
    """
    nx = np.array(nx, dtype=float)
    ny = np.array(ny, dtype=float)
    ta = a11 + a22
    tb = b11 + b22
    scale = np.abs(rx) + np.abs(ry) + np.sqrt(ta) + np.sqrt(tb)
    g, g1, g2 = _dual_terms(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, ta, tb)
    out_x, out_y, out_g = nx, ny, g.copy()
    idx = np.arange(nx.shape[0])
    shrink = np.ones_like(nx)
    pending = np.zeros(nx.shape[0], dtype=bool)
    # current working arrays (compacted as entries converge)
    w = [rx, ry, a11, a12, a22, b11, b12, b22, ta, tb, scale]
    for _ in range(max_iter):
        s = np.where(g2 < 0, -g1 / np.where(g2 < 0, g2, -1.0), np.copysign(0.25, g1))
        s = np.clip(s, -0.5, 0.5) * shrink
        # a Newton step below 1e-12 rad leaves an error of order 1e-24 in g;
        # a step halved twenty times means round-off has been reached
        active = (np.abs(s) > 1e-12) & (np.abs(g1) > 1e-15 * w[10]) & (shrink > 1e-6)
        n_act = int(np.count_nonzero(active))
        if n_act == 0:
            break
        if n_act <= handoff:
            pending[idx[active]] = True
            break
        if n_act < 0.5 * active.shape[0]:
            out_x[idx] = nx
            out_y[idx] = ny
            out_g[idx] = g
            keep = np.nonzero(active)[0]
            idx = idx[keep]
            nx, ny, g, g1, g2, s, shrink = (v[keep] for v in (nx, ny, g, g1, g2, s, shrink))
            w = [v[keep] for v in w]
            active = np.ones(keep.shape[0], dtype=bool)
        cx = nx - s * ny
        cy = ny + s * nx
        inv = 1.0 / np.sqrt(cx * cx + cy * cy)
        cx *= inv
        cy *= inv
        gc, g1c, g2c = _dual_terms(cx, cy, *w[:10])
        acc = (gc >= g - 4e-16 * w[10]) & active
        nx = np.where(acc, cx, nx)
        ny = np.where(acc, cy, ny)
        g = np.where(acc, gc, g)
        g1 = np.where(acc, g1c, g1)
        g2 = np.where(acc, g2c, g2)
        shrink = np.where(acc, 1.0, 0.5 * shrink)
    else:
        if idx.size:
            pending[idx[active]] = True
    out_x[idx] = nx
    out_y[idx] = ny
    out_g[idx] = g
    return out_x, out_y, out_g, pending


def _distance_kernel(c1, q1, c2, q2):
    """Exact minimum distance for equal-length arrays (no validation).

    Parameters are centres ``(n, 2)`` and shape components ``(q11, q12,
    q22)`` each ``(n,)``.  Returns ``distance, p1, p2, overlap, normal``.
    """
    n = c1.shape[0]
    dist = np.empty(n)
    p1 = np.empty((n, 2))
    p2 = np.empty((n, 2))
    ov = np.empty(n, dtype=bool)
    nrm = np.empty((n, 2))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for s in range(0, n, _CHUNK):
            e = min(n, s + _CHUNK)
            sl = slice(s, e)
            out = _distance_chunk(c1[sl], [q[sl] for q in q1], c2[sl], [q[sl] for q in q2])
            dist[sl], p1[sl], p2[sl], ov[sl], nrm[sl] = out
    return dist, p1, p2, ov, nrm


def _distance_chunk(c1, q1, c2, q2):
    r"""One cache-sized chunk of :func:`_distance_kernel`.

    1. A few Newton steps on the contact function give :math:`\lambda` and
       the normal :math:`w = M(\lambda)^{-1} r`.  For *any* :math:`\lambda`,
       the point :math:`x(\lambda) = c_1 + (1-\lambda) Q_1 w = c_2 - \lambda
       Q_2 w` lies on :math:`E_1` scaled by
       :math:`\mu_1 = (1-\lambda)\sqrt{w^\top Q_1 w}` and on :math:`E_2`
       scaled by :math:`\mu_2 = \lambda\sqrt{w^\top Q_2 w}`, and the line
       through it with normal :math:`w` is tangent to both and separates
       them.  So :math:`\min(\mu_1, \mu_2) > 1` certifies that :math:`w`
       strictly separates :math:`E_1` and :math:`E_2` (it lies in the arc
       where the dual is positive and unimodal), and
       :math:`\max(\mu_1, \mu_2) \le 1` certifies overlap
       (:math:`x(\lambda)` lies in both).
    2. Pairs certified neither way (nearly touching) get the contact
       function maximised to machine precision, where
       :math:`\mu_1 = \mu_2 = \sqrt F`.
    3. The dual ascent from :math:`w` gives the distance and closest points.
    """
    a11, a12, a22 = q1
    b11, b12, b22 = q2
    rx = c2[:, 0] - c1[:, 0]
    ry = c2[:, 1] - c1[:, 1]
    m = rx.shape[0]
    if m <= _SCALAR_BELOW:
        return _scalar_rows(np.arange(m), c1, q1, c2, q2, (np.zeros(m), np.empty((m, 2)), np.empty((m, 2)),
                                                          np.zeros(m, dtype=bool), np.empty((m, 2))))
    coef, dq, lam = _pw_coefficients(rx, ry, a11, a12, a22, b11, b12, b22)
    lo = np.zeros(m)
    hi = np.ones(m)
    lam, lo, hi, _ = _pw_newton(coef, lam, lo, hi, 3)
    F, wx, wy = _pw_point(rx, ry, a11, a12, a22, dq, lam, coef)
    mu1 = (1.0 - lam) ** 2 * (a11 * wx * wx + 2.0 * a12 * wx * wy + a22 * wy * wy)
    mu2 = lam * lam * (b11 * wx * wx + 2.0 * b12 * wx * wy + b22 * wy * wy)
    sep = (mu1 > 1.0) & (mu2 > 1.0)
    # both scale factors <= 1: the contact point lies in both ellipses
    overlap = (mu1 <= 1.0) & (mu2 <= 1.0)
    unsure = np.nonzero(~(sep | overlap))[0]
    scalar = np.zeros(m, dtype=bool)
    if unsure.size:
        cu = tuple(c[unsure] for c in coef)
        lu, _, _, conv = _pw_newton(cu, lam[unsure], lo[unsure], hi[unsure], 12)
        # the slow tail of the contact function is finished by the scalar kernel
        scalar[unsure[~conv]] = True
        Fu, wxu, wyu = _pw_point(
            rx[unsure], ry[unsure], a11[unsure], a12[unsure], a22[unsure],
            tuple(d[unsure] for d in dq), lu, cu,
        )
        same = (rx[unsure] == 0) & (ry[unsure] == 0)
        Fu = np.where(same, 0.0, Fu)
        lam[unsure], F[unsure], wx[unsure], wy[unsure] = lu, Fu, wxu, wyu
        # borderline contact values (F within 1e-8 of 1) still go through the
        # dual ascent, which then decides; clear overlaps stop here
        overlap[unsure] = Fu <= 1.0 - 1e-8
    overlap &= ~scalar
    dist = np.zeros(m)
    p1 = np.empty((m, 2))
    p2 = np.empty((m, 2))
    nn = np.sqrt(wx * wx + wy * wy)
    normal = np.empty((m, 2))
    normal[:, 0] = np.where(nn > 0, wx / np.where(nn > 0, nn, 1.0), 1.0)
    normal[:, 1] = np.where(nn > 0, wy / np.where(nn > 0, nn, 1.0), 0.0)

    io = np.nonzero(overlap)[0]
    if io.size:
        # the contact point c1 + (1 - lam) Q1 w lies in both ellipses
        l1 = 1.0 - lam[io]
        px = c1[io, 0] + l1 * (a11[io] * wx[io] + a12[io] * wy[io])
        py = c1[io, 1] + l1 * (a12[io] * wx[io] + a22[io] * wy[io])
        same = (rx[io] == 0) & (ry[io] == 0)
        px = np.where(same, c1[io, 0], px)
        py = np.where(same, c1[io, 1], py)
        p1[io, 0] = p2[io, 0] = px
        p1[io, 1] = p2[io, 1] = py

    idj = np.nonzero(~overlap & ~scalar)[0]
    if idj.size:
        sub1 = (a11[idj], a12[idj], a22[idj])
        sub2 = (b11[idj], b12[idj], b22[idj])
        vx, vy, g, pend = _dual_ascent(
            normal[idj, 0], normal[idj, 1], rx[idj], ry[idj], *sub1, *sub2, max_iter=40, handoff=_HANDOFF
        )
        scalar[idj[pend]] = True
        qax = sub1[0] * vx + sub1[1] * vy
        qay = sub1[1] * vx + sub1[2] * vy
        ha = np.sqrt(vx * qax + vy * qay)
        qbx = sub2[0] * vx + sub2[1] * vy
        qby = sub2[1] * vx + sub2[2] * vy
        hb = np.sqrt(vx * qbx + vy * qby)
        p1[idj, 0] = c1[idj, 0] + qax / ha
        p1[idj, 1] = c1[idj, 1] + qay / ha
        p2[idj, 0] = c2[idj, 0] - qbx / hb
        p2[idj, 1] = c2[idj, 1] - qby / hb
        normal[idj, 0] = vx
        normal[idj, 1] = vy
        touching = ~(g > 0.0)  # round-off at contact: call it contact
        dist[idj] = np.where(touching, 0.0, g)
        if np.any(touching):
            j = idj[touching]
            mid = 0.5 * (p1[j] + p2[j])
            p1[j] = mid
            p2[j] = mid
            overlap[j] = True
    out = (dist, p1, p2, overlap, normal)
    if np.any(scalar):
        _scalar_rows(np.nonzero(scalar)[0], c1, q1, c2, q2, out)
    return out


#: batches at most this long go through the scalar kernel (numpy's per-call
#: overhead dominates below it)
_SCALAR_BELOW = 32
#: the dual ascent hands its last few unfinished entries to the scalar kernel
_HANDOFF = 4


def _scalar_rows(rows, c1, q1, c2, q2, out):
    """Fill ``out = (dist, p1, p2, overlap, normal)`` at ``rows`` with :func:`_distance_scalar`."""
    dist, p1, p2, overlap, normal = out
    for k in rows.tolist():
        d, a, b, ov, nrm = _distance_scalar(
            (float(c1[k, 0]), float(c1[k, 1])), (float(q1[0][k]), float(q1[1][k]), float(q1[2][k])),
            (float(c2[k, 0]), float(c2[k, 1])), (float(q2[0][k]), float(q2[1][k]), float(q2[2][k])),
        )
        dist[k] = d
        p1[k] = a
        p2[k] = b
        overlap[k] = ov
        normal[k] = nrm
    return out


def _distance_scalar(c1, q1, c2, q2):
    """The kernel of :func:`_distance_chunk` for one pair, in Python floats.

    The same algorithm (contact-function start, safeguarded Newton ascent of
    the dual), written for scalars because numpy's per-call overhead
    dominates a single pair.  Returns ``(distance, p1, p2, overlap, normal)``.
    """
    a11, a12, a22 = q1
    b11, b12, b22 = q2
    x1, y1 = c1
    rx, ry = c2[0] - x1, c2[1] - y1
    if rx == 0.0 and ry == 0.0:
        return 0.0, (x1, y1), (x1, y1), True, (1.0, 0.0)
    d11, d12, d22 = b11 - a11, b12 - a12, b22 - a22
    A0 = a11 * a22 - a12 * a12
    A1 = a11 * d22 + d11 * a22 - 2.0 * a12 * d12
    A2 = d11 * d22 - d12 * d12
    B0 = a22 * rx * rx - 2.0 * a12 * rx * ry + a11 * ry * ry
    B1 = d22 * rx * rx - 2.0 * d12 * rx * ry + d11 * ry * ry
    s1 = math.sqrt(a11 * rx * rx + 2 * a12 * rx * ry + a22 * ry * ry)
    s2 = math.sqrt(b11 * rx * rx + 2 * b12 * rx * ry + b22 * ry * ry)
    if not s1 + s2 > 0.0:
        # centre offset so small that its square underflows: as concentric
        # (the vectorised kernel also reports these pairs as overlapping)
        return 0.0, (x1, y1), (x1, y1), True, (1.0, 0.0)
    lam = s1 / (s1 + s2)
    lo, hi = 0.0, 1.0
    for _ in range(40):
        N = lam * (1.0 - lam) * (B0 + B1 * lam)
        N1 = B0 + 2.0 * (B1 - B0) * lam - 3.0 * B1 * lam * lam
        N2 = 2.0 * (B1 - B0) - 6.0 * B1 * lam
        D = A0 + (A1 + A2 * lam) * lam
        D1 = A1 + 2.0 * A2 * lam
        num1 = N1 * D - N * D1
        f1 = num1 / (D * D)
        f2 = (N2 * D - N * 2.0 * A2) / (D * D) - 2.0 * D1 * num1 / (D * D * D)
        if f1 > 0:
            lo = lam
        else:
            hi = lam
        step = lam - f1 / f2 if f2 < 0 else -1.0
        new = step if lo <= step <= hi else 0.5 * (lo + hi)
        if abs(new - lam) <= 1e-15:
            lam = new
            break
        lam = new
    D = A0 + (A1 + A2 * lam) * lam
    F = lam * (1.0 - lam) * (B0 + B1 * lam) / D
    m11, m12, m22 = a11 + lam * d11, a12 + lam * d12, a22 + lam * d22
    nx, ny = m22 * rx - m12 * ry, -m12 * rx + m11 * ry
    if F <= 1.0 - 1e-8:
        wx, wy = nx / D, ny / D
        px = x1 + (1 - lam) * (a11 * wx + a12 * wy)
        py = y1 + (1 - lam) * (a12 * wx + a22 * wy)
        nn = math.hypot(nx, ny)
        return 0.0, (px, py), (px, py), True, (nx / nn, ny / nn)
    nn = math.hypot(nx, ny)
    nx, ny = nx / nn, ny / nn

    def value(nx, ny):
        return (nx * rx + ny * ry
                - math.sqrt(a11 * nx * nx + 2.0 * a12 * nx * ny + a22 * ny * ny)
                - math.sqrt(b11 * nx * nx + 2.0 * b12 * nx * ny + b22 * ny * ny))

    scale = abs(rx) + abs(ry) + math.sqrt(a11 + a22) + math.sqrt(b11 + b22)
    for _ in range(60):
        ax, ay = a11 * nx + a12 * ny, a12 * nx + a22 * ny
        qa = nx * ax + ny * ay
        ha = math.sqrt(qa)
        pa = nx * ay - ny * ax
        bx, by = b11 * nx + b12 * ny, b12 * nx + b22 * ny
        qb = nx * bx + ny * by
        hb = math.sqrt(qb)
        pb = nx * by - ny * bx
        nr = nx * rx + ny * ry
        g = nr - ha - hb
        g1 = nx * ry - ny * rx - pa / ha - pb / hb
        g2 = (-nr - (a11 + a22 - 2.0 * qa) / ha + pa * pa / (ha * qa)
              - (b11 + b22 - 2.0 * qb) / hb + pb * pb / (hb * qb))
        st = -g1 / g2 if g2 < 0 else math.copysign(0.25, g1)
        st = max(-0.5, min(0.5, st))
        # the convergence tests of the vectorised ascent (_dual_ascent)
        if abs(st) <= 1e-12 or abs(g1) <= 1e-15 * scale:
            break
        tx, ty = -ny, nx
        accepted = False
        for _k in range(20):
            cx, cy = nx + st * tx, ny + st * ty
            cn = math.hypot(cx, cy)
            cx, cy = cx / cn, cy / cn
            if value(cx, cy) >= g - 4e-16 * scale:
                accepted = True
                break
            st *= 0.5
            if abs(st) <= 1e-12:
                break
        if not accepted:
            break
        nx, ny = cx, cy
    ax, ay = a11 * nx + a12 * ny, a12 * nx + a22 * ny
    ha = math.sqrt(nx * ax + ny * ay)
    bx, by = b11 * nx + b12 * ny, b12 * nx + b22 * ny
    hb = math.sqrt(nx * bx + ny * by)
    g = nx * rx + ny * ry - ha - hb
    p1 = (x1 + ax / ha, y1 + ay / ha)
    p2 = (c2[0] - bx / hb, c2[1] - by / hb)
    if g <= 0.0:
        mid = (0.5 * (p1[0] + p2[0]), 0.5 * (p1[1] + p2[1]))
        return 0.0, mid, mid, True, (nx, ny)
    return g, p1, p2, False, (nx, ny)


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

def shape_components_scalar(e: Ellipse) -> tuple[float, float, float]:
    """``(q11, q12, q22)`` of one ellipse as Python floats."""
    c, sn = math.cos(e.heading), math.sin(e.heading)
    a2, b2 = e.a * e.a, e.b * e.b
    return a2 * c * c + b2 * sn * sn, (a2 - b2) * c * sn, a2 * sn * sn + b2 * c * c


def _pair_arrays(e1, e2):
    """Broadcast two Ellipse/EllipseArray arguments to equal-length arrays."""
    A = as_ellipse_array(e1, "e1")
    B = as_ellipse_array(e2, "e2")
    if len(A) != len(B):
        if len(A) == 1:
            A = EllipseArray(np.repeat(A.centers, len(B), 0), A.a[0], A.b[0], A.headings[0])
        elif len(B) == 1:
            B = EllipseArray(np.repeat(B.centers, len(A), 0), B.a[0], B.b[0], B.headings[0])
        else:
            raise ValidationError("e2", f"<{len(B)} ellipses>", f"must have the same length as e1 ({len(A)}) or length 1")
    return A, B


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
    A, B = _pair_arrays(e1, e2)
    dist, p1, p2, ov, nrm = _distance_kernel(A.centers, A.q, B.centers, B.q)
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
    d, *_ = _distance_kernel(E.centers[i], tuple(x[i] for x in q), E.centers[j], tuple(x[j] for x in q))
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
    d, *_ = _distance_kernel(A.centers[i], tuple(x[i] for x in qa), B.centers[j], tuple(x[j] for x in qb))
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
    for name, e in (("e1", e1), ("e2", e2)):
        if not isinstance(e, Ellipse):
            raise ValidationError(name, e, "must be an Ellipse")
    method = as_choice("method", method, ("fast", "qp", "search"))
    if method == "fast":
        if options:
            raise ValidationError("options", sorted(options), "method 'fast' takes no options")
        d, p1, p2, ov, nrm = _distance_scalar(
            e1.center.tolist(), shape_components_scalar(e1), e2.center.tolist(), shape_components_scalar(e2)
        )
        return DistanceResult(float(d), np.array(p1), np.array(p2), bool(ov), "fast", {"normal": np.array(nrm)})
    if method == "qp":
        tol = options.pop("tol", None)
        if options:
            raise ValidationError("options", sorted(options), "method 'qp' takes only 'tol'")
        return _default_qp(tol).solve(e1, e2)
    from .thesis.search import search_min_distance

    return search_min_distance(e1, e2, **options)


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
    A, B = _pair_arrays(e1, e2)
    c1, c2 = A.centers, B.centers
    (a11, a12, a22), (b11, b12, b22) = A.q, B.q
    rx = c2[:, 0] - c1[:, 0]
    ry = c2[:, 1] - c1[:, 1]
    same = (rx == 0) & (ry == 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        lam, F, wx, wy = _pw_kernel(rx, ry, a11, a12, a22, b11, b12, b22)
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
