r"""Kinematics of ellipses moving at constant velocities: when do they meet?

Shared low-level code below the controllers (Chapter 4's event-triggered
control, its rotation step Algorithm 9) and the bench: the first contact of
two ellipses along a relative velocity (the collision distance and time of
eqs. 4.9-4.12, exactly), the exact time of impact of two moving, rotating
ellipses (conservative advancement), and the collision sets of eq. (4.8).

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Chapter 4
   (eqs. 4.8-4.12).
.. [2] B. Mirtich, *Impulse-based Dynamic Simulation of Rigid Body Systems*,
   PhD thesis, UC Berkeley, 1996 (conservative advancement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validate import as_array, as_choice, as_float, as_int
from .errors import ValidationError
from .geometry import EllipseArray, broadcast_pair, support, support_points
from .separation import distances

__all__ = [
    "CollisionTimes",
    "collision_times",
    "disc_collision_times",
    "TimeOfImpact",
    "time_of_impact",
    "collision_set",
]

_HALF_PI = 0.5 * math.pi


# ---------------------------------------------------------------------------
# collision distance and time along the relative velocity (4.9)-(4.11)
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class CollisionTimes:
    r"""First contact of :math:`E_2 + t v` with :math:`E_1` (see :func:`collision_times`).

    Attributes
    ----------
    time : ndarray, shape (n,)
        Collision time :math:`t^* \ge 0` (4.11); ``inf`` when the pair never
        collides along :math:`v`, 0 when it overlaps now.
    distance : ndarray, shape (n,)
        Collision distance :math:`d^{col} = t^*|v|` (4.10); ``inf`` / 0 as
        ``time``.
    t_enter, t_exit : ndarray, shape (n,)
        Entering and leaving times of the whole line :math:`t\in\mathbb R`
        (``+inf`` / ``-inf`` when the line misses).
    point1, point2 : ndarray, shape (n, 2)
        The points of eq. (4.9) on :math:`E_1` and :math:`E_2` at time 0
        (parallel tangents, connecting segment parallel to :math:`v`); NaN
        when the line misses.
    normal : ndarray, shape (n, 2)
        The common normal :math:`n^*` at first contact (outward from
        :math:`E_1`); NaN when the line misses.
    """

    time: np.ndarray
    distance: np.ndarray
    t_enter: np.ndarray
    t_exit: np.ndarray
    point1: np.ndarray
    point2: np.ndarray
    normal: np.ndarray

    def __len__(self) -> int:
        return self.time.shape[0]


def _as_vectors(name: str, v: Any, n: int) -> np.ndarray:
    arr = as_array(name, v)
    if arr.shape == (2,):
        arr = np.broadcast_to(arr, (n, 2))
    if arr.shape != (n, 2):
        raise ValidationError(name, v, f"must have shape (2,) or ({n}, 2), got {arr.shape}")
    return np.asarray(arr, dtype=float)


def _line_contact(A: EllipseArray, B: EllipseArray, a: np.ndarray, w: np.ndarray, max_iter: int = 100):
    r"""Root of :math:`F(s) = w\cdot s_K(n(s))`, :math:`n(s) = \cos s\,a + \sin s\,w`.

    :math:`K = A - B`, :math:`s_K(n) = s_A(n) - s_B(-n)`.  :math:`F` is
    non-decreasing on :math:`[-\pi/2, \pi/2]` (it is the derivative of the
    convex :math:`\tau \mapsto h_K(a + \tau w)` at :math:`\tau = \tan s`); a
    root exists iff :math:`F(-\pi/2) = -h_K(-w) \le 0 \le h_K(w) =
    F(\pi/2)`, i.e. iff the line :math:`\mathbb R a` meets :math:`K`.
    Safeguarded Newton (bisection whenever a step leaves the bracket), started
    from the answer for the discs of radius :math:`\sqrt{\mathrm{tr}\,Q/2}`.

    Returns ``(hit, n, x)``: whether the line meets :math:`K`, the normal at
    the root and :math:`x = s_K(n)` (on the line).
    """
    m = a.shape[0]
    dc = A.centers - B.centers
    a11, a12, a22 = A.q
    b11, b12, b22 = B.q
    # F(+-pi/2) = +-h_K(+-w)
    hK_w = support(A, w) + support(B, -w)
    hK_mw = support(A, -w) + support(B, w)
    hit = (hK_w >= 0.0) & (hK_mw >= 0.0)
    ax, ay, wx, wy = a[:, 0], a[:, 1], w[:, 0], w[:, 1]
    wdc = wx * dc[:, 0] + wy * dc[:, 1]
    R = np.sqrt(0.5 * (a11 + a22)) + np.sqrt(0.5 * (b11 + b22))
    s = np.arcsin(np.clip(-wdc / R, -0.999, 0.999))
    lo = np.full(m, -_HALF_PI)
    hi = np.full(m, _HALF_PI)
    active = hit.copy()
    # wQ is constant: (w^T Q)
    wqa_x, wqa_y = a11 * wx + a12 * wy, a12 * wx + a22 * wy
    wqb_x, wqb_y = b11 * wx + b12 * wy, b12 * wx + b22 * wy
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(max_iter):
            if not active.any():
                break
            cs, sn = np.cos(s), np.sin(s)
            nx, ny = cs * ax + sn * wx, cs * ay + sn * wy
            dx, dy = -sn * ax + cs * wx, -sn * ay + cs * wy
            qa_x, qa_y = a11 * nx + a12 * ny, a12 * nx + a22 * ny
            qb_x, qb_y = b11 * nx + b12 * ny, b12 * nx + b22 * ny
            ha = np.sqrt(nx * qa_x + ny * qa_y)
            hb = np.sqrt(nx * qb_x + ny * qb_y)
            wna = wqa_x * nx + wqa_y * ny
            wnb = wqb_x * nx + wqb_y * ny
            F = wdc + wna / ha + wnb / hb
            dF = ((wqa_x * dx + wqa_y * dy) / ha - wna * (qa_x * dx + qa_y * dy) / ha**3
                  + (wqb_x * dx + wqb_y * dy) / hb - wnb * (qb_x * dx + qb_y * dy) / hb**3)
            pos = F > 0
            hi = np.where(active & pos, s, hi)
            lo = np.where(active & ~pos, s, lo)
            step = F / dF
            newton = s - step
            ok = (dF > 0) & (newton >= lo) & (newton <= hi)
            snew = np.where(ok, newton, 0.5 * (lo + hi))
            snew = np.where(F == 0.0, s, snew)
            done = (ok & (np.abs(step) <= 1e-15 * (1.0 + np.abs(s)))) | (F == 0.0) | (hi - lo <= 1e-15)
            s = np.where(active, snew, s)
            active &= ~done
    cs, sn = np.cos(s), np.sin(s)
    n = cs[:, None] * a + sn[:, None] * w
    x = support_points(A, n) - support_points(B, -n)
    return hit, n, x


def collision_times(e1, e2, v, *, exit: bool = True) -> CollisionTimes:
    r"""Collision distance and time of :math:`E_1` and :math:`E_2` along the
    relative velocity :math:`v` (thesis eqs. 4.9-4.11), exactly.

    :math:`E_2` moves relative to :math:`E_1` with the held velocity
    :math:`v = u_2 - u_1` (the thesis's :math:`\Delta v_{ij} = u_j - u_i`).
    The first contact is the ray cast of the Minkowski difference
    :math:`K = E_1 - E_2` along :math:`v` (module docstring): the entering
    time :math:`t_{enter} = \max_{n\cdot v<0} h_K(n)/(n\cdot v)` is found as
    the root of the monotone optimality condition :math:`w\cdot s_K(n) = 0`.

    Parameters
    ----------
    e1, e2 : Ellipse, EllipseArray or sequence of Ellipse
        Of equal length, or one of them of length 1 (broadcast).
    v : array_like, shape (2,) or (n, 2)
        Velocity of :math:`E_2` relative to :math:`E_1`.
    exit : bool
        Compute ``t_exit`` for every pair (default); with False only where
        it decides the answer (:math:`t_{enter} \le 0`); elsewhere it is
        reported as ``inf`` (it exceeds :math:`t_{enter} > 0`).

    Returns
    -------
    CollisionTimes
        ``time`` :math:`t^*` (``inf`` when the pair never collides along
        :math:`v`: the line misses :math:`K`, :math:`t_{exit} < 0`, or
        :math:`v = 0` with disjoint agents; 0 when they overlap now),
        ``distance`` :math:`t^*|v|` (4.10), the points of (4.9) and the
        common normal.
    """
    A, B = broadcast_pair(e1, e2)
    n = len(A)
    V = _as_vectors("v", v, n)
    speed = np.hypot(V[:, 0], V[:, 1])
    moving = speed > 0
    t_enter = np.full(n, np.inf)
    t_exit = np.full(n, -np.inf)
    p1 = np.full((n, 2), np.nan)
    p2 = np.full((n, 2), np.nan)
    nrm = np.full((n, 2), np.nan)
    im = np.flatnonzero(moving)
    if im.size:
        Am, Bm = A[im], B[im]
        vh = V[im] / speed[im, None]
        w = np.stack([-vh[:, 1], vh[:, 0]], axis=1)
        hit, n_e, x_e = _line_contact(Am, Bm, -vh, w)
        te = np.einsum("ij,ij->i", vh, x_e) / speed[im]
        tx = np.full(im.size, np.nan)
        need = hit if exit else hit & (te <= 0.0)
        if np.any(need):
            k = np.flatnonzero(need)
            _, _, x_x = _line_contact(Am[k], Bm[k], vh[k], w[k])
            tx[k] = np.einsum("ij,ij->i", vh[k], x_x) / speed[im][k]
        if not exit:
            tx = np.where(hit & ~need, np.inf, tx)  # t_exit > t_enter > 0
        t_enter[im] = np.where(hit, te, np.inf)
        t_exit[im] = np.where(hit, tx, -np.inf)
        ih = im[hit]
        nh = n_e[hit]
        p1[ih] = support_points(A[ih], nh)
        p2[ih] = support_points(B[ih], -nh)
        nrm[ih] = nh
    time = np.full(n, np.inf)
    fut = t_exit >= 0.0
    time[fut] = np.maximum(t_enter[fut], 0.0)
    standing = ~moving
    if np.any(standing):
        ov = distances(A[np.flatnonzero(standing)], B[np.flatnonzero(standing)]).overlap
        time[np.flatnonzero(standing)] = np.where(ov, 0.0, np.inf)
    with np.errstate(invalid="ignore"):
        dist = np.where(np.isfinite(time), time * speed, np.inf)
    dist = np.where(time == 0.0, 0.0, dist)
    return CollisionTimes(time, dist, t_enter, t_exit, p1, p2, nrm)


def disc_collision_times(c1, r1, c2, r2, v) -> np.ndarray:
    r"""First contact time of two discs under relative velocity ``v`` (closed form).

    :math:`|c_2 - c_1 + t v| = r_1 + r_2`; ``inf`` when they never meet in
    the future, 0 when they overlap now.  With the bounding discs of two
    ellipses (radius :math:`\max(a, b)`) it is a lower bound of their
    collision time, also when they rotate about their centres.
    """
    c1 = np.asarray(c1, float)
    c2 = np.asarray(c2, float)
    v = np.asarray(v, float)
    r = c2 - c1
    R = np.asarray(r1, float) + np.asarray(r2, float)
    vv = np.einsum("...i,...i->...", v, v)
    rv = np.einsum("...i,...i->...", r, v)
    rr = np.einsum("...i,...i->...", r, r)
    c = rr - R * R
    disc = rv * rv - vv * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-rv - np.sqrt(np.maximum(disc, 0.0))) / vv
    t = np.where((vv > 0) & (disc >= 0) & (t >= 0), t, np.inf)
    # moving apart after the contact, or never meeting
    t = np.where(c <= 0, 0.0, t)
    return t


# ---------------------------------------------------------------------------
# exact time of impact (conservative advancement)
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class TimeOfImpact:
    """Result of :func:`time_of_impact`.

    Attributes
    ----------
    time : ndarray, shape (n,)
        A lower bound of the first contact time, within ``tol`` of contact
        when ``converged``; ``inf`` when there is no contact before the
        horizon.
    iterations : ndarray of int, shape (n,)
        Advancement steps taken.
    converged : ndarray of bool, shape (n,)
        False where ``max_iter`` was reached (``time`` is then still a lower
        bound).
    """

    time: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


def time_of_impact(
    e1,
    e2,
    v1,
    v2,
    w1: Any = 0.0,
    w2: Any = 0.0,
    *,
    horizon: Any = np.inf,
    tol: float = 1e-6,
    max_iter: int = 200,
    rate_time: float = np.inf,
    translation: str = "raycast",
) -> TimeOfImpact:
    r"""Exact time of impact of two moving, rotating ellipses (conservative advancement).

    :math:`E_k(t)` has centre :math:`c_k + t v_k` and heading
    :math:`\phi_k + \min(t, t_\omega)\,\omega_k` (held velocities; heading
    rates held for :math:`t_\omega` = ``rate_time``, then headings held).  The
    exact distance :math:`d(t)` (:func:`optformation.separation.distances`)
    is Lipschitz in :math:`t` with constant

    .. math::

        L = |v_2 - v_1| + |\omega_1|\,\rho_1 + |\omega_2|\,\rho_2,
        \qquad \rho_k = \max(a_k, b_k),

    (no boundary point moves faster relative to the other body; after
    :math:`t_\omega` the rotation terms drop out), so
    :math:`t \leftarrow t + d(t)/L` never passes the first contact and
    converges to it.  Without rotation, :math:`d(t)` is the distance from
    the point :math:`t(v_1 - v_2)` to the convex set :math:`E_2 - E_1`, a
    convex function of :math:`t`: once it increases between two iterates of
    pure translation it increases for ever, and the pair is reported as never
    colliding.

    Parameters
    ----------
    e1, e2 : Ellipse, EllipseArray or sequence of Ellipse
        Of equal length, or one of length 1.
    v1, v2 : array_like, shape (2,) or (n, 2)
        Velocities.
    w1, w2 : float or array_like (n,)
        Heading rates (rad per unit time).
    horizon : float or array_like (n,)
        Contacts later than this are reported as ``inf`` (> 0).
    tol : float
        Contact when the distance is ``<= tol`` (> 0).
    max_iter : int
        Cap on the advancement steps (>= 1).
    rate_time : float
        How long the heading rates last (> 0; default for ever).  The
        event-triggered controller passes :math:`\Delta t`: Algorithm 9
        turns a heading by its increment during the event's step.
    translation : {"raycast", "ca"}
        Once no ellipse rotates any more (from the start for pairs without
        heading rates), finish with the exact ray cast of
        :func:`collision_times` (``"raycast"``, default; exact) or keep
        advancing conservatively (``"ca"``; a lower bound within ``tol``).
    """
    A, B = broadcast_pair(e1, e2)
    n = len(A)
    V1 = _as_vectors("v1", v1, n)
    V2 = _as_vectors("v2", v2, n)
    W1 = np.broadcast_to(as_array("w1", w1), (n,)).astype(float)
    W2 = np.broadcast_to(as_array("w2", w2), (n,)).astype(float)
    H = np.broadcast_to(as_array("horizon", horizon, finite=False), (n,)).astype(float)
    if np.any(np.isnan(H)) or np.any(H <= 0):
        raise ValidationError("horizon", horizon, "must be > 0")
    tol = as_float("tol", tol, positive=True)
    max_iter = as_int("max_iter", max_iter, low=1)
    tw = float(rate_time)
    if not tw > 0:
        raise ValidationError("rate_time", rate_time, "must be > 0")
    ray = as_choice("translation", translation, ("raycast", "ca")) == "raycast"
    Lt = np.hypot(*(V2 - V1).T)
    Lr = Lt + np.abs(W1) * A.bounding_radii + np.abs(W2) * B.bounding_radii
    t = np.zeros(n)
    out = np.full(n, np.inf)
    iters = np.zeros(n, dtype=np.int64)
    conv = np.ones(n, dtype=bool)
    active = np.ones(n, dtype=bool)
    still_rot = (W1 != 0) | (W2 != 0)
    dprev = np.full(n, np.inf)
    tprev = np.zeros(n)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        ti = t[idx]
        tr = np.minimum(ti, tw)
        Ak = EllipseArray(A.centers[idx] + ti[:, None] * V1[idx], A.a[idx], A.b[idx], A.headings[idx] + tr * W1[idx])
        Bk = EllipseArray(B.centers[idx] + ti[:, None] * V2[idx], B.a[idx], B.b[idx], B.headings[idx] + tr * W2[idx])
        d = distances(Ak, Bk).distance
        iters[idx] += 1
        contact = d <= tol
        out[idx[contact]] = ti[contact]
        L = np.where(still_rot[idx] & (ti < tw), Lr[idx], Lt[idx])
        still = ~contact & (L > 0)
        if ray:
            # the rotation is over: the rest is a translation, ray-cast it exactly
            hand = still & (~still_rot[idx] | (ti >= tw))
            if np.any(hand):
                h = np.flatnonzero(hand)
                ct = collision_times(Ak[h], Bk[h], V2[idx[h]] - V1[idx[h]], exit=False).time
                tt = ti[h] + ct
                out[idx[h]] = np.where(tt <= H[idx[h]], tt, np.inf)
                still &= ~hand
        # pure translation since the previous iterate: d is convex there, so once it increases it always does
        translating = ~still_rot[idx] | (tprev[idx] >= tw)
        still &= ~(translating & (d > dprev[idx]))
        dprev[idx] = d
        tprev[idx] = ti
        with np.errstate(divide="ignore"):
            tn = ti + d / np.where(L > 0, L, 1.0)
        late = still & (tn > H[idx])
        still &= ~late
        t[idx] = np.where(still, tn, ti)
        active[idx[~still]] = False
    left = np.flatnonzero(active)
    if left.size:
        out[left] = t[left]
        conv[left] = False
    return TimeOfImpact(out, iters, conv)


# ---------------------------------------------------------------------------
# collision set (4.8)
# ---------------------------------------------------------------------------

def collision_set(u: Any) -> np.ndarray:
    r"""The collision sets (4.8) of all agents: ``M[i, j]`` iff :math:`E_j \in C_i`.

    :math:`E_j \in C_i` when :math:`0 < \varphi_{ij} < 180^\circ`,
    :math:`\varphi_{ij} = \arccos\frac{u_i\cdot u_j}{|u_i||u_j|}`: the
    controls are not parallel (:math:`u_i \times u_j \ne 0`).  A standing
    agent (zero control) is in the collision set of every moving agent and
    has every moving agent in its own (see the module's Thesis note).
    """
    U = as_array("u", u, ndim=2)
    if U.shape[1] != 2:
        raise ValidationError("u", u, f"must have shape (N, 2), got {U.shape}")
    cross = U[:, None, 0] * U[None, :, 1] - U[:, None, 1] * U[None, :, 0]
    sp = np.hypot(U[:, 0], U[:, 1])
    scale = sp[:, None] * sp[None, :]
    crossed = np.abs(cross) > 1e-12 * scale
    zero = sp == 0.0
    standing = (zero[:, None] | zero[None, :]) & ~(zero[:, None] & zero[None, :])
    M = crossed | standing
    np.fill_diagonal(M, False)
    return M
