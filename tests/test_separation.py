"""Tests of optformation.separation: the exact kernel, the convex program, contact function, relation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from optformation import _kernels
from optformation.errors import SolverError, ValidationError
from optformation.geometry import Circle, Ellipse, EllipseArray
from optformation.separation import (
    DistanceQP,
    contact_function,
    distance_matrix,
    distances,
    min_distance,
    pairwise_distances,
    relation,
)

from _ellipse_strategies import (
    boundary_samples,
    disjoint_pairs,
    ellipses,
    place_at_gap,
    random_pairs,
    rigid,
)

# the convex program at tight tolerance (the retries relax it tenfold when
# clarabel stalls on a nearly touching pair; see DistanceQP)
TIGHT = DistanceQP(tol=1e-11, retries=3)


def _scale(e1, e2):
    return 1.0 + max(np.abs(e1.center).max(), np.abs(e2.center).max(), e1.a, e1.b, e2.a, e2.b)


def _outward_normal(e, p):
    g = e.inverse_shape_matrix @ (p - e.center)
    return g / np.linalg.norm(g)


# ---------------------------------------------------------------------------
# property-based
# ---------------------------------------------------------------------------

@settings(max_examples=150)
@given(random_pairs())
def test_symmetry(pair):
    e1, e2 = pair
    r12, r21 = min_distance(e1, e2), min_distance(e2, e1)
    assert r12.overlap == r21.overlap
    assert abs(r12.distance - r21.distance) <= 1e-12 * _scale(e1, e2)
    if not r12.overlap:
        assert np.allclose(r12.point1, r21.point2, atol=1e-6 * _scale(e1, e2))
        assert np.allclose(r12.point2, r21.point1, atol=1e-6 * _scale(e1, e2))


@settings(max_examples=150)
@given(random_pairs(), st.floats(-math.pi, math.pi), st.floats(-100, 100), st.floats(-100, 100))
def test_invariance_under_rigid_motions(pair, angle, dx, dy):
    e1, e2 = pair
    f1, f2 = rigid(e1, angle, (dx, dy)), rigid(e2, angle, (dx, dy))
    r, s = min_distance(e1, e2), min_distance(f1, f2)
    tol = 1e-9 * (_scale(e1, e2) + 100)
    if r.distance > tol:
        assert not s.overlap
    assert abs(r.distance - s.distance) <= tol
    if not r.overlap and r.distance > 1e-6:
        R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        assert np.allclose(R @ r.point1 + (dx, dy), s.point1, atol=1e-6 * (_scale(e1, e2) + 100))


@settings(max_examples=150)
@given(random_pairs())
def test_distance_between_bounds(pair):
    e1, e2 = pair
    r = min_distance(e1, e2)
    cd = float(np.hypot(*(e1.center - e2.center)))
    assert 0.0 <= r.distance <= cd + 1e-12 * _scale(e1, e2)
    assert r.distance >= cd - e1.bounding_radius - e2.bounding_radius - 1e-12 * _scale(e1, e2)
    # and it is at most the distance between any two boundary samples
    P, Q = boundary_samples(e1, 256), boundary_samples(e2, 256)
    sampled = np.sqrt(((P[:, None, :] - Q[None, :, :]) ** 2).sum(-1)).min()
    assert r.distance <= sampled + 1e-12 * _scale(e1, e2)


@settings(max_examples=150)
@given(random_pairs())
def test_zero_distance_exactly_when_not_disjoint(pair):
    e1, e2 = pair
    r = min_distance(e1, e2)
    rel = relation(e1, e2)
    assert (r.distance == 0.0) == (rel != "disjoint") == r.overlap
    # independent: a boundary sample of one strictly inside the other means overlap
    P, Q = boundary_samples(e1, 2048), boundary_samples(e2, 2048)
    if (e2.level(P) < 1 - 1e-9).any() or (e1.level(Q) < 1 - 1e-9).any():
        assert r.overlap and r.distance == 0.0
    if r.overlap:
        # the reported common point lies in both
        assert e1.level(r.point1) <= 1 + 1e-8 and e2.level(r.point1) <= 1 + 1e-8


@settings(max_examples=150)
@given(disjoint_pairs())
def test_closest_points_on_boundaries_and_normal_to_both(case):
    e1, e2, gap = case
    r = min_distance(e1, e2)
    sc = _scale(e1, e2)
    assert not r.overlap
    # closed form of the construction: the distance is the gap
    assert abs(r.distance - gap) <= 1e-12 * sc * (1 + gap)
    assert abs(float(e1.level(r.point1)) - 1.0) <= 1e-9
    assert abs(float(e2.level(r.point2)) - 1.0) <= 1e-9
    assert abs(np.linalg.norm(r.point2 - r.point1) - r.distance) <= 1e-9 * sc
    if gap > 1e-5 * sc:
        u = (r.point2 - r.point1) / np.linalg.norm(r.point2 - r.point1)
        assert np.allclose(_outward_normal(e1, r.point1), u, atol=1e-6)
        assert np.allclose(_outward_normal(e2, r.point2), -u, atol=1e-6)
    # the kernel's normal is the separating direction
    b = distances(e1, e2)
    n = b.normal[0]
    assert np.allclose(_outward_normal(e1, r.point1), n, atol=1e-6)


@settings(max_examples=60)
@given(random_pairs())
def test_fast_equals_qp(pair):
    e1, e2 = pair
    f, q = min_distance(e1, e2), TIGHT.solve(e1, e2)
    assert abs(f.distance - q.distance) <= 1e-8
    if f.distance > 1e-7:
        assert not q.overlap
    # the convex program's certificate brackets the exact distance
    assert q.info["lower"] - 1e-12 * _scale(e1, e2) <= f.distance <= q.info["upper"] + 1e-12 * _scale(e1, e2)


# ---------------------------------------------------------------------------
# fast == qp at <= 1e-8 on the six categories
# ---------------------------------------------------------------------------

def _shapes(rng, max_aspect):
    size = 10 ** rng.uniform(-1, 0.7)
    asp = 10 ** rng.uniform(0, math.log10(max_aspect))
    return (size, size / asp) if rng.random() < 0.5 else (size / asp, size)


def _category(name, k=40, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        a1, b1 = _shapes(rng, 10 if name != "aspect" else 100)
        a2, b2 = _shapes(rng, 10 if name != "aspect" else 100)
        e1 = Ellipse(rng.uniform(-10, 10, 2), a1, b1, rng.uniform(-3, 3))
        th, h2 = rng.uniform(-3, 3, 2)
        if name == "random":
            e2 = Ellipse(rng.uniform(-10, 10, 2), a2, b2, h2)
            out.append((e1, e2, None))
        elif name == "near":
            gap = 10 ** rng.uniform(-9, -3)
            out.append((e1, place_at_gap(e1, a2, b2, h2, th, gap), gap))
        elif name == "aspect":
            gap = 10 ** rng.uniform(-9, 1)
            out.append((e1, place_at_gap(e1, a2, b2, h2, th, gap), gap))
        elif name == "overlap":
            depth = rng.uniform(0.05, 0.9) * min(a1, b1, a2, b2)
            out.append((e1, place_at_gap(e1, a2, b2, h2, th, -depth), 0.0))
        elif name == "nested":
            f = rng.uniform(0.1, 0.8)
            inner = Ellipse(e1.center + rng.uniform(-0.1, 0.1, 2) * (1 - f) * min(a1, b1), f * a1, f * b1, e1.heading)
            out.append((e1, inner, 0.0) if rng.random() < 0.5 else (inner, e1, 0.0))
        elif name == "identical":
            out.append((e1, Ellipse(e1.center, e1.a, e1.b, e1.heading), 0.0))
        elif name == "far":
            v = np.array([math.cos(th), math.sin(th)])
            if rng.random() < 0.3:  # circles: closed form
                c1, c2 = Circle(e1.center, a1), Circle(e1.center + 1e4 * v, a2)
                out.append((c1, c2, 1e4 - a1 - a2))
            else:
                out.append((e1, Ellipse(e1.center + 1e4 * v, a2, b2, h2), None))
    return out


CATEGORIES = ["random", "near", "aspect", "overlap", "nested", "identical", "far"]


@pytest.mark.parametrize("name", CATEGORIES)
def test_fast_agrees_with_tight_qp(name):
    cases = _category(name, k=10 if name == "identical" else 40, seed=100 + CATEGORIES.index(name))
    worst = 0.0
    for e1, e2, truth in cases:
        f = min_distance(e1, e2)
        q = TIGHT.solve(e1, e2)
        worst = max(worst, abs(f.distance - q.distance))
        assert abs(f.distance - q.distance) <= 1e-8, (name, e1, e2, f.distance, q.distance)
        if truth is not None:
            assert abs(f.distance - truth) <= 1e-12 * (1 + abs(truth)) + 1e-13 * _scale(e1, e2)
        if name in ("overlap", "nested", "identical"):
            assert f.overlap and q.overlap and f.distance == 0.0 == q.distance
        if name in ("near", "aspect", "far"):
            assert not f.overlap
    assert worst <= 1e-8
    # the vectorised kernel (a batch longer than the scalar cut-off) gives the
    # same numbers as the scalar path of min_distance
    reps = -(-40 // len(cases))
    e1s = EllipseArray.from_ellipses([c[0] for c in cases] * reps)
    e2s = EllipseArray.from_ellipses([c[1] for c in cases] * reps)
    b = distances(e1s, e2s)
    for k, (e1, e2, _) in enumerate(cases * reps):
        f = min_distance(e1, e2)
        assert abs(b.distance[k] - f.distance) <= 1e-12 * _scale(e1, e2) * (1 + f.distance)
        assert bool(b.overlap[k]) == f.overlap


def test_touching_circles_closed_form():
    # two circles at exactly r1 + r2 (representable): contact, distance 0
    r = min_distance(Circle((0, 0), 1.0), Circle((3.0, 0.0), 2.0))
    assert r.overlap and r.distance == 0.0
    r = min_distance(Circle((0, 0), 1.0), Circle((3.0 + 2**-30, 0.0), 2.0))
    assert not r.overlap and r.distance == pytest.approx(2**-30, rel=1e-6)


# ---------------------------------------------------------------------------
# relation: four cases against dense sampling
# ---------------------------------------------------------------------------

def _sampled_relation(e1, e2, k=3000, margin=1e-6):
    P, Q = boundary_samples(e1, k), boundary_samples(e2, k)
    l12 = e2.level(P)  # E1 boundary in E2's level
    l21 = e1.level(Q)
    if np.all(l21 < 1 - margin):
        return "contains"
    if np.all(l12 < 1 - margin):
        return "inside"
    if np.any(l12 < 1 - margin) or np.any(l21 < 1 - margin):
        return "intersecting"
    if np.all(l12 > 1 + margin) and np.all(l21 > 1 + margin) and min_sample_gap(P, Q) > 1e-3:
        return "disjoint"
    return None  # ambiguous at the sampling resolution


def min_sample_gap(P, Q):
    return np.sqrt(((P[::10, None, :] - Q[None, ::10, :]) ** 2).sum(-1)).min()


def test_relation_four_cases_against_sampling():
    rng = np.random.default_rng(11)
    seen = {}
    cases = []
    for _ in range(150):
        e1 = Ellipse(rng.uniform(-3, 3, 2), *rng.uniform(0.3, 3, 2), rng.uniform(-3, 3))
        e2 = Ellipse(rng.uniform(-3, 3, 2), *rng.uniform(0.1, 3, 2), rng.uniform(-3, 3))
        cases.append((e1, e2))
    for _ in range(30):  # enforce nested cases
        e1 = Ellipse(rng.uniform(-3, 3, 2), *rng.uniform(1, 3, 2), rng.uniform(-3, 3))
        f = rng.uniform(0.1, 0.5)
        e2 = Ellipse(e1.center + rng.uniform(-0.2, 0.2, 2), f * e1.a, f * e1.b, e1.heading + rng.uniform(-0.3, 0.3))
        cases.append((e1, e2))
        cases.append((e2, e1))
    for e1, e2 in cases:
        expected = _sampled_relation(e1, e2)
        if expected is None:
            continue
        assert relation(e1, e2) == expected, (e1, e2)
        seen[expected] = seen.get(expected, 0) + 1
    assert set(seen) == {"disjoint", "contains", "inside", "intersecting"}


def test_relation_identical_and_internally_tangent():
    e = Ellipse((1, 1), 2.0, 1.0, 0.3)
    assert relation(e, e) == "contains"
    # a circle inscribed in a circle, touching from inside
    assert relation(Circle((0, 0), 2.0), Circle((1.0, 0.0), 1.0)) == "contains"
    assert relation(Circle((1.0, 0.0), 1.0), Circle((0, 0), 2.0)) == "inside"
    assert relation(Circle((0, 0), 1.0), Circle((2.5, 0.0), 1.0)) == "disjoint"
    assert relation(Circle((0, 0), 1.0), Circle((1.5, 0.0), 1.0)) == "intersecting"


# ---------------------------------------------------------------------------
# contact function
# ---------------------------------------------------------------------------

@settings(max_examples=100)
@given(ellipses(max_aspect=20), ellipses(max_aspect=20), st.floats(-math.pi, math.pi))
def test_contact_function_at_contact(e1, shape, theta):
    e2 = place_at_gap(e1, shape.a, shape.b, shape.heading, theta, 0.0)
    c = contact_function(e1, e2)
    assert abs(c.F - 1.0) <= 1e-8
    n = np.array([math.cos(theta), math.sin(theta)])
    assert np.allclose(c.normal, n, atol=1e-5)
    assert np.allclose(c.point, e1.support_point(n), atol=1e-5 * _scale(e1, e2))
    small = min(e1.a, e1.b, shape.a, shape.b)
    over = place_at_gap(e1, shape.a, shape.b, shape.heading, theta, -0.01 * small)
    apart = place_at_gap(e1, shape.a, shape.b, shape.heading, theta, 0.01 * small)
    assert contact_function(e1, over).F < 1.0 and contact_function(e1, over).overlap
    assert contact_function(e1, apart).F > 1.0 and not contact_function(e1, apart).overlap


@settings(max_examples=100)
@given(random_pairs(max_aspect=20), st.floats(0.3, 3.0))
def test_contact_function_scale_invariance(pair, s):
    e1, e2 = pair
    F = contact_function(e1, e2).F
    Fs = contact_function(e1.scaled(s), e2.scaled(s)).F
    assert Fs == pytest.approx(F / s**2, rel=1e-9, abs=1e-12)
    # the factor sqrt(F) makes the pair touch: scaling by it gives F = 1
    if F > 1e-6:
        m = math.sqrt(F)
        assert contact_function(e1.scaled(m), e2.scaled(m)).F == pytest.approx(1.0, rel=1e-9)
        r = min_distance(e1.scaled(m * (1 + 1e-6)), e2.scaled(m * (1 + 1e-6)))
        assert r.overlap
        assert not min_distance(e1.scaled(m * (1 - 1e-6)), e2.scaled(m * (1 - 1e-6))).overlap


def test_contact_function_circles_closed_form_and_batch():
    rng = np.random.default_rng(2)
    c1 = rng.uniform(-5, 5, (20, 2))
    c2 = rng.uniform(-5, 5, (20, 2))
    r1 = rng.uniform(0.2, 2, 20)
    r2 = rng.uniform(0.2, 2, 20)
    A, B = EllipseArray(c1, r1, r1), EllipseArray(c2, r2, r2)
    batch = contact_function(A, B)
    D = np.hypot(*(c2 - c1).T)
    assert np.allclose(batch.F, (D / (r1 + r2)) ** 2, rtol=1e-12)
    for k in range(20):
        single = contact_function(A[k], B[k])
        assert single.F == pytest.approx(batch.F[k], rel=1e-13)
    assert contact_function(Circle((1, 1), 1), Ellipse((1, 1), 2, 1)).F == 0.0


# ---------------------------------------------------------------------------
# batched forms and the scalar path
# ---------------------------------------------------------------------------

def test_pairwise_distances_and_distance_matrix():
    rng = np.random.default_rng(5)
    items = [Ellipse(rng.uniform(-8, 8, 2), *rng.uniform(0.2, 2, 2), rng.uniform(-3, 3)) for _ in range(12)]
    E = EllipseArray.from_ellipses(items)
    P = pairwise_distances(E)
    assert P.shape == (12, 12) and np.array_equal(P, P.T) and np.all(np.diag(P) == 0)
    M = distance_matrix(E[:5], E)
    for i in range(12):
        for j in range(12):
            if i != j:
                d = min_distance(items[i], items[j]).distance
                assert P[i, j] == pytest.approx(d, rel=1e-12, abs=1e-12)
                if i < 5:
                    assert M[i, j] == pytest.approx(d, rel=1e-12, abs=1e-12)
    assert np.all(np.diag(M[:5, :5]) == 0)
    assert pairwise_distances(E[:1]).shape == (1, 1)


def test_scalar_path_matches_vectorised(monkeypatch):
    rng = np.random.default_rng(6)
    n = 400
    A = EllipseArray(rng.uniform(-6, 6, (n, 2)), 10 ** rng.uniform(-1, 0.5, n), 10 ** rng.uniform(-1.5, 0.5, n), rng.uniform(-3, 3, n))
    B = EllipseArray(rng.uniform(-6, 6, (n, 2)), 10 ** rng.uniform(-1.5, 0.5, n), 10 ** rng.uniform(-1, 0.5, n), rng.uniform(-3, 3, n))
    # the whole batch through the vectorised path (with numba, batches this short take the compiled
    # scalar kernel, which min_distance below uses too)
    with monkeypatch.context() as m:
        m.setattr(_kernels, "COMPILED_BELOW", 0)
        b = distances(A, B)
    compiled = distances(A, B)
    assert np.array_equal(compiled.overlap, b.overlap)
    assert np.all(np.abs(compiled.distance - b.distance) <= 1e-12 * (1 + b.distance))
    assert len(b) == n
    for k in range(n):
        r = min_distance(A[k], B[k])
        assert r.overlap == bool(b.overlap[k])
        assert abs(r.distance - b.distance[k]) <= 1e-12 * (1 + r.distance)
        if not r.overlap and r.distance > 1e-6:
            assert np.allclose(r.point1, b.point1[k], atol=1e-7)
            assert np.allclose(r.point2, b.point2[k], atol=1e-7)
        assert b[k].distance == b.distance[k]
    # broadcasting one ellipse against many
    one = distances(A[0], B)
    assert np.allclose(one.distance, [min_distance(A[0], B[k]).distance for k in range(n)], rtol=1e-12, atol=1e-12)


def test_qp_backends_agree():
    rng = np.random.default_rng(8)
    compiled, viacvxpy = DistanceQP(tol=1e-10), DistanceQP(tol=1e-10, backend="cvxpy")
    for _ in range(8):
        e1 = Ellipse(rng.uniform(-5, 5, 2), *rng.uniform(0.2, 2, 2), rng.uniform(-3, 3))
        e2 = Ellipse(rng.uniform(-5, 5, 2), *rng.uniform(0.2, 2, 2), rng.uniform(-3, 3))
        a, b = compiled.solve(e1, e2), viacvxpy.solve(e1, e2)
        assert a.info["backend"] == "compiled" and b.info["backend"] == "cvxpy"
        assert abs(a.distance - b.distance) <= 1e-8
        assert a.overlap == b.overlap
        assert abs(a.distance - min_distance(e1, e2).distance) <= 1e-8
    r = min_distance(e1, e2, method="qp", tol=1e-9)
    assert r.method == "qp" and r.info["status"] == "Solved"


def test_solver_error_carries_status():
    # two interior-point iterations cannot reach any tolerance: no attempt is accepted
    qp = DistanceQP(tol=1e-12, retries=0, max_iter=2)
    with pytest.raises(SolverError) as info:
        qp.solve(Ellipse((0, 0), 1.0, 0.5), Ellipse((5, 1), 1.0, 0.3, 0.4))
    err = info.value
    assert err.solver == "clarabel"
    assert err.status and err.status != "Solved" and err.status != "optimal"
    assert err.status in str(err)


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------

def test_bad_input_raises_validation_errors():
    e = Ellipse((0, 0), 1, 1)
    cases = [
        (lambda: min_distance(e, (0, 0)), "e2"),
        (lambda: min_distance("e", e), "e1"),
        (lambda: min_distance(e, e, method="exact"), "method"),
        (lambda: min_distance(e, e, method="fast", tol=1e-9), "options"),
        (lambda: min_distance(e, e, method="qp", seed=1), "options"),
        (lambda: min_distance(e, e, method="qp", tol=-1.0), "tol"),
        (lambda: DistanceQP(tol=0.0), "tol"),
        (lambda: DistanceQP(backend="mosek"), "backend"),
        (lambda: DistanceQP(retries=-1), "retries"),
        (lambda: DistanceQP().solve(e, 3), "e2"),
        (lambda: distances(EllipseArray(np.zeros((3, 2)), 1, 1), EllipseArray(np.ones((2, 2)), 1, 1)), "e2"),
        (lambda: distances(e, "x"), "e2"),
        (lambda: relation(e, None), "e2"),
        (lambda: relation(e, e, tol=-1.0), "tol"),
        (lambda: contact_function(e, [1, 2]), "e2"),
        (lambda: pairwise_distances(5), "ellipses"),
    ]
    for call, field in cases:
        with pytest.raises(ValueError) as info:
            call()
        assert isinstance(info.value, ValidationError)
        assert info.value.field == field, (field, info.value)
