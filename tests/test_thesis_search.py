"""Tests of optformation.thesis.search: the thesis's Algorithms 1-3 as baselines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from optformation.errors import ValidationError
from optformation.geometry import Circle, Ellipse
from optformation.separation import min_distance
from optformation.tangency import Tangents, tangents
from optformation.thesis.search import (
    CONDITIONS,
    V1,
    V2,
    check_condition,
    search_min_distance,
    search_tangent,
    search_tangents,
)

from _ellipse_strategies import boundary_samples, place_at_gap


def _D(e1, e2, ti, tj):
    return float(np.linalg.norm(e1.boundary_points(ti) - e2.boundary_points(tj)))


# ---------------------------------------------------------------------------
# Algorithm 1
# ---------------------------------------------------------------------------

def test_seeded_and_reproducible():
    e1, e2 = Ellipse((0, 0), 2.0, 1.0, 0.3), Ellipse((5, 1), 1.0, 0.4, -0.5)
    a, b = search_min_distance(e1, e2, seed=7), search_min_distance(e1, e2, seed=7)
    assert a.distance == b.distance and np.array_equal(a.point1, b.point1)
    assert a.info["start_angles"] == b.info["start_angles"]
    c = search_min_distance(e1, e2, seed=8)
    assert c.info["start_angles"] != a.info["start_angles"]
    # the start angles are 2 pi rand(1) from the seeded generator
    rng = np.random.default_rng(7)
    assert a.info["start_angles"] == pytest.approx((2 * math.pi * rng.random(), 2 * math.pi * rng.random()))
    # the method="search" route of min_distance is the same function
    r = min_distance(e1, e2, method="search", seed=7)
    assert r.method == "search" and r.distance == a.distance
    assert a.info["delta"] == 0.01 and a.info["converged"]


def test_circles_resolution_error():
    """Two circles: d = |c1 - c2| - r1 - r2; the search is above it by a resolution error."""
    rng = np.random.default_rng(1)
    for k in range(12):
        r1, r2 = rng.uniform(0.3, 2.0, 2)
        v = rng.normal(size=2)
        v /= np.linalg.norm(v)
        gap = rng.uniform(0.2, 3.0)
        c1 = rng.uniform(-3, 3, 2)
        e1, e2 = Circle(c1, r1), Circle(c1 + (r1 + r2 + gap) * v, r2)
        exact = gap
        errors = {}
        for delta in (0.1, 0.01, 0.001):
            res = search_min_distance(e1, e2, seed=k, delta=delta)
            err = res.distance - exact
            # boundary points are never closer than the distance
            assert err >= -1e-12
            # the grid resolution: O(delta^2) for this well-conditioned case
            assert err <= (r1 + r2) * (1 + (r1 + r2) / gap) * delta**2
            errors[delta] = err
            assert res.info["converged"]
        assert errors[0.001] < errors[0.1]
    # the step-size error is real: with the printed delta = 1.8/pi it is large
    e1, e2 = Circle((0, 0), 1.0), Circle((3.3, 0.4), 0.7)
    exact = math.hypot(3.3, 0.4) - 1.7
    coarse = [search_min_distance(e1, e2, seed=s, delta=1.8 / math.pi).distance - exact for s in range(10)]
    assert max(coarse) > 1e-2


def test_local_minimum_of_the_pattern_search():
    """A circle just above the flat side of a 10:1 ellipse: the far vertex is a local minimum."""
    e1 = Ellipse((0.0, 0.0), 10.0, 1.0, 0.0)
    e2 = Circle((0.0, 2.5), 0.5)
    exact = min_distance(e1, e2)
    assert exact.distance == pytest.approx(1.0, abs=1e-12)  # (0, 1) to (0, 2)
    stuck, found = [], []
    for seed in range(30):
        r = search_min_distance(e1, e2, seed=seed)
        (stuck if r.distance > exact.distance + 1.0 else found).append((seed, r))
    assert stuck and found
    for seed, r in stuck:
        # it stopped near the bottom vertex (0, -1), 3 away from the circle
        assert r.distance == pytest.approx(3.0, abs=1e-2)
        assert np.allclose(r.point1, (0.0, -1.0), atol=0.2)
        # a genuine local minimum: no nearby pair of angles (finer than delta) is better
        ti, tj = r.info["final_angles"]
        here = _D(e1, e2, ti, tj)
        for di in np.linspace(-0.01, 0.01, 5):
            for dj in np.linspace(-0.01, 0.01, 5):
                assert _D(e1, e2, ti + di, tj + dj) >= here - 1e-3
        assert r.info["converged"]
    for seed, r in found:
        assert r.distance == pytest.approx(1.0, abs=5e-3)


def test_overlap_is_a_failure_mode():
    # nested circles: the search returns the gap between the boundaries
    outer, inner = Circle((0, 0), 3.0), Circle((0, 0), 1.0)
    r = search_min_distance(outer, inner, seed=0)
    assert r.distance == pytest.approx(2.0, abs=1e-3) and not r.overlap
    exact = min_distance(outer, inner)
    assert exact.overlap and exact.distance == 0.0
    # nested ellipses
    big, small = Ellipse((0, 0), 4.0, 2.0, 0.3), Ellipse((0.5, 0.2), 1.0, 0.5, 1.0)
    r = search_min_distance(big, small, seed=1)
    assert r.distance > 0.5 and not r.overlap and min_distance(big, small).overlap
    # crossing: the search stops near a crossing point with a small positive number
    e1, e2 = Ellipse((0, 0), 2.0, 1.0), Ellipse((1.5, 0.5), 1.0, 0.8, 0.4)
    assert min_distance(e1, e2).overlap
    r = search_min_distance(e1, e2, seed=2)
    assert r.overlap == (r.distance == 0.0)
    assert r.distance < 0.05


def test_max_iter_and_start():
    e1, e2 = Ellipse((0, 0), 2.0, 1.0), Circle((6, 0), 1.0)
    r = search_min_distance(e1, e2, start=(math.pi, math.pi / 2), max_iter=3)
    assert r.info["iterations"] == 3 and not r.info["converged"]
    full = search_min_distance(e1, e2, start=(math.pi, math.pi / 2))
    assert full.info["converged"] and full.distance == pytest.approx(3.0, abs=1e-3)
    assert full.distance < r.distance


def test_search_bad_input():
    e = Circle((0, 0), 1.0)
    f = Circle((3, 0), 1.0)
    for call, field in [
        (lambda: search_min_distance(e, f, delta=0.0), "delta"),
        (lambda: search_min_distance(e, f, delta=-0.1), "delta"),
        (lambda: search_min_distance(e, f, delta=4.0), "delta"),
        (lambda: search_min_distance(e, f, delta=math.nan), "delta"),
        (lambda: search_min_distance(e, f, max_iter=0), "max_iter"),
        (lambda: search_min_distance(e, f, max_iter=2.5), "max_iter"),
        (lambda: search_min_distance(e, f, seed=-1), "seed"),
        (lambda: search_min_distance(e, f, seed="x"), "seed"),
        (lambda: search_min_distance(e, f, start=1.0), "start"),
        (lambda: search_min_distance(e, f, start=(0.0, math.inf)), "start"),
        (lambda: search_min_distance((0, 0), f), "e1"),
        (lambda: min_distance(e, f, method="search", delta=0), "delta"),
        (lambda: search_tangent(e, f, 0), "condition"),
        (lambda: search_tangent(e, f, 5), "condition"),
        (lambda: search_tangent(e, f, 1.5), "condition"),
        (lambda: search_tangent(e, f, "1"), "condition"),
        (lambda: search_tangent(e, f, 1, delta=0), "delta"),
        (lambda: search_tangent(e, f, 1, max_iter=-3), "max_iter"),
        (lambda: search_tangent(e, None, 1), "e2"),
        (lambda: search_tangents(e, f, seed=-2), "seed"),
    ]:
        with pytest.raises(ValueError) as info:
            call()
        assert isinstance(info.value, ValidationError)
        assert info.value.field == field


# ---------------------------------------------------------------------------
# Algorithms 2-3
# ---------------------------------------------------------------------------

# which exact tangent each condition finds (documented in search_tangent)
CONDITION_TO_LINE = {1: ("outer", 1), 2: ("outer", 0), 3: ("inner", 1), 4: ("inner", 0)}


def _pairs(k, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        e1 = Ellipse(rng.uniform(-3, 3, 2), *rng.uniform(0.3, 2.5, 2), rng.uniform(-3, 3))
        gap = 10 ** rng.uniform(-1.5, 0.7)
        e2 = place_at_gap(e1, *rng.uniform(0.3, 2.5, 2), rng.uniform(-3, 3), rng.uniform(-3, 3), gap)
        out.append((e1, e2))
    return out


def test_each_condition_finds_its_tangent():
    delta = 0.01
    for k, (e1, e2) in enumerate(_pairs(12, 5)):
        exact = tangents(e1, e2)
        span = max(e1.a, e1.b, e2.a, e2.b)
        for cond, (kind, idx) in CONDITION_TO_LINE.items():
            res = search_tangent(e1, e2, cond, seed=100 * k + cond)
            assert res.converged and res.reason == "tangent" and res.condition == cond
            line = getattr(exact, kind)[idx]
            assert np.linalg.norm(res.point1 - line.point1) <= 3 * delta * span
            assert np.linalg.norm(res.point2 - line.point2) <= 3 * delta * span
            # the other three tangents are far from it
            for other in exact.lines:
                if other is not line:
                    assert np.linalg.norm(res.point1 - other.point1) + np.linalg.norm(res.point2 - other.point2) > 6 * delta * span
            # the searched line nearly supports both ellipses on the condition's sides
            u = res.direction
            left = np.array([-u[1], u[0]])
            P, Q = boundary_samples(e1, 2000), boundary_samples(e2, 2000)
            s1, s2 = (P - res.point1) @ left, (Q - res.point1) @ left
            side_i = +1 if cond in (1, 3) else -1  # E_i left of u for conditions 1, 3
            side_j = +1 if cond in (1, 4) else -1
            assert (side_i * s1).min() >= -3 * delta * span * delta * 10
            assert (side_j * s2).min() >= -3 * delta * span * delta * 10
            # reproducible
            again = search_tangent(e1, e2, cond, seed=100 * k + cond)
            assert np.array_equal(again.point1, res.point1) and again.iterations == res.iterations


def test_check_condition_reading():
    rng = np.random.default_rng(0)
    pi, pj = rng.normal(size=2), rng.normal(size=2)
    X1 = rng.normal(size=(3, 2))
    d = pi - pj
    # d V2 v^T is the cross product d x v; V1 is its negative
    for x in X1:
        assert d @ np.array(V2) @ (x - pj) == pytest.approx(d[0] * (x - pj)[1] - d[1] * (x - pj)[0])
        assert d @ np.array(V1) @ (x - pj) == pytest.approx(-(d @ np.array(V2) @ (x - pj)))
    # so "all values of one sign" cannot tell V1 from V2; "no negative value" can:
    # for a line with every point on one side, exactly one of conditions 1 and 2 holds
    e1, e2 = Circle((0, 0), 1.0), Circle((4, 0), 1.0)
    top = tangents(e1, e2).outer[0]  # the line y = 1, both circles below
    P = boundary_samples(e1, 64)
    Q = boundary_samples(e2, 64)
    assert check_condition(top.point1, top.point2, P, Q, 2)
    assert not check_condition(top.point1, top.point2, P, Q, 1)
    inner = tangents(e1, e2).inner
    assert check_condition(inner[0].point1, inner[0].point2, P, Q, 4)
    assert check_condition(inner[1].point1, inner[1].point2, P, Q, 3)
    assert not check_condition(inner[0].point1, inner[0].point2, P, Q, 3)
    assert set(CONDITIONS) == {1, 2, 3, 4}


def test_tangent_search_fails_without_the_tangent():
    # crossing ellipses have no inner tangents: the search does not converge
    e1, e2 = Circle((0, 0), 1.0), Circle((1.5, 0), 1.0)
    for cond in (3, 4):
        res = search_tangent(e1, e2, cond, seed=cond, max_iter=2000)
        assert not res.converged and res.reason in ("stalled", "max_iter")
        assert res.iterations <= 2000
    # the outer ones still exist and are found
    res = search_tangent(e1, e2, 2, seed=0)
    assert res.converged and res.point1[1] == pytest.approx(1.0, abs=1e-3)


def test_search_tangents_against_exact():
    for k, (e1, e2) in enumerate(_pairs(6, 9)):
        s = search_tangents(e1, e2, seed=k)
        x = tangents(e1, e2)
        assert isinstance(s, Tangents) and s.info["method"] == "search" and s.info["converged"]
        assert set(s.info["results"]) == {1, 2, 3, 4}
        for a, b in zip(s.lines, x.lines):
            assert a.kind == b.kind
            assert math.acos(min(1.0, float(a.normal @ b.normal))) <= 0.05
        assert s.psi == pytest.approx(x.psi, abs=0.05)
        assert np.allclose(s.midline, x.midline, atol=0.05)
        # (2.23) from the searched points
        u2, u3 = s.inner[0].direction, s.inner[1].direction
        assert s.psi == pytest.approx(math.acos(np.clip(u2 @ u3, -1, 1)), abs=1e-12)
