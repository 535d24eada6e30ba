r"""Many tiny QPs at once: one projection per agent onto its half-rows, boxes and speed disc.

Shared low-level code of the safety filters (:mod:`optformation.control.decentralised`
and :mod:`optformation.control.safety_filter`); no validation here.

Problem
-------
For each agent (in the scaled variables :math:`z = (u_x, u_y, \sigma\omega)`,
:math:`\sigma = \sqrt{w}` the square root of the heading-rate weight, so that
the objective is Euclidean):

.. math::

    \min_z\ \|z - \hat z\|^2 \quad\text{s.t.}\quad
    g_k\cdot z \ge c_k\ (k = 1..m),\quad |z_3| \le s_3,\quad
    |z_1|, |z_2| \le u_{max},\quad \|(z_1, z_2)\| \le v_{max}.

Method
------
The linear constraints are solved exactly by the dual active-set method of
Goldfarb and Idnani [1]_ for the identity Hessian: start from the
unconstrained minimum :math:`z = \hat z`, add the most violated constraint
:math:`p` by a step along the projection :math:`d` of :math:`g_p` on the null
space of the active normals (dropping an active constraint whose multiplier
reaches zero first), until no constraint is violated; a constraint whose
normal depends on the active ones with no multiplier that can decrease proves
infeasibility.  The speed disc is handled after the linear rows: if their
optimum :math:`z_L` keeps :math:`|u| \le v_{max}` it is the answer;
otherwise the disc is active at the optimum (were it inactive, the optimum
would be a local, hence the global, minimum over the linear rows alone), so
the optimum lies on the cylinder :math:`|u| = v_{max}`:

- the cylinder's closest point to :math:`\hat z` within the bounds of
  :math:`z_3` (:math:`u = v_{max}\hat u/|\hat u|`, :math:`z_3` clipped) is
  the optimum whenever it satisfies the rows;
- when no row couples :math:`z_3` with :math:`u` (circles, frozen or
  non-turning agents: *planar*), the optimum is on the circle
  :math:`|u| = v_{max}`, where the distance to :math:`\hat u` grows with
  the angle from :math:`\hat u`'s direction; so on the feasible arc that
  holds it, it is that direction or an end of the arc, a point where a
  row's line meets the circle: the feasible candidate closest to
  :math:`\hat z` among those (at most :math:`2m + 1`) is the optimum, in
  :math:`O(m^2)` flops;
- otherwise (a turning agent whose row couples :math:`z_3` with :math:`u`)
  the disc enters the active-set method by lazily generated tangent cuts
  :math:`n\cdot u \le v_{max}` at the current direction :math:`n = u/|u|`
  (each a valid outer constraint, so the iterates are optima of outer
  relaxations and converge to the optimum), at most ``MAXCUTS`` per agent.

A final radial scaling makes :math:`|u| \le v_{max}` hold exactly.

Scaling :math:`z \to t z` with :math:`t \in [0, 1]` keeps every constraint
with :math:`c_k \le 0` and every box satisfied; this is how a last round-off
violation is removed, and why stopping (:math:`z = 0`) is always feasible
when every :math:`c_k \le 0`.  An agent whose QP is infeasible (possible
only with some :math:`c_k > 0`) or exceeds the iteration limit gets
:math:`z = 0` and status 1.

The kernel is compiled by numba when it is installed (``HAVE_NUMBA``), and
runs as plain Python otherwise (same results, slower).

References
----------
.. [1] D. Goldfarb and A. Idnani, "A numerically stable dual method for
   solving strictly convex quadratic programs", Math. Programming 27 (1983)
   1-33.
"""

from __future__ import annotations

import math

import numpy as np

try:  # pragma: no cover - exercised by the environment
    import numba as _numba

    HAVE_NUMBA = True
    _njit = _numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def _njit(f):
        return f


__all__ = ["HAVE_NUMBA", "MAXCUTS", "assemble_rows", "bound_controls", "components", "main_blockers", "solve_agent_qps",
           "solve_into"]

#: tangent cuts of the speed disc per agent
MAXCUTS = 32


@_njit
def _rows(G, c, k0, k1, s3, umax, vmax, Gk, ck):
    """The agent's rows normalised, then the bounds of z_3 and the boxes, into ``Gk, ck``.

    Returns ``(m_rows, m, fixed3)`` (``m_rows = -1``: a zero row with ``c > 0``, infeasible)."""
    m = 0
    fixed3 = s3 <= 0.0
    # the agent's rows, normalised
    for k in range(k0, k1):
        g0 = G[k, 0]
        g1 = G[k, 1]
        g2 = 0.0 if fixed3 else G[k, 2]
        nn = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        if nn < 1e-300:
            if c[k] > 0.0:
                return -1, 0, fixed3
            continue
        Gk[m, 0] = g0 / nn
        Gk[m, 1] = g1 / nn
        Gk[m, 2] = g2 / nn
        ck[m] = c[k] / nn
        m += 1
    m_rows = m
    if not fixed3:
        Gk[m, 0] = 0.0
        Gk[m, 1] = 0.0
        Gk[m, 2] = -1.0
        ck[m] = -s3
        m += 1
        Gk[m, 0] = 0.0
        Gk[m, 1] = 0.0
        Gk[m, 2] = 1.0
        ck[m] = -s3
        m += 1
    if umax < vmax:
        for sgn in (1.0, -1.0):
            Gk[m, 0] = -sgn
            Gk[m, 1] = 0.0
            Gk[m, 2] = 0.0
            ck[m] = -umax
            m += 1
            Gk[m, 0] = 0.0
            Gk[m, 1] = -sgn
            Gk[m, 2] = 0.0
            ck[m] = -umax
            m += 1
    return m_rows, m, fixed3


@_njit
def _active_set(Gk, ck, m, z, act, lam, scale, disc, vmax):
    """The dual active-set method from ``z`` (the target) on rows ``Gk[:m] . z >= ck[:m]``; with ``disc``,
    tangent cuts of the speed disc are added lazily (module docstring).  Returns ``(status, m)``."""
    tol = 1e-12
    nA = 0
    cuts = 0
    r = np.zeros(3)
    d = np.zeros(3)
    max_outer = 4 * (m + MAXCUTS) + 20
    converged = False
    for _outer in range(max_outer):
        # most violated constraint (rows are unit normals)
        p = -1
        worst = -tol * scale
        for k in range(m):
            inact = False
            for q in range(nA):
                if act[q] == k:
                    inact = True
            if inact:
                continue
            s = Gk[k, 0] * z[0] + Gk[k, 1] * z[1] + Gk[k, 2] * z[2] - ck[k]
            if s < worst:
                worst = s
                p = k
        if p < 0:
            if disc and cuts < MAXCUTS:
                sp = math.hypot(z[0], z[1])
                if sp > vmax * (1.0 + 1e-13):
                    Gk[m, 0] = -z[0] / sp
                    Gk[m, 1] = -z[1] / sp
                    Gk[m, 2] = 0.0
                    ck[m] = -vmax
                    p = m
                    m += 1
                    cuts += 1
            if p < 0:
                converged = True
                break
        lam_p = 0.0
        gp0 = Gk[p, 0]
        gp1 = Gk[p, 1]
        gp2 = Gk[p, 2]
        added = False
        for _inner in range(8):
            # r = (N^T N)^{-1} N^T g_p, d = g_p - N r
            if nA == 0:
                d[0] = gp0
                d[1] = gp1
                d[2] = gp2
            elif nA == 1:
                a = act[0]
                r[0] = Gk[a, 0] * gp0 + Gk[a, 1] * gp1 + Gk[a, 2] * gp2
                d[0] = gp0 - r[0] * Gk[a, 0]
                d[1] = gp1 - r[0] * Gk[a, 1]
                d[2] = gp2 - r[0] * Gk[a, 2]
            elif nA == 2:
                a = act[0]
                b = act[1]
                g12 = Gk[a, 0] * Gk[b, 0] + Gk[a, 1] * Gk[b, 1] + Gk[a, 2] * Gk[b, 2]
                ra = Gk[a, 0] * gp0 + Gk[a, 1] * gp1 + Gk[a, 2] * gp2
                rb = Gk[b, 0] * gp0 + Gk[b, 1] * gp1 + Gk[b, 2] * gp2
                det = 1.0 - g12 * g12
                if det < 1e-14:
                    det = 1e-14
                r[0] = (ra - g12 * rb) / det
                r[1] = (rb - g12 * ra) / det
                d[0] = gp0 - r[0] * Gk[a, 0] - r[1] * Gk[b, 0]
                d[1] = gp1 - r[0] * Gk[a, 1] - r[1] * Gk[b, 1]
                d[2] = gp2 - r[0] * Gk[a, 2] - r[1] * Gk[b, 2]
            else:
                # three independent normals span R^3: d = 0, r = N^{-1} g_p
                a = act[0]
                b = act[1]
                e = act[2]
                m00, m01, m02 = Gk[a, 0], Gk[b, 0], Gk[e, 0]
                m10, m11, m12 = Gk[a, 1], Gk[b, 1], Gk[e, 1]
                m20, m21, m22 = Gk[a, 2], Gk[b, 2], Gk[e, 2]
                det = (m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20)
                       + m02 * (m10 * m21 - m11 * m20))
                if abs(det) < 1e-14:
                    det = 1e-14 if det >= 0 else -1e-14
                r[0] = (gp0 * (m11 * m22 - m12 * m21) - m01 * (gp1 * m22 - m12 * gp2)
                        + m02 * (gp1 * m21 - m11 * gp2)) / det
                r[1] = (m00 * (gp1 * m22 - m12 * gp2) - gp0 * (m10 * m22 - m12 * m20)
                        + m02 * (m10 * gp2 - gp1 * m20)) / det
                r[2] = (m00 * (m11 * gp2 - gp1 * m21) - m01 * (m10 * gp2 - gp1 * m20)
                        + gp0 * (m10 * m21 - m11 * m20)) / det
                d[0] = 0.0
                d[1] = 0.0
                d[2] = 0.0
            dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
            t2 = math.inf
            # a normal within 1e-6 of the span of the active ones counts as dependent (no ill-conditioned pairs,
            # e.g. two successive tangent cuts of the disc: the older one is then dropped)
            if dd > 1e-12:
                viol = ck[p] - (gp0 * z[0] + gp1 * z[1] + gp2 * z[2])
                t2 = viol / dd if viol > 0.0 else 0.0
            t1 = math.inf
            blk = -1
            for q in range(nA):
                if r[q] > 1e-12:
                    ratio = lam[q] / r[q]
                    if ratio < t1:
                        t1 = ratio
                        blk = q
            if t1 == math.inf and t2 == math.inf:
                return 1, m  # infeasible
            if t2 <= t1:
                for t in range(3):
                    z[t] += t2 * d[t]
                for q in range(nA):
                    lam[q] -= t2 * r[q]
                lam_p += t2
                act[nA] = p
                lam[nA] = lam_p
                nA += 1
                added = True
                break
            # partial step: drop the blocking constraint
            if dd > 1e-12:
                for t in range(3):
                    z[t] += t1 * d[t]
            for q in range(nA):
                lam[q] -= t1 * r[q]
            lam_p += t1
            for q in range(blk, nA - 1):
                act[q] = act[q + 1]
                lam[q] = lam[q + 1]
            nA -= 1
        if not added:
            return 1, m
        if nA > 3:  # pragma: no cover - independence keeps at most 3
            return 1, m
    if not converged:
        return 1, m
    return 0, m


@_njit
def _finish(Gk, ck, m_rows, z, disc, vmax, umax, fixed3, s3, scale):
    """The exact bounds and the removal of a round-off violation of the rows; returns the status."""
    # exact bounds: the speed disc by a radial scaling, the boxes by clipping
    if disc:
        # a margin of a few ulps, so that |u| <= v_max whichever correctly rounded hypot checks it
        vin = vmax * (1.0 - 8e-16)
        sp = math.hypot(z[0], z[1])
        if sp > vin:
            f = vin / sp
            z[0] *= f
            z[1] *= f
            z[2] *= f
    if umax < math.inf:
        z[0] = min(max(z[0], -umax), umax)
        z[1] = min(max(z[1], -umax), umax)
    if fixed3:
        z[2] = 0.0
    else:
        z[2] = min(max(z[2], -s3), s3)
    # the rows: a round-off violation is removed by scaling towards the stop
    tfac = 1.0
    for k in range(m_rows):
        v = Gk[k, 0] * z[0] + Gk[k, 1] * z[1] + Gk[k, 2] * z[2]
        if v < ck[k]:
            if ck[k] >= 0.0:
                if v < ck[k] - 1e-9 * scale:
                    z[0] = 0.0
                    z[1] = 0.0
                    z[2] = 0.0
                    return 1
            else:
                f = ck[k] / v
                if f < tfac:
                    tfac = f
    if tfac < 1.0:
        z[0] *= tfac
        z[1] *= tfac
        z[2] *= tfac
    return 0




@_njit
def _feasible(Gk, ck, m, x0, x1, x2, tol):
    """Whether ``(x0, x1, x2)`` satisfies the rows ``Gk[:m]`` to within ``tol``."""
    for k in range(m):
        if Gk[k, 0] * x0 + Gk[k, 1] * x1 + Gk[k, 2] * x2 - ck[k] < -tol:
            return False
    return True


@_njit
def _disc_candidates(Gk, ck, m, zh0, zh1, zh2, vmax, planar, tol, z):
    r"""The optimum when the speed disc is active, by enumeration (module docstring); False if not found.

    The optimum lies on the cylinder :math:`|u| = v_{max}` (the linear rows' optimum leaves the disc).
    Tried first: the cylinder's closest point within the bounds of :math:`z_3` (:math:`u = v_{max}\hat
    u/|\hat u|`, :math:`z_3 = \hat z_3` clipped), optimal when it satisfies the rows.  When the problem is planar (no row
    couples :math:`z_3` with :math:`u`, so :math:`z_3` is settled by its own bounds), every point of the
    circle :math:`|u| = v_{max}` that meets a row's line is a candidate too: on the circle the distance to
    :math:`\hat u` grows with the angle from :math:`\hat u`, so the optimum over a feasible arc is
    :math:`\hat u`'s direction or an end of the arc, which lies on a row's line.
    """
    # z_3 on the cylinder's closest point: its own bounds (the rows (0, 0, +-1))
    x2 = zh2
    for k in range(m):
        if Gk[k, 0] == 0.0 and Gk[k, 1] == 0.0 and Gk[k, 2] != 0.0:
            lim = ck[k] / Gk[k, 2]
            if Gk[k, 2] > 0.0:
                x2 = max(x2, lim)
            else:
                x2 = min(x2, lim)
    sp = math.hypot(zh0, zh1)
    if sp > 0.0:
        x0 = vmax * (zh0 / sp)
        x1 = vmax * (zh1 / sp)
        if _feasible(Gk, ck, m, x0, x1, x2, tol):
            z[0] = x0
            z[1] = x1
            z[2] = x2
            return True
    if not planar:
        return False
    best = math.inf
    found = False
    for k in range(m):
        g0 = Gk[k, 0]
        g1 = Gk[k, 1]
        gn = math.hypot(g0, g1)
        if gn == 0.0:
            continue
        n0 = g0 / gn
        n1 = g1 / gn
        cc = ck[k] / gn
        if abs(cc) > vmax:
            continue
        h = math.sqrt(max(vmax * vmax - cc * cc, 0.0))
        for sgn in (1.0, -1.0):
            x0 = cc * n0 - sgn * h * n1
            x1 = cc * n1 + sgn * h * n0
            f = (x0 - zh0) ** 2 + (x1 - zh1) ** 2
            if f < best and _feasible(Gk, ck, m, x0, x1, x2, tol):
                best = f
                z[0] = x0
                z[1] = x1
                z[2] = x2
                found = True
    return found


@_njit
def _solve_one(G, c, k0, k1, zh0, zh1, zh2, s3, umax, vmax, Gk, ck, act, lam, z):
    """One agent; returns 0 (solved) or 1 (infeasible / limit: z = 0)."""
    m_rows, m, fixed3 = _rows(G, c, k0, k1, s3, umax, vmax, Gk, ck)
    if m_rows < 0:
        z[0] = 0.0
        z[1] = 0.0
        z[2] = 0.0
        return 1
    if fixed3:
        zh2 = 0.0
    disc = vmax < math.inf
    scale = 1.0 + abs(zh0) + abs(zh1) + abs(zh2)
    # the linear rows first; the disc only if their optimum leaves it
    z[0] = zh0
    z[1] = zh1
    z[2] = zh2
    st, m2 = _active_set(Gk, ck, m, z, act, lam, scale, False, vmax)
    if st == 0 and disc and math.hypot(z[0], z[1]) > vmax * (1.0 + 1e-13):
        planar = True
        for k in range(m_rows):
            if Gk[k, 2] != 0.0:
                planar = False
        if not _disc_candidates(Gk, ck, m, zh0, zh1, zh2, vmax, planar, 1e-12 * scale, z):
            # tangent cuts of the disc (the general case: a row couples z_3 with u)
            z[0] = zh0
            z[1] = zh1
            z[2] = zh2
            st, m2 = _active_set(Gk, ck, m, z, act, lam, scale, True, vmax)
    if st != 0:
        z[0] = 0.0
        z[1] = 0.0
        z[2] = 0.0
        return 1
    return _finish(Gk, ck, m_rows, z, disc, vmax, umax, fixed3, s3, scale)


@_njit
def _workspace(agents, ptr):
    """The per-agent solve's work arrays, sized for the agent with the most rows (rows, bounds, cuts)."""
    mmax = 0
    for a in agents:
        k = ptr[a + 1] - ptr[a]
        if k > mmax:
            mmax = k
    cap = mmax + 6 + MAXCUTS + 1
    return np.empty((cap, 3)), np.empty(cap), np.zeros(4, dtype=np.int64), np.zeros(4), np.zeros(3)


@_njit
def _solve_many(agents, ptr, G, c, zhat, s3, umax, vmax, out, status):
    Gk, ck, act, lam, z = _workspace(agents, ptr)
    for a in agents:
        st = _solve_one(G, c, ptr[a], ptr[a + 1], zhat[a, 0], zhat[a, 1], zhat[a, 2], s3[a], umax, vmax,
                        Gk, ck, act, lam, z)
        out[a, 0] = z[0]
        out[a, 1] = z[1]
        out[a, 2] = z[2]
        status[a] = st


def solve_agent_qps(agents, ptr, G, c, zhat, s3, u_max: float, v_max: float):
    r"""Solve the QPs of ``agents`` (module docstring), in scaled variables.

    Parameters
    ----------
    agents : int array (K,)
        The agents to solve.
    ptr : int array (N + 1,)
        Rows of agent ``a`` are ``G[ptr[a]:ptr[a + 1]]``, ``c[...]``.
    G : (R, 3), c : (R,)
        Rows :math:`g\cdot z \ge c`.
    zhat : (N, 3)
        Targets :math:`\hat z`.
    s3 : (N,)
        Bounds of :math:`|z_3|` (0: :math:`z_3 = 0`).
    u_max, v_max : float
        Component and Euclidean speed bounds (``inf``: none).

    Returns
    -------
    z : (N, 3)
        Solutions for ``agents`` (other rows are zero).
    status : int8 (N,)
        0 solved, 1 stopped (infeasible or iteration limit).
    """
    N = zhat.shape[0]
    out = np.zeros((N, 3))
    status = np.zeros(N, dtype=np.int8)
    agents = np.ascontiguousarray(agents, dtype=np.int64)
    if agents.size:
        _solve_many(agents, np.ascontiguousarray(ptr, dtype=np.int64), np.ascontiguousarray(G, dtype=float),
                    np.ascontiguousarray(c, dtype=float), np.ascontiguousarray(zhat, dtype=float),
                    np.ascontiguousarray(s3, dtype=float), float(u_max), float(v_max), out, status)
    return out, status


@_njit
def _bound_many(x, umax, vmax, om, mode):
    """In place: ``x[:, 2]`` clipped to ``om``; ``u`` clipped (mode 0), scaled radially (1) or projected (2)."""
    n = x.shape[0]
    Gk = np.empty((6 + MAXCUTS + 1, 3))
    ck = np.empty(6 + MAXCUTS + 1)
    act = np.zeros(4, dtype=np.int64)
    lam = np.zeros(4)
    z = np.zeros(3)
    G0 = np.zeros((0, 3))
    c0 = np.zeros(0)
    vin = vmax * (1.0 - 8e-16)
    for a in range(n):
        x[a, 2] = min(max(x[a, 2], -om[a]), om[a])
        if mode == 0:
            x[a, 0] = min(max(x[a, 0], -umax), umax)
            x[a, 1] = min(max(x[a, 1], -umax), umax)
        elif mode == 1:
            # a margin of a few ulps, so that |u| <= v_max whichever correctly rounded hypot checks it
            sp = math.hypot(x[a, 0], x[a, 1])
            if sp > vin:
                f = vin / sp
                x[a, 0] *= f
                x[a, 1] *= f
        else:
            st = _solve_one(G0, c0, 0, 0, x[a, 0], x[a, 1], 0.0, 0.0, umax, vmax, Gk, ck, act, lam, z)
            if st == 0:
                x[a, 0] = z[0]
                x[a, 1] = z[1]
            else:  # pragma: no cover - round-off only: clip, then scale into the disc (feasible, not optimal)
                y0 = min(max(x[a, 0], -umax), umax)
                y1 = min(max(x[a, 1], -umax), umax)
                sp = math.hypot(y0, y1)
                f = min(1.0, vin / max(sp, 1e-300))
                x[a, 0] = y0 * f
                x[a, 1] = y1 * f


def bound_controls(xhat: np.ndarray, u_max: float, v_max: float, omega_max) -> np.ndarray:
    r"""The projection of controls ``(N, 3)`` = ``(u_x, u_y, omega)`` on the bounds.

    :math:`|\omega_i| \le \omega_{max}` (scalar or ``(N,)``) by clipping;
    :math:`|u_{i,x}|, |u_{i,y}| \le u_{max}` and :math:`|u_i| \le v_{max}`:
    a radial scaling when the disc lies inside the box (:math:`v_{max} \le
    u_{max}`), a clip when the box lies inside the disc (:math:`\sqrt2 u_{max}
    \le v_{max}`), otherwise the exact projection on their intersection by
    the per-agent QP without rows.  The result satisfies the bounds exactly.
    """
    x = np.array(xhat, dtype=float, copy=True, order="C")
    om = np.ascontiguousarray(np.broadcast_to(np.asarray(omega_max, dtype=float), x.shape[:1]))
    if v_max == math.inf or math.sqrt(2.0) * u_max <= v_max:
        mode = 0
    elif v_max <= u_max:
        mode = 1
    else:
        mode = 2
    if x.shape[0]:
        _bound_many(x, float(u_max), float(v_max), om, mode)
    return x


# ---------------------------------------------------------------------------
# the decentralised filter's step, assembled in a few passes
# ---------------------------------------------------------------------------

@_njit
def _assemble(N, centers, i, j, p1, p2, nrm, dist, circle, sig, x0, gamma, d_safe, margin,
              Gi, Gj, half, ptr, owner, pair_of, other, G, G_other, viol_rows, viol_pair, need):
    P = i.shape[0]
    for p in range(P):
        a = i[p]
        b = j[p]
        n0 = nrm[p, 0]
        n1 = nrm[p, 1]
        xi0 = p1[p, 0] - centers[a, 0]
        xi1 = p1[p, 1] - centers[a, 1]
        yj0 = p2[p, 0] - centers[b, 0]
        yj1 = p2[p, 1] - centers[b, 1]
        Gi[p, 0] = -n0
        Gi[p, 1] = -n1
        Gi[p, 2] = 0.0 if circle[a] else -(-n0 * xi1 + n1 * xi0)
        Gj[p, 0] = n0
        Gj[p, 1] = n1
        Gj[p, 2] = 0.0 if circle[b] else -n0 * yj1 + n1 * yj0
        h = -gamma * (dist[p] - d_safe - margin)
        half[p] = min(0.5 * h, 0.0)
    # rows grouped by agent: each agent's rows as pair members i first, then j, in pair order
    for a in range(N + 1):
        ptr[a] = 0
    for p in range(P):
        ptr[i[p] + 1] += 1
        ptr[j[p] + 1] += 1
    for a in range(N):
        ptr[a + 1] += ptr[a]
    fill = ptr[:N].copy()
    for side in range(2):
        for p in range(P):
            a = i[p] if side == 0 else j[p]
            o = j[p] if side == 0 else i[p]
            r = fill[a]
            fill[a] += 1
            owner[r] = a
            pair_of[r] = p
            other[r] = o
            for k in range(3):
                G[r, k] = Gi[p, k] if side == 0 else Gj[p, k]
                G_other[r, k] = Gj[p, k] if side == 0 else Gi[p, k]
            G[r, 2] /= sig[a]
    for p in range(P):
        viol_pair[p] = False
    for a in range(N):
        need[a] = False
    for r in range(2 * P):
        a = owner[r]
        v = G[r, 0] * x0[a, 0] + G[r, 1] * x0[a, 1] + G[r, 2] * x0[a, 2] * sig[a]
        viol_rows[r] = v < half[pair_of[r]]
        if viol_rows[r]:
            viol_pair[pair_of[r]] = True
            need[a] = True


def assemble_rows(centers, i, j, point1, point2, normal, distance, circle, sig, x0, gamma, d_safe, margin):
    r"""Rows of the decentralised filter's step, grouped by agent.

    For each pair :math:`(i, j)`: the gradients ``Gi, Gj`` ``(P, 3)`` of
    :func:`optformation.control.safety_filter.barrier_rows` (heading column 0
    for circles) and the half budget :math:`\min(-\tfrac12\gamma(d - d_{safe}
    - m), 0)`; the ``2P`` rows grouped by agent (agent ``a``'s are
    ``ptr[a]:ptr[a + 1]``, as the first agent of its pairs, then as the second,
    in pair order) with ``owner``, ``pair_of``, ``other``, ``G`` (heading
    column divided by ``sig[owner]``: the scaled variables) and ``G_other``
    (the other agent's gradient); the rows and pairs the controls ``x0``
    violate and the agents that have such a row (``need``).  Returns a dict.
    """
    N = centers.shape[0]
    P = i.shape[0]
    out = {"Gi": np.empty((P, 3)), "Gj": np.empty((P, 3)), "half": np.empty(P), "ptr": np.zeros(N + 1, np.int64),
           "owner": np.empty(2 * P, np.int64), "pair_of": np.empty(2 * P, np.int64),
           "other": np.empty(2 * P, np.int64), "G": np.empty((2 * P, 3)), "G_other": np.empty((2 * P, 3)),
           "viol_rows": np.empty(2 * P, np.bool_), "viol_pair": np.empty(P, np.bool_), "need": np.empty(N, np.bool_)}
    c = np.ascontiguousarray
    _assemble(N, c(centers, dtype=float), c(i, dtype=np.int64), c(j, dtype=np.int64), c(point1, dtype=float),
              c(point2, dtype=float), c(normal, dtype=float), c(distance, dtype=float), c(circle, dtype=np.bool_),
              c(sig, dtype=float), c(x0, dtype=float), float(gamma), float(d_safe), float(margin),
              out["Gi"], out["Gj"], out["half"], out["ptr"], out["owner"], out["pair_of"], out["other"], out["G"],
              out["G_other"], out["viol_rows"], out["viol_pair"], out["need"])
    return out


@_njit
def _blockers(i, j, nrm, u, viol, blocker, push, toward):
    for p in range(i.shape[0]):
        if not viol[p]:
            continue
        for side in range(2):
            a = i[p] if side == 0 else j[p]
            o = j[p] if side == 0 else i[p]
            s = 1.0 if side == 0 else -1.0
            n0 = s * nrm[p, 0]
            n1 = s * nrm[p, 1]
            sp = n0 * u[a, 0] + n1 * u[a, 1]
            if sp <= 0.0:
                continue
            if blocker[a] < 0 or sp > push[a] or (sp == push[a] and o < blocker[a]):
                blocker[a] = o
                push[a] = sp
                toward[a, 0] = n0
                toward[a, 1] = n1


def main_blockers(n: int, i, j, normal, u, viol):
    r"""The main blocker of every agent: ``(blocker (N,) int, push (N,), toward (N, 2))``.

    Among the pairs ``viol`` (whose row the controls ``u`` violate), agent
    :math:`i`'s blockers are the neighbours :math:`b` it pushes towards,
    :math:`s_{ib} = n_{ib}\cdot u_i > 0` (:math:`n_{ib}` the unit normal from
    :math:`E_i` to :math:`E_b`); the main one maximises :math:`s_{ib}` (ties:
    the lowest index).  ``blocker`` is -1, ``push`` 0 and ``toward`` 0 for an
    agent without blockers.
    """
    blocker = np.full(n, -1, dtype=np.int64)
    push = np.zeros(n)
    toward = np.zeros((n, 2))
    if len(i):
        c = np.ascontiguousarray
        _blockers(c(i, dtype=np.int64), c(j, dtype=np.int64), c(normal, dtype=float), c(u, dtype=float),
                  c(viol, dtype=np.bool_), blocker, push, toward)
    return blocker, push, toward


@_njit
def _solve_into(agents, ptr, G, c, xhat, sig, s3, frozen, umax, vmax, omax, out, ok):
    Gk, ck, act, lam, z = _workspace(agents, ptr)
    for a in agents:
        fz = frozen[a]
        st = _solve_one(G, c, ptr[a], ptr[a + 1], xhat[a, 0], xhat[a, 1], xhat[a, 2] * sig[a],
                        0.0 if fz else s3[a], umax, vmax, Gk, ck, act, lam, z)
        if st == 0:
            out[a, 0] = z[0]
            out[a, 1] = z[1]
            out[a, 2] = 0.0 if fz else min(max(z[2] / sig[a], -omax), omax)
            ok[a] = True
        else:
            out[a, 0] = 0.0
            out[a, 1] = 0.0
            out[a, 2] = 0.0
            ok[a] = False


def solve_into(agents, ptr, G, c, xhat, sig, s3, frozen, u_max: float, v_max: float, omega_max: float, out, ok) -> None:
    r"""The per-agent QPs of ``agents`` in the filter's own variables, written into ``out`` (N, 3) and ``ok`` (N,).

    Agent ``a`` has target :math:`\hat z = (\hat u, \sigma_a\hat\omega)`
    (``xhat`` unscaled, ``sig`` the scales), rows ``G[ptr[a]:ptr[a+1]] . z >=
    c[...]`` and :math:`|z_3| \le s_3` (0 when ``frozen``); ``out[a]`` gets
    :math:`(u, z_3/\sigma_a)` with the heading rate clipped to
    :math:`\pm\omega_{max}` (0 when frozen) and ``ok[a]`` True, or the stop
    and False (see :func:`solve_agent_qps`).  Other rows are untouched.
    """
    if len(agents):
        cc = np.ascontiguousarray
        _solve_into(cc(agents, dtype=np.int64), cc(ptr, dtype=np.int64), cc(G, dtype=float), cc(c, dtype=float),
                    cc(xhat, dtype=float), cc(sig, dtype=float), cc(s3, dtype=float), cc(frozen, dtype=np.bool_),
                    float(u_max), float(v_max), float(omega_max), out, ok)


@_njit
def _components(n, i, j, label):
    for a in range(n):
        label[a] = a
    for p in range(i.shape[0]):
        # union by the smaller root, with path halving
        x = i[p]
        while label[x] != x:
            label[x] = label[label[x]]
            x = label[x]
        y = j[p]
        while label[y] != y:
            label[y] = label[label[y]]
            y = label[y]
        if x < y:
            label[y] = x
        elif y < x:
            label[x] = y
    for a in range(n):
        r = a
        while label[r] != r:
            r = label[r]
        label[a] = r


def components(n: int, i, j) -> np.ndarray:
    """Connected components of the graph on ``n`` nodes with edges ``(i[k], j[k])`` (union-find): ``label (n,)``,
    the smallest node of each node's component."""
    label = np.empty(n, dtype=np.int64)
    if n:
        _components(n, np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64), label)
    return label
