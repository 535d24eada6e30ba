r"""Exact distance kernels between ellipses: raw arrays in, raw arrays out.

Shared low-level code of the package (public to its modules, private to
users: import from :mod:`optformation.separation` instead).  Functions here
do no validation.  An ellipse enters as its centre and its *factors*
``(a, b, cos phi, sin phi)`` (:attr:`optformation.geometry.EllipseArray.factors`):
every quantity is computed from the factored form, never from the entries
:math:`q = (q_{11}, q_{12}, q_{22})` of :math:`Q = R\,\mathrm{diag}(a^2, b^2)R^\top`,
because :math:`n^\top Q n` loses all accuracy to cancellation on thin
ellipses (its absolute error is :math:`\epsilon a^2`, so across a 1e6:1
ellipse the support function :math:`\sqrt{n^\top Q n} \approx b` is garbage).
Shape triples ``q`` are still accepted (converted by :func:`factors_from_q`,
with the accuracy that ``q`` carries).

Normalisation
-------------
Each pair is translated to the centre of its first ellipse and scaled by the
power of two :math:`2^{-e}` nearest above its extent
:math:`L = \max(|r_x|, |r_y|, \max(a_1, b_1), \max(a_2, b_2))`,
:math:`r = c_2 - c_1`.  Scaling by a power of two is exact, so the solve sees
the same geometry with every length in :math:`(0, 1]` and the largest near
1, whatever the input's magnitude (1e-300 or 1e300); lengths are scaled back
exactly at the end.

The sign and its certificates
-----------------------------
Quantities below are in normalised units; :math:`\epsilon = 2^{-52}`,
:math:`S = |r_x| + |r_y| + R_1 + R_2` with :math:`R_i = \max(a_i, b_i)`.

*Dual.*  :math:`d = \max(0, \max_{|n|=1} g(n))`,
:math:`g(n) = n\cdot r - h_1(n) - h_2(n)`,
:math:`h_i(n) = \sqrt{a_i^2 (n\cdot u_i)^2 + b_i^2 (n\cdot v_i)^2}`
(:math:`u_i, v_i` the axes).  Any unit :math:`n` with computed
:math:`g(n) > \tau = 16\epsilon S` is a *separating line* whose margin
survives every rounding of the evaluation and of the data (the rounding of
:math:`r` and of :math:`\cos\phi, \sin\phi`).  With
:math:`n = (\cos\theta, \sin\theta)`, :math:`\alpha = n\cdot u`,
:math:`\beta = n\cdot v`: :math:`h' = \alpha\beta(b^2 - a^2)/h` and
:math:`h + h'' = \rho = a^2 b^2/h^3` (the radius of curvature at the support
point), so :math:`g'' = -(g + \rho_1 + \rho_2)`: on the arc where
:math:`g > 0` the dual is strictly concave, and the Newton step
:math:`g'/(g + \rho_1 + \rho_2)` is computed without cancellation.

*Contact function* (Perram & Wertheim).  In 2-D, with :math:`\mu = 1-\lambda`,

.. math::

    f(\lambda) = \lambda\mu\,\frac{\mu P_1 + \lambda P_2}
    {\mu^2 D_1 + \lambda\mu C + \lambda^2 D_2},\quad
    P_i = r^\top \mathrm{adj}(Q_i) r = b_i^2 (r\cdot u_i)^2 + a_i^2 (r\cdot v_i)^2,\quad
    D_i = a_i^2 b_i^2,

    C = \mathrm{tr}(\mathrm{adj}(Q_1) Q_2)
      = b_1^2 (a_2^2 \cos^2\Delta + b_2^2 \sin^2\Delta) + a_1^2 (a_2^2 \sin^2\Delta + b_2^2 \cos^2\Delta),

:math:`\Delta = \phi_2 - \phi_1`: a ratio of sums of non-negative terms, so
that :math:`F = \max f` is computed to a few :math:`\epsilon` *relative*
accuracy at every aspect ratio.  :math:`\ln f` is concave; its derivative is
solved by safeguarded Newton.  The contact point of the scaled ellipses is
:math:`x = c_1 + \mu Q_1 w`, :math:`w = \mathrm{adj}(M) r/\det M`,
:math:`M = \mu Q_1 + \lambda Q_2`.  :math:`F < 1` overlap, :math:`F > 1`
disjoint; and since :math:`\sqrt F E_1` and :math:`\sqrt F E_2` touch,
:math:`d \le (\sqrt F - 1)(R_1 + R_2)`.

*Common point.*  A point :math:`x` whose computed levels
:math:`\ell_i(x) = ((x - c_i)\cdot u_i/a_i)^2 + ((x - c_i)\cdot v_i/b_i)^2`
satisfy :math:`\ell_i \le 1 - 2\delta_i/\min(a_i, b_i)`, with
:math:`\delta_i` a bound on the position error of the evaluation and of the
data, lies in both ellipses: it is an *overlap certificate*.

The kernel claims separation only with a separating line, overlap only with
a common point (or, on the slow path, a contact function below 1 by more than
the data's round-off); a pair certified neither way is *touching*: its
distance is at most ``resolution`` (from the contact function's upper
bound, a bracket of the dual maximum on its positive arc, or a *primal
bound* :math:`d \le d(x, E_1) + d(x, E_2)` at a candidate point :math:`x`,
each term from a point of the ellipse whose computed level proves it inside
-- the rounding charged as a distance, which keeps the bound tight across
thin ellipses), and it is reported as contact (distance 0, overlap) --
unless the pair is beyond double precision (:data:`RATIO_LIMIT`), which
raises.

Domain
------
Every finite input.  Let :math:`\rho = \max(L, |c|_\infty)/\min(a_1, b_1,
a_2, b_2)`, the ratio of the pair's extent (or of its coordinates) to its
thinnest semi-axis.  A pair whose gap exceeds the round-off of the
computation is answered exactly for any :math:`\rho` (a 1e6 x 1e-6 needle far
from a circle, unit circles at +-1e154, circles of radius 1e-27).  A pair
whose gap is within round-off is reported as touching when
:math:`\rho \le` :data:`RATIO_LIMIT` (then the round-off band is below
1e-2 of the thinnest semi-axis); beyond that its sign is not determined by
double precision -- its gap is below the round-off of its coordinates or of
its sizes -- and the kernel raises
:class:`~optformation.errors.ValidationError` naming the ratio.  For
:math:`\rho >` :data:`RATIO_LIMIT` the round-off of the coordinates,
:math:`8\epsilon |c|_\infty`, is part of every certificate's margin.
Distances beyond the float range are ``inf``.

The vectorised path (:func:`distance_kernel`) certifies almost every pair
with the centre line as a separating line and a Halley ascent of the dual
(:func:`distance_chunk`, :func:`dual_ascent`); the pairs the centre line does
not separate get the contact function (:func:`_contact_stage`: a certified
common point, or a separating contact normal and the ascent), all chunks'
leftovers together.  Pairs certified neither way (nearly touching, or where
the ascent stalls on an extreme aspect ratio) and pairs with
:math:`L/\min(a, b) > 10^{30}` go to the scalar path (:func:`pair_scalar`),
which maximises the contact function to machine precision, brackets the dual
maximum, and tries more certificates (chords along the axes for thin
ellipses, 64 more dual starts).  On ordinary pairs fewer than 0.1 % take it;
``benchmarks/bench_geometry.py`` prints the share on a hard set.

Compiled scalar kernel
----------------------
The scalar path is written in the subset of Python that numba compiles
(:data:`HAVE_NUMBA`; numba is a dependency of the package): one source, run
compiled when numba is installed and interpreted otherwise, with the same
steps and certificates (the results agree to the last few bits: ``hypot``
may differ by an ulp between the C library and Python).  Compiled, a pair
costs about a microsecond -- less than the vectorised path's per-pair cost
on the batch sizes the simulations use (numpy's per-call overhead dominates
batches of a few hundred pairs) -- so with numba every batch of at most
:data:`COMPILED_BELOW` pairs goes pair by pair through the compiled
:func:`pair_scalar` (:func:`_distance_rows`), and so do the vectorised
path's leftovers and :func:`distance_scalar`.  Without numba, batches of at
most :data:`SCALAR_BELOW` pairs take the interpreted scalar kernel and the
rest the vectorised path.  ``benchmarks/bench_geometry.py --small`` prints
the per-pair costs of the paths side by side.  The compiled functions are
cached on disk by numba (``cache=True``); the first call in a fresh
installation compiles them (a few seconds).

Examples
--------
>>> import numpy as np
>>> c1, c2 = np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]])
>>> circle = (np.array([1.0]), np.array([1.0]), np.array([1.0]), np.array([0.0]))
>>> d, p1, p2, overlap, normal = distance_kernel(c1, circle, c2, circle)
>>> float(d[0]), p1[0].tolist(), p2[0].tolist(), bool(overlap[0])
(1.0, [1.0, 0.0], [2.0, 0.0], False)

A pair of unit circles 1e300 apart is normalised exactly, then scaled back:

>>> P = normalise(np.array([[-1e300, 0.0]]), circle, np.array([[1e300, 0.0]]), circle)
>>> float(P.rx[0]) <= 1.0 < float(P.rx[0]) * 2, int(P.e[0])
(True, 998)

References
----------
.. [1] J. W. Perram and M. S. Wertheim, "Statistical mechanics of hard
   ellipsoids. I. Overlap algorithm and the contact function", J. Comput.
   Phys. 58 (1985) 409-416.
.. [2] S. Boyd and L. Vandenberghe, *Convex Optimization*, Cambridge
   University Press, 2004, Section 8.2 (distance between convex sets and its
   dual by separating hyperplanes).
.. [3] N. J. Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd
   ed., SIAM, 2002, Chapter 3 (the rounding-error bounds of the certificates).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .errors import SolverError, ValidationError

try:  # pragma: no cover - exercised by the environment
    import numba as _numba
    from numba.extending import register_jitable as _register_jitable

    # NUMBA_DISABLE_JIT=1 (numba's debugging switch) runs everything interpreted
    HAVE_NUMBA = not _numba.config.DISABLE_JIT
    _njit = _numba.njit(cache=True, nogil=True)
    _jitable = _register_jitable
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def _njit(f):
        return f

    def _jitable(f):
        return f

__all__ = [
    "CHUNK",
    "COMPILED_BELOW",
    "EPS",
    "HAVE_NUMBA",
    "RATIO_LIMIT",
    "KernelResult",
    "Unresolved",
    "contact_gauge",
    "dual_scalar",
    "contact_kernel",
    "common_point",
    "describe_unresolved",
    "inside",
    "distance_kernel",
    "distance_scalar",
    "dual_terms",
    "factors_from_q",
    "normalise",
    "pair_scalar",
    "shape_components_scalar",
    "shape_factors_scalar",
]

#: unit round-off times two (the spacing of doubles at 1)
EPS = 2.0**-52
#: ratio of a pair's extent or coordinates to its thinnest semi-axis beyond
#: which a gap within round-off is rejected instead of reported as contact
RATIO_LIMIT = 1e12
#: pairs per cache-sized chunk of :func:`distance_kernel`
CHUNK = 16384
#: without numba, batches at most this long go through the (interpreted) scalar kernel
SCALAR_BELOW = 48
#: with numba, batches at most this long go through the compiled scalar kernel
#: pair by pair: it is faster than the vectorised path up to several thousand
#: pairs per call, about as fast beyond (``benchmarks/bench_geometry.py --small``)
COMPILED_BELOW = 8192
#: the dual ascent hands its last few unfinished entries to the scalar kernel
HANDOFF = 4
#: shape ratios above this go to the scalar kernel (fourth powers of lengths
#: in the contact function stay far from underflow below it)
FAST_SHAPE_RATIO = 1e30

_K_DUAL = 16.0  # round-off of the dual value, in units of EPS * S
_K_LEVEL = 16.0  # round-off of a point's position, in units of EPS * |x|_1
_K_COORD = 8.0  # round-off of the coordinates, in units of EPS * |c|_inf
_K_TOUCH = 64.0  # touching band, in units of EPS * S
_K_F = 32.0  # relative round-off of the contact function


class Unresolved(ValidationError):
    """Raised by :func:`distance_kernel` for a pair beyond double precision.

    A :class:`~optformation.errors.ValidationError` whose field is the pair
    (``"pair <index>"``); ``index`` is the pair's position, ``ratio`` its
    :math:`\\rho` and ``band`` the round-off band (in the input's length
    unit).  The public functions re-raise it naming the ellipses.
    """

    def __init__(self, index: int, ratio: float, band: float):
        self.index = int(index)
        self.ratio = float(ratio)
        self.band = float(band)
        super().__init__(f"pair {self.index}", self.index, describe_unresolved(ratio, band))

    def __reduce__(self):
        return (type(self), (self.index, self.ratio, self.band))

    def __str__(self) -> str:
        return self.reason


def describe_unresolved(ratio: float, band: float) -> str:
    """The reason text of a pair beyond double precision."""
    return (
        f"beyond double precision: the pair's extent or coordinates are {ratio:.3g} times its thinnest "
        f"semi-axis (limit {RATIO_LIMIT:g}) and its gap lies within the round-off {band:.3g} of its "
        f"coordinates and sizes, so the sign of the gap is not determined"
    )


class KernelResult(NamedTuple):
    """Full output of :func:`distance_kernel` with ``details=True``."""

    distance: np.ndarray
    point1: np.ndarray
    point2: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    touching: np.ndarray
    resolution: np.ndarray
    slow: np.ndarray


# ---------------------------------------------------------------------------
# Shapes
# ---------------------------------------------------------------------------

def factors_from_q(q):
    r"""Factors ``(a, b, cos phi, sin phi)`` from shape entries ``(q11, q12, q22)``.

    The eigen-decomposition of :math:`Q`; the small eigenvalue
    :math:`\det Q/\lambda_{\max}` carries the cancellation error of ``q``
    itself (absolute :math:`\epsilon a^2`), so thin ellipses should be passed
    as factors.
    """
    q11, q12, q22 = (np.asarray(x, dtype=float) for x in q)
    half = 0.5 * (q11 - q22)
    d = np.hypot(half, q12)
    big = 0.5 * (q11 + q22) + d
    small = np.maximum(q11 * q22 - q12 * q12, 0.0) / np.where(big > 0, big, 1.0)
    ang = 0.5 * np.arctan2(q12, half)
    a = np.sqrt(big)
    b = np.maximum(np.sqrt(small), EPS * a)
    return a, b, np.cos(ang), np.sin(ang)


def _as_factors(s):
    if len(s) == 4:
        return tuple(np.asarray(x, dtype=float) for x in s)
    return factors_from_q(s)


def shape_components_scalar(e) -> tuple[float, float, float]:
    """``(q11, q12, q22)`` of one ellipse as Python floats."""
    c, sn = math.cos(e.heading), math.sin(e.heading)
    a2, b2 = e.a * e.a, e.b * e.b
    return a2 * c * c + b2 * sn * sn, (a2 - b2) * c * sn, a2 * sn * sn + b2 * c * c


def shape_factors_scalar(e) -> tuple[float, float, float, float]:
    """``(a, b, cos phi, sin phi)`` of one ellipse as Python floats."""
    return float(e.a), float(e.b), math.cos(e.heading), math.sin(e.heading)


# ---------------------------------------------------------------------------
# Normalisation
# ---------------------------------------------------------------------------

class Pairs(NamedTuple):
    """A chunk of pairs in normalised form (see the module docstring)."""

    rx: np.ndarray
    ry: np.ndarray
    a1: np.ndarray
    b1: np.ndarray
    co1: np.ndarray
    si1: np.ndarray
    a2: np.ndarray
    b2: np.ndarray
    co2: np.ndarray
    si2: np.ndarray
    e: np.ndarray  # int: one normalised unit is 2**e input units
    bc: np.ndarray  # coordinate round-off budget (0 unless ratio > RATIO_LIMIT)
    ratio: np.ndarray  # rho of the module docstring
    shape_ratio: np.ndarray  # L / min semi-axis


def _pow2(e):
    """``2.0**e`` for an int64 array with ``-1022 <= e <= 1023`` (exact, by bits)."""
    return ((e + 1023) << 52).view(np.float64)


def normalise(c1, f1, c2, f2) -> Pairs:
    """Translate each pair to its first centre and scale it by a power of two (exact)."""
    a1, b1, co1, si1 = f1
    a2, b2, co2, si2 = f2
    c1 = np.asarray(c1, dtype=float)
    c2 = np.asarray(c2, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        rx = c2[:, 0] - c1[:, 0]
        ry = c2[:, 1] - c1[:, 1]
    R1 = np.maximum(a1, b1)
    R2 = np.maximum(a2, b2)
    L = np.maximum(np.maximum(np.abs(rx), np.abs(ry)), np.maximum(R1, R2))
    _, e = np.frexp(L)
    e = e.astype(np.int64)
    ok = (e > -1000) & (e < 1000) & np.isfinite(L)
    if np.all(ok):
        s = _pow2(-e)
        rx = rx * s
        ry = ry * s
        a1 = a1 * s
        b1 = b1 * s
        a2 = a2 * s
        b2 = b2 * s
        mc = np.maximum(np.maximum(np.abs(c1[:, 0]), np.abs(c1[:, 1])), np.maximum(np.abs(c2[:, 0]), np.abs(c2[:, 1]))) * s
    else:
        rx, ry, a1, b1, a2, b2, e, mc = _normalise_exact(c1, a1, b1, c2, a2, b2)
    smin = np.minimum(np.minimum(a1, b1), np.minimum(a2, b2))
    Ln = np.maximum(np.maximum(np.abs(rx), np.abs(ry)), np.maximum(np.maximum(a1, b1), np.maximum(a2, b2)))
    with np.errstate(divide="ignore", over="ignore"):
        shape_ratio = Ln / smin
        ratio = np.maximum(Ln, mc) / smin
    bc = np.where(ratio > RATIO_LIMIT, _K_COORD * EPS * mc, 0.0)
    return Pairs(rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, e, bc, ratio, shape_ratio)


def _normalise_exact(c1, a1, b1, c2, a2, b2):
    """:func:`normalise` for any finite input (two exact scalings with ``ldexp``)."""
    big = np.max(np.abs(np.concatenate([c1, c2], axis=1)), axis=1)
    big = np.maximum(big, np.maximum(np.maximum(a1, b1), np.maximum(a2, b2)))
    _, e0 = np.frexp(big)
    e0 = e0.astype(np.int64)
    rx = np.ldexp(c2[:, 0], -e0) - np.ldexp(c1[:, 0], -e0)  # |.| <= 2: no overflow
    ry = np.ldexp(c2[:, 1], -e0) - np.ldexp(c1[:, 1], -e0)
    rmax = np.maximum(np.abs(rx), np.abs(ry))
    _, er = np.frexp(rmax)
    er = np.where(rmax > 0, er.astype(np.int64) + e0, np.iinfo(np.int64).min // 4)
    _, eR1 = np.frexp(np.maximum(a1, b1))
    _, eR2 = np.frexp(np.maximum(a2, b2))
    e = np.maximum(er, np.maximum(eR1.astype(np.int64), eR2.astype(np.int64)))
    k = e0 - e
    rx = np.ldexp(rx, k)
    ry = np.ldexp(ry, k)
    mc = np.ldexp(np.max(np.abs(np.concatenate([c1, c2], axis=1)), axis=1), -e)
    return rx, ry, np.ldexp(a1, -e), np.ldexp(b1, -e), np.ldexp(a2, -e), np.ldexp(b2, -e), e, mc


# ---------------------------------------------------------------------------
# The contact function
# ---------------------------------------------------------------------------

@_jitable
def contact_coefficients(rx, ry, a1, b1, co1, si1, a2, b2, co2, si2):
    r"""``(P1, P2, D1, D2, C)`` of the module docstring and the start :math:`\lambda_0`.

    :math:`\lambda_0 = h_1(r)/(h_1(r) + h_2(r))` is exact for circles.
    Works on arrays and on Python floats.
    """
    al1 = rx * co1 + ry * si1
    be1 = ry * co1 - rx * si1
    al2 = rx * co2 + ry * si2
    be2 = ry * co2 - rx * si2
    A1, B1, A2, B2 = a1 * a1, b1 * b1, a2 * a2, b2 * b2
    u, v = b1 * al1, a1 * be1
    P1 = u * u + v * v
    u, v = b2 * al2, a2 * be2
    P2 = u * u + v * v
    ab1, ab2 = a1 * b1, a2 * b2
    cd = co1 * co2 + si1 * si2
    sd = co1 * si2 - si1 * co2
    cc, ss = cd * cd, sd * sd
    C = B1 * (A2 * cc + B2 * ss) + A1 * (A2 * ss + B2 * cc)
    u, v = a1 * al1, b1 * be1
    h1 = (u * u + v * v) ** 0.5
    u, v = a2 * al2, b2 * be2
    h2 = (u * u + v * v) ** 0.5
    return (P1, P2, ab1 * ab1, ab2 * ab2, C), (al1, be1, al2, be2), h1 / (h1 + h2)


@_jitable
def contact_terms(coef, lam):
    r"""``f``, :math:`\varphi = (\ln f)'` and :math:`\varphi'` at ``lam`` (arrays or floats)."""
    P1, P2, D1, D2, C = coef
    mu = 1.0 - lam
    N = mu * P1 + lam * P2
    Den = mu * (mu * D1 + lam * C) + lam * lam * D2
    N1 = (P2 - P1) / N
    De1 = (2.0 * (lam * D2 - mu * D1) + (mu - lam) * C) / Den
    De2 = 2.0 * (D1 + D2 - C) / Den
    il, im = 1.0 / lam, 1.0 / mu
    phi = il - im + N1 - De1
    dphi = -il * il - im * im - N1 * N1 - De2 + De1 * De1
    return lam * mu * N / Den, phi, dphi, N, Den


def contact_newton(coef, lam, lo, hi, iters: int, tol: float = 0.0):
    r"""Safeguarded Newton on :math:`\varphi(\lambda) = (\ln f)'` inside ``[lo, hi]`` (arrays).

    :math:`\ln f` is concave, :math:`\varphi` decreasing; a step that leaves
    the bracket is replaced by bisection.  Returns ``lam, lo, hi, done``.
    """
    done = np.zeros(lam.shape, dtype=bool)
    for _ in range(iters):
        _, phi, dphi, _, _ = contact_terms(coef, lam)
        pos = phi > 0
        lo = np.where(pos, lam, lo)
        hi = np.where(pos, hi, lam)
        step = lam - phi / dphi
        ok = (step > lo) & (step < hi)
        new = np.where(ok, step, 0.5 * (lo + hi))
        done = np.abs(new - lam) <= tol * np.minimum(new, 1.0 - new)
        lam = new
        if tol and np.all(done | ~np.isfinite(lam)):
            break
    return lam, lo, hi, done


@_jitable
def contact_normal(coef_ab, lam, a1, b1, co1, si1, a2, b2, co2, si2):
    r"""Unnormalised :math:`\tilde w = \mathrm{adj}(M) r` (so :math:`w = \tilde w/\det M`)."""
    al1, be1, al2, be2 = coef_ab
    mu = 1.0 - lam
    ka, kb = b1 * b1 * al1, a1 * a1 * be1
    la, lb = b2 * b2 * al2, a2 * a2 * be2
    wx = mu * (ka * co1 - kb * si1) + lam * (la * co2 - lb * si2)
    wy = mu * (ka * si1 + kb * co1) + lam * (la * si2 + lb * co2)
    return wx, wy


@_jitable
def contact_point(wx, wy, k, a1, b1, co1, si1):
    r"""The contact point :math:`x - c_1 = k\,Q_1 \tilde w` (``k`` = :math:`\mu/\det M`)."""
    wu = wx * co1 + wy * si1
    wv = wy * co1 - wx * si1
    A = a1 * a1 * wu * k
    B = b1 * b1 * wv * k
    return A * co1 - B * si1, A * si1 + B * co1


def levels(x, y, a, b, co, si):
    """Level ``((p.u)/a)^2 + ((p.v)/b)^2`` of offsets ``(x, y)`` (arrays or floats)."""
    if not isinstance(a, np.ndarray):
        return _levels1(x, y, a, b, co, si)
    u = (x * co + y * si) / a
    v = (y * co - x * si) / b
    return u * u + v * v


@_jitable
def _levels1(x, y, a, b, co, si):
    """:func:`levels` for floats (an axis that underflowed: a segment or a point)."""
    if a == 0.0 or b == 0.0:
        return 0.0 if x == 0.0 and y == 0.0 else math.inf
    u = (x * co + y * si) / a
    v = (y * co - x * si) / b
    return u * u + v * v


def inside(x, y, a, b, co, si, delta):
    r"""Whether the offset ``(x, y)`` lies in the ellipse even if moved by up to ``delta``.

    With :math:`A = (p\cdot u)/a`, :math:`B = (p\cdot v)/b`, a displacement
    of length :math:`\delta` changes the level :math:`A^2 + B^2` by at most
    :math:`2\delta(|A|/a + |B|/b) + \delta^2(1/a^2 + 1/b^2)`; the test
    also allows :math:`8\epsilon` for the evaluation of the level itself.
    (Arrays or floats.)
    """
    if not isinstance(a, np.ndarray):
        return _inside1(x, y, a, b, co, si, delta)
    A = (x * co + y * si) / a
    B = (y * co - x * si) / b
    ia, ib = delta / a, delta / b
    return A * A + B * B + 2.0 * (abs(A) * ia + abs(B) * ib) + ia * ia + ib * ib <= 1.0 - 8.0 * EPS


@_jitable
def _inside1(x, y, a, b, co, si, delta):
    """:func:`inside` for floats."""
    if a == 0.0 or b == 0.0:
        # an axis below the float range of the normalised pair: a segment or a point
        return x == 0.0 and y == 0.0 and delta == 0.0
    A = (x * co + y * si) / a
    B = (y * co - x * si) / b
    ia, ib = delta / a, delta / b
    return A * A + B * B + 2.0 * (abs(A) * ia + abs(B) * ib) + ia * ia + ib * ib <= 1.0 - 8.0 * EPS


def contact_kernel(P: Pairs, iters: int = 100):
    r"""Maximise the contact function to machine precision on normalised pairs.

    Returns ``(lam, F, F_low, F_up, nx, ny, x, y)``: the maximiser, the
    value, rigorous bounds on the maximum (from the bracket and the concavity
    of :math:`\ln f`: :math:`\ln F \le \ln f(\lambda) + |\varphi(\lambda)|
    (hi - lo)`, widened by the evaluation's round-off), the unit normal
    :math:`w/|w|` and the contact point's offset from :math:`c_1`.
    Concentric pairs give ``F = 0``.
    """
    coef, ab, lam = contact_coefficients(P.rx, P.ry, P.a1, P.b1, P.co1, P.si1, P.a2, P.b2, P.co2, P.si2)
    same = (P.rx == 0) & (P.ry == 0)
    lam = np.where(same, 0.5, lam)
    lam, lo, hi, _ = contact_newton(coef, lam, np.zeros_like(lam), np.ones_like(lam), iters, tol=4 * EPS)
    f, phi, _, _, Den = contact_terms(coef, lam)
    with np.errstate(over="ignore"):
        grow = np.exp(np.minimum(np.abs(phi) * (hi - lo), 700.0))
    F_low = f * (1.0 - _K_F * EPS)
    F_up = f * grow * (1.0 + _K_F * EPS)
    wx, wy = contact_normal(ab, lam, P.a1, P.b1, P.co1, P.si1, P.a2, P.b2, P.co2, P.si2)
    nn = np.sqrt(wx * wx + wy * wy)
    nx = np.where(nn > 0, wx / np.where(nn > 0, nn, 1.0), 1.0)
    ny = np.where(nn > 0, wy / np.where(nn > 0, nn, 1.0), 0.0)
    x, y = contact_point(wx, wy, (1.0 - lam) / Den, P.a1, P.b1, P.co1, P.si1)
    z = np.zeros_like(f)
    F = np.where(same, z, f)
    return (lam, F, np.where(same, z, F_low), np.where(same, z, F_up), np.where(same, 1.0, nx),
            np.where(same, 0.0, ny), np.where(same, z, x), np.where(same, z, y))


#: shape ratios above this use the gauge form of the contact function
#: (:func:`contact_gauge`): the polynomial's dominant terms, of order
#: (size/extent)^2, stay far from underflow below it
GAUGE_SHAPE_RATIO = 1e100


def contact_gauge(rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, iters: int = 90):
    r"""The contact function from its dual form, for one normalised pair (Python floats).

    Scaling both ellipses by :math:`\mu` about their centres makes them touch
    when :math:`\max_n\, n\cdot r - \mu (h_1(n) + h_2(n)) = 0`, so

    .. math::

        \sqrt F = \max_{|n| = 1,\ n\cdot r > 0} \frac{n\cdot r}{h_1(n) + h_2(n)},

    the gauge of :math:`r` with respect to the Minkowski sum of the centred
    ellipses.  The ratio is quasi-concave on the half-circle
    :math:`n\cdot r > 0` (its super-level sets are the arcs where the concave
    :math:`n\cdot r - c(h_1 + h_2)` is non-negative), so a golden-section
    search finds it (over :math:`n = \mathrm{normalise}(n_0 + s t_0)`,
    :math:`|s| \le 1`, around the best of the centre line and the normals of
    the long sides); it uses only support functions (no fourth powers of
    lengths), hence works at any shape ratio; its sign is cross-checked by
    the certified distance kernel (:func:`optformation.separation.contact_function`).  At the maximiser
    :math:`\lambda^* = h_1/(h_1 + h_2)` and the contact point is
    :math:`c_1 + \sqrt F\, Q_1 n/h_1(n)`.  Returns ``(F, lam, nx, ny, x, y)``.
    """
    d = (rx, ry, a1, b1, co1, si1, a2, b2, co2, si2)

    def q(nx, ny):
        g = dual_scalar(nx, ny, d)[0]
        h = nx * rx + ny * ry - g  # h1 + h2
        return (nx * rx + ny * ry) / h if h > 0 else math.inf

    rn = math.hypot(rx, ry)
    # starts: the centre line and the normals of both long sides (where a thin
    # ellipse's support function has its kink; exact in floating point)
    cands = [(rx / rn, ry / rn)] + [(sg * vx, sg * vy) for vx, vy in ((-si1, co1), (-si2, co2)) for sg in (1.0, -1.0)]
    n0 = max((c for c in cands if c[0] * rx + c[1] * ry > 0), key=lambda c: q(*c))
    t0 = (-n0[1], n0[0])

    def along(s):
        x, y = n0[0] + s * t0[0], n0[1] + s * t0[1]
        h = math.hypot(x, y)
        return x / h, y / h

    # golden-section search over n = normalise(n0 + s t0), |s| <= 1 around the best start
    lo, hi = -1.0, 1.0
    inv = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - inv * (hi - lo), lo + inv * (hi - lo)
    f1, f2 = q(*along(x1)), q(*along(x2))
    for _ in range(iters):
        if f1 < f2:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + inv * (hi - lo)
            f2 = q(*along(x2))
        else:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - inv * (hi - lo)
            f1 = q(*along(x1))
    best = max((f1, along(x1)), (f2, along(x2)), (q(*n0), n0), key=lambda t: t[0])
    mu, (nx, ny) = best
    h1 = math.hypot(a1 * (nx * co1 + ny * si1), b1 * (ny * co1 - nx * si1))
    h2 = math.hypot(a2 * (nx * co2 + ny * si2), b2 * (ny * co2 - nx * si2))
    ox, oy = _support_offset_scalar(nx, ny, a1, b1, co1, si1)
    return mu * mu, (h1 / (h1 + h2) if h1 + h2 > 0 else 0.5), nx, ny, mu * ox, mu * oy


# ---------------------------------------------------------------------------
# The dual
# ---------------------------------------------------------------------------

def dual_terms(nx, ny, rx, ry, a1, b1, co1, si1, a2, b2, co2, si2):
    r"""Dual value, slope and curvature at unit directions ``n`` (arrays or floats).

    Returns ``(g, g1, k, h1, h2, al1, be1, al2, be2)`` with :math:`g`,
    :math:`g' = t\cdot r - h_1' - h_2'` (:math:`t = (-n_y, n_x)`) and
    :math:`k = -g'' = g + \rho_1 + \rho_2` (module docstring), and the
    support radii and frame coordinates of ``n``.
    """
    al1 = nx * co1 + ny * si1
    be1 = ny * co1 - nx * si1
    p, q = a1 * al1, b1 * be1
    hh1 = p * p + q * q
    h1 = hh1**0.5
    al2 = nx * co2 + ny * si2
    be2 = ny * co2 - nx * si2
    p, q = a2 * al2, b2 * be2
    hh2 = p * p + q * q
    h2 = hh2**0.5
    g = nx * rx + ny * ry - h1 - h2
    g1 = nx * ry - ny * rx - al1 * be1 * (b1 - a1) * (b1 + a1) / h1 - al2 * be2 * (b2 - a2) * (b2 + a2) / h2
    t1 = a1 * b1 / h1
    t2 = a2 * b2 / h2
    k = g + t1 * t1 / h1 + t2 * t2 / h2
    return g, g1, k, h1, h2, al1, be1, al2, be2


def _dual_fast(nx, ny, rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, dba1, dba2, ab1, ab2):
    r""":func:`dual_terms` with precomputed ``b^2 - a^2`` and ``a b``, for the ascent.

    Returns ``g``, ``g1`` :math:`= g'`, ``k`` :math:`= -g''` and ``g3``
    :math:`= g^{(3)} = 3(\rho_1 q_1 + \rho_2 q_2) - g'` (from
    :math:`\rho_i' = -3\rho_i q_i`, :math:`q_i = h_i'/h_i`; the curvatures
    change by the relative amount :math:`3(|q_1| + |q_2|)|s|` over a step
    :math:`s`).
    """
    al = nx * co1 + ny * si1
    be = ny * co1 - nx * si1
    p = a1 * al
    q = b1 * be
    hh = p * p + q * q
    h1 = np.sqrt(hh)
    q1 = al * be * dba1 / hh
    t1 = ab1 / h1
    r1 = t1 * t1 / h1
    al = nx * co2 + ny * si2
    be = ny * co2 - nx * si2
    p = a2 * al
    q = b2 * be
    hh = p * p + q * q
    h2 = np.sqrt(hh)
    q2 = al * be * dba2 / hh
    t2 = ab2 / h2
    r2 = t2 * t2 / h2
    g = nx * rx + ny * ry - h1 - h2
    g1 = nx * ry - ny * rx - q1 * h1 - q2 * h2
    k = g + r1 + r2
    g3 = 3.0 * (r1 * q1 + r2 * q2) - g1
    return g, g1, k, g3


def _dual_value(nx, ny, rx, ry, a1, b1, co1, si1, a2, b2, co2, si2):
    """The dual's value only (arrays): the ascent check of a final step."""
    p = a1 * (nx * co1 + ny * si1)
    q = b1 * (ny * co1 - nx * si1)
    g = nx * rx + ny * ry - np.sqrt(p * p + q * q)
    p = a2 * (nx * co2 + ny * si2)
    q = b2 * (ny * co2 - nx * si2)
    return g - np.sqrt(p * p + q * q)


def dual_ascent(nx, ny, g, g1, k, g3, data, tol, max_iter: int = 40, handoff: int = 0,
                defer: float = 0.0, shrink=None, skip=None):
    r"""Safeguarded Halley ascent of the dual from unit directions (arrays).

    ``data`` are the 14 arrays of :func:`_dual_fast` after ``n`` (the pair
    data), ``g, g1, k, g3`` its values at the start and ``tol`` the
    per-pair round-off of :math:`g` (``EPS * S / 4``).  The step is Halley's,
    :math:`s = s_N/\delta` with the Newton step :math:`s_N = g'/k`
    (:math:`k = -g'' > 0` on the arc where :math:`g > 0`) and
    :math:`\delta = 1 - s_N g^{(3)}/(2k)` clipped to [0.5, 2], then clipped
    to 0.5; the direction moves to :math:`\mathrm{normalise}(n + s t)`.  A
    candidate that lowers :math:`g` by more than its noise is rejected and
    the entry's step halved (each iteration costs one evaluation).

    Convergence is judged on the angle, because the closest points slide
    along a flat side by the radius of curvature times the angle's error
    (the value of :math:`g` is flat at its maximum and says little).  An
    entry is converged when :math:`|s|` is below the noise of :math:`g'` over
    the curvature, :math:`128\,\mathrm{tol}/k` (a critical point of the dual
    on its arc is its maximum), or right after an accepted full step whose
    remaining error is below it: the relative change of the curvature over
    a step is at most :math:`\kappa = s^2 + 3 r |s|` with :math:`r` the
    rate :math:`|h_1'/h_1| + |h_2'/h_2|` over the step, bounded by its
    global maximum :math:`\sum_i (a_i^2 - b_i^2)/(2 a_i b_i)` (a thin
    ellipse's kink can lie inside a step whose start sees a small rate), and
    the error left is about :math:`\kappa^2 |s|`.  When most active entries
    are one such step from converged, that step is taken with a value-only
    evaluation (:func:`_dual_value`, the ascent check) and the entries still
    needing full steps are compacted and iterated.  Once no more than
    ``handoff`` remain, or fewer than ``defer`` times the entries at the
    start, or after ``max_iter`` iterations, the rest (and entries whose step
    was halved thirty times) are flagged ``pending``.

    Entries flagged in ``skip`` take no part (their state may be garbage).
    Returns the final ``nx, ny, g, g1, k, g3, shrink`` (the state, to
    resume pending entries) and ``pending``.
    """
    m0 = nx.shape[0]
    state = [nx, ny, g, g1, k, g3, np.ones(m0) if shrink is None else shrink]
    out = None  # full-size copies of the state, once entries are compacted away
    idx = None  # positions of the working arrays in ``out``
    fin = np.zeros(m0, dtype=bool) if skip is None else skip.copy()
    pending = np.zeros(m0, dtype=bool)
    w = list(data)
    rejected = shrink is not None and bool(np.any(shrink != 1.0))
    # the rate |h'/h| of an ellipse never exceeds (a^2 - b^2)/(2 a b): its bound
    # over a whole step, where the local rate may miss a kink inside it, gives
    # kappa <= |s| (0.1 + 3 rmax) for |s| <= 0.1
    c = 0.1 + 1.5 * (np.abs(w[10]) / w[12] + np.abs(w[11]) / w[13])
    c2 = c * c
    cut = np.minimum(0.1, 0.3 / c)
    tl128 = 128.0 * tol
    tl16 = 16.0 * tol
    left = None
    for _ in range(max_iter):
        nx, ny, g, g1, k, g3, shr = state
        # g > 0 on the whole ascent, so k = g + rho1 + rho2 > 0
        ik = 1.0 / k
        sn = g1 * ik
        s = sn / np.clip(1.0 - (0.5 * ik) * sn * g3, 0.5, 2.0)
        a = np.abs(s)
        # the angle is known to the noise of g' over the curvature; a critical
        # point of the dual on its arc is its maximum
        atol = np.maximum(tl128 * ik, 4.0 * EPS)
        active = ~((a <= atol) | fin)
        if rejected:
            stuck = shr <= 1e-9
            active &= ~stuck
        n_act = int(np.count_nonzero(active))
        if n_act <= handoff or n_act < defer * m0:
            left = active | stuck if rejected else active
            break
        # one more step suffices when the error it leaves, about kappa^2 |s|, is below atol
        last = (a <= cut) & (a * a * a * c2 <= atol) & active
        s = np.clip(s, -0.5, 0.5)
        if rejected:
            s *= shr
            last &= shr == 1.0
        cx = nx - s * ny
        cy = ny + s * nx
        inv = 1.0 / np.sqrt(cx * cx + cy * cy)
        cx *= inv
        cy *= inv
        cont = active & ~last
        if np.count_nonzero(cont) < 0.5 * nx.shape[0]:
            # most entries are one step from converged: take that step with a
            # value-only evaluation (an ascent check), keep iterating the rest
            gl = _dual_value(cx, cy, *w[:10])
            okl = last & (gl >= g - tl16)
            nx = np.where(okl, cx, nx)
            ny = np.where(okl, cy, ny)
            g = np.where(okl, gl, g)
            state[:3] = [nx, ny, g]
            fin |= okl
            cont |= last & ~okl
            if out is None:
                out = [v.copy() for v in state]
                idx = np.arange(m0)
            else:
                for o, v in zip(out, state):
                    o[idx] = v
            if rejected:
                pending[idx[stuck]] = True
            keep = np.nonzero(cont)[0]
            if not keep.size:
                return (*out, pending)
            idx = idx[keep]
            state = [v[keep] for v in state]
            w = [v[keep] for v in w]
            c2, cut = c2[keep], cut[keep]
            if isinstance(tl128, np.ndarray):
                tl128, tl16 = tl128[keep], tl16[keep]
            cx, cy = cx[keep], cy[keep]
            last = np.zeros(keep.shape[0], dtype=bool)
            fin = np.zeros(keep.shape[0], dtype=bool)
            nx, ny, g, g1, k, g3, shr = state
        new = [cx, cy, *_dual_fast(cx, cy, *w), shr]
        rej = np.nonzero(new[2] < g - tl16)[0]  # a drop beyond the noise of g
        if rej.size:
            # restore the rejected entries and halve their next step
            for nv, ov in zip(new[:6], state[:6]):
                nv[rej] = ov[rej]
            if not rejected:
                new[6] = shr = np.ones(nx.shape[0])
                rejected = True
            ok = np.ones(nx.shape[0], dtype=bool)
            ok[rej] = False
            last &= ok
            shr[np.nonzero(ok)[0]] = 1.0
            shr[rej] *= 0.5
        state = new
        fin |= last
    else:
        left = ~fin
    if skip is not None and out is None:
        left = left & ~skip
    if out is None:
        return (*state, left)
    for o, v in zip(out, state):
        o[idx] = v
    pending[idx[left]] = True
    return (*out, pending)


# ---------------------------------------------------------------------------
# The vectorised kernel
# ---------------------------------------------------------------------------

class _Deferred:
    """Work the chunks hand on, finished in one pass for all chunks (numpy's
    per-call overhead would dominate small per-chunk tails)."""

    def __init__(self):
        self.pw = []  # (global rows, Pairs subset): the contact function is needed
        self.ascent = []  # (global rows, Pairs subset, state, data, tol, tau): unfinished ascents
        self.scalar = []  # (global rows, Pairs subset): the scalar path


def _take(P: Pairs, rows) -> Pairs:
    return Pairs(*(f[rows] for f in P))


def _concat(parts) -> Pairs:
    return Pairs(*(np.concatenate(fs) for fs in zip(*parts)))


def _dual_data(P: Pairs):
    """The 14 arrays of :func:`_dual_fast` after the direction, and ``S``, ``tau`` of the module docstring."""
    rx, ry, a1, b1, co1, si1, a2, b2, co2, si2 = P[:10]
    data = [rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, (b1 - a1) * (b1 + a1), (b2 - a2) * (b2 + a2), a1 * b1, a2 * b2]
    S = np.abs(rx) + np.abs(ry) + np.maximum(a1, b1) + np.maximum(a2, b2)
    return data, S, _K_DUAL * EPS * S + P.bc


def distance_kernel(c1, s1, c2, s2, *, details: bool = False):
    r"""Exact minimum distance for equal-length arrays (no validation).

    Parameters
    ----------
    c1, c2 : ndarray, shape (n, 2)
        Centres.
    s1, s2 : tuple of ndarray
        Factors ``(a, b, cos phi, sin phi)`` (exact at every aspect ratio) or
        shape entries ``(q11, q12, q22)`` (accurate to what ``q`` carries).
    details : bool
        Return a :class:`KernelResult` (with ``touching``, ``resolution``
        and the mask of pairs that took the slow path) instead of the tuple
        ``distance, p1, p2, overlap, normal``.

    Notes
    -----
    With numba, batches of at most :data:`COMPILED_BELOW` pairs go pair by
    pair through the compiled scalar kernel (``slow`` is then True for
    every pair); without it, batches of at most :data:`SCALAR_BELOW` pairs
    through the interpreted one.  Longer batches: chunks of :data:`CHUNK`
    pairs are normalised and go through :func:`distance_chunk`; the work it
    hands on (the contact function for the pairs the centre line does not
    separate, the last iterations of slow ascents, the scalar path) is
    finished for all chunks together.

    Raises
    ------
    Unresolved
        (a ``ValueError``) for the first pair beyond double precision (see
        the module docstring); ``index`` names it.
    """
    f1 = _as_factors(s1)
    f2 = _as_factors(s2)
    c1 = np.asarray(c1, dtype=float)
    c2 = np.asarray(c2, dtype=float)
    n = c1.shape[0]
    if HAVE_NUMBA and n <= COMPILED_BELOW:
        return _kernel_compiled(c1, f1, c2, f2, details)
    if n <= SCALAR_BELOW:
        return _kernel_small(c1, f1, c2, f2, details)
    dist = np.zeros(n)
    o1 = np.zeros((n, 2))
    o2 = np.zeros((n, 2))
    ov = np.zeros(n, dtype=bool)
    nrm = np.zeros((n, 2))
    touch = np.zeros(n, dtype=bool)
    res = np.zeros(n)
    slow = np.zeros(n, dtype=bool)
    e = np.zeros(n, dtype=np.int64)
    out = (dist, o1, o2, ov, nrm, touch, res)
    deferred = _Deferred()
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
        for s in range(0, n, CHUNK):
            sl = slice(s, min(n, s + CHUNK))
            P = normalise(c1[sl], [x[sl] for x in f1], c2[sl], [x[sl] for x in f2])
            e[sl] = P.e
            # one chunk only: nothing to gain from deferring its ascent's tail
            distance_chunk(P, s, out, deferred, defer=0.15 if n > CHUNK else 0.0)
        _finish(deferred, out, slow)
        # scale back exactly: one normalised unit is 2**e input units
        if n and e.min() >= -1022 and e.max() <= 1023:
            up = _pow2(e)
            dist *= up
            res *= up
            up = up[:, None]
            p1 = c1 + o1 * up
            p2 = c2 + o2 * up
        else:
            dist[:] = np.ldexp(dist, e)
            res[:] = np.ldexp(res, e)
            p1 = c1 + np.ldexp(o1, e[:, None])
            p2 = c2 + np.ldexp(o2, e[:, None])
    if details:
        return KernelResult(dist, p1, p2, ov, nrm, touch, res, slow)
    return dist, p1, p2, ov, nrm


def _kernel_compiled(c1, f1, c2, f2, details: bool):
    """:func:`distance_kernel` by the compiled scalar kernel, pair by pair (:func:`_distance_rows`)."""
    n = c1.shape[0]
    dist = np.empty(n)
    p1 = np.empty((n, 2))
    p2 = np.empty((n, 2))
    ov = np.empty(n, dtype=bool)
    nrm = np.empty((n, 2))
    touch = np.empty(n, dtype=bool)
    res = np.empty(n)
    code, k, ratio, band = _rows_compiled()(c1, *f1, c2, *f2, dist, p1, p2, ov, nrm, touch, res)
    if code == _UNRESOLVED:
        raise Unresolved(k, ratio, band)
    if code == _UNCERTIFIED:  # raises the SolverError with its message
        pair_scalar(*normalise_scalar(c1[k], [x[k] for x in f1], c2[k], [x[k] for x in f2]))
    if details:
        return KernelResult(dist, p1, p2, ov, nrm, touch, res, np.ones(n, dtype=bool))
    return dist, p1, p2, ov, nrm


def _kernel_small(c1, f1, c2, f2, details: bool):
    """:func:`distance_kernel` for a few pairs: :func:`distance_scalar` on each (numpy's
    per-call overhead would dominate the vectorised path)."""
    n = c1.shape[0]
    cl1, cl2 = c1.tolist(), c2.tolist()
    fl1 = [np.asarray(x, dtype=float).tolist() for x in f1]
    fl2 = [np.asarray(x, dtype=float).tolist() for x in f2]
    rows = []
    for k in range(n):
        try:
            rows.append(distance_scalar(cl1[k], [x[k] for x in fl1], cl2[k], [x[k] for x in fl2]))
        except Unresolved as err:
            raise Unresolved(k, err.ratio, err.band) from None
    if n:
        d, p1, p2, ov, nrm, touch, res = (list(col) for col in zip(*rows))
    else:
        d = p1 = p2 = ov = nrm = touch = res = []
    out = (np.array(d, dtype=float), np.array(p1, dtype=float).reshape(n, 2), np.array(p2, dtype=float).reshape(n, 2),
           np.array(ov, dtype=bool), np.array(nrm, dtype=float).reshape(n, 2))
    if details:
        return KernelResult(*out, np.array(touch, dtype=bool), np.array(res, dtype=float), np.ones(n, dtype=bool))
    return out


def distance_chunk(P: Pairs, base: int, out, deferred: _Deferred, defer: float = 0.15) -> None:
    r"""The bulk of :func:`distance_kernel` on one chunk of normalised pairs (rows ``base`` on).

    1. The centre line :math:`\hat r` (the optimum for circles); pairs with
       :math:`g(\hat r) > \tau` are certified separated (a separating line).
    2. Their dual ascent (:func:`dual_ascent`) runs until fewer than
       ``defer`` of them are unfinished (to completion when ``defer`` is 0);
       the closest points are the support points.
    3. The rest is handed on (``deferred``): the pairs :math:`\hat r` does not
       separate to :func:`_contact_stage`, the unfinished ascents to their
       completion, extreme shape ratios to :func:`pair_scalar`.

    Results go to ``out`` (normalised ``distance, offset1, offset2, overlap,
    normal, touching, resolution``, offsets from the respective centres).
    """
    m = P.rx.shape[0]
    rows = np.arange(base, base + m)
    if m <= SCALAR_BELOW:
        deferred.scalar.append((rows, P))
        return
    fast = P.shape_ratio <= FAST_SHAPE_RATIO
    data, S, tau = _dual_data(P)
    # 1. the start: the centre line
    rn = np.sqrt(P.rx * P.rx + P.ry * P.ry)
    nx = P.rx / rn
    ny = P.ry / rn
    g, g1, k, g3 = _dual_fast(nx, ny, *data)
    good = (g > tau) & fast
    iu = np.nonzero(~good & fast)[0]
    if iu.size:
        deferred.pw.append((rows[iu], _take(P, iu)))
    il = np.nonzero(~fast)[0]
    if il.size:
        deferred.scalar.append((rows[il], _take(P, il)))
    # 2. the ascent from the certified separating lines (on the whole chunk,
    # the others masked: cheaper than copying the subset)
    if not good.any():
        return
    tl = 0.25 * EPS * S
    *st, pend = dual_ascent(nx, ny, g, g1, k, g3, data, tl, max_iter=40, defer=defer,
                            handoff=0 if defer else HANDOFF, skip=~good)
    failed = _write_ascent(slice(base, base + m), st, pend & good, data, tau, out, good)
    if failed.size:
        deferred.scalar.append((rows[failed], _take(P, failed)))
    ip = np.nonzero(pend & good)[0]
    if ip.size:
        deferred.ascent.append((rows[ip], _take(P, ip), [v[ip] for v in st], [v[ip] for v in data], tl[ip], tau[ip]))


def _write_ascent(rows, state, pend, data, tau, out, among=None):
    """Write the finished ascents to ``out`` at ``rows`` (a slice or indices).

    With ``among`` (a mask of the entries that took part), every row is
    written -- the others are overwritten later by their own stage -- and the
    positions that took part but did not finish above ``tau`` are returned.
    Without it, only the finished entries (``~pend`` and ``g > tau``) are
    written and the unfinished positions returned.
    """
    dist, o1, o2, ov, normal, touch, res = out
    nx, ny, g = state[:3]
    done = ~pend & (g > tau)
    if among is not None:
        j, vx, vy, gv, tv, sd = rows, nx, ny, g, tau, data
        failed = np.nonzero(among & ~pend & ~done)[0]
    else:
        j = rows[done]
        vx, vy, gv, tv = nx[done], ny[done], g[done], tau[done]
        sd = [v[done] for v in data]
        failed = np.nonzero(~done)[0]
    dist[j] = gv
    res[j] = tv
    normal[j, 0] = vx
    normal[j, 1] = vy
    o1[j, 0], o1[j, 1] = _support_offset(vx, vy, *sd[2:6])
    sx, sy = _support_offset(-vx, -vy, *sd[6:10])
    o2[j, 0] = sx
    o2[j, 1] = sy
    return failed


def _contact_stage(rows, P: Pairs, out, deferred: _Deferred) -> None:
    r"""Pairs the centre line does not separate: the contact function, maximised.

    Four safeguarded Newton steps on :math:`\ln f`, then certificates: a
    contact point inside both ellipses with margins (:func:`inside`) for
    :math:`f \le 1`, a separating contact normal (:math:`g > \tau`) for
    :math:`f > 1`; the uncertified pairs get eleven more steps and a second
    chance.  Separated pairs join the ascents; the rest go to the scalar path.
    """
    dist, o1, o2, ov, normal, touch, res = out
    cols = P[:10]
    coef, ab, lam = contact_coefficients(*cols)
    lo, hi = np.zeros(lam.shape), np.ones(lam.shape)
    left = np.arange(lam.shape[0])
    for iters in (4, 11):
        if not left.size:
            return
        cu = tuple(c[left] for c in coef)
        lu, lo_u, hi_u, _ = contact_newton(cu, lam[left], lo[left], hi[left], iters, tol=1e-11)
        lam[left], lo[left], hi[left] = lu, lo_u, hi_u
        fu, _, _, _, Du = contact_terms(cu, lu)
        sub = [v[left] for v in cols]
        wxu, wyu = contact_normal(tuple(x[left] for x in ab), lu, *sub[2:])
        iv = 1.0 / np.sqrt(wxu * wxu + wyu * wyu)
        nxu, nyu = wxu * iv, wyu * iv
        unsettled = np.ones(left.size, dtype=bool)
        # a common point: the contact point, in both ellipses with margins
        o = np.nonzero(fu <= 1.0)[0]
        if o.size:
            so = [v[o] for v in sub]
            x, y = contact_point(wxu[o], wyu[o], (1.0 - lu[o]) / Du[o], *so[2:6])
            ux, uy = x - so[0], y - so[1]
            d1 = _K_LEVEL * EPS * (np.abs(x) + np.abs(y))
            d2 = _K_LEVEL * EPS * (np.abs(ux) + np.abs(uy) + np.abs(so[0]) + np.abs(so[1])) + P.bc[left[o]]
            cert = inside(x, y, *so[2:6], d1) & inside(ux, uy, *so[6:10], d2)
            oc = o[cert]
            j = rows[left[oc]]
            ov[j] = True
            dist[j] = 0.0
            o1[j, 0], o1[j, 1] = x[cert], y[cert]
            o2[j, 0], o2[j, 1] = ux[cert], uy[cert]
            normal[j, 0], normal[j, 1] = nxu[oc], nyu[oc]
            res[j] = (_K_DUAL * EPS * (np.abs(so[0]) + np.abs(so[1]) + np.maximum(so[2], so[3])
                                       + np.maximum(so[6], so[7])) + P.bc[left[o]])[cert]
            unsettled[oc] = False
        # a separating line at the maximiser's normal: the ascent takes over
        sp = np.nonzero(fu > 1.0)[0]
        if sp.size:
            Pl = _take(P, left[sp])
            data, S, tau = _dual_data(Pl)
            g, g1, k, g3 = _dual_fast(nxu[sp], nyu[sp], *data)
            good = np.nonzero(g > tau)[0]
            if good.size:
                deferred.ascent.append((rows[left[sp[good]]], _take(Pl, good),
                                        [nxu[sp[good]], nyu[sp[good]], g[good], g1[good], k[good], g3[good],
                                         np.ones(good.size)],
                                        [v[good] for v in data], 0.25 * EPS * S[good], tau[good]))
                unsettled[sp[good]] = False
        left = left[unsettled]
    if left.size:
        deferred.scalar.append((rows[left], _take(P, left)))


def _finish(deferred: _Deferred, out, slow) -> None:
    """Finish the work the chunks handed on, for all chunks at once."""
    if deferred.pw:
        rows = np.concatenate([r for r, _ in deferred.pw])
        P = _concat([p for _, p in deferred.pw])
        for s in range(0, rows.size, CHUNK):
            sl = slice(s, s + CHUNK)
            _contact_stage(rows[sl], _take(P, sl), out, deferred)
    if deferred.ascent:
        items = deferred.ascent
        rows = np.concatenate([it[0] for it in items])
        P = _concat([it[1] for it in items])
        state = [np.concatenate(v) for v in zip(*(it[2] for it in items))]
        data = [np.concatenate(v) for v in zip(*(it[3] for it in items))]
        tol = np.concatenate([it[4] for it in items])
        tau = np.concatenate([it[5] for it in items])
        for s in range(0, rows.size, CHUNK):
            sl = slice(s, s + CHUNK)
            st = [v[sl] for v in state]
            dt = [v[sl] for v in data]
            *st, pend = dual_ascent(*st[:6], dt, tol[sl], max_iter=40, handoff=HANDOFF, shrink=st[6])
            failed = _write_ascent(rows[sl], st, pend, dt, tau[sl], out)
            if failed.size:
                deferred.scalar.append((rows[sl][failed], _take(_take(P, sl), failed)))
    for rows, P in deferred.scalar:
        slow[rows] = True
        _scalar_rows(rows, P, out)


def _support_offset(nx, ny, a, b, co, si):
    r"""Support point offset :math:`Q n/h(n) = a (p/h) u + b (q/h) v`, :math:`p = a\,n\cdot u`, :math:`q = b\,n\cdot v` (arrays)."""
    p = a * (nx * co + ny * si)
    q = b * (ny * co - nx * si)
    ih = 1.0 / np.sqrt(p * p + q * q)
    A = a * (p * ih)
    B = b * (q * ih)
    return A * co - B * si, A * si + B * co


@_jitable
def _support_offset_scalar(nx, ny, a, b, co, si):
    """:func:`_support_offset` for Python floats, safe from under/overflow at any scale."""
    p = a * (nx * co + ny * si)
    q = b * (ny * co - nx * si)
    h = math.hypot(p, q)
    if h == 0.0:
        return 0.0, 0.0
    A = a * (p / h)
    B = b * (q / h)
    return A * co - B * si, A * si + B * co


def _scalar_rows(rows, P: Pairs, out):
    """Fill ``out`` at the global ``rows`` with :func:`pair_scalar` (``P`` holds their normalised data);
    raise :class:`Unresolved` for the first unresolved pair."""
    dist, o1, o2, ov, normal, touch, res = out
    if HAVE_NUMBA:
        code, i, ratio, band = _normalised_compiled()(np.asarray(rows, dtype=np.int64), *P[:10], *P[11:], *out)
        if code == _UNRESOLVED:
            raise Unresolved(int(rows[i]), ratio, _ldexp_inf(band, int(P.e[i])))
        if code == _UNCERTIFIED:  # raises the SolverError with its message
            pair_scalar(*(f[i].item() for f in P))
        return out
    fields = [f.tolist() for f in P]
    for i, k in enumerate(rows.tolist()):
        args = [f[i] for f in fields]
        kind, d, x1, y1, x2, y2, nx, ny, r = pair_scalar(*args)
        if kind == "unresolved":
            raise Unresolved(k, args[12], _ldexp_inf(r, args[10]))
        dist[k] = d
        o1[k, 0], o1[k, 1] = x1, y1
        o2[k, 0], o2[k, 1] = x2, y2
        ov[k] = kind != "sep"
        normal[k, 0], normal[k, 1] = nx, ny
        touch[k] = kind == "touch"
        res[k] = r
    return out


# ---------------------------------------------------------------------------
# The scalar (slow, exhaustive) kernel
# ---------------------------------------------------------------------------
#
# Written in the subset of Python that numba compiles: every helper below is
# ``_jitable`` (a plain Python function when called from Python, compiled
# into the compiled entry points), the entry points are ``_njit``.  Without
# numba the same code runs interpreted.

#: outcome codes of :func:`_pair_code` (the ``kind`` strings of :func:`pair_scalar`)
_SEP, _OVERLAP, _TOUCH, _UNRESOLVED, _UNCERTIFIED = 0, 1, 2, 3, 4
_KINDS = ("sep", "overlap", "touch", "unresolved")


@_jitable
def dual_scalar(nx, ny, d):
    """Value, slope, ``k = -g''``, third derivative and curvature ``rate`` of the dual at the unit direction ``n``.

    Python floats, safe at any scale (``hypot``, no squared lengths); an
    axis that underflowed in the normalised pair (a segment or a point) has
    support radius ``a |n.u|`` and no curvature.
    """
    rx, ry, a1, b1, co1, si1, a2, b2, co2, si2 = d
    al = nx * co1 + ny * si1
    be = ny * co1 - nx * si1
    h1 = math.hypot(a1 * al, b1 * be)
    al2 = nx * co2 + ny * si2
    be2 = ny * co2 - nx * si2
    h2 = math.hypot(a2 * al2, b2 * be2)
    g = nx * rx + ny * ry - h1 - h2
    g1 = nx * ry - ny * rx
    k = g
    g3 = 0.0
    rate = 0.0
    if h1 > 0.0:
        q = (al * be) * ((b1 - a1) / h1) * ((b1 + a1) / h1)  # h'/h
        g1 -= q * h1
        t = a1 * (b1 / h1)
        r = t * (t / h1)
        k += r
        g3 += r * q
        rate += abs(q)
    if h2 > 0.0:
        q = (al2 * be2) * ((b2 - a2) / h2) * ((b2 + a2) / h2)
        g1 -= q * h2
        t = a2 * (b2 / h2)
        r = t * (t / h2)
        k += r
        g3 += r * q
        rate += abs(q)
    return g, g1, k, 3.0 * g3 - g1, rate


@_jitable
def _local_max(nx, ny, d, tol):
    r"""Maximise the dual near the unit direction ``n`` (Python floats).

    Halley steps (as in :func:`dual_ascent`) while :math:`k > 0`
    (otherwise half-radian steps up the slope), inside the bracket of
    directions between a point of positive and one of negative slope once
    there is one, with bisection when a step leaves it or does not halve the
    previous step.  Stops when the bracket has collapsed to round-off, or
    when the local model is valid over the step and the step is below the
    noise of :math:`g'` over the curvature (the angle, not the flat value,
    decides: the closest points depend on it).  A bracket inside the arc
    :math:`g > 0` gives an upper bound on the maximum by concavity (the
    intersection of the two end tangents).  Returns the best ``(g, nx, ny)``
    seen and an upper bound on the local maximum (``inf`` when there is
    none).
    """
    g, g1, k, g3, rate = dual_scalar(nx, ny, d)
    best_g, best_x, best_y = g, nx, ny
    upper = math.inf
    # the bracket ends: slope > 0 (maximum counter-clockwise) / slope < 0
    has_lo = has_hi = False
    lx = ly = lg = lg1 = 0.0
    ux = uy = ug = ug1 = 0.0
    prev = math.inf
    tl128 = 128.0 * tol
    for _ in range(400):
        if g1 > 0:
            has_lo = True
            lx, ly, lg, lg1 = nx, ny, g, g1
        elif g1 < 0:
            has_hi = True
            ux, uy, ug, ug1 = nx, ny, g, g1
        else:
            break
        if k > 0:
            s = g1 / k
            den = 1.0 - 0.5 * s * g3 / k
            s = s / (0.5 if den < 0.5 else (2.0 if den > 2.0 else den))
            a = abs(s)
            if a * (a + 3.0 * rate) <= 0.3 and a <= (tl128 / k if tl128 > 4.0 * EPS * k else 4.0 * EPS):
                upper = min(upper, best_g + abs(g1 * s) + tol)
                break
            if s > 0.5:
                s = 0.5
            elif s < -0.5:
                s = -0.5
        else:
            s = 0.5 if g1 > 0 else -0.5
        cx, cy = nx - s * ny, ny + s * nx
        cn = math.hypot(cx, cy)
        cx, cy = cx / cn, cy / cn
        if has_lo and has_hi:
            cr = lx * uy - ly * ux
            dt = lx * ux + ly * uy
            if cr > 0 and dt > 0:
                w = math.atan2(cr, dt)
                if w <= 4 * EPS:
                    break
                if lg > 0 and ug > 0 and lg1 > ug1:
                    # tangents at both ends bound a concave g from above
                    x = (ug - lg - ug1 * w) / (lg1 - ug1)
                    upper = min(upper, lg + lg1 * min(max(x, 0.0), w))
                if not ((lx * cy - ly * cx > 0) and (cx * uy - cy * ux > 0)) or abs(s) > 0.5 * prev:
                    cx, cy = lx + ux, ly + uy
                    cn = math.hypot(cx, cy)
                    cx, cy = cx / cn, cy / cn
        prev = abs(math.atan2(nx * cy - ny * cx, nx * cx + ny * cy))
        nx, ny = cx, cy
        g, g1, k, g3, rate = dual_scalar(nx, ny, d)
        if g > best_g:
            best_g, best_x, best_y = g, nx, ny
    # at the maximum g is flat to round-off: prefer the last iterate (whose
    # angle has converged) unless it is lower by more than the noise
    if g >= best_g - 16.0 * tol:
        best_g, best_x, best_y = max(g, best_g), nx, ny
    return best_g, best_x, best_y, upper


@_jitable
def _pw_scalar(coef, lam):
    """Maximise the contact function (Python floats); returns ``lam, f, F_low, F_up, Den``."""
    lo, hi = 0.0, 1.0
    for _ in range(200):
        f, phi, dphi, _, _ = contact_terms(coef, lam)
        if phi > 0:
            lo = lam
        else:
            hi = lam
        step = lam - phi / dphi if dphi < 0 else -1.0
        if not lo < step < hi:
            step = 0.5 * (lo + hi)
        if abs(step - lam) <= 2 * EPS * min(step, 1.0 - step) or hi - lo <= 2 * EPS * min(lam, 1.0 - lam):
            lam = step
            break
        lam = step
    f, phi, _, _, Den = contact_terms(coef, lam)
    grow = math.exp(min(abs(phi) * (hi - lo), 700.0))
    return lam, f, f * (1.0 - _K_F * EPS), f * grow * (1.0 + _K_F * EPS), Den


def pair_scalar(rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, e=0, bc=0.0, ratio=1.0, shape_ratio=1.0):
    r"""Certified distance of one normalised pair, in Python floats (the slow path).

    Arguments are the fields of :class:`Pairs` for one pair (``e`` is not
    used).  Returns
    ``(kind, distance, o1x, o1y, o2x, o2y, nx, ny, resolution)`` in
    normalised units, ``kind`` one of ``"sep"`` (a separating line:
    distance > 0), ``"overlap"`` (a common point, or a contact function
    below 1 by more than the data's round-off), ``"touch"`` (neither, and
    the distance is at most ``resolution``) and ``"unresolved"`` (beyond
    double precision; ``resolution`` is the round-off band).

    The work is :func:`_pair_code` (compiled by numba when it is
    installed); this wrapper names the outcome.

    Raises
    ------
    SolverError
        When no certificate and no distance bound is found (not expected:
        every pair within :data:`RATIO_LIMIT` is settled or touching).
    """
    args = (float(rx), float(ry), float(a1), float(b1), float(co1), float(si1), float(a2), float(b2), float(co2),
            float(si2), float(bc), float(ratio), float(shape_ratio))
    out = _pair_code(*args)
    if out[0] == _UNCERTIFIED:
        raise SolverError(
            "distance kernel",
            "uncertified",
            f"no separating line, common point or distance bound for the normalised pair {args[:10]!r} "
            f"(best dual {out[1]:.3g})",
        )
    return (_KINDS[out[0]],) + tuple(out[1:])


@_njit
def _pair_code(rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, bc, ratio, shape_ratio):
    r"""The certified distance of one normalised pair: :func:`pair_scalar` with an outcome code.

    Returns ``(code, distance, o1x, o1y, o2x, o2y, nx, ny, resolution)``,
    ``code`` one of ``_SEP``, ``_OVERLAP``, ``_TOUCH``, ``_UNRESOLVED`` and
    ``_UNCERTIFIED`` (then ``distance`` is the best dual value found).

    Steps: the dual from the centre line (a separating line there is
    climbed by bracketed local maximisation: most pairs end here); otherwise
    the contact function maximised to machine precision (when the shape
    ratio allows, :data:`FAST_SHAPE_RATIO`), its normal as a second start;
    common-point candidates (the contact point seen from either centre,
    their midpoint, either centre, chords through them along the axes); the
    contact function's bounds; and, when they disagree with the dual, 64
    further starts around the circle.
    """
    d = (rx, ry, a1, b1, co1, si1, a2, b2, co2, si2)
    R1, R2 = max(a1, b1), max(a2, b2)
    S = abs(rx) + abs(ry) + R1 + R2
    tau = _K_DUAL * EPS * S + bc
    geo = 4.0 * EPS * S + bc  # data round-off (r, cos, sin) and coordinates, as a length
    tol = 0.25 * EPS * S
    if rx == 0.0 and ry == 0.0:
        return (_OVERLAP, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, tau)
    # -- separation, first from the centre line alone (most pairs)
    rn = math.hypot(rx, ry)
    sx, sy = rx / rn, ry / rn
    start_g = dual_scalar(sx, sy, d)[0]
    has_top = False
    top = (0.0, 0.0, 0.0, 0.0)
    if start_g > tau:
        top = _local_max(sx, sy, d, tol)
        has_top = True
        if top[0] > tau:
            return _separated(top, d, tau)
    has_pw = False
    pw = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # the contact function's coefficients are fourth powers of lengths: only
    # when neither the shapes nor the centre offset are extreme (a nearly
    # concentric pair is settled by the centre candidates below)
    if shape_ratio <= FAST_SHAPE_RATIO and max(abs(rx), abs(ry)) >= 1e-60:
        coef, ab, lam0 = contact_coefficients(rx, ry, a1, b1, co1, si1, a2, b2, co2, si2)
        lam, f, F_low, F_up, Den = _pw_scalar(coef, lam0)
        wx, wy = contact_normal(ab, lam, a1, b1, co1, si1, a2, b2, co2, si2)
        wn = math.hypot(wx, wy)
        xa, ya = contact_point(wx, wy, (1.0 - lam) / Den, a1, b1, co1, si1)
        xb, yb = contact_point(-wx, -wy, lam / Den, a2, b2, co2, si2)  # offset from c2
        pw = (lam, f, F_low, F_up, wx / wn, wy / wn, xa, ya, xb + rx, yb + ry)
        has_pw = True
        # the contact normal as a start, when better than the centre line
        # beyond the noise (ties keep the centre line, so that symmetric
        # pairs get symmetric answers)
        gw = dual_scalar(pw[4], pw[5], d)[0]
        if gw > start_g + 16.0 * tol and (not has_top or gw > top[0] + 16.0 * tol):
            cand = _local_max(pw[4], pw[5], d, tol)
            if not has_top or cand[0] > top[0]:
                top = cand
                has_top = True
            if top[0] > tau:
                return _separated(top, d, tau)
    if not has_top:
        top = _local_max(sx, sy, d, tol)
        if top[0] > tau:
            return _separated(top, d, tau)

    # -- overlap: common-point candidates
    cands = [(rx, ry, 1), (0.0, 0.0, 0)]
    if has_pw:
        xa, ya, xb, yb = pw[6], pw[7], pw[8], pw[9]
        cands.append((xa, ya, 2))
        cands.append((xb, yb, 2))
        cands.append((0.5 * (xa + xb), 0.5 * (ya + yb), 2))
    for x, y, kind in cands:
        if common_point(x, y, d, bc, kind):
            return (_OVERLAP, 0.0, x, y, x - rx, y - ry, top[1], top[2], tau)
    # chords through the candidates along the four axes: on thin ellipses the
    # contact point slides along a flat side, but the chords still cross
    axes = ((co1, si1), (-si1, co1), (co2, si2), (-si2, co2))
    for x, y, _ in cands:
        for ux, uy in axes:
            ok, cx, cy = _chord_point(x, y, ux, uy, d, bc)
            if ok:
                return (_OVERLAP, 0.0, cx, cy, cx - rx, cy - ry, top[1], top[2], tau)
    # -- overlap from the contact function: the ellipses shrunk by sqrt(F) < 1
    # touch at a point lying (1 - sqrt(F)) min(a, b) deep in both
    if has_pw and pw[3] < 1.0 and (1.0 - math.sqrt(pw[3])) * min(a1, b1, a2, b2) > geo:
        x, y = _best_point(cands, d)
        return (_OVERLAP, 0.0, x, y, x - rx, y - ry, pw[4], pw[5], tau)

    out = _verdict(top, has_pw, pw[3], R1, R2, S, geo, tau, ratio, cands, d, False)
    if out[0] >= 0:
        return out
    # -- no certificate and no bound yet: exhaustive dual starts (every local
    # maximum with g > 0 is the one maximum, so their bounds combine)
    upper = top[3] if top[0] > 0 else math.inf
    for j in range(64):
        t = 2.0 * math.pi * j / 64
        cand = _local_max(math.cos(t), math.sin(t), d, tol)
        if cand[0] > 0:
            upper = min(upper, cand[3])
        if cand[0] > top[0]:
            top = cand
    top = (top[0], top[1], top[2], upper)
    if top[0] > tau:
        return _separated(top, d, tau)
    # the last resort: the primal bounds of the candidate points and of the
    # support points at the best dual direction.  Thin ellipses touching end
    # to end or along their flat sides have a contact function whose bound
    # (sqrt(F) - 1)(R1 + R2), and whose contact point, are far off; where
    # the dual is not positive its local maximum bounds nothing
    x1, y1 = _support_offset_scalar(top[1], top[2], a1, b1, co1, si1)
    x2, y2 = _support_offset_scalar(-top[1], -top[2], a2, b2, co2, si2)
    x2, y2 = x2 + rx, y2 + ry
    cands.append((x1, y1, 2))
    cands.append((x2, y2, 2))
    cands.append((0.5 * (x1 + x2), 0.5 * (y1 + y2), 2))
    out = _verdict(top, has_pw, pw[3], R1, R2, S, geo, tau, ratio, cands, d, True)
    if out[0] >= 0:
        return out
    if ratio > RATIO_LIMIT:
        return (_UNRESOLVED, 0.0, 0.0, 0.0, 0.0, 0.0, top[1], top[2], tau)
    return (_UNCERTIFIED, top[0], 0.0, 0.0, 0.0, 0.0, top[1], top[2], tau)


@_jitable
def _verdict(top, has_pw, F_up, R1, R2, S, geo, tau, ratio, cands, d, primal):
    r"""Touching (or unresolved) when the distance is proven to lie within the band; code -1 otherwise.

    The proven upper bounds on the distance: from the contact function
    (:math:`\sqrt{F_{up}} E_1` and :math:`\sqrt{F_{up}} E_2` touch), from a
    local maximum of the dual in the arc :math:`g > 0` (it is the global
    one), and with ``primal`` from the candidate points (:func:`_point_reach`).
    """
    rx, ry = d[0], d[1]
    reach = math.inf  # a proven upper bound on the distance
    if has_pw:
        reach = max(math.sqrt(F_up) - 1.0, 0.0) * (R1 + R2) + geo
    if top[0] > 0:
        # a local maximum in the arc g > 0 is the global one: the distance
        reach = min(reach, top[3] + geo)
    if primal:
        for x, y, _ in cands:
            # 4 EPS S: the rounding of the offset from c2
            reach = min(reach, _point_reach(x, y, d) + 4.0 * EPS * S + geo)
    if reach > _K_TOUCH * EPS * S:
        return (-1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if ratio > RATIO_LIMIT:
        return (_UNRESOLVED, 0.0, 0.0, 0.0, 0.0, 0.0, top[1], top[2], max(tau, reach))
    x, y = _best_point(cands, d)
    return (_TOUCH, 0.0, x, y, x - rx, y - ry, top[1], top[2], max(tau, reach))


@_jitable
def _point_reach(x, y, d):
    r"""An upper bound on the distance between the ellipses from one point (the offset ``(x, y)`` from :math:`c_1`).

    :math:`d(E_1, E_2) \le d(x, E_1) + d(x, E_2)` (triangle inequality);
    see :func:`_distance_bound`.
    """
    rx, ry, a1, b1, co1, si1, a2, b2, co2, si2 = d
    return _distance_bound(x, y, a1, b1, co1, si1) + _distance_bound(x - rx, y - ry, a2, b2, co2, si2)


@_jitable
def _distance_bound(x, y, a, b, co, si):
    r"""An upper bound on the distance from the offset ``p = (x, y)`` to the centred ellipse (floats).

    A computed level :math:`\tilde\ell(q)` is, up to a relative
    :math:`8\epsilon` (divisions, squares, sum), the exact level of a point
    :math:`q'` within :math:`4\epsilon|q|_1` of :math:`q` (the rounding of
    the rotation, as a displacement).  So a point :math:`q` with
    :math:`\tilde\ell(q)(1 + 8\epsilon) \le 1` proves
    :math:`d(p, E) \le |p - q| + 4\epsilon|q|_1` -- measured in distance, not
    in level (across a thin ellipse a displacement :math:`\delta` changes
    the level by :math:`\delta/\min(a, b)` but the distance by
    :math:`\delta` only).  Two points :math:`q` are tried: :math:`p` scaled
    radially to the level :math:`1 - 32\epsilon`, and :math:`p` moved along
    the shorter axis onto that level (close to the nearest point when the
    ellipse is thin and :math:`p` lies off its flat side).
    """
    lev = _levels1(x, y, a, b, co, si)
    if not lev < math.inf:
        return math.inf
    if lev * (1.0 + 8.0 * EPS) <= 1.0:
        return 4.0 * EPS * (abs(x) + abs(y))
    if a == 0.0 or b == 0.0:
        return math.inf
    target = 1.0 - 32.0 * EPS
    best = math.inf
    # radially
    t = math.sqrt(target / lev)
    qx, qy = x * t, y * t
    if _levels1(qx, qy, a, b, co, si) * (1.0 + 8.0 * EPS) <= 1.0:
        best = math.hypot(x - qx, y - qy) * (1.0 + 4.0 * EPS) + 4.0 * EPS * (abs(qx) + abs(qy))
    # along the shorter axis
    A = (x * co + y * si) / a
    B = (y * co - x * si) / b
    if b <= a and A * A < target:
        B = math.copysign(math.sqrt(target - A * A), B)
    elif a < b and B * B < target:
        A = math.copysign(math.sqrt(target - B * B), A)
    else:
        return best
    u, v = a * A, b * B
    qx, qy = u * co - v * si, u * si + v * co
    if _levels1(qx, qy, a, b, co, si) * (1.0 + 8.0 * EPS) <= 1.0:
        best = min(best, math.hypot(x - qx, y - qy) * (1.0 + 4.0 * EPS) + 4.0 * EPS * (abs(qx) + abs(qy)))
    return best


@_jitable
def _separated(top, d, tau):
    g, nx, ny = top[0], top[1], top[2]
    rx, ry, a1, b1, co1, si1, a2, b2, co2, si2 = d
    x1, y1 = _support_offset_scalar(nx, ny, a1, b1, co1, si1)
    x2, y2 = _support_offset_scalar(-nx, -ny, a2, b2, co2, si2)
    return (_SEP, g, x1, y1, x2, y2, nx, ny, tau)


@_jitable
def common_point(x, y, d, bc, kind):
    r"""Whether the offset ``(x, y)`` from :math:`c_1` lies in both ellipses, with round-off margins.

    ``kind`` says which offsets are exact: 0 ``x`` (the point is
    :math:`c_1`), 1 ``x - r`` (the point is :math:`c_2`), 2 neither; the
    rounding of :math:`r` is charged to the other ellipse.
    """
    rx, ry, a1, b1, co1, si1, a2, b2, co2, si2 = d
    ux, uy = x - rx, y - ry
    # the uncertain relative position of the two ellipses (the rounding of r
    # and, beyond RATIO_LIMIT, of the coordinates) is one displacement:
    # charge it to one ellipse only
    rel = _K_LEVEL * EPS * (abs(rx) + abs(ry)) + bc
    if kind == 0:  # the point is c1: exact in E1's frame
        d1, d2 = 0.0, rel
    elif kind == 1:  # the point is c2: exact in E2's frame
        d1, d2 = rel, 0.0
    else:
        d1 = _K_LEVEL * EPS * (abs(x) + abs(y))
        d2 = _K_LEVEL * EPS * (abs(ux) + abs(uy)) + rel
    return _inside1(x, y, a1, b1, co1, si1, d1) and _inside1(ux, uy, a2, b2, co2, si2, d2)


@_jitable
def _chord_interval(px, py, ux, uy, a, b, co, si, level):
    """``(ok, t1, t2)``: the parameters ``t1 <= t <= t2`` with level ``<= level`` on the line
    ``p + t u`` (``p`` an offset from the centre); ``ok`` False when there are none."""
    if a == 0.0 or b == 0.0:
        return False, 0.0, 0.0
    p = (px * co + py * si) / a
    q = (py * co - px * si) / b
    du = (ux * co + uy * si) / a
    dv = (uy * co - ux * si) / b
    A = du * du + dv * dv
    B = p * du + q * dv  # half the linear coefficient
    C = p * p + q * q - level
    disc = B * B - A * C
    if not disc > 0 or not A > 0:
        return False, 0.0, 0.0
    root = math.sqrt(disc)
    far = -B - math.copysign(root, B)  # no cancellation
    t1, t2 = far / A, (C / far if far != 0 else 0.0)
    return True, min(t1, t2), max(t1, t2)


@_jitable
def _chord_point(x, y, ux, uy, d, bc):
    r"""``(ok, px, py)``: a certified common point on the line through the offset ``(x, y)`` along ``u``.

    Both chords (where each level is at most 1 minus a margin) are solved as
    quadratics in the line parameter; the midpoint of their intersection is
    checked by :func:`common_point`.
    """
    rx, ry, a1, b1, co1, si1, a2, b2, co2, si2 = d
    ok1, lo1, hi1 = _chord_interval(x, y, ux, uy, a1, b1, co1, si1, 1.0)
    ok2, lo2, hi2 = _chord_interval(x - rx, y - ry, ux, uy, a2, b2, co2, si2, 1.0)
    if not (ok1 and ok2):
        return False, 0.0, 0.0
    lo, hi = max(lo1, lo2), min(hi1, hi2)
    if not lo < hi:
        return False, 0.0, 0.0
    t = 0.5 * (lo + hi)
    px, py = x + t * ux, y + t * uy
    return common_point(px, py, d, bc, 2), px, py


@_jitable
def _best_point(cands, d):
    """The candidate offset with the smallest larger level (the nearest to a common point)."""
    rx, ry, a1, b1, co1, si1, a2, b2, co2, si2 = d
    best_v = math.inf
    best_x = best_y = 0.0
    first = True
    for x, y, _ in cands:
        v = max(_levels1(x, y, a1, b1, co1, si1), _levels1(x - rx, y - ry, a2, b2, co2, si2))
        if first or v < best_v:
            best_v, best_x, best_y = v, x, y
            first = False
    return best_x, best_y


# ---------------------------------------------------------------------------
# Entry points of the scalar kernel
# ---------------------------------------------------------------------------

@_jitable
def _normalise_one(x1, y1, a1, b1, co1, si1, x2, y2, a2, b2, co2, si2):
    """:func:`normalise` for one pair in floats: the 14 fields of :class:`Pairs` (``e`` an int)."""
    big = max(abs(x1), abs(y1), abs(x2), abs(y2), a1, b1, a2, b2)
    e0 = math.frexp(big)[1]
    rx = math.ldexp(x2, -e0) - math.ldexp(x1, -e0)
    ry = math.ldexp(y2, -e0) - math.ldexp(y1, -e0)
    rmax = max(abs(rx), abs(ry))
    e = max(math.frexp(rmax)[1] + e0 if rmax > 0 else -(10**6), math.frexp(max(a1, b1))[1], math.frexp(max(a2, b2))[1])
    rx, ry = math.ldexp(rx, e0 - e), math.ldexp(ry, e0 - e)
    a1, b1, a2, b2 = math.ldexp(a1, -e), math.ldexp(b1, -e), math.ldexp(a2, -e), math.ldexp(b2, -e)
    mc = math.ldexp(max(abs(x1), abs(y1), abs(x2), abs(y2)), -e)
    smin = min(a1, b1, a2, b2)
    Ln = max(abs(rx), abs(ry), a1, b1, a2, b2)
    shape_ratio = Ln / smin if smin > 0 else math.inf
    ratio = max(Ln, mc) / smin if smin > 0 else math.inf
    bc = _K_COORD * EPS * mc if ratio > RATIO_LIMIT else 0.0
    return (rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, e, bc, ratio, shape_ratio)


def normalise_scalar(c1, f1, c2, f2):
    """:func:`normalise` for one pair in Python floats; returns a tuple of the :class:`Pairs` fields."""
    a1, b1, co1, si1 = f1
    a2, b2, co2, si2 = f2
    return _normalise_one(float(c1[0]), float(c1[1]), float(a1), float(b1), float(co1), float(si1),
                          float(c2[0]), float(c2[1]), float(a2), float(b2), float(co2), float(si2))


@_jitable
def _ldexp_jit(x, e):
    """``x 2^e``, ``inf`` (with the sign of ``x``) beyond the float range."""
    if e > 2200:
        e = 2200
    elif e < -2200:
        e = -2200
    if x == 0.0 or not (abs(x) < math.inf):
        return x
    m, k = math.frexp(x)
    if k + e > 1024:
        return math.copysign(math.inf, x)
    return math.ldexp(x, e)


@_njit
def _distance_one(x1, y1, a1, b1, co1, si1, x2, y2, a2, b2, co2, si2):
    """One pair, raw input: normalised, :func:`_pair_code`, scaled back (floats).

    Returns ``(code, distance, p1x, p1y, p2x, p2y, nx, ny, resolution,
    ratio)`` in the input's units (for ``_UNRESOLVED``, ``resolution`` is
    the round-off band).
    """
    P = _normalise_one(x1, y1, a1, b1, co1, si1, x2, y2, a2, b2, co2, si2)
    code, d, o1x, o1y, o2x, o2y, nx, ny, r = _pair_code(P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9],
                                                        P[11], P[12], P[13])
    e = P[10]
    return (code, _ldexp_jit(d, e), x1 + _ldexp_jit(o1x, e), y1 + _ldexp_jit(o1y, e), x2 + _ldexp_jit(o2x, e),
            y2 + _ldexp_jit(o2y, e), nx, ny, _ldexp_jit(r, e), P[12])


@_njit
def _distance_rows(c1, a1, b1, co1, si1, c2, a2, b2, co2, si2, dist, p1, p2, ov, nrm, touch, res):
    """:func:`_distance_one` on every row, written to the output arrays.

    Stops at the first pair that is unresolved or uncertified and returns
    ``(code, row, ratio, band)``; ``(0, -1, 0, 0)`` when every pair is
    answered.
    """
    for k in range(c1.shape[0]):
        code, d, x1, y1, x2, y2, nx, ny, r, ratio = _distance_one(
            c1[k, 0], c1[k, 1], a1[k], b1[k], co1[k], si1[k], c2[k, 0], c2[k, 1], a2[k], b2[k], co2[k], si2[k])
        if code >= _UNRESOLVED:
            return code, k, ratio, r
        dist[k] = d
        p1[k, 0] = x1
        p1[k, 1] = y1
        p2[k, 0] = x2
        p2[k, 1] = y2
        ov[k] = code != _SEP
        nrm[k, 0] = nx
        nrm[k, 1] = ny
        touch[k] = code == _TOUCH
        res[k] = r
    return 0, -1, 0.0, 0.0


@_njit
def _normalised_rows(rows, rx, ry, a1, b1, co1, si1, a2, b2, co2, si2, bc, ratio, shape_ratio,
                     dist, o1, o2, ov, nrm, touch, res):
    """:func:`_pair_code` on normalised pairs, written to the output rows ``rows[i]`` (normalised units).

    Returns ``(code, i, ratio, band)`` for the first pair that is unresolved
    or uncertified (``i`` its position in the inputs), ``(0, -1, 0, 0)``
    otherwise.
    """
    for i in range(rows.shape[0]):
        code, d, x1, y1, x2, y2, nx, ny, r = _pair_code(rx[i], ry[i], a1[i], b1[i], co1[i], si1[i], a2[i], b2[i],
                                                        co2[i], si2[i], bc[i], ratio[i], shape_ratio[i])
        if code >= _UNRESOLVED:
            return code, i, ratio[i], r
        k = rows[i]
        dist[k] = d
        o1[k, 0] = x1
        o1[k, 1] = y1
        o2[k, 0] = x2
        o2[k, 1] = y2
        ov[k] = code != _SEP
        nrm[k, 0] = nx
        nrm[k, 1] = ny
        touch[k] = code == _TOUCH
        res[k] = r
    return 0, -1, 0.0, 0.0


def distance_scalar(c1, s1, c2, s2):
    """The certified distance of one pair (Python floats): :func:`pair_scalar` on the normalised pair.

    ``s1, s2`` are factors ``(a, b, cos phi, sin phi)`` or shape entries.
    Returns ``(distance, p1, p2, overlap, normal, touching, resolution)``.

    Raises
    ------
    Unresolved
        For a pair beyond double precision (``index`` 0).
    """
    if len(s1) == 3:
        s1 = tuple(float(v[0]) for v in factors_from_q([np.array([x]) for x in s1]))
    if len(s2) == 3:
        s2 = tuple(float(v[0]) for v in factors_from_q([np.array([x]) for x in s2]))
    args = (float(c1[0]), float(c1[1]), *(float(x) for x in s1), float(c2[0]), float(c2[1]), *(float(x) for x in s2))
    code, d, x1, y1, x2, y2, nx, ny, r, ratio = _distance_one(*args)
    if code == _UNRESOLVED:
        raise Unresolved(0, ratio, r)
    if code == _UNCERTIFIED:
        pair_scalar(*normalise_scalar(c1, s1, c2, s2))  # raises the SolverError with its message
    return d, (x1, y1), (x2, y2), code != _SEP, (nx, ny), code == _TOUCH, r


def _ldexp_inf(x: float, e: int) -> float:
    try:
        return math.ldexp(x, e)
    except OverflowError:
        return math.inf


# ---------------------------------------------------------------------------
# Compiled entry points with one signature each
# ---------------------------------------------------------------------------

_ROWS = None
_NORMALISED = None


def _signature(*kinds):
    """A numba signature of ``"ro1"``/``"ro2"`` (read-only 1-D/2-D float arrays, any layout, so that
    writable, read-only and strided inputs all convert to it: one compilation), ``"w1"``/``"w2"``
    (writable float arrays), ``"b1"`` (writable bool) and ``"i1"`` (read-only int64)."""
    from numba import types

    table = {
        "ro1": types.Array(types.float64, 1, "A", readonly=True),
        "ro2": types.Array(types.float64, 2, "A", readonly=True),
        "i1": types.Array(types.int64, 1, "A", readonly=True),
        "w1": types.Array(types.float64, 1, "C"),
        "w2": types.Array(types.float64, 2, "C"),
        "wa2": types.Array(types.float64, 2, "A"),
        "b1": types.Array(types.boolean, 1, "C"),
        "ba1": types.Array(types.boolean, 1, "A"),
        "wa1": types.Array(types.float64, 1, "A"),
    }
    return tuple(table[k] for k in kinds)


def _rows_compiled():
    """:func:`_distance_rows`, compiled (or loaded from numba's cache) on first use for one signature."""
    global _ROWS
    if _ROWS is None:
        _distance_rows.compile(_signature("ro2", "ro1", "ro1", "ro1", "ro1", "ro2", "ro1", "ro1", "ro1", "ro1",
                                          "w1", "w2", "w2", "b1", "w2", "b1", "w1"))
        _distance_rows.disable_compile()
        _ROWS = _distance_rows
    return _ROWS


def _normalised_compiled():
    """:func:`_normalised_rows`, compiled on first use for one signature (outputs of any layout)."""
    global _NORMALISED
    if _NORMALISED is None:
        _normalised_rows.compile(_signature("i1", *["ro1"] * 13, "wa1", "wa2", "wa2", "ba1", "wa2", "ba1", "wa1"))
        _normalised_rows.disable_compile()
        _NORMALISED = _normalised_rows
    return _NORMALISED
