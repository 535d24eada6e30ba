"""Tests of optformation.neighbourhood: sensing and avoidance graphs."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from optformation.errors import ValidationError
from optformation.geometry import Circle, Ellipse, EllipseArray
from optformation.neighbourhood import (
    avoidance_graph,
    candidate_pairs,
    groups,
    neighbour_edges,
    proximity_pairs,
    sensing_graph,
)
from optformation.proximity import ProximityCache
from optformation.separation import distances
from optformation.separation import min_distance, pairwise_distances

from _ellipse_strategies import boundary_samples


def _swarm(n, seed, *, box=20.0, separated=False, max_aspect=8.0):
    rng = np.random.default_rng(seed)
    items = []
    while len(items) < n:
        size = rng.uniform(0.3, 2.0)
        asp = rng.uniform(1.0, max_aspect)
        e = Ellipse(rng.uniform(-box, box, 2), size, size / asp, rng.uniform(-3, 3))
        if separated and any(min_distance(e, f).overlap for f in items):
            continue
        items.append(e)
    return items


def _brute_edges(items, R):
    out = {}
    for i in range(len(items)):
        for j in range(i + 1, len(items)):
            d = min_distance(items[i], items[j]).distance
            if d <= R:
                out[(i, j)] = d
    return out


@pytest.mark.parametrize("seed, R", [(0, 1.0), (1, 3.0), (2, 0.25), (3, 9.0)])
def test_edge_model_against_brute_force(seed, R):
    items = _swarm(60, seed)
    brute = _brute_edges(items, R)
    G = sensing_graph(items, R)
    assert isinstance(G, nx.Graph) and not G.is_directed()
    assert sorted(G.nodes) == list(range(60))
    assert {tuple(sorted(e)) for e in G.edges} == set(brute)
    for (i, j), d in brute.items():
        assert G.edges[i, j]["distance"] == pytest.approx(d, rel=1e-12, abs=1e-12)
    # the same relation with R_avo
    A = avoidance_graph(items, R)
    assert set(A.edges) == set(G.edges)
    # groups: the neighbours, sorted, from the brute force
    for i in range(60):
        expected = sorted({j for (a, b) in brute for j in (a, b) if i in (a, b)} - {i})
        assert groups(G, i) == expected
    i, j, d = proximity_pairs(items, R)
    assert set(zip(i.tolist(), j.tolist())) == set(brute)
    assert np.all(i < j)
    assert np.allclose(d, [brute[(a, b)] for a, b in zip(i.tolist(), j.tolist())], rtol=1e-12, atol=1e-12)


def test_kd_tree_culling_finds_every_pair_of_a_brute_force():
    rng = np.random.default_rng(7)
    n = 700
    E = EllipseArray(rng.uniform(-60, 60, (n, 2)), rng.uniform(0.05, 3.0, n), rng.uniform(0.05, 0.6, n), rng.uniform(-3, 3, n))
    D = pairwise_distances(E)  # every pair through the kernel, no culling
    for R in (0.5, 2.0, 6.0):
        ci, cj = candidate_pairs(E, R)
        cand = set(zip(ci.tolist(), cj.tolist()))
        bi, bj = np.nonzero(np.triu(D <= R, 1))
        brute = set(zip(bi.tolist(), bj.tolist()))
        assert brute <= cand
        assert len(cand) < n * (n - 1) / 2  # the culling does cull
        i, j, d = proximity_pairs(E, R)
        assert set(zip(i.tolist(), j.tolist())) == brute
        assert np.allclose(d, D[i, j], rtol=1e-12, atol=1e-12)


def _oval(e, R):
    return Ellipse(e.center, e.a + R, e.b + R, e.heading)


def test_oval_model_against_dense_sampling():
    items = _swarm(45, 11, box=12.0, separated=True)
    R = 2.0
    G = sensing_graph(items, R, model="oval")
    assert isinstance(G, nx.DiGraph)
    assert sorted(G.nodes) == list(range(45))
    decided = 0
    asymmetric = 0
    for i, ei in enumerate(items):
        oval = _oval(ei, R)
        A = ei.thesis_coefficient_matrix()
        B = oval.thesis_coefficient_matrix()
        for j, ej in enumerate(items):
            if i == j:
                continue
            P = boundary_samples(ej, 2000)
            H = np.c_[P, np.ones(len(P))]
            # eq. (3.4) with the (corrected) matrices of (2.1): outside E_i, inside the oval
            sensed = (np.einsum("ij,jk,ik->i", H, A, H) > 0) & (np.einsum("ij,jk,ik->i", H, B, H) < 0)
            lev = oval.level(P)
            if sensed.any() and lev.min() < 1 - 1e-4:
                assert G.has_edge(i, j), (i, j)
                assert G.edges[i, j]["distance"] == pytest.approx(min_distance(ei, ej).distance, rel=1e-12, abs=1e-12)
                decided += 1
            elif lev.min() > 1 + 1e-4:
                assert not G.has_edge(i, j), (i, j)
            if G.has_edge(i, j) != G.has_edge(j, i):
                asymmetric += 1
    assert decided > 10 and asymmetric > 0
    # every oval edge is an edge of the edge model with the same range
    E = sensing_graph(items, R, model="edge")
    for i, j in G.edges:
        assert E.has_edge(i, j)
    assert avoidance_graph(items, R, model="oval").edges == G.edges
    for i in range(45):
        assert groups(G, i) == sorted(G.successors(i))


def test_oval_of_circles_is_the_edge_model():
    # for circles the oval with radius r + R is exactly the set within R
    rng = np.random.default_rng(2)
    items = [Circle(rng.uniform(-10, 10, 2), r) for r in rng.uniform(0.2, 1.5, 40)]
    R = 1.7
    G_oval = sensing_graph(items, R, model="oval")
    G_edge = sensing_graph(items, R, model="edge")
    assert {tuple(sorted(e)) for e in G_oval.edges} == {tuple(sorted(e)) for e in G_edge.edges}
    for i, j in G_edge.edges:
        assert G_oval.has_edge(i, j) and G_oval.has_edge(j, i)


def test_isolated_and_small_inputs():
    items = [Circle((0, 0), 1.0), Circle((100, 0), 1.0), Circle((3, 0), 1.0)]
    G = sensing_graph(items, 1.5)
    assert sorted(G.nodes) == [0, 1, 2]
    assert sorted(G.edges) == [(0, 2)]
    assert G.edges[0, 2]["distance"] == pytest.approx(1.0)
    assert groups(G, 1) == [] and groups(G, 0) == [2]
    single = sensing_graph([Circle((0, 0), 1.0)], 1.0)
    assert list(single.nodes) == [0] and single.number_of_edges() == 0
    empty = sensing_graph([], 1.0, model="oval")
    assert empty.number_of_nodes() == 0
    i, j, d = proximity_pairs([Circle((0, 0), 1.0)], 5.0)
    assert i.size == j.size == d.size == 0


def test_bad_input():
    items = [Circle((0, 0), 1.0), Circle((3, 0), 1.0)]
    for call, field in [
        (lambda: sensing_graph(items, 0.0), "R"),
        (lambda: sensing_graph(items, -1.0), "R"),
        (lambda: sensing_graph(items, math.nan), "R"),
        (lambda: sensing_graph(items, "far"), "R"),
        (lambda: avoidance_graph(items, 0.0), "R_avo"),
        (lambda: sensing_graph(items, 1.0, model="circle"), "model"),
        (lambda: proximity_pairs(items, -2.0), "R"),
        (lambda: sensing_graph([items[0], "x"], 1.0), "ellipses"),
        (lambda: groups(sensing_graph(items, 1.0), 5), "i"),
        (lambda: groups(sensing_graph(items, 1.0), 0.5), "i"),
    ]:
        with pytest.raises(ValueError) as info:
            call()
        assert isinstance(info.value, ValidationError)
        assert info.value.field == field


# ---------------------------------------------------------------------------
# neighbour_edges: the same relations as edge arrays (the simulation's form)
# ---------------------------------------------------------------------------

def _dense_oval_edges(E, R):
    """Every ordered pair through the kernel, no culling and no disc test: E_j meets the oval of E_i."""
    n = len(E)
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    ov = EllipseArray(E.centers[i], E.a[i] + R, E.b[i] + R, E.headings[i])
    meets = distances(ov, E[j]).overlap
    return set(zip(i[meets].tolist(), j[meets].tolist()))


@pytest.mark.parametrize("seed, R", [(0, 1.0), (1, 3.0), (4, 0.4)])
def test_neighbour_edges_against_dense_computations(seed, R):
    rng = np.random.default_rng(seed)
    n = 80
    E = EllipseArray(rng.uniform(-25, 25, (n, 2)), rng.uniform(0.3, 2.5, n), rng.uniform(0.1, 1.0, n), rng.uniform(-3, 3, n))
    D = pairwise_distances(E)
    edge = {(i, j) for i in range(n) for j in range(n) if i != j and D[i, j] <= R}
    oval = _dense_oval_edges(E, R)
    assert len(edge) > 20 and len(oval) > 10
    for prox in (None, ProximityCache(E)):
        for model, expected in (("edge", edge), ("oval", oval)):
            rows, cols = neighbour_edges(E, R, model=model, proximity=prox)
            got = list(zip(rows.tolist(), cols.tolist()))
            assert set(got) == expected and len(got) == len(expected)
            # sorted by (row, col), no self-loops: the order of numpy.unique over the graph's edges
            assert got == sorted(got) and np.all(rows != cols)
    # and the graphs are made of them
    assert {(i, j) for i, j in sensing_graph(E, R, model="oval").edges} == oval
    assert {tuple(sorted(e)) for e in sensing_graph(E, R).edges} == {(i, j) for i, j in edge if i < j}


def test_oval_disc_test_agrees_with_the_kernel_near_touching():
    # circles: E_j meets the oval of E_i (a circle of radius r_i + R) iff |c_i - c_j| <= r_i + R + r_j;
    # centre distances straddling the inscribed-disc test's margin and the touching distance
    R = 1.5
    ri, rj = 1.0, 0.7
    S = ri + R + rj
    for f, meets in ((1 - 3e-6, True), (1 - 1e-6, True), (1 - 5e-7, True), (1 - 1e-9, True), (1 + 1e-9, False),
                     (1 + 1e-6, False)):
        E = EllipseArray([[0.0, 0.0], [S * f, 0.0]], [ri, rj], [ri, rj], [0.0, 0.0])
        rows, cols = neighbour_edges(E, R, model="oval")
        assert (set(zip(rows.tolist(), cols.tolist())) == {(0, 1), (1, 0)}) == meets, f
    # thin ellipses: the disc test decides only inside the inscribed discs, the kernel the rest
    rng = np.random.default_rng(9)
    n = 60
    E = EllipseArray(rng.uniform(-12, 12, (n, 2)), rng.uniform(1.0, 3.0, n), rng.uniform(0.05, 0.3, n), rng.uniform(-3, 3, n))
    rows, cols = neighbour_edges(E, 0.5, model="oval")
    assert set(zip(rows.tolist(), cols.tolist())) == _dense_oval_edges(E, 0.5)


def test_neighbour_edges_small_and_bad_input():
    one = EllipseArray([[0.0, 0.0]], [1.0], [1.0], [0.0])
    for model in ("edge", "oval"):
        rows, cols = neighbour_edges(one, 2.0, model=model)
        assert rows.size == cols.size == 0
    with pytest.raises(ValidationError) as info:
        neighbour_edges(one, 0.0)
    assert info.value.field == "R"
    with pytest.raises(ValidationError) as info:
        neighbour_edges(one, 1.0, model="disc")
    assert info.value.field == "model"
