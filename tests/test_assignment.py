"""Exact mapping (optformation.assignment): exactness shown against brute force."""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog, minimize

from optformation.assignment import (
    AssignmentResult,
    DistanceCost,
    ExactMapper,
    FixedMapper,
    Mapper,
    MappingContext,
    assign,
    distance_cost,
    make_mapper,
    sum_of_distances_cost,
)
from optformation.errors import ValidationError

# ---------------------------------------------------------------------------
# independent references
# ---------------------------------------------------------------------------


def injections(n, m):
    return np.array(list(itertools.permutations(range(m), n)), dtype=np.int64).reshape(-1, n)


def per_agent(P, F, perms, offsets=None):
    """(K, N) distances |p_i - (f_perm(i) + c)| by plain norms (no library code)."""
    T = F[perms]
    if offsets is not None:
        T = T + offsets[:, None, :]
    return np.linalg.norm(T - P[None, :, :], axis=2)


def brute(P, F, kind, free=False):
    """Optimal cost over all injections; free sumsq uses the centroid offset per permutation."""
    perms = injections(len(P), len(F))
    offsets = None
    if free:
        assert kind == "sumsq"
        offsets = (P[None, :, :] - F[perms]).mean(axis=1)
    d = per_agent(P, F, perms, offsets)
    if kind == "sum":
        return d.sum(axis=1).min()
    if kind == "sumsq":
        return (d**2).sum(axis=1).min()
    mx = d.max(axis=1)
    best = mx.min()
    sums = d.sum(axis=1)[mx <= best * (1 + 1e-12) + 1e-12]
    return best, sums.min()


def cost_of(kind, d):
    return {"sum": d.sum(), "sumsq": (d**2).sum(), "bottleneck": d.max()}[kind]


def check_result(res, P, F, kind):
    """The result is internally consistent, recomputed from scratch."""
    perm = np.asarray(res.permutation)
    assert perm.shape == (len(P),)
    assert np.unique(perm).size == len(P)
    assert perm.min() >= 0 and perm.max() < len(F)
    d = np.linalg.norm(F[perm] + res.offset - P, axis=1)
    np.testing.assert_allclose(res.distances, d, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.targets, F[perm] + res.offset, rtol=1e-12, atol=1e-12)
    assert res.cost == pytest.approx(cost_of(kind, d), rel=1e-12, abs=1e-12)
    assert res.cost_name == kind


coord = st.floats(min_value=-50, max_value=50, allow_nan=False, allow_infinity=False)
# integer coordinates produce many ties (equal distances): the hard case for tie-breaking
int_coord = st.integers(min_value=-4, max_value=4).map(float)


@st.composite
def instances(draw, max_n=6, extra=2, coords=None):
    n = draw(st.integers(1, max_n))
    m = n + draw(st.integers(0, extra))
    while math.perm(m, n) > 20000:
        m -= 1
    c = coords if coords is not None else draw(st.sampled_from([coord, int_coord]))
    P = np.array(draw(st.lists(st.tuples(c, c), min_size=n, max_size=n)), dtype=float)
    F = np.array(draw(st.lists(st.tuples(c, c), min_size=m, max_size=m)), dtype=float)
    return P, F


def rand_instance(seed, n, m=None, scale=10.0):
    rng = np.random.default_rng(seed)
    m = n if m is None else m
    return rng.uniform(-scale, scale, (n, 2)), rng.uniform(-scale, scale, (m, 2))


# ---------------------------------------------------------------------------
# exactness without translation
# ---------------------------------------------------------------------------


@given(instances())
def test_sum_matches_brute_force(inst):
    P, F = inst
    res = assign(P, F, cost="sum")
    check_result(res, P, F, "sum")
    assert res.cost == pytest.approx(brute(P, F, "sum"), rel=1e-9, abs=1e-9)
    assert res.exact and not res.free_translation
    np.testing.assert_array_equal(res.offset, [0.0, 0.0])


@given(instances())
def test_sumsq_matches_brute_force(inst):
    P, F = inst
    res = assign(P, F, cost="sumsq")
    check_result(res, P, F, "sumsq")
    assert res.cost == pytest.approx(brute(P, F, "sumsq"), rel=1e-9, abs=1e-9)


@given(instances())
def test_bottleneck_matches_brute_force_with_sum_tie_break(inst):
    P, F = inst
    res = assign(P, F, cost="bottleneck")
    check_result(res, P, F, "bottleneck")
    best_max, best_sum = brute(P, F, "bottleneck")
    assert res.cost == pytest.approx(best_max, rel=1e-9, abs=1e-9)
    assert res.total_distance == pytest.approx(best_sum, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("n, m", [(7, 7), (8, 8), (6, 8), (7, 8)])
@pytest.mark.parametrize("seed", [0, 1])
def test_all_costs_brute_force_up_to_n8(n, m, seed):
    P, F = rand_instance(100 * n + seed, n, m)
    for kind in ("sum", "sumsq"):
        res = assign(P, F, cost=kind)
        check_result(res, P, F, kind)
        assert res.cost == pytest.approx(brute(P, F, kind), rel=1e-10)
    res = assign(P, F, cost="bottleneck")
    best_max, best_sum = brute(P, F, "bottleneck")
    assert res.cost == pytest.approx(best_max, rel=1e-10)
    assert res.total_distance == pytest.approx(best_sum, rel=1e-10)


def test_bottleneck_breaks_ties_by_smallest_sum():
    # agent 2 must take slot 2 (distance 10: the bottleneck); agents 0 and 1
    # can keep their slots (sum 0) or swap (sum 2): both have max 10
    P = np.array([[0.0, 0.0], [0.0, 1.0], [100.0, 0.0]])
    F = np.array([[0.0, 1.0], [0.0, 0.0], [100.0, 10.0]])
    res = assign(P, F, cost="bottleneck")
    assert res.cost == pytest.approx(10.0)
    assert res.permutation.tolist() == [1, 0, 2]
    assert res.total_distance == pytest.approx(10.0)


def test_sum_optimum_equals_lp_relaxation_at_n30():
    # the assignment polytope is integral: the LP optimum is the assignment optimum
    P, F = rand_instance(7, 30, 34)
    n, m = len(P), len(F)
    D = np.linalg.norm(P[:, None, :] - F[None, :, :], axis=2)
    A_rows = np.kron(np.eye(n), np.ones(m))  # each agent exactly once
    A_cols = np.kron(np.ones(n), np.eye(m))  # each slot at most once
    lp = linprog(D.ravel(), A_ub=A_cols, b_ub=np.ones(m), A_eq=A_rows, b_eq=np.ones(n), bounds=(0, 1), method="highs")
    assert lp.status == 0
    res = assign(P, F, cost="sum")
    assert res.cost == pytest.approx(lp.fun, rel=1e-9)


@pytest.mark.parametrize("seed, n, m", [(0, 40, 45), (1, 40, 45), (2, 40, 45), (3, 80, 85)])
def test_bottleneck_certificate(seed, n, m):
    # optimality proof: the answer uses only edges <= t, and the graph of the
    # edges < t has no matching of all agents (networkx, independent of scipy);
    # n*m above 4096 exercises the max-flow feasibility test, below it the 0/1
    # assignment test
    P, F = rand_instance(seed, n, m)
    res = assign(P, F, cost="bottleneck")
    check_result(res, P, F, "bottleneck")
    t = res.cost
    D = np.linalg.norm(P[:, None, :] - F[None, :, :], axis=2)
    G = nx.Graph()
    G.add_nodes_from(("a", i) for i in range(len(P)))
    G.add_nodes_from(("s", j) for j in range(len(F)))
    G.add_edges_from((("a", i), ("s", j)) for i, j in zip(*np.nonzero(D < t * (1 - 1e-12))))
    match = nx.bipartite.hopcroft_karp_matching(G, top_nodes=[("a", i) for i in range(len(P))])
    assert sum(1 for k in match if k[0] == "a") < len(P)


# ---------------------------------------------------------------------------
# free translation
# ---------------------------------------------------------------------------


@given(instances(max_n=6, extra=0))
def test_free_sumsq_square_is_exact(inst):
    P, F = inst
    res = assign(P, F, cost="sumsq", free_translation=True)
    check_result(res, P, F, "sumsq")
    assert res.exact and res.free_translation
    assert res.cost == pytest.approx(brute(P, F, "sumsq", free=True), rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(res.offset, P.mean(axis=0) - F.mean(axis=0), atol=1e-12)


@pytest.mark.parametrize("n", [7, 8])
def test_free_sumsq_exact_n7_n8(n):
    P, F = rand_instance(n, n)
    F = F + np.array([30.0, -20.0])  # far away: translation matters
    res = assign(P, F, cost="sumsq", free_translation=True)
    assert res.cost == pytest.approx(brute(P, F, "sumsq", free=True), rel=1e-10)
    assert res.cost < assign(P, F, cost="sumsq").cost


def assert_assignment_optimal_at_offset(res, P, F, kind):
    """For the result's offset, no injection is better (brute force)."""
    perms = injections(len(P), len(F))
    d = per_agent(P, F + res.offset, perms)
    if kind == "bottleneck":
        assert res.cost <= d.max(axis=1).min() * (1 + 1e-9) + 1e-12
    else:
        assert res.cost <= cost_of_rows(kind, d).min() * (1 + 1e-9) + 1e-12


def cost_of_rows(kind, d):
    return {"sum": d.sum(axis=1), "sumsq": (d**2).sum(axis=1), "bottleneck": d.max(axis=1)}[kind]


def best_offset_for(P, F, perm, kind, starts):
    """Continuous minimisation of the cost over the offset (Nelder-Mead, several starts)."""
    R = P - F[perm]

    def f(c):
        d = np.linalg.norm(R - c, axis=1)
        return cost_of(kind, d)

    vals = [minimize(f, np.asarray(s, float), method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 4000}).fun for s in starts]
    return min(vals)


@pytest.mark.parametrize("kind", ["sum", "bottleneck"])
@given(inst=instances(max_n=5, extra=1, coords=coord))
@settings(max_examples=25)
def test_free_translation_is_a_local_optimum_never_worse(kind, inst):
    P, F = inst
    fixed = assign(P, F, cost=kind)
    res = assign(P, F, cost=kind, free_translation=True)
    check_result(res, P, F, kind)
    assert not res.exact
    # never worse than no translation
    assert res.cost <= fixed.cost * (1 + 1e-9) + 1e-9
    # the alternation is monotone
    h = np.array(res.history)
    assert np.all(np.diff(h) <= 1e-12 * np.maximum(1.0, np.abs(h[:-1])))
    assert res.history[-1] == pytest.approx(res.cost, rel=1e-9, abs=1e-9)
    # fixed point of both steps: assignment optimal at the offset ...
    assert_assignment_optimal_at_offset(res, P, F, kind)
    # ... and the offset optimal for the assignment (independent optimiser)
    R = P - F[res.permutation]
    other = best_offset_for(P, F, res.permutation, kind, [res.offset, R.mean(axis=0), R[0]])
    scale = max(1.0, res.cost)
    assert res.cost <= other + 1e-5 * scale


@pytest.mark.parametrize("kind", ["sum", "bottleneck"])
@pytest.mark.parametrize("seed", range(4))
def test_free_translation_against_global_brute_force(kind, seed):
    # global optimum: for every permutation, the best offset by a continuous optimiser
    P, F = rand_instance(seed, 4)
    F = F + np.array([5.0, 3.0])
    res = assign(P, F, cost=kind, free_translation=True)
    glob = math.inf
    for perm in injections(4, 4):
        R = P - F[perm]
        glob = min(glob, best_offset_for(P, F, perm, kind, [R.mean(axis=0), np.median(R, axis=0)]))
    # a local optimum cannot beat the global one; on these tiny cases it finds it
    assert res.cost >= glob - 1e-6 * max(1.0, glob)
    assert res.cost <= glob * (1 + 1e-4) + 1e-6


@pytest.mark.parametrize("n, m", [(4, 6), (5, 7)])
def test_free_sumsq_rectangular_is_local_optimum(n, m):
    P, F = rand_instance(3 * n + m, n, m)
    res = assign(P, F, cost="sumsq", free_translation=True)
    check_result(res, P, F, "sumsq")
    assert not res.exact
    assert res.cost <= assign(P, F, cost="sumsq").cost * (1 + 1e-12)
    # offset = mean residual of its permutation (closed form) ...
    np.testing.assert_allclose(res.offset, (P - F[res.permutation]).mean(axis=0), atol=1e-9)
    # ... and the permutation optimal at its offset
    assert_assignment_optimal_at_offset(res, P, F, "sumsq")
    # never below the true optimum (brute force with the per-permutation centroid)
    perms = injections(n, m)
    offs = (P[None] - F[perms]).mean(axis=1)
    glob = (per_agent(P, F, perms, offs) ** 2).sum(axis=1).min()
    assert res.cost >= glob * (1 - 1e-12)


@pytest.mark.parametrize("kind", ["sum", "sumsq", "bottleneck"])
def test_free_translation_recovers_a_translated_permuted_copy(kind):
    rng = np.random.default_rng(5)
    P = rng.uniform(0, 10, (9, 2))
    perm = rng.permutation(9)
    shift = np.array([40.0, -25.0])
    F = np.empty_like(P)
    F[perm] = P - shift  # slot perm[i] is agent i minus the shift
    res = assign(P, F, cost=kind, free_translation=True)
    assert res.cost == pytest.approx(0.0, abs=1e-6)
    assert res.permutation.tolist() == perm.tolist()
    np.testing.assert_allclose(res.offset, shift, atol=1e-6)
    assert assign(P, F, cost=kind).cost > 1.0


# ---------------------------------------------------------------------------
# input validation and result object
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "positions, formation, kwargs, field",
    [
        ([[0.0, np.nan]], [[0.0, 0.0]], {}, "positions"),
        ([[0.0, 0.0]], [[np.inf, 0.0]], {}, "formation"),
        ([[0.0, 0.0, 0.0]], [[0.0, 0.0]], {}, "positions"),
        ([0.0, 0.0], [[0.0, 0.0]], {}, "positions"),
        (np.zeros((0, 2)), [[0.0, 0.0]], {}, "positions"),
        ([], [[0.0, 0.0]], {}, "positions"),
        ([[0.0, 0.0]], np.zeros((0, 2)), {}, "formation"),
        ([[0.0, 0.0], [1.0, 1.0]], [[0.0, 0.0]], {}, "formation"),
        ([[0.0, 0.0]], [[1.0, 1.0]], {"cost": "max"}, "cost"),
        ([[0.0, 0.0]], [[1.0, 1.0]], {"free_translation": "yes"}, "free_translation"),
        ([[0.0, 0.0]], [[1.0, 1.0]], {"max_iter": 0}, "max_iter"),
        ([["a", "b"]], [[1.0, 1.0]], {}, "positions"),
    ],
)
def test_bad_input_raises_validation_error(positions, formation, kwargs, field):
    with pytest.raises(ValidationError) as info:
        assign(positions, formation, **kwargs)
    assert info.value.field == field
    assert isinstance(info.value, ValueError)


def test_fewer_slots_message_names_counts():
    with pytest.raises(ValidationError, match="1 slots for 2 agents"):
        assign([[0, 0], [1, 1]], [[0, 0]])


def test_result_is_frozen_and_read_only():
    res = assign([[0, 0], [3, 4]], [[3, 4], [0, 0]])
    assert isinstance(res, AssignmentResult)
    assert res.permutation.tolist() == [1, 0]
    assert res.cost == 0.0
    with pytest.raises(ValueError):
        res.permutation[0] = 1
    with pytest.raises(AttributeError):
        res.cost = 1.0  # type: ignore[misc]


def test_single_agent_and_rectangular():
    res = assign([[0.0, 0.0]], [[5.0, 0.0], [1.0, 0.0], [3.0, 0.0]], cost="bottleneck")
    assert res.permutation.tolist() == [1] and res.cost == pytest.approx(1.0)
    res = assign([[0.0, 0.0]], [[5.0, 0.0], [1.0, 1.0]], cost="sum", free_translation=True)
    assert res.cost == pytest.approx(0.0, abs=1e-7)


# ---------------------------------------------------------------------------
# vectorised costs
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["sum", "sumsq", "bottleneck"])
def test_distance_cost_matches_loop_and_paths_agree_bitwise(kind):
    P, F = rand_instance(11, 6, 9)
    offset = np.array([0.5, -1.0])
    perms = injections(6, 9)[::37]
    # a plain loop
    expect = []
    for p in perms:
        d = [math.dist(P[i], F[p[i]] + offset) for i in range(6)]
        expect.append({"sum": sum(d), "sumsq": sum(x * x for x in d), "bottleneck": max(d)}[kind])
    small = distance_cost(P, F, cost=kind, offset=offset)
    got_small = np.concatenate([small(perms[i : i + 1]) for i in range(len(perms))])
    big = distance_cost(P, F, cost=kind, offset=offset)
    got_big = big(perms)  # large batch: cached distance matrix
    assert big._matrix is not None and small._matrix is None
    np.testing.assert_allclose(got_small, expect, rtol=1e-12)
    np.testing.assert_array_equal(got_small, got_big)


def test_sum_of_distances_cost_is_the_thesis_L():
    P = np.array([[0.0, 0.0], [1.0, 0.0]])
    F = np.array([[0.0, 3.0], [1.0, 4.0]])
    c = sum_of_distances_cost(P, F)
    assert isinstance(c, DistanceCost) and c.kind == "sum"
    np.testing.assert_allclose(c(np.array([[0, 1], [1, 0]])), [7.0, math.sqrt(17) + math.sqrt(10)])
    np.testing.assert_allclose(c(np.array([0, 1])), [7.0])
    np.testing.assert_allclose(sum_of_distances_cost(P, F, offset=[0, -3])(np.array([[0, 1]])), [1.0])


@pytest.mark.parametrize("bad", [np.array([[0, 2]]), np.array([[0.0, 1.0]]), np.array([[[0, 1]]]), np.array([[-1, 0]]), np.array([[0, 1, 1]])])
def test_distance_cost_rejects_bad_permutations(bad):
    c = sum_of_distances_cost([[0, 0], [1, 1]], [[0, 0], [1, 1]])
    with pytest.raises(ValidationError) as info:
        c(bad)
    assert info.value.field == "perms"


# ---------------------------------------------------------------------------
# the mapper interface
# ---------------------------------------------------------------------------


def test_mapping_context_validates_and_defaults():
    ctx = MappingContext([[0, 0], [1, 0]], [[0, 1], [1, 1], [2, 2]])
    assert ctx.n == 2 and ctx.m == 3
    assert isinstance(ctx.cost, DistanceCost)
    with pytest.raises(ValidationError) as info:
        MappingContext([[0, 0]], [[0, 1]], cost=3)
    assert info.value.field == "cost"
    with pytest.raises(ValidationError) as info:
        MappingContext([[0, 0], [1, 0]], [[0, 1], [1, 1]], previous=[0, 0])
    assert info.value.field == "previous"
    with pytest.raises(ValidationError):
        MappingContext([[0, 0], [1, 0]], [[0, 1]])


def test_exact_mapper_solves_and_reports_the_context_cost():
    P, F = rand_instance(3, 7)
    sq = distance_cost(P, F, cost="sumsq")
    m = ExactMapper(cost="sum")
    perm = m.step(MappingContext(P, F, cost=sq))
    ref = assign(P, F, cost="sum")
    assert perm.tolist() == ref.permutation.tolist()
    # the reported cost is the context's (sum of squares), not the sum
    assert m.last_cost == pytest.approx(float(np.sum(np.linalg.norm(F[perm] - P, axis=1) ** 2)))
    assert m.stats.iterations == 1 and m.stats.cost_evaluations == 1
    assert m.finished
    res = ExactMapper(cost="bottleneck").solve(P, F, cost=distance_cost(P, F, cost="bottleneck"))
    assert res.cost == pytest.approx(brute(P, F, "bottleneck")[0])
    assert res.rounds == 1 and res.converged


def test_exact_mapper_free_translation_keeps_offset():
    P, F = rand_instance(4, 5)
    m = ExactMapper(cost="sumsq", free_translation=True)
    m.step(MappingContext(P, F))
    np.testing.assert_allclose(m.last_result.offset, P.mean(axis=0) - F.mean(axis=0))


def test_fixed_mapper_and_initial_sources():
    P, F = rand_instance(9, 4)
    m = FixedMapper()
    ctx = MappingContext(P, F)
    assert m.step(ctx).tolist() == [0, 1, 2, 3]  # identity by default
    m.reset(initial=[3, 2, 1, 0])
    assert m.step(ctx).tolist() == [3, 2, 1, 0]
    assert m.stats.changes == 0 and m.stats.iterations == 1
    m.reset()
    assert m.step(MappingContext(P, F, previous=[1, 0, 3, 2])).tolist() == [1, 0, 3, 2]
    with pytest.raises(ValidationError) as info:
        m.reset(initial=[0, 0, 1, 2])
        m.step(ctx)
    assert info.value.field == "initial"
    with pytest.raises(ValidationError) as info:
        m.step("not a context")
    assert info.value.field == "ctx"


class Scripted(Mapper):
    """A mapper whose costs follow a script, to test ``solve``'s stopping rule."""

    name = "scripted"

    def __init__(self, script):
        self.script = list(script)
        super().__init__()

    def _step(self, ctx, current):
        k = self.stats.iterations
        value = self.script[k] if k < len(self.script) else self.script[-1]
        perm = np.roll(current, 1) if k % 2 else current.copy()
        return perm, value


@pytest.mark.parametrize(
    "script, patience, max_rounds, rounds, to_best, best, converged",
    [
        ([5, 4, 4, 4, 3, 3, 3, 3], 3, 100, 8, 5, 3, True),
        ([5, 4, 4, 4, 3, 3, 3, 3], 2, 100, 4, 2, 4, True),
        ([5, 4, 3, 2, 1, 0.5], 3, 4, 4, 4, 2, False),
        ([1, 2, 3, 0.5, 0.5], 5, 100, 9, 4, 0.5, True),
    ],
)
def test_solve_stops_after_patience_rounds_without_improvement(script, patience, max_rounds, rounds, to_best, best, converged):
    m = Scripted(script)
    res = m.solve([[0, 0], [1, 1], [2, 2]], [[0, 0], [1, 1], [2, 2]], patience=patience, max_rounds=max_rounds)
    assert res.rounds == rounds
    assert res.rounds_to_best == to_best
    assert res.cost == best
    assert res.converged is converged and res.capped is (not converged)
    assert res.history.tolist() == [float(script[min(i, len(script) - 1)]) for i in range(rounds)]
    assert res.stats.iterations == rounds
    # the mapping changes on every odd round (np.roll), the test's own count
    assert res.stats.changes == rounds // 2


def test_cost_callable_must_return_one_finite_cost_per_candidate():
    P, F = rand_instance(2, 3)
    for bad in (lambda perms: np.zeros(len(perms) + 1), lambda perms: np.full(len(perms), np.nan)):
        with pytest.raises(ValidationError) as info:
            FixedMapper().step(MappingContext(P, F, cost=bad))
        assert info.value.field == "cost"


def test_make_mapper_builds_every_named_mapper():
    from optformation.thesis import AdaptiveRandomMapper, Ch5RandomMapper, NearestMapper, RandomMapper

    assert isinstance(make_mapper("exact", cost="bottleneck"), ExactMapper)
    assert isinstance(make_mapper("fixed"), FixedMapper)
    assert make_mapper("random", eta=7).eta == 7
    a = make_mapper("adaptive", eta=2, kappa=3)
    assert isinstance(a, AdaptiveRandomMapper) and (a.eta, a.kappa) == (2, 3)
    assert isinstance(make_mapper("nearest"), NearestMapper)
    c = make_mapper("ch5-random", kappa=4, r_min=2)
    assert isinstance(c, Ch5RandomMapper) and (c.kappa, c.r_min) == (4, 2)
    assert isinstance(make_mapper("random"), RandomMapper)
    with pytest.raises(ValidationError):
        make_mapper("genetic")
    with pytest.raises(ValidationError):
        make_mapper("nearest", kappa=3)


# ---------------------------------------------------------------------------
# scale: the assignment is invariant under uniform scaling (issue 11, item 3)
# ---------------------------------------------------------------------------

def test_huge_coordinates_from_the_issue():
    res = assign([[0, 0]], [[1e155, 0]])
    assert res.permutation.tolist() == [0] and res.cost == 1e155


@pytest.mark.parametrize("k", [-700, -400, 520, 700])
@pytest.mark.parametrize("cost", ["sum", "bottleneck", "sumsq"])
def test_power_of_two_scaling_gives_the_same_assignment(k, cost):
    rng = np.random.default_rng(k + 1000)
    P, F = rng.uniform(-10, 10, (2, 7, 2))
    ref = assign(P, F, cost=cost)
    s = 2.0 ** k
    power = 2 if cost == "sumsq" else 1
    if cost == "sumsq" and abs(k) > 500:
        # the squared distances are beyond double precision: an error naming the field, or 0 for underflow
        if k > 0:
            with pytest.raises(ValidationError, match="positions"):
                assign(P * s, F * s, cost=cost)
        return
    res = assign(P * s, F * s, cost=cost)
    assert res.permutation.tolist() == ref.permutation.tolist()
    assert res.cost == pytest.approx(ref.cost * s ** power, rel=1e-12)
    assert np.allclose(res.distances / s, ref.distances, rtol=1e-12)


def _enclosing_radius_brute(R):
    """Smallest enclosing circle by brute force: the best circle through two points (diameter) or three."""
    import itertools

    best = np.inf
    cands = []
    for i, j in itertools.combinations(range(len(R)), 2):
        cands.append(0.5 * (R[i] + R[j]))
    for i, j, k in itertools.combinations(range(len(R)), 3):
        (ax, ay), (bx, by), (cx, cy) = R[i], R[j], R[k]
        d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        if abs(d) < 1e-12:
            continue
        ux = ((ax**2 + ay**2) * (by - cy) + (bx**2 + by**2) * (cy - ay) + (cx**2 + cy**2) * (ay - by)) / d
        uy = ((ax**2 + ay**2) * (cx - bx) + (bx**2 + by**2) * (ax - cx) + (cx**2 + cy**2) * (bx - ax)) / d
        cands.append(np.array([ux, uy]))
    for c in cands:
        r = np.hypot(*(R - c).T).max()
        best = min(best, r)
    return best


@pytest.mark.parametrize("seed", range(6))
def test_translation_centres_against_independent_optimality_checks(seed):
    from optformation.assignment import _Centre

    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 9))
    shift, scale = rng.normal(size=2) * 1e3, 10.0 ** rng.uniform(-2, 2)
    R = shift + scale * rng.normal(size=(n, 2))
    # the minimax centre: the radius of the smallest enclosing circle, found by brute force over the
    # circles through two or three of the points
    c = _Centre("bottleneck", n)(R)
    assert np.hypot(*(R - c).T).max() == pytest.approx(_enclosing_radius_brute(R), rel=1e-6)
    # the geometric median: the first-order condition (the unit vectors towards the points sum to zero;
    # at one of the points k, the others' sum has length at most 1: the subgradient condition), and no
    # point of a fine grid around it does better
    m = _Centre("sum", n)(R)
    d = np.hypot(*(R - m).T)
    k = int(np.argmin(d))
    if d[k] < 1e-6 * scale:
        others = np.delete(R, k, axis=0) - R[k]
        u = others / np.hypot(*others.T)[:, None]
        assert np.hypot(*u.sum(axis=0)) <= 1.0 + 1e-6
    else:
        u = (R - m) / d[:, None]
        assert np.hypot(*u.sum(axis=0)) < 1e-4 * n
    f = lambda x: np.hypot(*(R - x).T).sum()
    g = np.linspace(-1, 1, 21) * 1e-3 * scale
    grid = m + np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    assert f(m) <= min(f(x) for x in grid) * (1 + 1e-9)


def test_translation_centre_of_identical_residuals_is_that_point():
    from optformation.assignment import _Centre

    R = np.tile([[3.0, -2.0]], (4, 1))
    for kind in ("sum", "bottleneck"):
        np.testing.assert_array_equal(_Centre(kind, 4)(R), [3.0, -2.0])


def _median_sets(seed):
    """Residual sets of the kinds the mapper meets: clouds at any scale and offset, duplicated points,
    lattices, and agents resting in their slots (a cluster agreeing to 1e-9 with a few points around)."""
    rng = np.random.default_rng(seed)
    for t in range(60):
        n = int(rng.integers(2, 60))
        R = rng.normal(size=(n, 2)) * 10 ** rng.uniform(-3, 3) + rng.normal(size=2) * 100
        kind = t % 4
        if kind == 1:
            R[rng.integers(n, size=max(1, n // 4))] = R[0]
        elif kind == 2:
            R = np.round(R / np.abs(R).max() * 5)
        elif kind == 3:
            k = int(rng.integers(1, n + 1))
            R[:k] = R[0] + 1e-9 * rng.normal(size=(k, 2))
        yield R


@pytest.mark.parametrize("seed", range(4))
def test_geometric_median_newton_is_as_good_as_the_socp(seed):
    # the certified Newton answer against clarabel's SOCP of the same centre (a second method), and the
    # convex optimality conditions checked directly: the subgradient of sum |r_i - c| contains zero
    from optformation._centres import geometric_median
    from optformation.assignment import _Centre

    certified = 0
    for R in _median_sets(seed):
        n = len(R)
        f = lambda x: np.hypot(*(R - x).T).sum()
        socp = _Centre("sum", n).socp(R)
        c = geometric_median(R)
        if c is None:
            continue
        certified += 1
        scale = max(np.abs(R - R.mean(axis=0)).max(), 1e-300)
        assert f(c) <= f(socp) + 1e-9 * f(socp) + 1e-12 * scale
        d = np.hypot(*(R - c).T)
        near = d <= 1e-6 * scale
        u = (R[~near] - c) / d[~near, None]
        # off the points the unit vectors sum to ~0; at (or next to) points, their pull is at most their count;
        # up to the round-off of c on the coordinates' grid (eps |R|), which turns each u_i by eps |R| / d_i
        grid = 8 * np.finfo(float).eps * np.abs(R).max() * (1.0 / d[~near]).sum()
        assert np.hypot(*u.sum(axis=0)) <= near.sum() + 1e-6 * n + grid
    # the fallback is for degenerate (collinear) sets only: the Newton method certifies nearly all
    assert certified >= 55


def test_geometric_median_certifies_a_minimiser_inside_a_tight_cluster():
    # agents resting in their slots: residuals agreeing to about 1e-9 .. 1e-7 (of the set's extent) hold
    # the minimiser, where the plain cluster bound 2 sum_K d_k is not below 1e-9 f (it certified 25 of
    # these 120); the sharpened certificate (the cluster's own unit vectors, a small beta) proves it: the
    # answer, against clarabel's SOCP
    from optformation._centres import geometric_median
    from optformation.assignment import _Centre

    rng = np.random.default_rng(5)
    certified = 0
    for t in range(120):
        n = int(rng.integers(8, 50))
        k = int(rng.integers(n // 2 + 1, n))  # more than half the points: the minimiser is in the cluster
        R = rng.normal(size=(n, 2)) * 5 + rng.normal(size=2) * 50
        spread = 10 ** rng.uniform(-9, -7)
        R[:k] = R[0] + spread * rng.normal(size=(k, 2))
        f = lambda x: np.hypot(*(R - x).T).sum()
        c = geometric_median(R)
        if c is None:
            continue
        certified += 1
        socp = _Centre("sum", n).socp(R)
        assert f(c) <= f(socp) * (1 + 1e-9)
        # the answer lies in the cluster (within its extent and the round-off of the coordinates)
        assert np.hypot(*(c - R[0])) <= 10 * spread + 1e-13 * np.abs(R).max()
    assert certified >= 110


def test_geometric_median_collinear_and_tiny_sets():
    from optformation._centres import geometric_median

    # collinear with an odd count: the middle point (a point of the set, certified exactly)
    np.testing.assert_allclose(geometric_median(np.array([[0.0, 0.0], [1.0, 1.0], [5.0, 5.0]])), [1.0, 1.0])
    # one point, two points (any point of the segment is optimal: the Newton start, their mean)
    np.testing.assert_array_equal(geometric_median(np.array([[2.0, -3.0]])), [2.0, -3.0])
    c = geometric_median(np.array([[0.0, 0.0], [4.0, 0.0]]))
    assert c is None or (0.0 <= c[0] <= 4.0 and abs(c[1]) < 1e-12)
    # not finite: no answer (the caller's SOCP then reports the solver's status)
    assert geometric_median(np.array([[0.0, np.nan], [1.0, 0.0], [0.0, 1.0]])) is None


def test_free_translation_assignment_uses_newton_and_matches_the_socp_path(monkeypatch):
    # the whole alternation with the Newton centre against the same alternation with clarabel's centre
    import optformation.assignment as A

    rng = np.random.default_rng(7)
    results = []
    for _ in range(10):
        n = int(rng.integers(5, 30))
        P = rng.normal(size=(n, 2)) * 5
        F = rng.normal(size=(n, 2)) * 5 + 3.0
        results.append((P, F, assign(P, F, cost="sum", free_translation=True)))
    monkeypatch.setattr(A._Centre, "__call__", lambda self, R: self.socp(R) if self.kind != "sumsq" else R.mean(axis=0))
    for P, F, fast in results:
        slow = assign(P, F, cost="sum", free_translation=True)
        assert fast.cost <= slow.cost * (1 + 1e-8)
        # the offset is the best one for the permutation: the SOCP of its residuals does no better
        R = P - F[fast.permutation]
        best = np.hypot(*(R - A._Centre("sum", len(R)).socp(R)).T).sum()
        assert fast.cost <= best * (1 + 1e-8)


def _plain_alternation(kind, P, F, max_iter=100, tol=1e-10):
    """The alternation of assign without its short cuts: every round solves the centre and the assignment."""
    from optformation.assignment import _Centre, _distances, _key, _solve_fixed

    centre = _Centre(kind, P.shape[0])
    best = None
    for c0 in (np.zeros(2), P.mean(axis=0) - F.mean(axis=0)):
        c = c0
        perm = _solve_fixed(kind, P, F + c)
        key = _key(kind, _distances(P, F, perm, c))
        for _ in range(max_iter):
            before = key
            c_new = centre(P - F[perm])
            k_new = _key(kind, _distances(P, F, perm, c_new))
            if k_new < key:
                c, key = c_new, k_new
            p_new = _solve_fixed(kind, P, F + c)
            k_new = _key(kind, _distances(P, F, p_new, c))
            if k_new < key:
                perm, key = p_new, k_new
            if before[0] - key[0] <= tol * max(abs(before[0]), 1e-300):
                break
        if best is None or key < best[2]:
            best = (perm, c, key)
    return best


@pytest.mark.parametrize("kind", ["sum", "bottleneck", "sumsq"])
@pytest.mark.parametrize("seed", range(6))
def test_alternation_short_cuts_give_the_plain_alternation_result(kind, seed):
    # skipping assignments at an unchanged offset, stopping after an unchanged assignment and
    # sharing solved offsets / permutations between the two starts change no result, to the bit
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 30))
    m = n + (int(rng.integers(1, 4)) if kind == "sumsq" else 0)  # square sumsq is solved in closed form
    F = rng.uniform(-5, 5, (m, 2))
    perm0 = rng.permutation(m)[:n]
    # agents near a translate of their slots (the steady state of a run), some resting exactly in them
    P = F[perm0] + np.array([3.0, -1.0]) + rng.normal(0, 0.3, (n, 2)) * (rng.random((n, 1)) < 0.6)
    res = assign(P, F, cost=kind, free_translation=True)
    perm, c, key = _plain_alternation(kind, P, F)
    assert res.permutation.tolist() == perm.tolist()
    assert res.offset.tolist() == np.asarray(c, dtype=float).tolist()
    assert res.history[-1] == key[0]
