"""The Chapter 2 and 3 controllers against hand-computed values of the thesis's formulas.

Each test builds a small configuration whose neighbourhoods are known by
construction (centre distances far from the ranges) and compares the
controllers with eqs. (2.13), (2.16), (2.18)-(2.19), (2.22), (3.5)-(3.6),
(3.20) evaluated by hand or by brute force.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from optformation.control.base import AgentState, StepContext
from optformation.control.displacement import (
    Ch2Controller,
    Ch3Controller,
    closed_neighbourhood_weights,
    displacement_error,
    neighbourhood_desired,
    neighbourhood_edges,
    neighbourhood_graph,
    neighbourhood_weights,
    theorem1_bound,
)
from optformation.errors import ValidationError
from optformation.geometry import EllipseArray
from optformation.neighbourhood import sensing_graph
from optformation.params import Ch2Params, Ch3Params
from optformation.separation import pairwise_distances


def make_ctx(positions, a, b, headings=0.0, formation=None, mapping=None, *, step=0, velocities=None, cache=None):
    p = np.asarray(positions, dtype=float)
    n = p.shape[0]
    a = np.broadcast_to(np.asarray(a, dtype=float), (n,)).copy()
    b = np.broadcast_to(np.asarray(b, dtype=float), (n,)).copy()
    h = np.broadcast_to(np.asarray(headings, dtype=float), (n,)).copy()
    v = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, dtype=float)
    f = p.copy() if formation is None else np.asarray(formation, dtype=float)
    perm = np.arange(n) if mapping is None else np.asarray(mapping, dtype=np.int64)
    state = AgentState(float(step), step, p, h, a, b, v)
    return StepContext(state, f, perm, 1.0, np.random.default_rng(0), {} if cache is None else cache)


# ---------------------------------------------------------------------------
# (2.13): one neighbour; (2.16): two neighbours
# ---------------------------------------------------------------------------

def test_one_neighbour_is_eq_2_13():
    # unit circles: agents 0 and 1 are 3 apart (gap 1 <= R_sen = 2), agent 2 is 40 away
    p = np.array([[0.0, 0.0], [3.0, 0.0], [40.0, 0.0]])
    f = np.array([[0.0, 0.0], [0.0, 5.0], [10.0, 0.0]])
    ctx = make_ctx(p, 1.0, 1.0, formation=f)
    ctrl = Ch2Controller(Ch2Params(R_sen=2.0, R_avo=1.0, d_stop=0.1), isolated="hold")
    g = ctrl.desired(ctx)
    # (2.13): g_i = f_i + (O_ij - O_fij), O_ij = (p_i + p_j)/2, O_fij = (f_i + f_j)/2
    O01 = np.array([1.5, 0.0])
    Of01 = np.array([0.0, 2.5])
    assert np.allclose(g[0], f[0] + O01 - Of01)  # (-1.5 + 1.5, 0 - 2.5) + ...
    assert np.allclose(g[0], [1.5, -2.5])
    assert np.allclose(g[1], [1.5, 2.5])
    # the isolated agent holds still with the literal reading
    assert np.allclose(g[2], p[2])
    u, w = ctrl.control(ctx, g)
    assert np.allclose(u, g - p)  # (2.14)/(2.19)
    assert np.all(w == 0)


def test_two_neighbours_is_eq_2_16():
    # agent 0 in the middle senses 1 and 2 (gaps 1); 1 and 2 are 6 apart (gap 4 > R_sen)
    p = np.array([[0.0, 0.0], [3.0, 0.0], [-3.0, 0.0]])
    f = np.array([[1.0, 1.0], [4.0, -2.0], [-5.0, 3.0]])
    ctx = make_ctx(p, 1.0, 1.0, formation=f)
    g = Ch2Controller(Ch2Params(R_sen=2.0, R_avo=1.0, d_stop=0.1)).desired(ctx)
    # (2.16) for agent 0 (mean over three), (2.13) for agents 1 and 2 (mean over two)
    Oijk = p.mean(axis=0)
    Ofijk = f.mean(axis=0)
    assert np.allclose(g[0], f[0] + Oijk - Ofijk)
    assert np.allclose(g[0], [1.0 + 0.0 - 0.0, 1.0 + 0.0 - 2.0 / 3.0])
    assert np.allclose(g[1], f[1] + (p[0] + p[1]) / 2 - (f[0] + f[1]) / 2)
    assert np.allclose(g[2], f[2] + (p[0] + p[2]) / 2 - (f[0] + f[2]) / 2)


def test_desired_uses_the_mapping():
    p = np.array([[0.0, 0.0], [3.0, 0.0]])
    f = np.array([[0.0, 0.0], [0.0, 5.0]])
    ctx = make_ctx(p, 1.0, 1.0, formation=f, mapping=[1, 0])
    g = Ch2Controller(Ch2Params(R_sen=2.0, R_avo=1.0, d_stop=0.1)).desired(ctx)
    # agent 0 -> f_1 = (0, 5), agent 1 -> f_0
    assert np.allclose(g[0], f[1] + p.mean(0) - f.mean(0))
    assert np.allclose(g[1], f[0] + p.mean(0) - f.mean(0))


def test_consensus_fixed_point_is_a_translate_of_F():
    # at a translate of F every g_i = p_i, whatever the neighbourhoods
    rng = np.random.default_rng(3)
    f = rng.uniform(-20, 20, size=(6, 2)) * np.array([3.0, 1.0])
    perm = rng.permutation(6)
    p = f[perm] + np.array([7.0, -4.0])
    ctx = make_ctx(p, 0.5, 0.3, headings=rng.uniform(0, 3, 6), formation=f, mapping=perm)
    ctrl = Ch2Controller(Ch2Params(R_sen=9.0, R_avo=5.0))
    g = ctrl.desired(ctx)
    assert np.allclose(g, p)
    assert ctrl.converged(ctx, g)


@pytest.mark.parametrize("rule", ["group", "slot", "hold"])
def test_isolated_agent_rules(rule):
    p = np.array([[0.0, 0.0], [3.0, 0.0], [50.0, 50.0]])
    f = np.array([[0.0, 0.0], [2.0, 0.0], [10.0, 10.0]])
    ctx = make_ctx(p, 1.0, 1.0, formation=f)
    g = Ch2Controller(Ch2Params(R_sen=2.0, R_avo=1.0, d_stop=0.1), isolated=rule).desired(ctx)
    e = p - f
    expected = {"group": f[2] + e.mean(axis=0), "slot": f[2], "hold": p[2]}[rule]
    assert np.allclose(g[2], expected)
    # the connected pair is unaffected by the rule
    assert np.allclose(g[0], f[0] + p[:2].mean(0) - f[:2].mean(0))


def test_group_rule_joins_a_consensus():
    # an agent that never senses anyone still ends in the formation of the others
    p = np.array([[0.0, 0.0], [3.0, 0.0], [60.0, 0.0]])
    f = np.array([[0.0, 0.0], [3.0, 1.0], [6.0, 0.0]])
    ctrl = Ch2Controller(Ch2Params(R_sen=2.0, R_avo=1.0, d_stop=0.1), tol=1e-9)
    for k in range(400):
        ctx = make_ctx(p, 1.0, 1.0, formation=f, step=k)
        g = ctrl.desired(ctx)
        u, _ = ctrl.control(ctx, g)
        p = p + 0.2 * u
    assert displacement_error(p, f, np.arange(3)) < 1e-6


# ---------------------------------------------------------------------------
# mapping cost (2.22): vectorised over candidates, against a brute-force loop
# ---------------------------------------------------------------------------

def test_mapping_cost_matches_brute_force():
    rng = np.random.default_rng(7)
    n = 5
    p = rng.uniform(-12, 12, size=(n, 2))
    a = rng.uniform(0.5, 1.5, n)
    b = rng.uniform(0.3, 1.0, n)
    h = rng.uniform(0, np.pi, n)
    f = rng.uniform(-10, 10, size=(n, 2))
    R = 6.0
    ctx = make_ctx(p, a, b, headings=h, formation=f)
    ctrl = Ch2Controller(Ch2Params(R_sen=R, R_avo=3.0, d_stop=0.1), isolated="slot")
    cost = ctrl.mapping_cost(ctx)
    D = pairwise_distances(EllipseArray(p, a, b, h))
    nbrs = [[j for j in range(n) if j != i and D[i, j] <= R] for i in range(n)]
    perms = np.array(list(itertools.permutations(range(n))))
    got = cost(perms)
    for k, perm in enumerate(perms):
        total = 0.0
        for i in range(n):
            if nbrs[i]:
                idx = [i] + nbrs[i]
                g = f[perm[i]] + p[idx].mean(0) - f[perm[idx]].mean(0)
            else:
                g = f[perm[i]]
            total += math.hypot(*(p[i] - g))
        assert got[k] == pytest.approx(total, rel=1e-12, abs=1e-12)
    # consistent with desired() under the current mapping
    g = ctrl.desired(ctx)
    assert cost(ctx.mapping[None, :])[0] == pytest.approx(np.hypot(*(g - p).T).sum())


def test_mapping_cost_with_more_slots_than_agents():
    p = np.array([[0.0, 0.0], [3.0, 0.0]])
    f = np.array([[0.0, 0.0], [0.0, 5.0], [9.0, 9.0]])
    ctx = make_ctx(p, 1.0, 1.0, formation=f, mapping=[0, 2])
    cost = Ch2Controller(Ch2Params(R_sen=2.0, R_avo=1.0, d_stop=0.1)).mapping_cost(ctx)
    c = cost(np.array([[0, 1], [2, 0]]))
    # L = sum |p_i - g_i| = sum |e_i - mean(e)| for a connected pair
    for row, perm in zip(c, ([0, 1], [2, 0])):
        e = p - f[perm]
        assert row == pytest.approx(np.hypot(*(e - e.mean(0)).T).sum())


# ---------------------------------------------------------------------------
# Chapter 3: oval neighbourhoods (3.4), control step (3.5), Theorem 1 (3.20)
# ---------------------------------------------------------------------------

def _oval_neighbours_by_sampling(p, a, b, h, R, samples=20000):
    """j in H_i iff some boundary point of E_j lies inside the oval of E_i (dense sampling)."""
    n = p.shape[0]
    E = EllipseArray(p, a, b, h)
    theta = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    out = []
    for i in range(n):
        c, s = math.cos(h[i]), math.sin(h[i])
        row = []
        for j in range(n):
            if j == i:
                continue
            x = E[j].boundary_points(theta) - p[i]
            u = c * x[:, 0] + s * x[:, 1]
            v = -s * x[:, 0] + c * x[:, 1]
            if np.min((u / (a[i] + R)) ** 2 + (v / (b[i] + R)) ** 2) <= 1.0:
                row.append(j)
        out.append(row)
    return out


def test_ch3_oval_neighbourhood_and_control_step():
    # a long thin agent 0 along x: agent 1 ahead is within its oval, agent 2 off the diagonal
    # is not, although both are within R of it (the edge model would take both)
    p = np.array([[0.0, 0.0], [8.5, 0.0], [6.55, 3.78]])
    a = np.array([5.0, 1.0, 1.0])
    b = np.array([1.0, 1.0, 1.0])
    h = np.zeros(3)
    f = np.array([[0.0, 0.0], [10.0, 1.0], [0.0, 7.0]])
    R = 3.0
    D = pairwise_distances(EllipseArray(p, a, b, h))
    assert D[0, 1] <= R and D[0, 2] <= R  # both edge neighbours of agent 0
    nb = _oval_neighbours_by_sampling(p, a, b, h, R)
    assert nb[0] == [1]
    ctx = make_ctx(p, a, b, headings=h, formation=f)
    prm = Ch3Params(R_sen=R, R_avo=1.0, sigma=0.1, d_stop=0.1, epsilon=0.5, lam=0.5)
    ctrl = Ch3Controller(prm, isolated="hold")
    g = ctrl.desired(ctx)
    for i in range(3):
        idx = [i] + nb[i]
        expected = f[i] + p[idx].mean(0) - f[idx].mean(0)  # (3.6)
        assert np.allclose(g[i], expected)
    u, w = ctrl.control(ctx, g)
    assert np.allclose(u, 0.1 * (g - p))  # (3.5)
    assert np.all(w == 0)


def test_theorem1_bound_formula():
    # (3.20): (n-1) R_avo (1 + d_stop/(eps - d_stop)) / (d_i + d_l)
    assert theorem1_bound(5, 2.0, 0.1, 0.5, 3.0, 2.0) == pytest.approx(4 * 2.0 * 1.25 / 5.0)
    got = theorem1_bound(3, 1.0, 0.2, 1.0, np.array([1.0, 0.0]), np.array([1.0, 0.0]))
    assert got[0] == pytest.approx(2 * 1.0 * (1 + 0.2 / 0.8) / 2.0)
    assert got[1] == math.inf
    with pytest.raises(ValidationError):
        theorem1_bound(5, 2.0, 0.5, 0.5, 1.0, 1.0)  # epsilon must exceed d_stop
    with pytest.raises(ValidationError):
        theorem1_bound(1, 2.0, 0.1, 0.5, 1.0, 1.0)


def test_ch3_info_reports_theorem1_bound_over_avoidance_pairs():
    # agents 0 and 1 within each other's avoidance ovals (gap 1 < R_avo = 1.5); agent 2 far
    p0 = np.array([[0.0, 0.0], [3.0, 0.0], [30.0, 0.0]])
    f = np.array([[0.0, 0.0], [6.0, 4.0], [30.0, 9.0]])
    prm = Ch3Params(R_sen=4.0, R_avo=1.5, sigma=0.1, d_stop=0.1, epsilon=0.5, lam=0.5)
    ctrl = Ch3Controller(prm)
    ctx0 = make_ctx(p0, 1.0, 1.0, formation=f, step=0)
    g0 = ctrl.desired(ctx0)
    ctrl.control(ctx0, g0)
    # first step: d_i = |g_i(0) - p_i(0)|
    d = np.hypot(*(g0 - p0).T)
    assert ctrl.info()["theorem1_bound"] == pytest.approx(theorem1_bound(3, 1.5, 0.1, 0.5, d[0], d[1]))
    assert ctrl.info()["lam"] == 0.5
    # next step: d_i = |g_i(0) - p_i(1)|
    p1 = p0 + np.array([[0.0, -0.2], [0.1, 0.3], [0.0, 0.0]])
    ctx1 = make_ctx(p1, 1.0, 1.0, formation=f, step=1)
    g1 = ctrl.desired(ctx1)
    ctrl.control(ctx1, g1)
    d = np.hypot(*(g0 - p1).T)
    assert ctrl.info()["theorem1_bound"] == pytest.approx(theorem1_bound(3, 1.5, 0.1, 0.5, d[0], d[1]))
    assert ctrl.info()["lam_within_bound"] == (0.5 < ctrl.info()["theorem1_bound"])


# ---------------------------------------------------------------------------
# Algorithm 6's termination and the shared graphs
# ---------------------------------------------------------------------------

def test_displacement_error():
    rng = np.random.default_rng(11)
    f = rng.uniform(-5, 5, size=(7, 2))
    perm = rng.permutation(7)
    p = f[perm] + np.array([3.0, 2.0])
    assert displacement_error(p, f, perm) == pytest.approx(0.0, abs=1e-12)
    q = p.copy()
    q[2] += np.array([0.7, 0.0])
    # e_2 moves by 0.7: |e_2 - mean| = 0.7 * 6/7, pairwise diameter 0.7
    assert displacement_error(q, f, perm) == pytest.approx(0.6)
    assert displacement_error(q, f, perm, pairwise=True) == pytest.approx(0.7)
    big = rng.uniform(-50, 50, size=(200, 2))
    e = big - f[np.zeros(200, dtype=int)]
    brute = max(math.hypot(*(e[i] - e[j])) for i in range(200) for j in range(i))
    assert displacement_error(big, f, np.zeros(200, dtype=int), pairwise=True) == pytest.approx(brute)


def test_converged_uses_tol():
    f = np.array([[0.0, 0.0], [4.0, 0.0]])
    p = np.array([[0.0, 0.0], [4.0 + 3e-3, 0.0]])  # each agent 1.5e-3 from the centroid translate
    ctx = make_ctx(p, 1.0, 1.0, formation=f)
    assert not Ch2Controller(tol=1e-3).converged(ctx, p)
    assert Ch2Controller(tol=2e-3).converged(ctx, p)


def test_edge_graph_from_proximity_cache_equals_neighbourhood_module():
    from optformation.proximity import ProximityCache

    rng = np.random.default_rng(5)
    n = 12
    p = rng.uniform(-20, 20, size=(n, 2))
    a = rng.uniform(1, 3, n)
    b = rng.uniform(0.5, 1, n)
    h = rng.uniform(0, 3, n)
    E = EllipseArray(p, a, b, h)
    ctx = make_ctx(p, a, b, headings=h, cache={"proximity": ProximityCache(E)})
    G = neighbourhood_graph(ctx, "sensing", 5.0, "edge")
    H = sensing_graph(E, 5.0, model="edge")
    assert sorted(map(tuple, map(sorted, G.edges()))) == sorted(map(tuple, map(sorted, H.edges())))
    assert ctx.cache["sensing_graph"] is G
    W, iso = neighbourhood_weights(G, n)
    assert np.allclose(np.asarray(W.sum(axis=1)).ravel(), 1.0)
    deg = np.array([G.degree(i) for i in range(n)])
    assert np.array_equal(iso, deg == 0)


def test_controller_validation():
    with pytest.raises(ValidationError):
        Ch2Controller(Ch3Params())
    with pytest.raises(ValidationError):
        Ch3Controller(Ch2Params())
    with pytest.raises(ValidationError):
        Ch2Controller(isolated="nowhere")
    with pytest.raises(ValidationError):
        Ch2Controller(tol=0.0)


# ---------------------------------------------------------------------------
# the step's neighbourhoods as edge arrays, the weights without a graph
# ---------------------------------------------------------------------------

def _coo_weights(rows, cols, n):
    """W of the closed neighbourhoods through scipy's COO -> CSR conversion (the construction before issue 13)."""
    import scipy.sparse as sp

    r = np.concatenate([np.arange(n), rows])
    c = np.concatenate([np.arange(n), cols])
    deg = np.bincount(r, minlength=n).astype(float)
    return sp.csr_matrix((1.0 / deg[r], (r, c)), shape=(n, n)), deg == 1.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_weights_equal_the_coo_construction_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    n = 40
    # a random directed relation (an agent without edges included), edges in any order
    mask = rng.random((n, n)) < 0.08
    np.fill_diagonal(mask, False)
    mask[3] = False
    rows, cols = np.nonzero(mask)
    perm = rng.permutation(rows.size)
    W, iso = closed_neighbourhood_weights(rows[perm], cols[perm], n)
    V, iso2 = _coo_weights(rows, cols, n)
    assert np.array_equal(iso, iso2) and iso[3]
    assert np.array_equal(W.toarray(), V.toarray())
    # edges sorted by (row, col) (what the step's edge arrays are) take the merge: the same CSR arrays
    S, iso3 = closed_neighbourhood_weights(rows, cols, n)
    assert np.array_equal(iso3, iso2)
    for x, y in ((S.indptr, W.indptr), (S.indices, W.indices), (S.data, W.data)):
        assert np.array_equal(x, y)
    assert np.allclose(np.asarray(W.sum(axis=1)).ravel(), 1.0)
    # the products that give the desired positions (2.18), identical to the last bit
    X = rng.normal(size=(n, 14))
    assert np.array_equal(W @ X, V @ X)
    p, f = rng.uniform(-9, 9, (n, 2)), rng.uniform(-9, 9, (n, 2))
    perms = np.stack([rng.permutation(n) for _ in range(5)])
    for rule in ("group", "slot", "hold"):
        assert np.array_equal(neighbourhood_desired(p, f, perms, W, iso, rule), neighbourhood_desired(p, f, perms, V, iso2, rule))


@pytest.mark.parametrize("model", ["edge", "oval"])
def test_step_edges_equal_the_graph_of_the_neighbourhood_module(model):
    from optformation.neighbourhood import sensing_graph
    from optformation.proximity import ProximityCache

    rng = np.random.default_rng(11)
    n = 30
    p = rng.uniform(-15, 15, size=(n, 2))
    a = rng.uniform(1, 2.5, n)
    b = a * rng.uniform(0.3, 1, n)
    h = rng.uniform(0, 3, n)
    E = EllipseArray(p, a, b, h)
    H = sensing_graph(E, 3.0, model=model)
    expected = sorted(H.edges) if model == "oval" else sorted([(i, j) for i, j in H.edges] + [(j, i) for i, j in H.edges])
    for cache in ({}, {"proximity": ProximityCache(E)}):
        ctx = make_ctx(p, a, b, headings=h, cache=cache)
        rows, cols = neighbourhood_edges(ctx, "sensing", 3.0, model)
        assert list(zip(rows.tolist(), cols.tolist())) == expected
        assert neighbourhood_edges(ctx, "sensing", 3.0, model) is ctx.cache[("sensing_edges", 3.0, model)]
        G = neighbourhood_graph(ctx, "sensing", 3.0, model)
        assert G.is_directed() == (model == "oval") and sorted(G.edges) == sorted(H.edges)
        for i, j in H.edges:
            assert G.edges[i, j]["distance"] == pytest.approx(H.edges[i, j]["distance"], rel=1e-12, abs=1e-12)
        # the controller's weights are those of the graph
        ctrl = (Ch3Controller(Ch3Params(R_sen=3.0)) if model == "oval" else Ch2Controller(Ch2Params(R_sen=3.0, R_avo=1.0)))
        W, iso = ctrl.weights(ctx)
        V, iso2 = neighbourhood_weights(H, n)
        assert np.array_equal(W.toarray(), V.toarray()) and np.array_equal(iso, iso2)
