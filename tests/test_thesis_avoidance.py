"""Algorithm 5 (eqs. 2.23-2.32), the adaptive update (3.7)-(3.12) and the rotation of Section 2.3.5.

Checked against closed forms for circles (the collision angle
:math:`\\psi = 2\\arcsin((r_1 + r_2)/|c_1 - c_2|)` and its tangent
directions), hand-computed step lengths, ray casting with exact distances
(the wedge of the inner tangents is the translational collision cone), and a
second distance method (the convex program) for the rotation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from optformation.control.base import AgentState, StepContext
from optformation.control.displacement import theorem1_bound
from optformation.errors import ValidationError
from optformation.geometry import Ellipse, EllipseArray
from optformation.params import Ch2Params, Ch3Params
from optformation.separation import distances, min_distance
from optformation.thesis.avoidance import (
    AdaptiveAvoidance,
    CollisionAngleAvoidance,
    _free_tangent,
    avoidance_angles,
    pair_geometry,
    vector_angle,
)
from optformation.thesis.rotation import SelfCentreRotation, nearest_agents

CH2 = Ch2Params(R_sen=9.0, R_avo=5.0, zeta=0.3, d_stop=0.1, distance="fast")


def make_ctx(positions, a, b, headings=0.0, *, formation=None, step=0, dt=1.0, seed=0):
    p = np.asarray(positions, dtype=float)
    n = p.shape[0]
    a = np.broadcast_to(np.asarray(a, dtype=float), (n,)).copy()
    b = np.broadcast_to(np.asarray(b, dtype=float), (n,)).copy()
    h = np.broadcast_to(np.asarray(headings, dtype=float), (n,)).copy()
    f = p.copy() if formation is None else np.asarray(formation, dtype=float)
    state = AgentState(step * dt, step, p, h, a, b, np.zeros((n, 2)))
    return StepContext(state, f, np.arange(n), dt, np.random.default_rng(seed), {})


def angle_of(v):
    return math.atan2(v[1], v[0])


# ---------------------------------------------------------------------------
# geometry: psi (2.23), midline (2.25), the wedge
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("r1, r2, D", [(1.0, 1.0, 5.0), (1.0, 2.5, 6.0), (0.5, 0.2, 1.0)])
def test_psi_of_two_circles_closed_form(r1, r2, D):
    ctx = make_ctx([[0.0, 0.0], [D, 0.0]], [r1, r2], [r1, r2])
    geom = pair_geometry(ctx, np.array([0, 1]), np.array([1, 0]), distance="fast", delta=0.01)
    psi = 2.0 * math.asin((r1 + r2) / D)
    assert geom.psi == pytest.approx([psi, psi], abs=1e-12)
    assert geom.distance == pytest.approx([D - r1 - r2] * 2, abs=1e-12)
    # tangent vectors from E_i to E_j at +-psi/2 about the centre line
    angs = sorted(angle_of(t) for t in geom.vectors[0])
    assert angs == pytest.approx([-psi / 2, psi / 2], abs=1e-10)
    # midline (2.25) along c_j - c_i, of length 2 cos(psi/2); reversed for the reversed pair
    assert geom.midline[0] == pytest.approx([2 * math.cos(psi / 2), 0.0], abs=1e-10)
    assert geom.midline[1] == pytest.approx([-2 * math.cos(psi / 2), 0.0], abs=1e-10)
    # the normal of d_min points from E_i to E_j
    assert geom.normal[0] == pytest.approx([1.0, 0.0], abs=1e-12)


def test_midline_bisects_the_inner_tangents():
    rng = np.random.default_rng(2)
    for _ in range(20):
        c = rng.uniform(-10, 10, size=(2, 2))
        if np.hypot(*(c[1] - c[0])) < 9:
            c[1] = c[0] + 12 * (c[1] - c[0]) / np.hypot(*(c[1] - c[0]))
        ctx = make_ctx(c, rng.uniform(1, 3, 2), rng.uniform(0.5, 1, 2), rng.uniform(0, 3, 2))
        g = pair_geometry(ctx, np.array([0]), np.array([1]), distance="fast", delta=0.01)
        t2, t3 = g.vectors[0]
        m = g.midline[0]
        assert vector_angle(m, t2) == pytest.approx(vector_angle(m, t3), abs=1e-10)
        assert vector_angle(m, t2) == pytest.approx(g.psi[0] / 2, abs=1e-10)
        # t2, t3 run from E_i to E_j: their tails lie on E_i, heads on E_j
        # (and psi is the arccos of (2.23))
        cos = float(t2 @ t3) / (np.hypot(*t2) * np.hypot(*t3))
        assert g.psi[0] == pytest.approx(math.acos(cos), abs=1e-7)


def _hits(e_moving: Ellipse, e_static: Ellipse, direction, length=60.0, samples=3000):
    """Whether translating ``e_moving`` along ``direction`` meets ``e_static`` (ray casting)."""
    d = np.asarray(direction, dtype=float) / np.hypot(*direction)
    s = np.linspace(0.0, length, samples)
    moved = EllipseArray(e_moving.center + s[:, None] * d, e_moving.a, e_moving.b, e_moving.heading)
    return bool(np.any(distances(moved, e_static).overlap))


def test_wedge_is_the_translational_collision_cone():
    # the directions within psi/2 of the midline are exactly those along which E_i would run into E_j
    rng = np.random.default_rng(4)
    for _ in range(8):
        e1 = Ellipse((0.0, 0.0), rng.uniform(1, 3), rng.uniform(0.4, 1), rng.uniform(0, np.pi))
        ang = rng.uniform(-np.pi, np.pi)
        e2 = Ellipse((9 * math.cos(ang), 9 * math.sin(ang)), rng.uniform(1, 3), rng.uniform(0.4, 1), rng.uniform(0, np.pi))
        ctx = make_ctx([e1.center, e2.center], [e1.a, e2.a], [e1.b, e2.b], [e1.heading, e2.heading])
        g = pair_geometry(ctx, np.array([0]), np.array([1]), distance="fast", delta=0.01)
        m = angle_of(g.midline[0])
        half = g.psi[0] / 2
        for eps in (-0.02, 0.02):
            for side in (-1, 1):
                th = m + side * (half + eps)
                assert _hits(e1, e2, (math.cos(th), math.sin(th))) == (eps < 0)


# ---------------------------------------------------------------------------
# Algorithm 5, as printed and in the safe reading
# ---------------------------------------------------------------------------

def test_printed_correction_is_eq_2_29_to_2_31():
    # E_0 at the origin heading for E_1 (unit circles 5 apart): the step turns onto the tangent
    # at +psi/2 (closest to u) with length zeta (d - d_stop)
    D, r = 5.0, 1.0
    ctx = make_ctx([[0.0, 0.0], [D, 0.0]], r, r)
    av = CollisionAngleAvoidance(CH2, reading="printed")
    u = np.array([[10.0, 1.0], [0.0, 0.0]])
    desired = ctx.state.positions + u
    out, w = av.apply(ctx, u, np.zeros(2), desired)
    psi = 2 * math.asin(2 * r / D)
    d = D - 2 * r
    assert np.hypot(*out[0]) == pytest.approx(0.3 * (d - 0.1), rel=1e-12)  # (2.30)
    assert angle_of(out[0]) == pytest.approx(psi / 2, abs=1e-10)  # (2.29), (2.31)
    assert np.all(out[1] == 0)
    info = av.info()
    assert info["corrected"].tolist() == [True, False]
    assert info["partner"][0] == 1
    assert info["d_min"][0] == pytest.approx(d)
    # (2.32)
    assert ctx.cache["avoidance_desired"][0] == pytest.approx(out[0])


def test_direction_out_of_the_wedge_is_kept():
    ctx = make_ctx([[0.0, 0.0], [5.0, 0.0]], 1.0, 1.0)
    for reading in ("printed", "safe"):
        av = CollisionAngleAvoidance(CH2, reading=reading)
        u = np.array([[1.0, 1.0], [3.0, -4.0]])  # 45 deg > psi/2 = 23.6 deg; agent 1 moves away
        out, _ = av.apply(ctx, u, np.zeros(2), ctx.state.positions + u)
        assert np.array_equal(out, u)
        assert av.info()["n_corrected"] == 0


def test_agents_stop_within_d_stop():
    ctx = make_ctx([[0.0, 0.0], [2.05, 0.0]], 1.0, 1.0)  # d = 0.05 < d_stop
    for reading in ("printed", "safe"):
        av = CollisionAngleAvoidance(CH2, reading=reading)
        u = np.array([[1.0, 0.0], [-1.0, 0.0]])
        out, _ = av.apply(ctx, u, np.zeros(2), ctx.state.positions + u)
        assert np.all(out == 0)


def test_safe_reading_step_keeps_the_travel_bound():
    # one member: the same tangent as printed, stretched to the travel bound (2.33)
    D, r = 5.0, 1.0
    ctx = make_ctx([[0.0, 0.0], [D, 0.0]], r, r)
    av = CollisionAngleAvoidance(CH2)  # reading="safe"
    u = np.array([[10.0, 1.0], [0.0, 0.0]])
    out, _ = av.apply(ctx, u, np.zeros(2), ctx.state.positions + u)
    psi = 2 * math.asin(2 * r / D)
    assert angle_of(out[0]) == pytest.approx(psi / 2, abs=1e-10)
    # travel projected on d_min (along +x) is zeta (d - d_stop)
    assert out[0, 0] == pytest.approx(0.3 * (D - 2 * r - 0.1), rel=1e-12)
    # a nominal step whose travel is within the share is kept, even into the wedge
    small = np.array([[0.5, 0.0], [0.0, 0.0]])
    out2, _ = av.apply(make_ctx([[0.0, 0.0], [D, 0.0]], r, r), small, np.zeros(2), small)
    assert np.array_equal(out2, small)


def _in_circle_cone(c0, r0, cj, rj, t):
    """Strictly inside the collision cone of two circles (closed form)."""
    rel = np.asarray(cj) - np.asarray(c0)
    half = math.asin((r0 + rj) / np.hypot(*rel))
    return vector_angle(t, rel) < half - 1e-9


def test_safe_reading_leaves_every_wedge():
    # E_1 straight ahead, E_2 placed so that the printed tangent (+psi/2) points into its wedge
    c = np.array([[0.0, 0.0], [5.0, 0.0], [4.0, 2.6]])
    r = np.array([1.0, 1.0, 0.6])
    u = np.array([[10.0, 0.5], [0.0, 0.0], [0.0, 0.0]])
    printed = CollisionAngleAvoidance(CH2, reading="printed")
    out_p, _ = printed.apply(make_ctx(c, r, r), u, np.zeros(3), c + u)
    assert _in_circle_cone(c[0], r[0], c[2], r[2], out_p[0])  # the printed choice runs into E_2
    safe = CollisionAngleAvoidance(CH2)
    out_s, _ = safe.apply(make_ctx(c, r, r), u, np.zeros(3), c + u)
    assert np.hypot(*out_s[0]) > 0
    for j in (1, 2):
        assert not _in_circle_cone(c[0], r[0], c[j], r[j], out_s[0])
    # the travel towards every member stays within its share (2.33)-(2.34)
    t = out_s[0]
    for j in (1, 2):
        dj = min_distance(Ellipse(c[0], r[0], r[0]), Ellipse(c[j], r[j], r[j]))
        n = (dj.point2 - dj.point1) / dj.distance
        assert float(t @ n) <= 0.3 * (dj.distance - 0.1) + 1e-12
    assert np.hypot(*t) <= np.hypot(*u[0]) + 1e-12


def test_surrounded_agent_stops():
    # four circles around E_0: every tangent ray points into a neighbour's wedge
    c = np.array([[0.0, 0.0], [3.0, 0.0], [-3.0, 0.0], [0.0, 3.0], [0.0, -3.0]])
    r = np.full(5, 1.2)
    u = np.zeros((5, 2))
    u[0] = [5.0, 0.2]
    out, _ = CollisionAngleAvoidance(CH2).apply(make_ctx(c, r, r), u, np.zeros(5), c + u)
    assert np.all(out[0] == 0)


def test_avoidance_angles_against_definition():
    ctx = make_ctx([[0.0, 0.0], [6.0, 1.0], [-2.0, 7.0]], [2.0, 1.5, 1.0], [1.0, 0.5, 0.8], [0.3, 1.0, -0.4])
    rows, cols = np.array([0, 0, 1, 2]), np.array([1, 2, 0, 0])
    g = pair_geometry(ctx, rows, cols, distance="fast", delta=0.01)
    u = np.array([[1.0, 0.3], [-1.0, 0.0], [0.2, -1.0]])
    phi, conflict = avoidance_angles(g, u)
    for k in range(4):
        ui, m = u[rows[k]], g.midline[k]
        expected = math.acos(float(ui @ m) / (np.hypot(*ui) * np.hypot(*m)))  # (2.27)
        assert phi[k] == pytest.approx(expected, abs=1e-9)
        assert conflict[k] == (expected < g.psi[k] / 2)


def test_search_tangents_are_used_when_asked():
    D, r = 5.0, 1.0
    prm = CH2.replace(distance="search")
    ctx = make_ctx([[0.0, 0.0], [D, 0.0]], r, r)
    g = pair_geometry(ctx, np.array([0]), np.array([1]), distance="search", delta=prm.delta)
    psi = 2 * math.asin(2 * r / D)
    # Algorithms 2-3 stop on the delta grid: tangent points within ~delta * r of the exact ones,
    # so the directions (length ~ |t| >= D - 2r) are off by at most ~2 delta r / (D - 2r) each
    tol = 4 * prm.delta * r / (D - 2 * r)
    assert abs(g.psi[0] - psi) <= tol
    assert abs(g.distance[0] - (D - 2 * r)) <= 2 * prm.delta**2 * r + 1e-12
    out, _ = CollisionAngleAvoidance(prm, reading="printed").apply(
        ctx, np.array([[10.0, 1.0], [0.0, 0.0]]), np.zeros(2), np.zeros((2, 2)))
    assert abs(angle_of(out[0]) - psi / 2) <= tol


# ---------------------------------------------------------------------------
# the adaptive update (3.7)-(3.12)
# ---------------------------------------------------------------------------

CH3 = Ch3Params(R_sen=4.0, R_avo=3.5, sigma=0.1, d_stop=0.1, epsilon=0.5, lam=0.5, distance="fast")


def test_adaptive_update_is_eqs_3_9_to_3_12():
    D, r = 5.0, 1.0
    p = np.array([[0.0, 0.0], [D, 0.0]])
    desired = np.array([[20.0, 2.0], [D, 0.0]])
    u = CH3.sigma * (desired - p)  # (3.5)
    av = AdaptiveAvoidance(CH3, reading="printed")
    out, _ = av.apply(make_ctx(p, r, r), u, np.zeros(2), desired)
    d = D - 2 * r
    d_goal = np.hypot(*(desired[0] - p[0]))  # first step: |g(0) - p(0)|
    zeta = CH3.lam * d_goal / d  # (3.12), one member
    assert np.hypot(*out[0]) == pytest.approx(CH3.sigma * zeta * (d - CH3.d_stop), rel=1e-12)  # (3.9)-(3.10)
    psi = 2 * math.asin(2 * r / D)
    assert angle_of(out[0]) == pytest.approx(psi / 2, abs=1e-10)
    info = av.info()
    assert info["zeta"][0] == pytest.approx(zeta)
    assert info["zeta"][1] == 0.0
    # (3.11)
    assert np.allclose(av.info()["d_goal"], [d_goal, 0.0])
    # Theorem 1's bound for the pair (0, 1)
    assert info["theorem1_bound"] == pytest.approx(theorem1_bound(2, 3.5, 0.1, 0.5, d_goal, 0.0))
    assert info["lam_within_bound"] == (0.5 < info["theorem1_bound"])


def test_adaptive_sum_runs_over_the_avoidance_group():
    p = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, -4.5]])
    r = np.ones(3)
    desired = np.array([[20.0, 2.0], [5.0, 0.0], [0.0, -4.5]])
    u = CH3.sigma * (desired - p)
    av = AdaptiveAvoidance(CH3, reading="printed")
    out, _ = av.apply(make_ctx(p, r, r), u, np.zeros(3), desired)
    d01, d02 = 3.0, 2.5
    zeta = CH3.lam * np.hypot(20.0, 2.0) / (d01 + d02)
    assert av.info()["zeta"][0] == pytest.approx(zeta)
    # E_l is the member of smallest phi (E_1, straight ahead), so d_il = d01
    assert av.info()["partner"][0] == 1
    assert np.hypot(*out[0]) == pytest.approx(CH3.sigma * zeta * (d01 - CH3.d_stop))


def test_adaptive_uses_previous_desired():
    p0 = np.array([[0.0, 0.0], [5.0, 0.0]])
    g0 = np.array([[20.0, 2.0], [5.0, 0.0]])
    av = AdaptiveAvoidance(CH3, reading="printed")
    av.apply(make_ctx(p0, 1.0, 1.0, step=0), CH3.sigma * (g0 - p0), np.zeros(2), g0)
    p1 = p0 + np.array([[0.3, 0.1], [0.0, 0.0]])
    g1 = np.array([[25.0, 0.0], [5.0, 0.0]])
    av.apply(make_ctx(p1, 1.0, 1.0, step=1), CH3.sigma * (g1 - p1), np.zeros(2), g1)
    assert av.info()["d_goal"][0] == pytest.approx(np.hypot(*(g0[0] - p1[0])))  # |g(k-1) - p(k)|


def test_avoidance_validation():
    with pytest.raises(ValidationError):
        CollisionAngleAvoidance(CH3)
    with pytest.raises(ValidationError):
        AdaptiveAvoidance(CH2)
    with pytest.raises(ValidationError):
        CollisionAngleAvoidance(CH2, reading="other")


# ---------------------------------------------------------------------------
# self-centre rotation (Section 2.3.5)
# ---------------------------------------------------------------------------

def test_rotation_picks_the_largest_of_three_distances():
    rng = np.random.default_rng(8)
    rot = SelfCentreRotation(CH2)
    gamma = CH2.gamma
    checked = 0
    for _ in range(12):
        c = np.array([[0.0, 0.0], rng.uniform(5, 7, 2) * rng.choice([-1, 1], 2), [40.0, 40.0]])
        a = np.array([3.0, 2.0, 1.0])
        b = np.array([1.0, 1.0, 1.0])
        h = rng.uniform(0, np.pi, 3)
        ctx = make_ctx(c, a, b, h)
        w = rot.apply(ctx, np.zeros((3, 2)), np.zeros(3))
        # the convex program, a second method, for the three headings of agent 0 against agent 1
        E1 = Ellipse(c[1], a[1], b[1], h[1])
        d = [min_distance(Ellipse(c[0], a[0], b[0], h[0] + s), E1, method="qp").distance for s in (0, gamma, -gamma)]
        if min(abs(d[0] - d[1]), abs(d[0] - d[2]), abs(d[1] - d[2])) < 1e-6:
            continue
        best = int(np.argmax(d))
        assert w[0] == pytest.approx([0.0, gamma, -gamma][best])
        assert rot.info()["nearest"][0] == 1
        checked += 1
    assert checked >= 8


def test_circles_do_not_rotate_and_rotation_can_be_off():
    ctx = make_ctx([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]], 1.0, 1.0)
    assert np.all(SelfCentreRotation(CH2).apply(ctx, np.zeros((3, 2)), np.zeros(3)) == 0)
    ctx = make_ctx([[0.0, 0.0], [7.0, 0.0]], [3.0, 2.0], [1.0, 1.0], [0.5, 0.0])
    assert np.all(SelfCentreRotation(CH2.replace(rotation=False)).apply(ctx, np.zeros((2, 2)), np.zeros(2)) == 0)


def test_rotation_is_evaluated_after_the_move():
    # agent 0 moves next to agent 2: its nearest agent after the step is 2, not 1
    c = np.array([[0.0, 0.0], [7.0, 0.0], [0.0, 20.0]])
    a, b, h = np.array([3.0, 2.0, 2.0]), np.ones(3), np.array([0.4, 0.0, 1.0])
    dt = 0.5
    u = np.array([[0.0, 30.0], [0.0, 0.0], [0.0, 0.0]])
    rot = SelfCentreRotation(CH2)
    w = rot.apply(make_ctx(c, a, b, h, dt=dt), u, np.zeros(3))
    moved = EllipseArray(c + dt * u, a, b, h)
    nearest, _ = nearest_agents(moved)
    assert nearest[0] == 2 and rot.info()["nearest"][0] == 2
    d = [min_distance(Ellipse(moved.centers[0], 3.0, 1.0, 0.4 + s), moved[2], method="qp").distance
         for s in (0, CH2.gamma, -CH2.gamma)]
    assert w[0] * dt == pytest.approx([0.0, CH2.gamma, -CH2.gamma][int(np.argmax(d))])


def test_rotation_with_the_search():
    c = np.array([[0.0, 0.0], [6.0, 1.0]])
    a, b, h = np.array([3.0, 2.0]), np.array([1.0, 1.0]), np.array([0.3, 1.2])
    exact = SelfCentreRotation(CH2).apply(make_ctx(c, a, b, h), np.zeros((2, 2)), np.zeros(2))
    search = SelfCentreRotation(CH2.replace(distance="search")).apply(make_ctx(c, a, b, h), np.zeros((2, 2)), np.zeros(2))
    # distinct margins (checked with the convex program) far above the search's delta^2 resolution
    E1 = Ellipse(c[1], a[1], b[1], h[1])
    d = [min_distance(Ellipse(c[0], a[0], b[0], h[0] + s), E1, method="qp").distance for s in (0, CH2.gamma, -CH2.gamma)]
    assert min(abs(d[0] - d[1]), abs(d[0] - d[2])) > 100 * CH2.delta**2
    assert search[0] == pytest.approx(exact[0])


# ---------------------------------------------------------------------------
# the vectorised steps against per-agent loops and against computing every tangent
# ---------------------------------------------------------------------------

def _crowd(n, seed, *, box=14.0, gap=0.15):
    """Non-overlapping random ellipses and circles packed in a box (many pairs within R_avo)."""
    rng = np.random.default_rng(seed)
    c, a, b, h = [], [], [], []
    while len(c) < n:
        ai = rng.uniform(0.5, 2.0)
        bi = ai if rng.random() < 0.3 else ai * rng.uniform(0.3, 1.0)
        e = (rng.uniform(-box, box, 2), ai, bi, rng.uniform(-3, 3))
        if c:
            d = distances(EllipseArray(np.array(c), np.array(a), np.array(b), np.array(h)),
                          EllipseArray(np.array([e[0]]), [e[1]], [e[2]], [e[3]]))
            if np.any(d.overlap | (d.distance < gap)):
                continue
        for lst, v in zip((c, a, b, h), e):
            lst.append(v)
    return np.array(c), np.array(a), np.array(b), np.array(h)


def _free_tangent_loop(geom, u, agents):
    """The per-agent loop of the free tangent (the implementation before issue 13), as a reference."""
    order = np.argsort(geom.rows, kind="stable")
    rows_sorted = geom.rows[order]
    lo = np.searchsorted(rows_sorted, agents, side="left")
    hi = np.searchsorted(rows_sorted, agents, side="right")
    pair = np.full(agents.shape[0], -1, dtype=np.int64)
    tk = np.full(agents.shape[0], -1, dtype=np.int64)
    for q, (i, s, e) in enumerate(zip(agents, lo, hi)):
        ks = order[s:e]
        if not np.all(geom.valid[ks]):
            continue
        V = geom.vectors[ks].reshape(-1, 2)
        ang = vector_angle(V[:, None, :], geom.midline[ks][None, :, :])
        feasible = ~np.any(ang < 0.5 * geom.psi[ks][None, :] - 1e-9, axis=1)
        if not np.any(feasible):
            continue
        theta = np.where(feasible, vector_angle(u[i][None, :], V), np.inf)
        c = int(np.argmin(theta))
        pair[q] = ks[c // 2]
        tk[q] = c % 2
    return pair, tk


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_free_tangent_equals_the_per_agent_loop(seed):
    c, a, b, h = _crowd(30, seed)
    ctx = make_ctx(c, a, b, h)
    n = len(c)
    D = distances(EllipseArray(c[:, None].repeat(n, 1).reshape(-1, 2), np.repeat(a, n), np.repeat(b, n), np.repeat(h, n)),
                  EllipseArray(np.tile(c, (n, 1)), np.tile(a, n), np.tile(b, n), np.tile(h, n))).distance.reshape(n, n)
    rows, cols = np.nonzero((D <= 4.0) & ~np.eye(n, dtype=bool))
    geom = pair_geometry(ctx, rows, cols, distance="fast", delta=0.01)
    # a touching pair (no tangents) stops its agents: mark one pair invalid by hand
    geom.valid[0] = False
    geom.vectors[0] = np.nan
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 2)) * rng.uniform(0.1, 5.0, (n, 1))
    u[5] = 0.0
    agents = np.unique(rows)
    # the wedges of a dense group leave some agents no free tangent, others one
    got = _free_tangent(geom, u, agents)
    ref = _free_tangent_loop(geom, u, agents)
    assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
    assert np.any(got[0] == -1) and np.any(got[0] >= 0)
    # a tie (u along the bisector of two equal tangents) goes to the first candidate, as argmin does
    ctx2 = make_ctx([[0.0, 0.0], [5.0, 0.0]], 1.0, 1.0)
    g2 = pair_geometry(ctx2, np.array([0]), np.array([1]), distance="fast", delta=0.01)
    uu = np.array([[1.0, 0.0], [0.0, 0.0]])
    assert [x.tolist() for x in _free_tangent(g2, uu, np.array([0]))] == [x.tolist() for x in _free_tangent_loop(g2, uu, np.array([0]))]


class _AllTangents:
    """Mixin: every call of geometry() computes the tangents of every pair (the computation before issue 13)."""

    def geometry(self, ctx, tangents=True):
        return super().geometry(ctx, True)


class _Ch2All(_AllTangents, CollisionAngleAvoidance):
    pass


class _Ch3All(_AllTangents, AdaptiveAvoidance):
    pass


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_tangents_on_demand_give_the_decisions_of_all_tangents(seed):
    """The safe reading computes tangents only for the groups with a pair over its share; the
    corrected controls and every decision must be those of computing all of them."""
    c, a, b, h = _crowd(28, 10 + seed, gap=0.05 if seed % 2 else 0.3)
    n = len(c)
    rng = np.random.default_rng(seed)
    checked = {"some_kept": 0, "some_corrected": 0, "lazy": 0}
    for scale in (0.05, 0.5, 3.0):
        u = rng.normal(size=(n, 2)) * scale
        u[rng.random(n) < 0.15] = 0.0
        desired = c + u
        for fast, full, prm in ((CollisionAngleAvoidance, _Ch2All, CH2), (AdaptiveAvoidance, _Ch3All, CH3)):
            outs = []
            for cls in (fast, full):
                ctx = make_ctx(c, a, b, h, step=3)
                av = cls(prm)
                av.reset(None, None)
                outs.append((av.apply(ctx, u, np.zeros(n), desired)[0], av.info(), ctx.cache["avoidance_desired"]))
                if cls is fast:
                    table = ctx.cache["tangents"]["exact"]
                    lazy = 0 < np.count_nonzero(table.has_t) < table.has_t.size
            (u1, i1, g1), (u2, i2, g2) = outs
            assert np.array_equal(u1, u2)
            assert np.array_equal(g1, g2)
            for key in ("corrected", "partner", "tangent"):
                assert np.array_equal(i1[key], i2[key]), key
            assert np.array_equal(i1["d_min"], i2["d_min"], equal_nan=True)
            checked["some_corrected"] += int(i1["n_corrected"] > 0)
            checked["some_kept"] += int(i1["n_corrected"] < n)
            checked["lazy"] += int(lazy and i1["n_corrected"] > 0)  # some tangents skipped, some agents corrected
    assert checked["some_corrected"] >= 3 and checked["some_kept"] >= 3 and checked["lazy"] >= 1, checked


def test_pair_geometry_with_tangents_on_demand():
    c, a, b, h = _crowd(20, 21)
    n = len(c)
    rows, cols = np.nonzero(~np.eye(n, dtype=bool))
    full = pair_geometry(make_ctx(c, a, b, h), rows, cols, distance="fast", delta=0.01)
    mask = np.random.default_rng(0).random(rows.size) < 0.3
    ctx = make_ctx(c, a, b, h)
    none = pair_geometry(ctx, rows, cols, distance="fast", delta=0.01, tangents=False)
    part = pair_geometry(ctx, rows, cols, distance="fast", delta=0.01, tangents=mask)
    for g in (none, part):
        assert np.array_equal(g.distance, full.distance)
        # normals known for every clear pair, whether or not its tangents were computed
        assert np.array_equal(g.normal, full.normal, equal_nan=True)
    assert not none.valid.any() and np.all(np.isnan(none.vectors))
    # the pairs asked for (and their reverses: one unordered pair, computed once) have the tangents of the full call
    key = np.minimum(rows, cols) * n + np.maximum(rows, cols)
    have = np.isin(key, key[mask])
    assert np.array_equal(part.valid, full.valid & have)
    assert np.array_equal(part.vectors[have], full.vectors[have])
    assert np.array_equal(part.psi[have], full.psi[have]) and np.array_equal(part.midline[have], full.midline[have])
    assert np.all(np.isnan(part.vectors[~have]))


def test_circles_keep_their_heading_next_to_ellipses():
    # circles among ellipses: the three exact distances of a rotated circle differ by round-off only,
    # it must not turn; the ellipses still take the best of their three headings (the convex program)
    c, a, b, h = _crowd(24, 31, gap=0.5)
    circle = a == b
    assert circle.sum() >= 4 and (~circle).sum() >= 4
    rot = SelfCentreRotation(CH2)
    w = rot.apply(make_ctx(c, a, b, h), np.zeros((len(c), 2)), np.zeros(len(c)))
    assert np.all(w[circle] == 0) and np.all(rot.info()["rotated"][circle] == 0)
    nearest = rot.info()["nearest"]
    E = EllipseArray(c, a, b, h)
    for i in np.flatnonzero(~circle):
        d = [min_distance(Ellipse(c[i], a[i], b[i], h[i] + s), E[int(nearest[i])], method="qp").distance
             for s in (0.0, CH2.gamma, -CH2.gamma)]
        if min(abs(d[0] - d[1]), abs(d[0] - d[2]), abs(d[1] - d[2])) > 1e-6:
            assert w[i] == pytest.approx([0.0, CH2.gamma, -CH2.gamma][int(np.argmax(d))])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_moved_nearest_from_the_proximity_cache_equals_a_fresh_search(seed):
    from optformation.proximity import ProximityCache

    c, a, b, h = _crowd(40, 40 + seed, box=20.0, gap=0.2)
    # two agents far from the others: no pair within the known range, compared with every agent
    c = np.vstack([c, [[80.0, 80.0], [-90.0, 75.0]]])
    a, b, h = np.append(a, [1.5, 1.0]), np.append(b, [0.5, 0.4]), np.append(h, [0.3, 2.0])
    n = len(c)
    rng = np.random.default_rng(seed)
    agents = rng.random(n) < 0.7
    agents[-2:] = True
    for brute in (0, 4):
        rot = SelfCentreRotation(CH2)
        rot.BRUTE_AGENTS = brute
        for scale in (0.0, 0.3, 3.0, 40.0):  # 40: steps longer than the known range, the fresh search decides
            u = rng.normal(size=(n, 2)) * scale
            ctx = make_ctx(c, a, b, h, dt=0.1)
            ctx.cache["proximity"] = ProximityCache(EllipseArray(c, a, b, h))
            moved = EllipseArray(c + 0.1 * u, a, b, h)
            got = rot.moved_nearest(ctx, moved, u, agents)
            ref, _ = nearest_agents(moved)
            assert np.array_equal(got[agents], ref[agents]) and np.all(got[~agents] == -1), (brute, scale)
            # without a cache: the fresh search
            assert np.array_equal(rot.moved_nearest(make_ctx(c, a, b, h, dt=0.1), moved, u, agents)[agents], ref[agents])
