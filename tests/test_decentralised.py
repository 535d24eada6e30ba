"""The decentralised safety filter and its batched per-agent QP kernel."""

from __future__ import annotations

import math

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from optformation._reference import reference_distance
from optformation.control._agent_qp import bound_controls, solve_agent_qps
from optformation.control.base import AgentState, StepContext
from optformation.control.decentralised import DecentralisedFilter
from optformation.geometry import Ellipse, EllipseArray
from optformation.params import SafetyFilterParams
from optformation.proximity import ProximityCache


# ---------------------------------------------------------------------------
# the kernel against clarabel
# ---------------------------------------------------------------------------

def _clarabel_qp(G, c, zh, s3, umax, vmax):
    """The same per-agent QP through clarabel (second-order cone for the disc)."""
    P = sp.diags([2.0, 2.0, 2.0]).tocsc()
    q = -2.0 * zh
    Gr = G.copy()
    if s3 == 0:
        Gr[:, 2] = 0.0
    A = [np.atleast_2d(-Gr).reshape(-1, 3),
         np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], float),
         np.array([[0, 0, 0], [-1, 0, 0], [0, -1, 0]], float)]
    b = [-c, [s3, s3, umax, umax, umax, umax], [vmax, 0, 0]]
    cones = [clarabel.NonnegativeConeT(len(c) + 6), clarabel.SecondOrderConeT(3)]
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-11
    sol = clarabel.DefaultSolver(P, q, sp.csc_matrix(np.vstack(A)), np.concatenate([np.asarray(x, float) for x in b]),
                                 cones, s).solve()
    return str(sol.status), np.array(sol.x)


def test_agent_qps_are_feasible_and_optimal():
    rng = np.random.default_rng(3)
    N = 150
    m = rng.integers(0, 9, N)
    ptr = np.r_[0, np.cumsum(m)]
    G = rng.normal(size=(ptr[-1], 3))
    G[rng.random(ptr[-1]) < 0.3, 2] = 0.0
    c = -np.abs(rng.normal(size=ptr[-1])) * rng.uniform(0, 1, ptr[-1])  # c <= 0: the stop is feasible
    zh = rng.normal(size=(N, 3)) * 2
    s3 = rng.uniform(0, 1.5, N)
    s3[rng.random(N) < 0.2] = 0.0
    umax, vmax = 1.2, 1.0
    z, status = solve_agent_qps(np.arange(N), ptr, G, c, zh, s3, umax, vmax)
    assert not status.any()  # every QP with c <= 0 is feasible: nobody stops
    for a in range(N):
        Ga, ca = G[ptr[a]:ptr[a + 1]].copy(), c[ptr[a]:ptr[a + 1]]
        if s3[a] == 0:
            Ga[:, 2] = 0.0
            assert z[a, 2] == 0.0
        # feasible, the bounds exactly
        assert np.all(Ga @ z[a] >= ca - 1e-12)
        assert math.hypot(z[a, 0], z[a, 1]) <= vmax
        assert np.all(np.abs(z[a, :2]) <= umax) and abs(z[a, 2]) <= s3[a]
        # optimal: not worse than an interior-point solver (the objective within 1e-7)
        st_, x = _clarabel_qp(G[ptr[a]:ptr[a + 1]], ca, zh[a], s3[a], umax, vmax)
        assert st_ in ("Solved", "AlmostSolved")
        f_ours = float(np.sum((z[a] - zh[a]) ** 2))
        f_ref = float(np.sum((x - zh[a]) ** 2))
        assert f_ours <= f_ref + 1e-7 * (1.0 + f_ref)


def test_stopping_is_feasible_and_scaling_keeps_feasibility():
    rng = np.random.default_rng(4)
    N = 60
    m = rng.integers(1, 7, N)
    ptr = np.r_[0, np.cumsum(m)]
    G = rng.normal(size=(ptr[-1], 3))
    c = -np.abs(rng.normal(size=ptr[-1]))
    zh = rng.normal(size=(N, 3)) * 3
    z, status = solve_agent_qps(np.arange(N), ptr, G, c, zh, np.ones(N), 1.0, 1.0)
    for a in range(N):
        Ga, ca = G[ptr[a]:ptr[a + 1]], c[ptr[a]:ptr[a + 1]]
        assert np.all(Ga @ np.zeros(3) >= ca)  # the stop satisfies every row with c <= 0
        for t in (0.0, 0.25, 0.5, 1.0):  # so does every scaling of a feasible answer
            assert np.all(Ga @ (t * z[a]) >= ca - 1e-12)


def test_an_infeasible_agent_stops():
    # x >= 1 and x <= -1 (c > 0): no control satisfies both; the agent gets the stop
    G = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    c = np.array([1.0, 1.0])
    z, status = solve_agent_qps(np.arange(1), np.array([0, 2]), G, c, np.array([[0.3, 0.2, 0.0]]), np.ones(1), 5.0, 5.0)
    assert status[0] == 1
    np.testing.assert_array_equal(z[0], 0.0)


def test_bound_controls_is_the_exact_projection():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(200, 3)) * 3
    u_max, v_max = 1.0, 1.2  # neither bound contains the other
    y = bound_controls(x, u_max, v_max, 0.5)
    assert np.all(np.hypot(y[:, 0], y[:, 1]) <= v_max)
    assert np.all(np.abs(y[:, :2]) <= u_max) and np.all(np.abs(y[:, 2]) <= 0.5)
    # against a fine polar grid of the feasible set: no feasible point is closer
    r = np.linspace(0, v_max, 200)
    t = np.linspace(-math.pi, math.pi, 721)
    R, T = np.meshgrid(r, t)
    P = np.stack([R.ravel() * np.cos(T.ravel()), R.ravel() * np.sin(T.ravel())], 1)
    P = P[np.all(np.abs(P) <= u_max, axis=1)]
    for k in range(0, 200, 10):
        best = np.min(np.hypot(*(P - x[k, :2]).T))
        assert math.hypot(*(y[k, :2] - x[k, :2])) <= best + 1e-9


# ---------------------------------------------------------------------------
# pairwise safety of one filtered step (property test)
# ---------------------------------------------------------------------------

def _ctx(E, dt):
    n = len(E)
    state = AgentState(0.0, 0, E.centers, E.headings, E.a, E.b, np.zeros((n, 2)))
    return StepContext(state, np.zeros((n, 2)), np.arange(n), dt, np.random.default_rng(0),
                       cache={"proximity": ProximityCache(E)})


@st.composite
def _close_groups(draw):
    """2 or 3 agents (ellipses up to 4:1, or circles) at random gaps in [d_safe, 1.5]."""
    k = draw(st.sampled_from([2, 3]))
    d_safe = 0.1
    agents = []
    for idx in range(k):
        circle = draw(st.booleans())
        b = draw(st.floats(0.2, 0.8))
        a = b if circle else b * draw(st.floats(1.0, 4.0))
        heading = draw(st.floats(-math.pi, math.pi))
        if idx == 0:
            agents.append(Ellipse((0.0, 0.0), a, b, heading))
            continue
        # place along a random direction, pushed out until the gap to every agent is in range
        ang = draw(st.floats(-math.pi, math.pi))
        gap = draw(st.floats(d_safe + 1e-3, 1.5))
        ref = agents[draw(st.integers(0, len(agents) - 1))]
        dirn = np.array([math.cos(ang), math.sin(ang)])
        dist = max(ref.a, ref.b) + max(a, b) + gap
        for _ in range(60):
            cand = Ellipse(ref.center + dist * dirn, a, b, heading)
            gaps = [reference_distance(cand, e) for e in agents]
            if min(gaps) >= d_safe + 1e-3:
                break
            dist += 0.1
        else:  # pragma: no cover - the loop always finds room
            continue
        # pull back towards the reference until the closest gap is the drawn one (or d_safe)
        agents.append(cand)
    nominal = draw(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-2, 2)), min_size=len(agents),
                            max_size=len(agents)))
    return agents, np.array(nominal, dtype=float), d_safe


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(_close_groups(), st.sampled_from([0.05, 0.1, 0.2]), st.booleans())
def test_one_filtered_step_never_comes_closer_than_d_safe(group, dt, turning):
    agents, nominal, d_safe = group
    E = EllipseArray.from_ellipses(agents)
    prm = SafetyFilterParams(d_safe=d_safe, gamma=0.5 / dt, u_max=1.0, v_max=1.0,
                             omega_max=math.radians(90.0) if turning else 0.0, dt=dt, filter="decentralised")
    filt = DecentralisedFilter(prm)
    u, w = filt.apply(_ctx(E, dt), nominal[:, :2], nominal[:, 2], None)
    # the bounds hold exactly
    assert np.all(np.hypot(u[:, 0], u[:, 1]) <= 1.0)
    assert np.all(np.abs(w) <= prm.omega_max)
    # the next state, by the independent reference distance: never closer than d_safe
    # (the start is at least d_safe apart), up to the reference's own accuracy
    E1 = EllipseArray(E.centers + dt * u, E.a, E.b, E.headings + dt * w)
    for p in range(len(agents)):
        for q in range(p + 1, len(agents)):
            assert reference_distance(E1[p], E1[q]) >= d_safe - 1e-9


def test_reciprocal_split_each_agent_holds_half_the_budget():
    # head-on: both agents push into each other; each takes half of the barrier budget
    E = EllipseArray([[0.0, 0.0], [1.3, 0.0]], 0.5, 0.5, 0.0)
    dt, gamma, d_safe = 0.1, 5.0, 0.1
    filt = DecentralisedFilter(SafetyFilterParams(d_safe=d_safe, gamma=gamma, u_max=1.0, v_max=1.0, omega_max=0.0,
                                                  dt=dt, deadlock_bias=0.0), exchange_plans=False)
    u, w = filt.apply(_ctx(E, dt), np.array([[1.0, 0.0], [-1.0, 0.0]]), np.zeros(2), None)
    d = 0.3  # exact distance of the circles
    half = 0.5 * gamma * (d - d_safe - filt.margin)
    # closed form: each may approach at exactly half the budget (the row n.u_i <= half binds)
    np.testing.assert_allclose(u[0], [half, 0.0], atol=1e-9)
    np.testing.assert_allclose(u[1], [-half, 0.0], atol=1e-9)
    d1 = np.hypot(*(E.centers[1] + dt * u[1] - E.centers[0] - dt * u[0])) - 1.0
    assert d1 >= d_safe  # together: the pair's barrier condition d1 >= d_safe + (1 - gamma dt)(d - d_safe)
    assert d1 == pytest.approx(d_safe + filt.margin + (1 - gamma * dt) * (d - d_safe - filt.margin), abs=1e-12)


def test_a_stopped_neighbour_does_not_void_the_guarantee():
    # agent 1 cannot move (its nominal is zero); agent 0 alone must keep the pair safe with its half
    E = EllipseArray([[0.0, 0.0], [1.3, 0.2]], [0.5, 0.6], [0.5, 0.3], [0.0, 0.7])
    dt = 0.1
    filt = DecentralisedFilter(SafetyFilterParams(d_safe=0.1, gamma=5.0, u_max=2.0, v_max=2.0,
                                                  omega_max=math.radians(45), dt=dt))
    u, w = filt.apply(_ctx(E, dt), np.array([[2.0, 0.3], [0.0, 0.0]]), np.array([0.5, 0.0]), None)
    np.testing.assert_array_equal(u[1], 0.0)
    E1 = EllipseArray(E.centers + dt * u, E.a, E.b, E.headings + dt * w)
    assert reference_distance(E1[0], E1[1]) >= 0.1 - 1e-9


def test_decentralised_filter_parameters_are_validated():
    with pytest.raises(Exception) as exc:
        DecentralisedFilter(SafetyFilterParams(), exchange_plans="yes")
    assert getattr(exc.value, "field", None) == "exchange_plans"


# ---------------------------------------------------------------------------
# liveness: a jam whose agents move to and fro without getting anywhere
# ---------------------------------------------------------------------------

def _min_swept_circle_distance(positions, radius):
    """The exact smallest gap of equal circles moving on straight lines between the recorded states (closed form)."""
    best = math.inf
    n = positions.shape[1]
    for k in range(positions.shape[0] - 1):
        p0, p1 = positions[k], positions[k + 1]
        for a in range(n):
            d0 = p0[a] - p0[a + 1:]
            dv = (p1[a] - p1[a + 1:]) - d0
            vv = np.einsum("pk,pk->p", dv, dv)
            t = np.clip(np.where(vv > 0, -np.einsum("pk,pk->p", d0, dv) / np.where(vv > 0, vv, 1.0), 0.0), 0.0, 1.0)
            gap = np.hypot(*(d0 + t[:, None] * dv).T) - 2.0 * radius
            if gap.size:
                best = min(best, float(gap.min()))
    return best


def test_a_livelocked_pair_against_a_wall_of_resting_agents_gets_through():
    # two agents head-on along a wall of agents resting on their goals (the last jam of the 1024-agent circle
    # swap, straightened): each step they slide to and fro across the corridor at up to their top speed, so the
    # stuck test (speed at most deadlock_ratio of the nominal's) never fires and no detour starts (the filter
    # before the livelock test stopped as deadlocked, 2 agents not arrived); the livelock test (blocked for
    # LIVELOCK_WINDOWS windows with no net displacement) sends them round
    import optformation as of

    wall = np.array([[-1.2, y] for y in (-5.0, -3.5, -2.0, -0.5, 1.0, 2.5, 4.0)])
    start = np.vstack([[[0.0, 0.0], [-0.042, -1.115]], wall])
    goals = np.vstack([[[-1.2, -14.0], [-1.2, 5.5]], wall])
    d_safe = 0.1
    res = of.simulate(EllipseArray(start, 0.5, 0.5, 0.0), goals, filter="decentralised", d_safe=d_safe, max_time=40.0)
    P = res.positions
    assert np.all(np.hypot(*(P[-1] - goals).T) <= 0.1)  # every agent arrived, the two movers included
    assert P.shape[0] - 1 < 400  # well before the time limit (the old filter stopped as deadlocked)
    assert _min_swept_circle_distance(P, 0.5) >= d_safe - 1e-9  # exact, between the steps too
