"""Unit tests of the Chapter 4 event-triggered control (optformation.control.event_triggered)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from optformation.control.base import AgentState, StepContext
from optformation.control.event_triggered import (
    EventTriggeredController,
    deviation_distance,
    deviation_time,
    theorem2_bound,
    theorem2_bounds_per_agent,
)
from optformation.kinematics import collision_set, collision_times, disc_collision_times, time_of_impact
from optformation.errors import ValidationError
from optformation.geometry import Ellipse, EllipseArray
from optformation.params import Ch4Params
from optformation.separation import distances
from optformation.thesis.rotation_ch4 import Algorithm9Rotation


def random_pairs(n, seed):
    rng = np.random.default_rng(seed)
    A = EllipseArray(rng.uniform(-6, 6, (n, 2)), rng.uniform(0.4, 3, n), rng.uniform(0.4, 3, n), rng.uniform(0, 2 * np.pi, n))
    B = EllipseArray(rng.uniform(-6, 6, (n, 2)), rng.uniform(0.4, 3, n), rng.uniform(0.4, 3, n), rng.uniform(0, 2 * np.pi, n))
    v = rng.normal(size=(n, 2))
    return A, B, v


def first_contact_by_bisection(A, B, v, t_max=40.0, samples=801):
    """Independent: sample the exact distance of A and B + t v on a grid, then bisect."""
    ts = np.linspace(0.0, t_max, samples)
    n = len(A)
    out = np.full(n, np.inf)
    lo = np.zeros(n)
    found = np.zeros(n, bool)
    for k, t in enumerate(ts):
        ov = distances(A, EllipseArray(B.centers + t * v, B.a, B.b, B.headings)).overlap
        new = ov & ~found
        out[new] = t
        if k:
            lo[new] = ts[k - 1]
        found |= ov
    idx = np.flatnonzero(found & (out > 0))
    a, b = lo[idx], out[idx]
    for _ in range(60):
        m = 0.5 * (a + b)
        Bm = EllipseArray(B.centers[idx] + m[:, None] * v[idx], B.a[idx], B.b[idx], B.headings[idx])
        ov = distances(A[idx], Bm).overlap
        b = np.where(ov, m, b)
        a = np.where(ov, a, m)
    out[idx] = b
    return out


def sampled_distances(A, B, v, ts):
    """Exact distance of A and B + t v at the times ``ts`` (rows)."""
    return np.array([distances(A, EllipseArray(B.centers + t * v, B.a, B.b, B.headings)).distance for t in ts])


# ---------------------------------------------------------------------------
# collision distance and time (4.9)-(4.11)
# ---------------------------------------------------------------------------

def test_collision_time_matches_bisection_of_exact_distance():
    A, B, v = random_pairs(40, 3)
    ct = collision_times(A, B, v)
    ref = first_contact_by_bisection(A, B, v)
    hit = np.isfinite(ref)
    assert hit.sum() > 8 and (~hit).sum() > 8
    np.testing.assert_allclose(ct.time[hit], ref[hit], atol=1e-9)
    np.testing.assert_allclose(ct.distance[hit], ref[hit] * np.hypot(*v[hit].T), atol=1e-8)


def test_collision_time_is_the_first_contact():
    A, B, v = random_pairs(120, 4)
    ct = collision_times(A, B, v)
    fin = np.flatnonzero(np.isfinite(ct.time) & (ct.time > 0))
    never = np.flatnonzero(np.isinf(ct.time))
    assert fin.size >= 10 and never.size >= 10
    t = ct.time[fin]
    at = distances(A[fin], EllipseArray(B.centers[fin] + t[:, None] * v[fin], B.a[fin], B.b[fin], B.headings[fin]))
    before = distances(A[fin], EllipseArray(B.centers[fin] + (t * (1 - 1e-7))[:, None] * v[fin], B.a[fin], B.b[fin], B.headings[fin]))
    assert np.all(at.distance <= 1e-9)
    assert np.all(before.distance > 0)
    # no contact earlier (sampled), and none at all for the infinite ones
    ts = np.linspace(0, 60, 601)
    D = sampled_distances(A, B, v, ts)
    assert np.all(D[:, never] > 0)
    for k, i in enumerate(fin):
        assert np.all(D[ts < t[k] * (1 - 1e-6), i] > 0)


def test_collision_points_satisfy_4_9():
    A, B, v = random_pairs(200, 5)
    ct = collision_times(A, B, v)
    k = np.flatnonzero(np.isfinite(ct.time) & (ct.time > 0))
    assert k.size > 20
    # on the ellipses (4.1)
    for E, P in ((A, ct.point1), (B, ct.point2)):
        for i in k[:40]:
            lev = E[int(i)].level(P[i])
            assert abs(lev - 1.0) < 1e-9
    # parallel tangents: both outward normals are +-n*
    for i in k[:40]:
        n1 = A[int(i)].normals(A[int(i)].parameter_of_normal(ct.normal[i]))
        n2 = B[int(i)].normals(B[int(i)].parameter_of_normal(-ct.normal[i]))
        assert abs(n1[0] * n2[1] - n1[1] * n2[0]) < 1e-9
    # connecting line parallel to the relative velocity, with p1 = p2 + t v
    d = ct.point1[k] - ct.point2[k]
    cross = d[:, 0] * v[k, 1] - d[:, 1] * v[k, 0]
    assert np.max(np.abs(cross)) < 1e-8
    np.testing.assert_allclose(d, ct.time[k, None] * v[k], atol=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_collision_time_of_circles_closed_form(seed):
    rng = np.random.default_rng(seed)
    c1, c2 = rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2) + 8.0
    r1, r2 = rng.uniform(0.5, 2, 2)
    v = (c1 - c2) / np.linalg.norm(c1 - c2) * 2.0 + rng.normal(scale=0.3, size=2)
    ct = collision_times(Ellipse(c1, r1, r1), Ellipse(c2, r2, r2), v)
    # |c2 - c1 + t v| = r1 + r2, smaller root
    r = c2 - c1
    a, b, c = v @ v, 2 * r @ v, r @ r - (r1 + r2) ** 2
    disc = b * b - 4 * a * c
    expected = (-b - math.sqrt(disc)) / (2 * a) if disc >= 0 else math.inf
    assert ct.time[0] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert disc_collision_times(c1, r1, c2, r2, v) == pytest.approx(expected, rel=1e-12)


def test_collision_time_infinite_when_separating_or_missing():
    E1 = Ellipse((0.0, 0.0), 2.0, 1.0, 0.3)
    E2 = Ellipse((6.0, 0.0), 1.0, 0.5, 1.0)
    away = collision_times(E1, E2, (1.0, 0.2))  # E2 moves away
    assert math.isinf(away.time[0]) and math.isinf(away.distance[0])
    assert away.t_exit[0] < 0  # the line meets K, but in the past
    miss = collision_times(E1, E2, (0.0, 1.0))  # moves across, misses
    assert math.isinf(miss.time[0]) and math.isinf(miss.t_enter[0])
    still = collision_times(E1, E2, (0.0, 0.0))
    assert math.isinf(still.time[0])
    over = collision_times(E1, Ellipse((1.0, 0.0), 1.0, 1.0), (1.0, 0.0))  # overlapping now
    assert over.time[0] == 0.0 and over.distance[0] == 0.0
    hit = collision_times(E1, E2, (-1.0, 0.0))
    assert 0 < hit.time[0] < 6


def test_time_of_impact_without_rotation_is_the_ray_cast():
    A, B, v = random_pairs(80, 11)
    ct = collision_times(A, B, v)
    toi = time_of_impact(A, B, np.zeros((80, 2)), v, horizon=60.0, tol=1e-9, max_iter=2000)
    fin = np.isfinite(ct.time) & (ct.time < 60)
    assert np.array_equal(np.isfinite(toi.time), fin)
    assert np.all(toi.time[fin] <= ct.time[fin] + 1e-12)  # conservative
    np.testing.assert_allclose(toi.time[fin], ct.time[fin], atol=1e-6)


def test_time_of_impact_with_heading_rates_against_sampling():
    rng = np.random.default_rng(2)
    n = 16
    A = EllipseArray(rng.uniform(-3, 3, (n, 2)), rng.uniform(1, 3, n), rng.uniform(0.3, 1, n), rng.uniform(0, 6, n))
    B = EllipseArray(rng.uniform(6, 9, (n, 2)), rng.uniform(1, 3, n), rng.uniform(0.3, 1, n), rng.uniform(0, 6, n))
    v1 = rng.normal(scale=0.3, size=(n, 2))
    v2 = (A.centers - B.centers) / 4.0
    w1, w2 = rng.uniform(-2, 2, n), rng.uniform(-2, 2, n)
    toi = time_of_impact(A, B, v1, v2, w1, w2, horizon=10.0, tol=1e-8, max_iter=5000)

    def at(t):
        t = np.broadcast_to(t, (n,))
        return distances(EllipseArray(A.centers + t[:, None] * v1, A.a, A.b, A.headings + t * w1),
                         EllipseArray(B.centers + t[:, None] * v2, B.a, B.b, B.headings + t * w2)).distance

    # independent: the exact distance sampled along the motion
    ts = np.linspace(0, 10, 1001)
    D = np.array([at(t) for t in ts])
    first = np.array([ts[np.argmax(D[:, i] <= 0)] if np.any(D[:, i] <= 0) else np.inf for i in range(n)])
    hit = np.isfinite(first)
    assert hit.sum() > n // 2
    assert np.all(np.isfinite(toi.time[hit])) and toi.converged.all()
    assert np.all(toi.time[hit] <= first[hit])  # never after the first sampled overlap
    d = at(np.where(np.isfinite(toi.time), toi.time, 0.0))
    assert np.all(d[np.isfinite(toi.time)] <= 1e-8)  # in contact at the reported time
    for i in np.flatnonzero(np.isfinite(toi.time)):  # and no sampled contact before it
        assert np.all(D[ts < toi.time[i] - 1e-9, i] > 0)
    assert np.all(np.isinf(toi.time[~hit]) | (toi.time[~hit] <= 10))


def test_time_of_impact_with_a_rotation_during_one_step():
    # headings turn for rate_time, then are held: CA throughout vs CA + exact ray cast vs sampling
    rng = np.random.default_rng(8)
    n = 40
    A = EllipseArray(rng.uniform(-3, 3, (n, 2)), rng.uniform(1, 3, n), rng.uniform(0.3, 1, n), rng.uniform(0, 6, n))
    B = EllipseArray(rng.uniform(5, 8, (n, 2)), rng.uniform(1, 3, n), rng.uniform(0.3, 1, n), rng.uniform(0, 6, n))
    v2 = (A.centers - B.centers) / 3.0 + rng.normal(scale=0.3, size=(n, 2))
    w1, w2 = rng.uniform(-20, 20, n), rng.uniform(-20, 20, n)
    tw = 0.05
    ray = time_of_impact(A, B, (0.0, 0.0), v2, w1, w2, horizon=10.0, tol=1e-10, rate_time=tw)
    ca = time_of_impact(A, B, (0.0, 0.0), v2, w1, w2, horizon=10.0, tol=1e-10, rate_time=tw, translation="ca", max_iter=20000)
    assert ca.converged.all()
    fin = np.isfinite(ray.time)
    assert np.array_equal(fin, np.isfinite(ca.time)) and fin.sum() > n // 3
    np.testing.assert_allclose(ray.time[fin], ca.time[fin], atol=1e-6)
    # the heading stops turning at tw: the state at the reported time, built by hand, is in contact
    t = ray.time[fin]
    tr = np.minimum(t, tw)
    Ea = EllipseArray(A.centers[fin], A.a[fin], A.b[fin], A.headings[fin] + tr * w1[fin])
    Eb = EllipseArray(B.centers[fin] + t[:, None] * v2[fin], B.a[fin], B.b[fin], B.headings[fin] + tr * w2[fin])
    assert np.all(distances(Ea, Eb).distance <= 1e-8)
    with pytest.raises(ValidationError):
        time_of_impact(A, B, (0.0, 0.0), v2, rate_time=0.0)


# ---------------------------------------------------------------------------
# collision set, deviation
# ---------------------------------------------------------------------------

def test_collision_set_uses_the_angle_between_controls():
    u = np.array([[1.0, 0.0], [2.0, 0.0], [-1.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    M = collision_set(u)
    phi = lambda i, j: math.degrees(math.acos(u[i] @ u[j] / np.linalg.norm(u[i]) / np.linalg.norm(u[j])))
    assert phi(0, 1) == 0 and not M[0, 1]  # same direction
    assert phi(0, 2) == 180 and not M[0, 2]  # opposite: excluded as printed
    assert 0 < phi(0, 3) < 180 and M[0, 3] and M[3, 0]
    assert M[0, 4] and M[4, 0]  # a standing agent can be hit
    assert not M.diagonal().any()


@pytest.mark.parametrize("seed", range(6))
def test_deviation_distance_is_where_the_ray_leaves_the_circle(seed):
    rng = np.random.default_rng(seed)
    p, f = rng.normal(size=2) * 5, rng.normal(size=2) * 5
    u = rng.normal(size=2)
    e = u / np.linalg.norm(u)
    r = np.linalg.norm(f - p)
    # independent: roots of |p + s e - f|^2 = r^2
    roots = np.roots([1.0, 2 * e @ (p - f), (p - f) @ (p - f) - r * r]).real
    expected = max(0.0, roots.max())
    assert deviation_distance(p, f, u)[0] == pytest.approx(expected, abs=1e-9)
    assert np.linalg.norm(p + deviation_distance(p, f, u)[0] * e - f) == pytest.approx(r, rel=1e-9)


def test_deviation_time_closed_form():
    p, f = np.array([1.0, 2.0]), np.array([7.0, -3.0])
    gamma, beta = 0.5, 0.6
    for theta in (0.0, 0.4, -1.1, 2.0):
        c, s = math.cos(theta), math.sin(theta)
        u = gamma * np.array([[c, -s], [s, c]]) @ (f - p)
        expected = 2 * beta * max(math.cos(theta), 0.0) / gamma
        assert deviation_time(p, f, u, beta)[0] == pytest.approx(expected, abs=1e-12)
    assert math.isinf(deviation_time(p, p, np.zeros(2), beta)[0])


# ---------------------------------------------------------------------------
# Theorem 2
# ---------------------------------------------------------------------------

def printed_bound(P, F, Fn, theta, q, dt):
    """(4.28) with the printed coefficients, term by term (sin terms as printed, i.e. R(-theta))."""
    x0, y0 = P[:, 0], P[:, 1]
    xF, yF = F[:, 0], F[:, 1]
    xN, yN = Fn[:, 0], Fn[:, 1]
    c, s = np.cos(theta), np.sin(theta)
    l2 = (xF - x0) ** 2 + (yF - y0) ** 2
    Ca = 2 * l2.sum()
    Cb = 2 * np.sum(c * (x0 - xF) * (xN - x0) + s * (y0 - yF) * (xN - x0)
                    + c * (y0 - yF) * (yN - y0) + s * (xF - x0) * (yN - y0))
    Cc = np.sum((x0 - xN) ** 2 + (y0 - yN) ** 2 - l2)
    return (-Cb + math.sqrt(Cb * Cb - 4 * Ca * Cc)) / (2 * q * dt * Ca)


@pytest.mark.parametrize("seed", range(5))
def test_theorem2_bound_is_the_printed_formula(seed):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(6, 2)) * 5
    F = P + rng.normal(size=(6, 2)) * 3
    Fn = F + rng.normal(size=(6, 2)) * 0.2
    theta = rng.uniform(-1.2, 1.2, 6)
    q, dt = 37.0, 0.01
    # the printed sin terms are those of R(-theta): equal to ours at -theta
    assert theorem2_bound(P, F, Fn, -theta, q, dt) == pytest.approx(printed_bound(P, F, Fn, theta, q, dt), rel=1e-12)
    assert theorem2_bound(P, F, Fn, 0.0, q, dt) == pytest.approx(printed_bound(P, F, Fn, np.zeros(6), q, dt), rel=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_theorem2_bound_decreases_the_sum_of_squares(seed):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(5, 2)) * 5
    F = P + rng.normal(size=(5, 2)) * 3
    theta = rng.uniform(-1.0, 1.0, 5)
    q, dt = 50.0, 0.01

    def sumsq_after(gamma):
        d = F - P
        c, s = np.cos(theta), np.sin(theta)
        Rd = np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], 1)
        P1 = P + q * dt * gamma * Rd  # (4.20)
        return np.sum((F - P1) ** 2)

    before = np.sum((F - P) ** 2)
    g = theorem2_bound(P, F, None, theta, q, dt)
    ge = theorem2_bound(P, F, None, theta, q, dt, exact=True)
    assert ge == pytest.approx(2 * g, rel=1e-12)  # unchanged slots: the exact bound is twice (4.28)
    assert sumsq_after(g) <= before
    assert sumsq_after(ge) == pytest.approx(before, rel=1e-10)  # the exact bound is tight
    assert sumsq_after(1.01 * ge) > before
    # per agent, vectorised, as the controller reports it
    per = theorem2_bounds_per_agent(P, F, theta, q, dt)
    for i in range(5):
        assert per[i] == pytest.approx(theorem2_bound(P[i], F[i], None, theta[i], q, dt), rel=1e-12)
        assert per[i] == pytest.approx(math.cos(theta[i]) / (q * dt), rel=1e-12)


# ---------------------------------------------------------------------------
# the event scheme on hand-made scenarios (no simulation loop)
# ---------------------------------------------------------------------------

def drive(controller, positions, a, b, formation, steps, dt, headings=None, rotation=None, seed=0):
    """Integrate p <- p + dt u with the controller (and a rotation step), as the loop does."""
    n = len(positions)
    p = np.array(positions, float)
    phi = np.zeros(n) if headings is None else np.array(headings, float)
    v = np.zeros((n, 2))
    rng = np.random.default_rng(seed)
    a, b = np.asarray(a, float), np.asarray(b, float)
    F = np.asarray(formation, float)
    controller.reset(AgentState(0.0, 0, p, phi, a, b, v), F, rng)
    if rotation is not None:
        rotation.reset(None, rng)
    traj = [p.copy()]
    for k in range(steps):
        st = AgentState(k * dt, k, p.copy(), phi.copy(), a, b, v)
        ctx = StepContext(st, F, np.arange(n), dt, rng, cache={})
        g = controller.desired(ctx)
        u, w = controller.control(ctx, g)
        if rotation is not None:
            w = rotation.apply(ctx, u, w)
        p = p + dt * u
        phi = phi + dt * w
        v = u
        traj.append(p.copy())
    return np.array(traj)


def test_timer_and_trigger_without_collisions():
    # two agents far apart moving in parallel lanes: Timer = t_dev = 2 beta / gamma
    par = Ch4Params(alpha=0.8, beta=0.6, gamma=0.5, T_ref=(0.3, 0.7), dt=0.01)
    ctrl = EventTriggeredController(par, seed=1)
    P = [[0.0, 0.0], [0.0, 50.0]]
    F = [[10.0, 0.0], [8.0, 50.0]]
    drive(ctrl, P, [1, 1], [0.5, 0.5], F, 800, 0.01)
    tdev = 2 * 0.6 / 0.5
    for i, T in enumerate((0.3, 0.7)):
        gap = math.ceil(round((tdev - T) / 0.01, 9))  # steps until Timer <= T_ref
        expected = np.arange(0, 800, gap)
        np.testing.assert_array_equal(ctrl.log.event_steps(i), expected)
    r0 = ctrl.log.records[0]
    assert r0["t_dev"] == pytest.approx(tdev) and r0["timer"] == pytest.approx(tdev)
    assert not any(r["stuck"] for r in ctrl.log.records)


def test_timer_takes_the_collision_time_and_triggers_before_it():
    # two circles on a head-on course with crossing (not parallel) controls
    par = Ch4Params(alpha=0.8, beta=0.6, gamma=0.5, T_ref=(0.2, 0.2), dt=0.01, theta_max=0.0)
    ctrl = EventTriggeredController(par, seed=0)
    P = np.array([[0.0, 0.0], [12.0, 1.0]])
    F = np.array([[12.0, -1.0], [0.0, 0.0]])
    drive(ctrl, P, [1, 1], [1, 1], F, 1, 0.01)
    u = 0.5 * (F - P)
    t_star = collision_times(Ellipse(P[0], 1, 1), Ellipse(P[1], 1, 1), u[1] - u[0]).time[0]
    # closed form for circles
    r, v = P[1] - P[0], u[1] - u[0]
    qa, qb, qc = v @ v, 2 * r @ v, r @ r - 4.0
    assert t_star == pytest.approx((-qb - math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa), rel=1e-12)
    rec = {r["agent"]: r for r in ctrl.log.records if r["step"] == 0}
    assert rec[0]["tau_col"] == pytest.approx(t_star, rel=1e-12)
    assert rec[0]["timer"] == pytest.approx(min(0.8 * t_star, 2.4), rel=1e-12)
    assert rec[0]["partner"] == 1
    # next event: the first step at which the decreasing Timer reaches T_ref
    ctrl2 = EventTriggeredController(par, seed=0)
    drive(ctrl2, P, [1, 1], [1, 1], F, 400, 0.01)
    k1 = int(ctrl2.log.event_steps(0)[1])
    assert k1 == math.ceil(round((0.8 * t_star - 0.2) / 0.01, 9))


def stuck_scenario():
    """Agent 1 wants to pass through agent 2, which sits on the way to its own nearby slot."""
    P = [[0.0, 0.0], [3.0, 0.05]]
    F = [[8.0, 0.0], [3.2, 0.6]]
    return P, [1.0, 1.0], [0.6, 0.6], F


def test_zeno_freedom_and_events_every_step_when_stuck():
    par = Ch4Params(T_ref=(0.9, 0.9), dt=0.01)
    ctrl = EventTriggeredController(par, seed=3)
    P, a, b, F = stuck_scenario()
    drive(ctrl, P, a, b, F, 300, 0.01)
    assert any(r["stuck"] for r in ctrl.log.records)
    for i in range(2):
        steps = ctrl.log.event_steps(i)
        assert np.all(np.diff(steps) >= 1)  # never two events of one agent within dt
        t = steps * 0.01
        assert np.all(np.diff(t) >= 0.01 - 1e-12)
    # while stuck, the agent triggers at every step (the minimum inter-event time is reached)
    stuck_steps = [r["step"] for r in ctrl.log.records if r["agent"] == 0 and r["stuck"]]
    assert any(s + 1 in ctrl.log.event_steps(0) for s in stuck_steps)


def test_random_rotation_is_seeded():
    P, a, b, F = stuck_scenario()
    par = Ch4Params(T_ref=(0.9, 0.9), dt=0.01)
    runs = []
    for seed in (5, 5, 6):
        ctrl = EventTriggeredController(par, seed=seed)
        traj = drive(ctrl, P, a, b, F, 200, 0.01)
        runs.append((traj, [r["theta"] for r in ctrl.log.records]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    assert runs[0][1] != runs[2][1]
    th = np.array([r for r in runs[0][1] if r != 0.0])
    assert th.size and np.all(np.abs(th) < math.pi / 2)


def test_controls_are_held_between_events():
    par = Ch4Params(T_ref=(0.5, 0.5), dt=0.01)
    ctrl = EventTriggeredController(par, seed=0)
    P = [[0.0, 0.0], [0.0, 40.0]]
    F = [[6.0, 2.0], [-5.0, 40.0]]
    drive(ctrl, P, [1, 1], [1, 1], F, 500, 0.01)
    U = np.array(ctrl.log.u)
    E = ctrl.log.event_matrix()
    changed = np.any(U[1:] != U[:-1], axis=2)
    assert np.all(E[1:][changed])  # a control changes only at an event of its agent
    # (4.18) at the events, theta = 0 here
    traj = drive(EventTriggeredController(par, seed=0), P, [1, 1], [1, 1], F, 500, 0.01)
    for r in ctrl.log.records:
        np.testing.assert_allclose(r["u"], 0.5 * (np.array(F)[r["agent"]] - traj[r["step"], r["agent"]]), atol=1e-12)


def test_time_trigger_updates_every_step():
    par = Ch4Params(T_ref=(0.5, 0.5), dt=0.01)
    ctrl = EventTriggeredController(par, trigger="time", seed=0)
    drive(ctrl, [[0.0, 0.0], [0.0, 40.0]], [1, 1], [1, 1], [[6.0, 2.0], [-5.0, 40.0]], 50, 0.01)
    assert ctrl.event_counts().tolist() == [50, 50]


# ---------------------------------------------------------------------------
# Algorithm 9
# ---------------------------------------------------------------------------

def test_algorithm9_picks_the_heading_with_the_largest_collision_distance():
    par = Ch4Params(rho=(math.radians(5), 0.0, math.radians(-5)), dt=0.01)
    rot = Algorithm9Rotation(par)
    E = EllipseArray([[0.0, 0.0], [6.0, 1.5], [0.0, 30.0]], [3.0, 1.0, 1.0], [0.8, 1.0, 1.0], [0.4, 0.0, 0.0])
    u = np.array([[1.0, 0.2], [-1.0, 0.0], [0.0, -0.1]])
    st = AgentState(0.0, 0, E.centers, E.headings, E.a, E.b, np.zeros((3, 2)))
    events = np.array([True, False, False])
    ctx = StepContext(st, np.zeros((3, 2)), np.arange(3), 0.01, np.random.default_rng(0),
                      cache={"ch4": {"events": events, "collision_set": collision_set(u)}})
    w = rot.apply(ctx, u, np.zeros(3))
    # independent: the partner with the smallest collision distance by bisection, then each rotated heading
    t = first_contact_by_bisection(E[[0, 0]], E[[1, 2]], u[[1, 2]] - u[0], t_max=60)
    dists = dict(zip((1, 2), t * np.linalg.norm(u[[1, 2]] - u[0], axis=1)))
    j = min(dists, key=dists.get)
    assert j == 1
    m = len(par.rho)
    Ei = EllipseArray(E.centers[[0] * m], E.a[[0] * m], E.b[[0] * m], E.headings[0] + np.array(par.rho))
    vv = np.repeat((u[j] - u[0])[None], m, 0)
    cand = first_contact_by_bisection(Ei, E[[j] * m], vv, t_max=60) * np.linalg.norm(u[j] - u[0])
    assert np.all(np.isfinite(cand)) and np.ptp(cand) > 1e-3
    best = par.rho[int(np.argmax(cand))]
    assert w[0] * 0.01 == pytest.approx(best)
    assert w[1] == 0.0 and w[2] == 0.0  # no event, no rotation
    assert rot.info()["chosen_collision_distance"][0] == pytest.approx(max(cand), abs=1e-6)


def test_controller_hands_algorithm9_to_the_rotation_step():
    # the increments the controller evaluates (for the TOI and the cache) are the rotation step's own
    par = Ch4Params(T_ref=(0.9, 0.9, 0.9), dt=0.01, rotation=True, rho=(math.radians(3), 0.0, math.radians(-3)))
    ctrl = EventTriggeredController(par, seed=0)
    rot = Algorithm9Rotation(par)
    E = EllipseArray([[0.0, 0.0], [7.0, 1.0], [0.0, 9.0]], [3.0, 1.5, 1.0], [1.0, 0.7, 1.0], [0.4, 1.0, 0.0])
    F = np.array([[9.0, 1.5], [-2.0, 0.0], [0.0, 12.0]])
    st = AgentState(0.0, 0, E.centers, E.headings, E.a, E.b, np.zeros((3, 2)))
    rng = np.random.default_rng(0)
    ctrl.reset(st, F, rng)
    ctx = StepContext(st, F, np.arange(3), 0.01, rng, cache={})
    u, w = ctrl.control(ctx, ctrl.desired(ctx))
    assert "algorithm9" in ctx.cache["ch4"]
    cached = rot.apply(ctx, u, w)
    fresh = rot.apply(StepContext(st, F, np.arange(3), 0.01, rng, cache={}), u, w)  # every agent has an event
    np.testing.assert_array_equal(cached, fresh)
    assert np.any(cached != 0)
    np.testing.assert_array_equal(ctrl.step_heading_rates, cached)


def test_algorithm9_keeps_the_heading_without_a_collision_threat():
    rot = Algorithm9Rotation(Ch4Params())
    E = EllipseArray([[0.0, 0.0], [10.0, 0.0]], [2.0, 2.0], [1.0, 1.0], [0.3, 0.1])
    u = np.array([[-1.0, 0.1], [1.0, 0.3]])  # separating
    st = AgentState(0.0, 0, E.centers, E.headings, E.a, E.b, np.zeros((2, 2)))
    ctx = StepContext(st, np.zeros((2, 2)), np.arange(2), 0.01, np.random.default_rng(0), cache={})
    assert np.all(rot.apply(ctx, u, np.zeros(2)) == 0.0)


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------

@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"alpha": 0.5}, "alpha"),
        ({"alpha": 1.0}, "alpha"),
        ({"beta": 0.0}, "beta"),
        ({"beta": 1.0}, "beta"),
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": -1.0}, "gamma"),
        ({"dt": 0.0}, "dt"),
        ({"T_ref": (0.5, 0.0)}, "T_ref[1]"),
        ({"T_ref": (0.5, -2.0)}, "T_ref[1]"),
    ],
)
def test_bad_parameters_name_the_parameter(kwargs, field):
    with pytest.raises(ValidationError) as exc:
        EventTriggeredController(**kwargs)
    assert exc.value.field == field
    assert field.split("[")[0] in str(exc.value)


def test_T_ref_of_the_wrong_length_names_T_ref():
    ctrl = EventTriggeredController(Ch4Params(T_ref=(0.5, 0.6, 0.7)))
    st = AgentState(0.0, 0, np.zeros((2, 2)) + [[0, 0], [10, 0]], np.zeros(2), np.ones(2), np.ones(2), np.zeros((2, 2)))
    with pytest.raises(ValidationError) as exc:
        ctrl.reset(st, np.zeros((2, 2)), np.random.default_rng(0))
    assert exc.value.field == "T_ref"


def test_bad_trigger_and_problem_file_errors():
    with pytest.raises(ValidationError) as exc:
        EventTriggeredController(trigger="sometimes")
    assert exc.value.field == "trigger"
    import pathlib

    from optformation.errors import ProblemFileError
    from optformation.problem import loads_problem

    text = pathlib.Path(__file__).resolve().parents[1].joinpath("problems/thesis/ch4-example1.toml").read_text()
    for old, new, key in (
        ("alpha = 0.8", "alpha = 0.4", "alpha"),
        ("gamma = 0.5", "gamma = 0", "gamma"),
        ("T_ref = [0.7418, 0.2768,", "T_ref = [0.7418, -0.2768,", "T_ref"),
        ("T_ref = [0.7418, 0.2768,", "T_ref = [0.2768,", "T_ref"),
    ):
        with pytest.raises(ProblemFileError) as exc:
            loads_problem(text.replace(old, new))
        assert key in exc.value.key
