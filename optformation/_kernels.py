r"""Exact distance kernels between ellipses: raw arrays in, raw arrays out.

Shared low-level code of the package (public to its modules, private to
users: import from :mod:`optformation.separation` instead).  Every function
here takes centres ``(n, 2)`` and shape components ``q = (q11, q12, q22)``
(each ``(n,)``, the entries of :math:`Q = R\,\mathrm{diag}(a^2, b^2)R^\top`)
and does no validation.  The mathematics is in the docstring of
:mod:`optformation.separation`.

References
----------
.. [1] J. W. Perram and M. S. Wertheim, "Statistical mechanics of hard
   ellipsoids. I. Overlap algorithm and the contact function", J. Comput.
   Phys. 58 (1985) 409-416.
.. [2] S. Boyd and L. Vandenberghe, *Convex Optimization*, Cambridge
   University Press, 2004, Section 8.2 (distance between convex sets and its
   dual by separating hyperplanes).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "CHUNK",
    "contact_kernel",
    "dual_terms",
    "distance_kernel",
    "distance_scalar",
    "shape_components_scalar",
]

#: pairs per cache-sized chunk of :func:`distance_kernel`
CHUNK = 16384

# ---------------------------------------------------------------------------
# Raw vectorised kernels (arrays of equal length, no validation)
# ---------------------------------------------------------------------------

def contact_coefficients(rx, ry, a11, a12, a22, b11, b12, b22):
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


def contact_newton(coef, lam, lo, hi, iters: int):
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


def contact_point(rx, ry, a11, a12, a22, dq, lam, coef):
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


def contact_kernel(rx, ry, a11, a12, a22, b11, b12, b22, iters: int = 60):
    r"""Maximise the Perram-Wertheim function; returns ``(lam, F, wx, wy)``.

    ``w = M(\lambda^*)^{-1} r`` is normal to both scaled ellipses at the
    contact point :math:`c_1 + (1-\lambda^*) Q_1 w`.
    """
    coef, dq, lam = contact_coefficients(rx, ry, a11, a12, a22, b11, b12, b22)
    lam, _, _, _ = contact_newton(coef, lam, np.zeros_like(lam), np.ones_like(lam), iters)
    F, wx, wy = contact_point(rx, ry, a11, a12, a22, dq, lam, coef)
    return lam, F, wx, wy


def dual_terms(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, ta, tb):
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


def dual_ascent(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, max_iter: int = 80, handoff: int = 0):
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
    g, g1, g2 = dual_terms(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, ta, tb)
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
        gc, g1c, g2c = dual_terms(cx, cy, *w[:10])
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


def distance_kernel(c1, q1, c2, q2):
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
        for s in range(0, n, CHUNK):
            e = min(n, s + CHUNK)
            sl = slice(s, e)
            out = distance_chunk(c1[sl], [q[sl] for q in q1], c2[sl], [q[sl] for q in q2])
            dist[sl], p1[sl], p2[sl], ov[sl], nrm[sl] = out
    return dist, p1, p2, ov, nrm


def distance_chunk(c1, q1, c2, q2):
    r"""One cache-sized chunk of :func:`distance_kernel`.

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
    if m <= SCALAR_BELOW:
        return scalar_rows(np.arange(m), c1, q1, c2, q2, (np.zeros(m), np.empty((m, 2)), np.empty((m, 2)),
                                                          np.zeros(m, dtype=bool), np.empty((m, 2))))
    coef, dq, lam = contact_coefficients(rx, ry, a11, a12, a22, b11, b12, b22)
    lo = np.zeros(m)
    hi = np.ones(m)
    lam, lo, hi, _ = contact_newton(coef, lam, lo, hi, 3)
    F, wx, wy = contact_point(rx, ry, a11, a12, a22, dq, lam, coef)
    mu1 = (1.0 - lam) ** 2 * (a11 * wx * wx + 2.0 * a12 * wx * wy + a22 * wy * wy)
    mu2 = lam * lam * (b11 * wx * wx + 2.0 * b12 * wx * wy + b22 * wy * wy)
    sep = (mu1 > 1.0) & (mu2 > 1.0)
    # both scale factors <= 1: the contact point lies in both ellipses
    overlap = (mu1 <= 1.0) & (mu2 <= 1.0)
    unsure = np.nonzero(~(sep | overlap))[0]
    scalar = np.zeros(m, dtype=bool)
    if unsure.size:
        cu = tuple(c[unsure] for c in coef)
        lu, _, _, conv = contact_newton(cu, lam[unsure], lo[unsure], hi[unsure], 12)
        # the slow tail of the contact function is finished by the scalar kernel
        scalar[unsure[~conv]] = True
        Fu, wxu, wyu = contact_point(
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
        vx, vy, g, pend = dual_ascent(
            normal[idj, 0], normal[idj, 1], rx[idj], ry[idj], *sub1, *sub2, max_iter=40, handoff=HANDOFF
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
        scalar_rows(np.nonzero(scalar)[0], c1, q1, c2, q2, out)
    return out


#: batches at most this long go through the scalar kernel (numpy's per-call
#: overhead dominates below it)
SCALAR_BELOW = 32
#: the dual ascent hands its last few unfinished entries to the scalar kernel
HANDOFF = 4


def scalar_rows(rows, c1, q1, c2, q2, out):
    """Fill ``out = (dist, p1, p2, overlap, normal)`` at ``rows`` with :func:`distance_scalar`."""
    dist, p1, p2, overlap, normal = out
    for k in rows.tolist():
        d, a, b, ov, nrm = distance_scalar(
            (float(c1[k, 0]), float(c1[k, 1])), (float(q1[0][k]), float(q1[1][k]), float(q1[2][k])),
            (float(c2[k, 0]), float(c2[k, 1])), (float(q2[0][k]), float(q2[1][k]), float(q2[2][k])),
        )
        dist[k] = d
        p1[k] = a
        p2[k] = b
        overlap[k] = ov
        normal[k] = nrm
    return out


def distance_scalar(c1, q1, c2, q2):
    """The kernel of :func:`distance_chunk` for one pair, in Python floats.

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
        # the convergence tests of the vectorised ascent (dual_ascent)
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



def shape_components_scalar(e) -> tuple[float, float, float]:
    """``(q11, q12, q22)`` of one ellipse as Python floats."""
    c, sn = math.cos(e.heading), math.sin(e.heading)
    a2, b2 = e.a * e.a, e.b * e.b
    return a2 * c * c + b2 * sn * sn, (a2 - b2) * c * sn, a2 * sn * sn + b2 * c * c
