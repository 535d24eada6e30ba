"""The thesis's mappers (optformation.thesis.mappers) against their text."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from optformation.assignment import MappingContext, assign, sum_of_distances_cost
from optformation.errors import ValidationError
from optformation.thesis import (
    AdaptiveRandomMapper,
    Ch5RandomMapper,
    NearestMapper,
    RandomMapper,
    from_thesis,
    nearest_choice,
    random_mappings,
    to_thesis,
)


def rand_instance(seed, n, m=None):
    rng = np.random.default_rng(seed)
    m = n if m is None else m
    return rng.uniform(0, 20, (n, 2)), rng.uniform(0, 20, (m, 2))


def L(P, F, perm):
    """The thesis's total distance (2.22), by a plain loop."""
    return sum(math.dist(P[i], F[perm[i]]) for i in range(len(P)))


class Recorder:
    """A context cost that records every pool it is asked to score."""

    def __init__(self, P, F):
        self.P, self.F = P, F
        self.pools = []

    def __call__(self, perms):
        perms = np.array(perms)
        self.pools.append(perms.copy())
        return np.array([L(self.P, self.F, p) for p in perms])


def run_steps(mapper, P, F, steps, initial=None):
    """Step a mapper on a fixed context; return the recorder and the mappings (incl. the initial)."""
    rec = Recorder(P, F)
    ctx = MappingContext(P, F, cost=rec)
    mapper.reset(initial=initial)
    perms = [np.arange(len(P)) if initial is None else np.asarray(initial)]
    for _ in range(steps):
        perms.append(mapper.step(ctx))
    return rec, perms


def is_injection(p, m):
    p = np.asarray(p)
    return np.unique(p).size == p.size and p.min() >= 0 and p.max() < m


# ---------------------------------------------------------------------------
# notation helpers
# ---------------------------------------------------------------------------


def test_thesis_notation_round_trip():
    # Section 2.4: F_opt = {3 1 2 5 4}, elements are the identities in F
    assert from_thesis([3, 1, 2, 5, 4]).tolist() == [2, 0, 1, 4, 3]
    assert to_thesis([2, 0, 1, 4, 3]) == [3, 1, 2, 5, 4]
    p = [3, 1, 2, 5, 4, 7, 6, 8, 9, 10]  # Example 3's initial mapping
    assert to_thesis(from_thesis(p)) == p
    for bad in ([0, 1, 2], [1, 1, 2], [1, 2, 4]):
        with pytest.raises(ValidationError):
            from_thesis(bad)
    assert from_thesis([2, 5], m=5).tolist() == [1, 4]


def test_random_mappings_are_uniform_injections_and_distinct_on_request():
    rng = np.random.default_rng(0)
    X = random_mappings(rng, 6000, 3, 3)
    assert all(is_injection(x, 3) for x in X[:50])
    counts = np.unique(X, axis=0, return_counts=True)[1]
    assert counts.size == 6 and counts.min() > 850  # 1000 expected each
    Y = random_mappings(rng, 5, 3, 3, distinct=True)
    assert np.unique(Y, axis=0).shape[0] == 5
    Z = random_mappings(rng, 50, 2, 3, distinct=True)  # only 6 injections exist
    assert Z.shape == (6, 2) and np.unique(Z, axis=0).shape[0] == 6
    W = random_mappings(rng, 10, 4, 7, distinct=True)
    assert all(is_injection(w, 7) for w in W) and np.unique(W, axis=0).shape[0] == 10


# ---------------------------------------------------------------------------
# Algorithm 4
# ---------------------------------------------------------------------------


def test_random_eta0_keeps_the_initial_mapping():
    P, F = rand_instance(1, 5)
    init = from_thesis([3, 1, 2, 5, 4])
    m = RandomMapper(eta=0, seed=3)
    rec, perms = run_steps(m, P, F, 10, initial=init)
    assert all(p.tolist() == init.tolist() for p in perms)
    assert m.stats.changes == 0 and m.stats.iterations == 10
    assert m.stats.cost_evaluations == 10 and all(len(pool) == 1 for pool in rec.pools)
    res = m.solve(P, F, initial=init)
    assert res.permutation.tolist() == init.tolist()
    assert res.cost == pytest.approx(L(P, F, init))


@given(seed=st.integers(0, 10_000), eta=st.integers(1, 8), n=st.integers(2, 7), extra=st.integers(0, 2))
@settings(max_examples=40)
def test_random_pool_holds_previous_optimum_and_cost_never_increases(seed, eta, n, extra):
    P, F = rand_instance(seed, n, n + extra)
    m = RandomMapper(eta=eta, seed=seed)
    rec, perms = run_steps(m, P, F, 12)
    changes = 0
    for k, pool in enumerate(rec.pools):
        prev, new = perms[k], perms[k + 1]
        assert pool.shape == (eta + 1, n)  # (2.21): eta random mappings and r_op^{k-1}
        assert pool[0].tolist() == prev.tolist()
        assert all(is_injection(p, n + extra) for p in pool)
        costs = [L(P, F, p) for p in pool]
        assert L(P, F, new) == pytest.approx(min(costs))  # r_op^k: minimum of L^k (2.22)
        assert L(P, F, new) <= L(P, F, prev) + 1e-12
        changes += new.tolist() != prev.tolist()
    assert m.stats.changes == changes
    assert m.stats.iterations == 12 and m.stats.cost_evaluations == 12 * (eta + 1)


def test_random_ties_keep_the_previous_mapping():
    # all slots at the same point: every mapping costs the same, nothing changes
    P, _ = rand_instance(2, 4)
    F = np.zeros((4, 2))
    m = RandomMapper(eta=10, seed=0)
    rec, perms = run_steps(m, P, F, 5)
    assert m.stats.changes == 0 and all(p.tolist() == [0, 1, 2, 3] for p in perms)


def test_random_is_deterministic_per_seed_and_seeds_differ():
    P, F = rand_instance(5, 8)
    a = RandomMapper(eta=3, seed=42).solve(P, F, patience=50)
    b = RandomMapper(eta=3, seed=42).solve(P, F, patience=50)
    c = RandomMapper(eta=3, seed=43).solve(P, F, patience=50)
    assert a.history.tolist() == b.history.tolist() and a.permutation.tolist() == b.permutation.tolist()
    assert a.history.tolist() != c.history.tolist()
    # a Generator is used as a shared stream; reset with an int replays
    m = RandomMapper(eta=3, seed=42)
    first = m.solve(P, F, patience=50)
    again = m.solve(P, F, patience=50)
    assert first.history.tolist() == again.history.tolist()
    g = np.random.default_rng(42)
    m2 = RandomMapper(eta=3, seed=g)
    x = m2.solve(P, F, patience=50)
    y = m2.solve(P, F, patience=50)  # the stream continues
    assert x.history.tolist() == a.history.tolist()
    assert y.history.tolist() != x.history.tolist() or y.rounds != x.rounds


def test_random_finds_the_optimum_of_a_small_instance():
    P, F = rand_instance(8, 4)
    best = min(L(P, F, p) for p in itertools.permutations(range(4)))
    res = RandomMapper(eta=5, seed=1).solve(P, F, patience=100)
    assert res.cost == pytest.approx(best)
    assert res.converged and res.rounds == res.rounds_to_best + 100


# ---------------------------------------------------------------------------
# Section 3.4
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("keep_previous", [True, False])
def test_adaptive_mapper_follows_section_3_4(keep_previous):
    kappa, eta, steps = 3, 2, 25
    regen_seen = 0
    for seed in range(12):
        P, F = rand_instance(seed, 6)
        m = AdaptiveRandomMapper(eta=eta, kappa=kappa, keep_previous=keep_previous, seed=seed)
        rec, perms = run_steps(m, P, F, steps)
        frozen = False
        for k in range(1, steps + 1):  # iteration k used rec.pools[k-1] and produced perms[k]
            pool, prev, new = rec.pools[k - 1], perms[k - 1], perms[k]
            if k <= kappa:
                # initialization: eta distinct random mappings and r_op(k-1)
                assert pool.shape == (eta + 1, 6) and pool[0].tolist() == prev.tolist()
                assert np.unique(pool[1:], axis=0).shape[0] == eta
                assert L(P, F, new) <= L(P, F, prev) + 1e-12
                continue
            group = np.array(perms[k - kappa : k])  # r_op(k-kappa) .. r_op(k-1)
            fixed = np.all(group == group[0], axis=0)
            t = int((~fixed).sum())
            if t == 0 or frozen:
                # all the same: r_op(k) = r_op(k-1), and it stays so
                frozen = True
                assert new.tolist() == prev.tolist() and pool.shape[0] == 1
                assert m.finished
                continue
            regen_seen += 0 < t < 6
            cands = pool[1:] if keep_previous else pool
            assert cands.shape == (t, 6)  # t mappings regenerated
            if keep_previous:
                assert pool[0].tolist() == prev.tolist()
                assert L(P, F, new) <= L(P, F, prev) + 1e-12
            assert np.all(cands[:, fixed] == prev[fixed])  # invariant elements kept
            assert all(is_injection(c, 6) for c in cands)
            assert np.all(new[fixed] == prev[fixed])
            assert L(P, F, new) == pytest.approx(min(L(P, F, c) for c in pool))
    assert regen_seen > 0  # the regeneration with some fixed elements was exercised


def test_adaptive_kappa1_freezes_after_one_round():
    P, F = rand_instance(3, 5)
    m = AdaptiveRandomMapper(eta=4, kappa=1, seed=0)
    rec, perms = run_steps(m, P, F, 6)
    assert all(p.tolist() == perms[1].tolist() for p in perms[1:])
    assert m.finished
    res = m.solve(P, F, patience=100)
    assert res.rounds == 2 and res.converged


def test_adaptive_rectangular_regenerates_into_free_slots():
    P, F = rand_instance(4, 4, 9)
    m = AdaptiveRandomMapper(eta=3, kappa=2, seed=5)
    rec, perms = run_steps(m, P, F, 30)
    for pool in rec.pools:
        assert all(is_injection(p, 9) for p in pool)
    used = {int(s) for pool in rec.pools for p in pool for s in p}
    assert max(used) >= 4  # slots beyond the first n are used


# ---------------------------------------------------------------------------
# Algorithm 8
# ---------------------------------------------------------------------------


def test_algorithm8_can_produce_a_non_permutation_and_it_is_resolved():
    # agents 0 and 1 are both nearest to slot 0; agent 2 is nearest to slot 1
    P = np.array([[0.0, 0.0], [0.5, 0.0], [10.0, 0.0]])
    F = np.array([[0.0, 1.0], [10.0, 1.0], [20.0, 1.0]])
    raw = nearest_choice(P, F)
    assert raw.tolist() == [0, 0, 1]  # Algorithm 8 as written: not a permutation
    perm, displaced = NearestMapper.resolve_choice(P, F)
    # agent 0 is nearer to slot 0 than agent 1 and keeps it; agent 2 keeps slot 1;
    # the displaced agent 1 takes the free slot 2
    assert perm.tolist() == [0, 2, 1] and displaced == 1
    m = NearestMapper()
    out = m.step(MappingContext(P, F))
    assert out.tolist() == [0, 2, 1] and m.last_conflicts == 1
    assert m.last_cost == pytest.approx(L(P, F, [0, 2, 1]))


def test_algorithm8_strict_inequality_sends_ties_to_the_other_slot():
    P = np.array([[0.0, 0.0], [100.0, 100.0]])
    F = np.array([[1.0, 0.0], [-1.0, 0.0], [100.0, 101.0]])
    # agent 0: d_00 = 1 = min D_0 (slot 1) -> not d_00 < min D_0 -> slot 1
    assert nearest_choice(P, F).tolist() == [1, 2]


def greedy_reference(P, F, choice):
    """Winners keep their slots; losers by globally nearest pair first (plain loops)."""
    n = len(P)
    D = [[math.dist(P[i], F[j]) for j in range(len(F))] for i in range(n)]
    perm = [-1] * n
    for s in set(choice):
        claim = [i for i in range(n) if choice[i] == s]
        win = min(claim, key=lambda i: (D[i][s], i))
        perm[win] = s
    losers = [i for i in range(n) if perm[i] < 0]
    free = [j for j in range(len(F)) if j not in perm]
    while losers:
        i, j = min(((i, j) for i in losers for j in free), key=lambda ij: D[ij[0]][ij[1]])
        perm[i] = j
        losers.remove(i)
        free.remove(j)
    return perm


@given(seed=st.integers(0, 100_000), n=st.integers(2, 12), extra=st.integers(0, 3))
@settings(max_examples=60)
def test_nearest_resolution_matches_a_plain_greedy(seed, n, extra):
    rng = np.random.default_rng(seed)
    # clustered slots make conflicts likely
    P = rng.uniform(0, 10, (n, 2))
    F = rng.uniform(0, 3, (n + extra, 2))
    raw = nearest_choice(P, F)
    # Algorithm 8 recomputed by plain loops
    for i in range(n):
        d_ii = math.dist(P[i], F[i])
        others = [(math.dist(P[i], F[j]), j) for j in range(n + extra) if j != i]
        dmin, jmin = min(others)
        assert raw[i] == (i if d_ii < dmin else jmin)
    perm, displaced = NearestMapper.resolve_choice(P, F)
    assert is_injection(perm, n + extra)
    assert perm.tolist() == greedy_reference(P, F, raw.tolist())
    assert displaced == n - len(set(raw.tolist()))
    if len(set(raw.tolist())) == n:
        assert perm.tolist() == raw.tolist()  # Algorithm 8 itself when it is a permutation


def test_nearest_assignment_resolution_is_optimal_for_the_displaced():
    rng = np.random.default_rng(9)
    P = rng.uniform(0, 10, (7, 2))
    F = rng.uniform(0, 2, (8, 2))
    raw = nearest_choice(P, F)
    perm, _ = NearestMapper.resolve_choice(P, F, "assignment")
    greedy, _ = NearestMapper.resolve_choice(P, F, "greedy")
    assert is_injection(perm, 8)
    winners = [i for i in range(7) if greedy[i] == raw[i] and perm[i] == raw[i]]
    losers = [i for i in range(7) if i not in winners]
    free = [j for j in range(8) if j not in set(perm[winners].tolist())]
    best = min(
        sum(math.dist(P[i], F[j]) for i, j in zip(losers, js)) for js in itertools.permutations(free, len(losers))
    )
    assert sum(math.dist(P[i], F[perm[i]]) for i in losers) == pytest.approx(best)


def test_nearest_is_finished_after_one_round_and_ignores_cost_for_choice():
    P, F = rand_instance(6, 6)
    m = NearestMapper()
    res = m.solve(P, F, patience=10)
    assert res.rounds == 1 and m.finished and res.stats.cost_evaluations == 1


# ---------------------------------------------------------------------------
# Section 5.2
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("r_min", [None, 1, 3])
def test_ch5_mapper_follows_section_5_2(r_min):
    kappa, eta, n, steps = 3, 3, 6, 40
    branches = set()
    for seed in range(10):
        P, F = rand_instance(50 + seed, n)
        m = Ch5RandomMapper(eta=eta, kappa=kappa, r_min=r_min, seed=seed)
        threshold = r_min if r_min is not None else math.ceil(n / 4)
        assert m.effective_r_min(n) == threshold
        rec, perms = run_steps(m, P, F, steps)
        final = False
        for k in range(1, steps + 1):
            pool, prev, new = rec.pools[k - 1], perms[k - 1], perms[k]
            if final:
                assert pool.shape[0] == 1 and new.tolist() == prev.tolist()
                continue
            if k <= kappa:
                assert pool.shape == (eta + 1, n) and pool[0].tolist() == prev.tolist()
                branches.add("init")
            else:
                rows = np.array(perms[k - kappa : k])  # M_op, the last kappa optima (5.12)
                fixed = np.all(rows == rows[0], axis=0)
                r = int(fixed.sum())
                if r == n:
                    final = True  # all rows the same: the final mapping, stop
                    assert new.tolist() == prev.tolist() and pool.shape[0] == 1 and m.finished
                    branches.add("final")
                    continue
                assert pool[0].tolist() == prev.tolist()  # L_op(k-1) in the min (5.10)
                if r < threshold:
                    assert pool.shape == (eta + 1, n)  # "r << n": as if no duplicates
                    branches.add("random")
                else:
                    assert pool.shape == (n - r + 1, n)  # n - r mappings + the previous optimum
                    assert np.all(pool[:, fixed] == prev[fixed])
                    branches.add("fixed")
            assert all(is_injection(p, n) for p in pool)
            assert L(P, F, new) == pytest.approx(min(L(P, F, p) for p in pool))
            assert L(P, F, new) <= L(P, F, prev) + 1e-12
    assert {"init", "final"} <= branches
    if r_min == 1:
        assert "fixed" in branches


def test_ch5_solve_stops_when_the_optimal_set_agrees():
    P, F = rand_instance(77, 5)
    m = Ch5RandomMapper(eta=5, kappa=10, seed=1)
    res = m.solve(P, F, patience=10_000, max_rounds=10_000)
    assert res.converged and m.finished
    # the last kappa optima are all the same mapping
    assert res.rounds >= 11
    assert np.all(res.history[-10:] == res.history[-1])


def test_ch5_and_thesis_example_notation():
    # Section 5.5 lists optimal mappings 1-based, e.g. {1 4 3 2 5}
    p = from_thesis([1, 4, 3, 2, 5])
    P, F = rand_instance(2, 5)
    m = Ch5RandomMapper(eta=5, kappa=10, seed=0)
    rec, perms = run_steps(m, P, F, 1, initial=p)
    assert rec.pools[0][0].tolist() == [0, 3, 2, 1, 4]


# ---------------------------------------------------------------------------
# common behaviour
# ---------------------------------------------------------------------------


MAKERS = [
    lambda s: RandomMapper(eta=4, seed=s),
    lambda s: AdaptiveRandomMapper(eta=4, kappa=3, seed=s),
    lambda s: Ch5RandomMapper(eta=4, kappa=3, seed=s),
    lambda s: NearestMapper(seed=s),
]


@pytest.mark.parametrize("make", MAKERS)
def test_every_mapper_is_deterministic_and_counts(make):
    P, F = rand_instance(13, 7, 9)
    a = make(5).solve(P, F, patience=15)
    b = make(5).solve(P, F, patience=15)
    assert a.permutation.tolist() == b.permutation.tolist() and a.history.tolist() == b.history.tolist()
    assert a.stats == b.stats
    assert is_injection(a.permutation, 9)
    assert a.cost == pytest.approx(L(P, F, a.permutation))
    assert a.cost >= assign(P, F).cost - 1e-9  # nothing beats the exact assignment
    assert a.stats.iterations == a.rounds
    assert np.all(np.diff(a.history) <= 1e-12)
    assert a.stats.changes <= a.rounds


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: RandomMapper(eta=-1), "eta"),
        (lambda: RandomMapper(eta=2.5), "eta"),
        (lambda: AdaptiveRandomMapper(eta=0), "eta"),
        (lambda: AdaptiveRandomMapper(kappa=0), "kappa"),
        (lambda: AdaptiveRandomMapper(keep_previous="no"), "keep_previous"),
        (lambda: Ch5RandomMapper(r_min=0), "r_min"),
        (lambda: Ch5RandomMapper(kappa=-3), "kappa"),
        (lambda: NearestMapper(resolve="auction"), "resolve"),
        (lambda: RandomMapper(seed="x"), "seed"),
        (lambda: RandomMapper(seed=-1), "seed"),
    ],
)
def test_bad_parameters_raise(build, field):
    with pytest.raises(ValidationError) as info:
        build()
    assert info.value.field == field


def test_mapper_refuses_a_context_of_another_size():
    m = RandomMapper(eta=2, seed=0)
    m.step(MappingContext(*rand_instance(0, 4)))
    with pytest.raises(ValidationError):
        m.step(MappingContext(*rand_instance(0, 5)))
    m.reset()
    assert is_injection(m.step(MappingContext(*rand_instance(0, 5))), 5)


def test_default_cost_is_sum_of_distances():
    P, F = rand_instance(21, 5)
    m = RandomMapper(eta=3, seed=2)
    m.step(MappingContext(P, F))
    assert m.last_cost == pytest.approx(L(P, F, m.current))
    assert sum_of_distances_cost(P, F)(m.current)[0] == pytest.approx(m.last_cost)


# ---------------------------------------------------------------------------
# bounds and defaults (issues 10-11)
# ---------------------------------------------------------------------------

def test_eta_and_kappa_are_bounded_with_a_named_error():
    from optformation.params import MAPPINGS_LIMIT, MappingParams, SpecialThesisParams

    for make, field in ((lambda v: Ch5RandomMapper(eta=v), "eta"), (lambda v: Ch5RandomMapper(kappa=v), "kappa"),
                        (lambda v: RandomMapper(eta=v), "eta"), (lambda v: AdaptiveRandomMapper(kappa=v), "kappa"),
                        (lambda v: MappingParams(name="ch5-random", eta=v), "eta"),
                        (lambda v: SpecialThesisParams(eta=v), "eta"), (lambda v: SpecialThesisParams(kappa=v), "kappa")):
        make(MAPPINGS_LIMIT)  # the bound itself is accepted (nothing is allocated before a round)
        for bad in (MAPPINGS_LIMIT + 1, 1e20):
            with pytest.raises(ValidationError) as exc:
                make(bad)
            assert exc.value.field == field and f"<= {MAPPINGS_LIMIT}" in str(exc.value)


def test_mapper_defaults_are_those_of_the_parameter_dataclasses():
    from optformation.params import MappingParams, SpecialThesisParams

    th = SpecialThesisParams()
    assert (Ch5RandomMapper().eta, Ch5RandomMapper().kappa) == (th.eta, th.kappa) == (5, 10)  # Section 5.5
    ad = MappingParams(name="adaptive")
    assert (AdaptiveRandomMapper().eta, AdaptiveRandomMapper().kappa) == (ad.eta, ad.kappa)
    assert RandomMapper().eta == MappingParams(name="random").eta
