r"""The geometric median of a planar point set, by a certified Newton method (compiled by numba).

The exact mapper's free translation (:func:`optformation.assignment.assign`,
``free_translation=True``, ``cost="sum"``) needs, at every round of its
alternation, the offset :math:`c` minimising the total moving distance for a
fixed permutation: the *geometric median* of the residuals
:math:`z_i = p_i - f_{\pi(i)}`,

.. math::

    c^\star = \arg\min_{c \in \mathbb R^2} f(c), \qquad
    f(c) = \sum_{i=1}^n |z_i - c| .

It is the second-order cone program that :class:`optformation.assignment._Centre`
hands to clarabel; a mapper run inside a simulation solves it several times per
step, and the interior-point solve (with its set-up) was half of a thesis
controller's step.  Here :math:`f` is minimised directly by Newton's method,
with gradient and Hessian (away from the points)

.. math::

    \nabla f(c) = -\sum_i u_i, \qquad
    \nabla^2 f(c) = \sum_i \frac{I - u_i u_i^\top}{|z_i - c|},
    \qquad u_i = \frac{z_i - c}{|z_i - c|},

and an Armijo backtracking line search (the full step once the Newton
decrement is below the round-off of :math:`f`, where the Armijo test can no
longer see a decrease), so that :math:`f` decreases at every iteration and convergence is quadratic near :math:`c^\star` (where the Hessian
is positive definite: the points are not all on one line).

Certificate
-----------
The answer is returned only with a certificate of optimality from the convex
first-order conditions; otherwise the caller falls back to the SOCP.

- Away from the points, by Lagrange duality: :math:`f(c) = \max\{\sum_i
  w_i^\top (z_i - c) : |w_i| \le 1\}`, so for every :math:`w` with
  :math:`|w_i| \le 1` and :math:`\sum_i w_i = 0`, :math:`\sum_i w_i^\top z_i
  \le f(c^\star)`.  The unit vectors :math:`u_i` shifted by their mean
  :math:`\bar g = \frac1n \sum_i u_i = -\nabla f(c)/n` and scaled,
  :math:`w_i = (u_i - \bar g)/(1 + |\bar g|)`, are such a point, and
  :math:`f(c) - \sum_i w_i^\top z_i = \bigl(f(c)|\bar g| + \bar g^\top
  \sum_i (z_i - c)\bigr)/(1 + |\bar g|) \le 2|\bar g| f(c)`: the relative
  gap is at most :math:`2|\nabla f(c)|/n`, and the answer is returned when
  that is at most :data:`GAP_TOL` (clarabel's own default relative gap is
  :math:`10^{-8}`).
- At or next to points: with :math:`K` the points within :data:`CLUSTER` of
  :math:`c` and :math:`s = \sum_{i \notin K} u_i`, the choice :math:`w_i =
  u_i` off :math:`K`, :math:`w_k = -s/|K|` on it is dual feasible when
  :math:`|s| \le |K|`, with gap at most :math:`2\sum_{k \in K} |z_k - c|`
  (the minimiser of a point set is often one of its points, or next to a
  cluster of them: the agents already in the formation); certified when the
  relative gap bound is at most :data:`GAP_TOL`.  Inside a cluster tighter
  than that tolerance allows (agents resting in their slots to
  :math:`10^{-9}`) the bound is sharpened: with :math:`v_k` the unit vectors
  to the cluster's points and :math:`r = s + \sum_K v_k` (minus the
  gradient), :math:`w_k = (1-\beta) v_k + q`, :math:`q = -((1-\beta) r +
  \beta s)/|K|`, is feasible for :math:`\beta = |r|/(|K| - |s| - |r|)`,
  with gap at most :math:`2\beta \sum_K |z_k - c|`: small where the
  iterate is the cluster's own optimum to the cluster's scale, which is as
  far as a double can place it (:func:`_cluster_certified`).  At a single point
  :math:`z_j` of multiplicity :math:`m` this is the exact test
  :math:`|\sum_{z_i \ne z_j} u_i| \le m` (the subdifferential of :math:`f` at
  :math:`z_j` is :math:`\{-\sum_{z_i \ne z_j} u_i + v : |v| \le m\}`),
  applied exactly at :math:`z_j` whenever an iterate comes close to
  the nearest point; when it fails, an iterate drawn into :math:`z_j` (where
  :math:`f` is not differentiable) steps out along the steepest descent
  direction :math:`s/|s|`, :math:`s = \sum_{z_i \ne z_j} u_i` (the
  modification of Weiszfeld's method by Vardi and Zhang).

Collinear point sets whose minimiser is not one of their points (where
:math:`f` is piecewise linear along the line, and the Newton step undefined)
and any run that does not certify within the iteration cap return
``ok = False``.

References
----------
.. [1] E. Weiszfeld, "Sur le point pour lequel la somme des distances de n
   points donnes est minimum", Tohoku Math. J. 43 (1937) 355-386.
.. [2] Y. Vardi and C.-H. Zhang, "The multivariate L1-median and associated
   data depth", PNAS 97 (2000) 1423-1426.
.. [3] S. Boyd and L. Vandenberghe, *Convex Optimization*, Cambridge
   University Press, 2004 (Section 9.5: Newton's method with backtracking).
"""

from __future__ import annotations

import math

import numpy as np

from ._kernels import _njit

__all__ = ["geometric_median", "GAP_TOL"]

#: certificate of an interior minimiser: the relative duality gap ``2 |grad f| / n <= GAP_TOL``
GAP_TOL = 1e-9
#: radius (points scaled to ``max |z| <= 1``) of the cluster of points around an iterate in the
#: certificate of a minimiser at or next to points (see :func:`_cluster_certified`)
CLUSTER = 1e-6
#: iteration cap of the Newton method (quadratic convergence takes a handful)
MAX_ITER = 60


@_njit
def _objective(Z, cx, cy):
    s = 0.0
    for i in range(Z.shape[0]):
        s += math.hypot(Z[i, 0] - cx, Z[i, 1] - cy)
    return s


@_njit
def _at_point(Z, j):
    """The optimality test at the point ``Z[j]``, and the way out of it when it fails.

    Returns ``(optimal, ex, ey, slope, curvature)``: ``optimal`` when
    ``|s| <= m`` with ``s`` the sum of the unit vectors from ``Z[j]`` to the
    other points and ``m`` the multiplicity of ``Z[j]``; else the direction of
    steepest descent ``e = s/|s|``, the one-sided derivative ``m - |s| < 0``
    of ``f`` along it and the curvature of the other points' terms along it.
    """
    px, py = Z[j, 0], Z[j, 1]
    sx = 0.0
    sy = 0.0
    m = 0
    for i in range(Z.shape[0]):
        dx = Z[i, 0] - px
        dy = Z[i, 1] - py
        d = math.hypot(dx, dy)
        if d == 0.0:
            m += 1
        else:
            sx += dx / d
            sy += dy / d
    ns = math.hypot(sx, sy)
    if ns <= m:
        return True, 0.0, 0.0, 0.0, 0.0
    ex = sx / ns
    ey = sy / ns
    h = 0.0
    for i in range(Z.shape[0]):
        dx = Z[i, 0] - px
        dy = Z[i, 1] - py
        d = math.hypot(dx, dy)
        if d > 0.0:
            c = (dx * ex + dy * ey) / d
            h += (1.0 - c * c) / d
    return False, ex, ey, m - ns, h


@_njit
def _cluster_certified(Z, cx, cy, f, tol):
    """The duality certificate with the points within :data:`CLUSTER` of ``c`` taken as one cluster ``K``.

    With ``s`` the sum of the unit vectors ``u_i`` of the other points,
    ``v_k`` those of the cluster's points (0 for a point at ``c``) and
    ``r = s + sum_K v_k`` (minus the gradient), the choice ``w_i = u_i`` off
    ``K`` and ``w_k = (1 - beta) v_k + q`` on it, ``q = -((1 - beta) r +
    beta s)/|K|``, sums to zero, and ``|w_k| <= 1`` when ``|(1 - beta) r +
    beta s| <= beta |K|``, which holds for ``beta = |r| / (|K| - |s| - |r|)``
    (when positive and at most 1) and for ``beta = 1`` when ``|s| <= |K|``.
    Its gap is ``sum_K (beta d_k - q . (z_k - c)) <= 2 beta sum_K d_k``,
    certified when that (with a round-off allowance) is at most ``tol f(c)``.
    ``beta = 1`` is the plain cluster bound ``2 sum_K d_k``; a small ``beta``
    certifies a minimiser inside a cluster of points that agree to far less
    than ``tol`` (agents resting in their slots), where the directions to
    the cluster's points are settled only to the cluster's scale.
    """
    sx = 0.0
    sy = 0.0
    vx = 0.0
    vy = 0.0
    k = 0
    near = 0.0
    for i in range(Z.shape[0]):
        dx = Z[i, 0] - cx
        dy = Z[i, 1] - cy
        d = math.hypot(dx, dy)
        if d <= CLUSTER:
            k += 1
            near += d
            if d > 0.0:
                vx += dx / d
                vy += dy / d
        else:
            sx += dx / d
            sy += dy / d
    ns = math.hypot(sx, sy)
    if k == 0 or ns > k:
        return False
    nr = math.hypot(sx + vx, sy + vy)
    beta = 1.0
    room = k - ns - nr
    if room > 0.0:
        beta = min(1.0, nr / room)
    return 2.0 * beta * near + 1e-15 * f <= tol * f


@_njit
def _median_kernel(Z, tol, max_iter):
    n = Z.shape[0]
    cx = 0.0
    cy = 0.0
    for i in range(n):
        cx += Z[i, 0]
        cy += Z[i, 1]
    cx /= n
    cy /= n
    f = _objective(Z, cx, cy)
    tested = -1
    escapes = 0
    for _ in range(max_iter):
        gx = 0.0
        gy = 0.0
        hxx = 0.0
        hxy = 0.0
        hyy = 0.0
        dmin = math.inf
        jmin = 0
        for i in range(n):
            dx = Z[i, 0] - cx
            dy = Z[i, 1] - cy
            d = math.hypot(dx, dy)
            if d < dmin:
                dmin = d
                jmin = i
            if d == 0.0:
                continue
            ux = dx / d
            uy = dy / d
            gx -= ux
            gy -= uy
            w = 1.0 / d
            hxx += w * (1.0 - ux * ux)
            hxy -= w * ux * uy
            hyy += w * (1.0 - uy * uy)
        if dmin <= CLUSTER and _cluster_certified(Z, cx, cy, f, tol):
            return cx, cy, True
        # close to a point: is that point the minimiser?  (tested exactly at the point)  If not, step
        # out of it along the steepest descent direction: Newton's iterates can be drawn into a point
        # that is not the minimiser, where f is not differentiable
        if dmin < 1e-3 and (jmin != tested or dmin < 1e-9):
            tested = jmin
            optimal, ex, ey, dslope, curv = _at_point(Z, jmin)
            if optimal:
                return Z[jmin, 0], Z[jmin, 1], True
            if dmin < 1e-9:
                escapes += 1
                if escapes > 4:
                    return cx, cy, False
                px, py = Z[jmin, 0], Z[jmin, 1]
                fp = _objective(Z, px, py)
                t = -dslope / curv if curv > 0.0 else 1.0
                t = min(t, 2.0)
                found = False
                for _ls in range(60):
                    fn = _objective(Z, px + t * ex, py + t * ey)
                    if fn < fp + 1e-4 * t * dslope:
                        found = True
                        break
                    t *= 0.5
                if not found:
                    return cx, cy, False
                cx, cy, f = px + t * ex, py + t * ey, fn
                continue
        if dmin > 0.0 and 2.0 * math.hypot(gx, gy) <= tol * n:
            return cx, cy, True
        det = hxx * hyy - hxy * hxy
        tr = hxx + hyy
        if dmin > 0.0 and det > 1e-12 * tr * tr:
            sx = -(hyy * gx - hxy * gy) / det
            sy = -(hxx * gy - hxy * gx) / det
        else:
            sx = -gx
            sy = -gy
        slope = gx * sx + gy * sy
        if not slope < 0.0:
            sx = -gx
            sy = -gy
            slope = -(gx * gx + gy * gy)
            if not slope < 0.0:
                return cx, cy, False
        t = 1.0
        moved = False
        if -slope <= 1e-12 * (1.0 + f):
            # the Newton decrement is below the round-off of f: the Armijo test cannot see the decrease,
            # so the full step is taken (the quadratic region); the certificate is checked at the next iterate
            nx = cx + sx
            ny = cy + sy
            fn = _objective(Z, nx, ny)
            if fn <= f + 1e-13 * (1.0 + f):
                moved = True
        for _ls in range(0 if moved else 60):
            nx = cx + t * sx
            ny = cy + t * sy
            fn = _objective(Z, nx, ny)
            if fn <= f + 1e-4 * t * slope:
                moved = True
                break
            t *= 0.5
        if not moved or (nx == cx and ny == cy):
            return cx, cy, False
        cx, cy, f = nx, ny, fn
    return cx, cy, False


@_njit
def _median_scaled(R, tol, max_iter):
    """Shift and scale ``R`` to its own box (``max |z| = 1``), run the kernel, map the answer back."""
    n = R.shape[0]
    lox = hix = R[0, 0]
    loy = hiy = R[0, 1]
    for i in range(n):
        x = R[i, 0]
        y = R[i, 1]
        if not (math.isfinite(x) and math.isfinite(y)):
            return 0.0, 0.0, False
        lox = min(lox, x)
        hix = max(hix, x)
        loy = min(loy, y)
        hiy = max(hiy, y)
    mx = 0.5 * (lox + hix)
    my = 0.5 * (loy + hiy)
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(R[i, 0] - mx), abs(R[i, 1] - my))
    if not scale > 0.0:
        return mx, my, True
    Z = np.empty((n, 2))
    for i in range(n):
        Z[i, 0] = (R[i, 0] - mx) / scale
        Z[i, 1] = (R[i, 1] - my) / scale
    cx, cy, ok = _median_kernel(Z, tol, max_iter)
    return mx + scale * cx, my + scale * cy, ok


def geometric_median(R: np.ndarray) -> np.ndarray | None:
    r"""The geometric median :math:`\arg\min_c \sum_i |r_i - c|` of ``R`` (shape ``(n, 2)``), or None.

    Newton's method with backtracking on the points shifted and scaled to
    their own box (so the certificate's tolerance is relative); the answer is
    returned only when certified optimal (see the module's docstring), else
    ``None`` (collinear points, or no certificate within :data:`MAX_ITER`
    iterations): the caller then solves the SOCP.

    Examples
    --------
    >>> geometric_median(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0]])).tolist()
    [1.0, 1.0]
    >>> geometric_median(np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])).tolist()  # a point is the minimiser
    [1.0, 0.0]
    """
    R = np.asarray(R, dtype=np.float64)
    if R.ndim != 2 or R.shape[1] != 2 or R.shape[0] == 0:
        return None
    cx, cy, ok = _median_scaled(R, GAP_TOL, MAX_ITER)
    return np.array([cx, cy]) if ok else None
