"""Tests of optformation.tangency: the four common tangents, psi (2.23) and the midline (2.25)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from optformation.errors import ValidationError
from optformation.geometry import Circle, Ellipse, EllipseArray
from optformation.separation import distances, min_distance
from optformation.tangency import OverlapError, TangentBatch, Tangents, tangents, tangents_batch

from _ellipse_strategies import boundary_samples, disjoint_pairs, place_at_gap, rigid


def _scale(e1, e2):
    return 1.0 + max(np.abs(e1.center).max(), np.abs(e2.center).max(), e1.a, e1.b, e2.a, e2.b)


def _outward_normal(e, p):
    g = e.inverse_shape_matrix @ (p - e.center)
    return g / np.linalg.norm(g)


def cross(a, b):
    return float(a[0] * b[1] - a[1] * b[0])


def _rot90(v, sign):
    """R(sign * pi/2) v."""
    return np.array([-sign * v[1], sign * v[0]])


def _check_lines(e1, e2, t, *, tol_level=1e-9, samples=4096):
    """Every line touches both ellipses; inner ones separate them, outer ones do not."""
    sc = _scale(e1, e2)
    P, Q = boundary_samples(e1, samples), boundary_samples(e2, samples)
    span1 = max(e1.a, e1.b) * (2 * math.pi / samples) ** 2
    span2 = max(e2.a, e2.b) * (2 * math.pi / samples) ** 2
    for k, line in enumerate(t.lines):
        n, o = line.normal, line.offset
        assert abs(np.linalg.norm(n) - 1.0) <= 1e-12
        assert abs(float(e1.level(line.point1)) - 1.0) <= tol_level
        assert abs(float(e2.level(line.point2)) - 1.0) <= tol_level
        # tangent points lie on the line
        assert abs(n @ line.point1 - o) <= 1e-9 * sc
        assert abs(n @ line.point2 - o) <= 1e-9 * sc
        # touching: the line normal is the boundary normal at both points
        assert np.allclose(_outward_normal(e1, line.point1), n, atol=1e-6)
        s1 = P @ n - o
        s2 = Q @ n - o
        # supporting line of E1: all of E1 in n.x <= o, the sampled maximum near o
        assert s1.max() <= 1e-9 * sc and s1.max() >= -span1 - 1e-9 * sc
        if line.kind == "inner":
            assert np.allclose(_outward_normal(e2, line.point2), -n, atol=1e-6)
            assert s2.min() >= -1e-9 * sc and s2.min() <= span2 + 1e-9 * sc
            assert n @ e1.center < o < n @ e2.center
        else:
            assert line.kind == "outer"
            assert np.allclose(_outward_normal(e2, line.point2), n, atol=1e-6)
            assert s2.max() <= 1e-9 * sc and s2.max() >= -span2 - 1e-9 * sc
        # orientation convention: u = R(-pi/2) n for lines 0, R(+pi/2) n for lines 1
        sign = -1 if k in (0, 2) else +1
        assert np.allclose(line.direction, _rot90(n, sign), atol=1e-6)


# ---------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("r1, r2, D", [(1.0, 1.0, 4.0), (1.0, 2.0, 5.0), (0.3, 1.7, 2.5), (2.0, 0.5, 1e4), (1.0, 1.0, 2.0 + 1e-9)])
def test_two_circles_closed_form(r1, r2, D):
    ang = 0.7
    v = np.array([math.cos(ang), math.sin(ang)])
    c1 = np.array([1.0, -2.0])
    e1, e2 = Circle(c1, r1), Circle(c1 + D * v, r2)
    t = tangents(e1, e2)
    # inner tangents: n.(c2 - c1) = r1 + r2; outer: n.(c2 - c1) = r1 - r2
    for line in t.inner:
        assert float(line.normal @ v) == pytest.approx((r1 + r2) / D, abs=1e-12)
    for line in t.outer:
        assert float(line.normal @ v) == pytest.approx((r1 - r2) / D, abs=1e-12)
    # the ccw end first
    assert cross(v, t.inner[0].normal) > 0 > cross(v, t.inner[1].normal)
    assert cross(v, t.outer[0].normal) > 0 > cross(v, t.outer[1].normal)
    # the collision angle: the inner tangents cross at the point dividing c1c2 as r1 : r2
    assert t.psi == pytest.approx(2 * math.asin((r1 + r2) / D), rel=1e-9, abs=1e-12)
    X = c1 + D * r1 / (r1 + r2) * v
    for line in t.inner:
        assert abs(line.normal @ X - line.offset) <= 1e-9 * D
    m = t.midline
    assert np.allclose(m / np.linalg.norm(m), v, atol=1e-9)
    assert np.linalg.norm(m) == pytest.approx(2 * math.cos(t.psi / 2), rel=1e-9, abs=1e-12)
    _check_lines(e1, e2, t)


# ---------------------------------------------------------------------------
# properties
# ---------------------------------------------------------------------------

@settings(max_examples=120)
@given(disjoint_pairs(gaps=(1e-9, 1e4)))
def test_tangent_lines_touch_both_and_inner_separate(case):
    e1, e2, gap = case
    t = tangents(e1, e2)
    _check_lines(e1, e2, t)
    assert 0.0 < t.psi < math.pi
    # (2.23) and (2.25) recomputed from the points
    u2 = t.inner[0].point2 - t.inner[0].point1
    u3 = t.inner[1].point2 - t.inner[1].point1
    psi = math.acos(np.clip(u2 @ u3 / (np.linalg.norm(u2) * np.linalg.norm(u3)), -1, 1))
    assert t.psi == pytest.approx(psi, abs=1e-7)
    assert np.allclose(t.midline, u2 / np.linalg.norm(u2) + u3 / np.linalg.norm(u3), atol=1e-12)
    # the midline points from E1 towards E2
    assert t.midline @ (e2.center - e1.center) > 0


@settings(max_examples=80)
@given(disjoint_pairs(gaps=(1e-6, 100.0)))
def test_swapping_the_pair(case):
    e1, e2, _ = case
    t, s = tangents(e1, e2), tangents(e2, e1)
    tol = 1e-7 * _scale(e1, e2)
    for k in (0, 1):
        assert np.allclose(s.inner[k].point1, t.inner[k].point2, atol=tol)
        assert np.allclose(s.inner[k].point2, t.inner[k].point1, atol=tol)
        assert np.allclose(s.inner[k].normal, -t.inner[k].normal, atol=1e-9)
        assert np.allclose(s.outer[k].point1, t.outer[1 - k].point2, atol=tol)
        assert np.allclose(s.outer[k].normal, t.outer[1 - k].normal, atol=1e-9)
    assert s.psi == pytest.approx(t.psi, abs=1e-9)
    assert np.allclose(s.midline, -t.midline, atol=1e-9)


@settings(max_examples=80)
@given(disjoint_pairs(gaps=(1e-4, 100.0)), st.floats(-math.pi, math.pi), st.floats(-50, 50), st.floats(-50, 50))
def test_invariance_under_rigid_motions(case, angle, dx, dy):
    e1, e2, _ = case
    t = tangents(e1, e2)
    s = tangents(rigid(e1, angle, (dx, dy)), rigid(e2, angle, (dx, dy)))
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    tol = 1e-7 * (_scale(e1, e2) + 50)
    for a, b in zip(t.lines, s.lines):
        assert np.allclose(R @ a.point1 + (dx, dy), b.point1, atol=tol)
        assert np.allclose(R @ a.point2 + (dx, dy), b.point2, atol=tol)
        assert np.allclose(R @ a.normal, b.normal, atol=1e-9)
    assert s.psi == pytest.approx(t.psi, abs=1e-9)
    assert np.allclose(R @ t.midline, s.midline, atol=1e-9)


def test_high_aspect_near_touching_and_far():
    rng = np.random.default_rng(3)
    for _ in range(25):
        size = 10 ** rng.uniform(-1, 0.7)
        e1 = Ellipse(rng.uniform(-5, 5, 2), size, size / 100, rng.uniform(-3, 3))
        for gap in (1e-9, 1e-3, 1.0, 1e4):
            e2 = place_at_gap(e1, 2 * size / 100, 2 * size, rng.uniform(-3, 3), rng.uniform(-3, 3), gap)
            t = tangents(e1, e2)
            _check_lines(e1, e2, t, samples=20000)
            assert t.info["distance"] == pytest.approx(gap, rel=1e-9, abs=1e-12)
            # the inner normals are the two ends of the arc of separating normals,
            # which contains the optimal one (the kernel's normal)
            n_star = distances(e1, e2).normal[0]
            n2, n3 = t.inner[0].normal, t.inner[1].normal
            assert cross(n_star, n2) > 0 > cross(n_star, n3)
            # and psi is the supplement of the angle between them
            assert t.psi == pytest.approx(math.pi - math.acos(np.clip(n2 @ n3, -1, 1)), abs=1e-6)


def test_batch_matches_single_and_flags_overlap():
    rng = np.random.default_rng(4)
    items1, items2 = [], []
    for k in range(30):
        e1 = Ellipse(rng.uniform(-5, 5, 2), *rng.uniform(0.2, 2, 2), rng.uniform(-3, 3))
        gap = rng.uniform(-0.5, 2.0) * min(e1.a, e1.b)
        e2 = place_at_gap(e1, *rng.uniform(0.2, 2, 2), rng.uniform(-3, 3), rng.uniform(-3, 3), gap)
        items1.append(e1)
        items2.append(e2)
    b = tangents_batch(EllipseArray.from_ellipses(items1), EllipseArray.from_ellipses(items2))
    assert isinstance(b, TangentBatch) and len(b) == 30
    assert b.inner_point1.shape == (30, 2, 2) and b.outer_normal.shape == (30, 2, 2) and b.midline.shape == (30, 2)
    assert 0 < b.valid.sum() < 30
    for k, (e1, e2) in enumerate(zip(items1, items2)):
        r = min_distance(e1, e2)
        assert bool(b.valid[k]) == (not r.overlap)
        if r.overlap:
            assert np.all(np.isnan(b.inner_point1[k])) and math.isnan(b.psi[k])
            with pytest.raises(OverlapError):
                b[k]
            continue
        t = tangents(e1, e2)
        bk = b[k]
        assert isinstance(bk, Tangents)
        for line, other in zip(t.lines, bk.lines):
            assert np.allclose(line.point1, other.point1, atol=1e-12)
            assert np.allclose(line.normal, other.normal, atol=1e-12)
        # the single pair takes the scalar distance path, the batch the
        # vectorised one: the same angle up to rounding
        assert abs(bk.psi - t.psi) <= 8 * np.finfo(float).eps * math.pi


def test_overlapping_pairs_raise_a_clear_error():
    e = Ellipse((0.0, 0.0), 2.0, 1.0, 0.2)
    pairs = [
        (e, Ellipse((1.0, 0.5), 1.0, 1.0)),  # crossing
        (e, Ellipse((0.1, 0.0), 0.5, 0.2)),  # nested
        (e, e),  # identical
        (Circle((0, 0), 1.0), Circle((2.0, 0.0), 1.0)),  # touching
    ]
    for e1, e2 in pairs:
        with pytest.raises(OverlapError) as info:
            tangents(e1, e2)
        err = info.value
        assert isinstance(err, ValidationError) and isinstance(err, ValueError)
        assert err.distance == 0.0
        text = str(err)
        assert repr(e1) in text and repr(e2) in text and "distance 0" in text


def test_bad_input():
    e = Circle((0, 0), 1.0)
    with pytest.raises(ValidationError) as info:
        tangents(e, (3, 0))
    assert info.value.field == "e2"
    with pytest.raises(ValidationError) as info:
        tangents("e", e)
    assert info.value.field == "e1"
    with pytest.raises(ValidationError):
        tangents_batch(EllipseArray(np.zeros((3, 2)), 1, 1), EllipseArray(np.ones((2, 2)), 1, 1))


def test_plot_separation_draws_the_exact_tangents(tmp_path):
    from optformation.plotting.geometry import example_pairs, plot_pairs_grid, plot_separation

    e1, e2 = Ellipse((0.0, 0.0), 2.0, 1.0, 0.3), Ellipse((4.5, 1.5), 1.2, 0.6, -0.8)
    ax = plot_separation(e1, e2)
    t = tangents(e1, e2)
    r = min_distance(e1, e2)
    lines = {ln.get_label(): np.column_stack(ln.get_data()) for ln in ax.get_lines()}
    seg = lines["minimum distance"]
    assert np.allclose(seg, [r.point1, r.point2])
    for label, line in zip(("$l_2$", "$l_3$", "outer 1", "outer 2"), t.lines):
        xy = lines[label]
        assert np.allclose(xy @ line.normal, line.offset, atol=1e-9)
    path = plot_pairs_grid(example_pairs(), tmp_path / "pairs.png")
    assert path.exists() and path.stat().st_size > 10_000


@pytest.mark.parametrize("seed", range(4))
def test_circle_pairs_in_closed_form_agree_with_the_root_finder(seed):
    # two circles take the closed form of _tangent_chunk; ellipses whose axes differ by 1e-12 take the
    # bracketed Newton iteration: the lines must agree to the perturbation's order
    from optformation.geometry import Ellipse

    rng = np.random.default_rng(seed)
    for _ in range(20):
        r1, r2 = rng.uniform(0.1, 3.0, size=2)
        c1 = rng.normal(size=2) * 10
        ang = rng.uniform(-math.pi, math.pi)
        D = r1 + r2 + 10 ** rng.uniform(-6, 2)
        c2 = c1 + D * np.array([math.cos(ang), math.sin(ang)])
        t = tangents(Circle(c1, r1), Circle(c2, r2))
        q = tangents(Ellipse(c1, r1, r1 * (1 - 1e-12), 0.3), Ellipse(c2, r2, r2 * (1 - 1e-12), -1.1))
        for a, b in zip(t.inner + t.outer, q.inner + q.outer):
            assert np.allclose(a.normal, b.normal, atol=1e-9)
            assert np.allclose(a.point1, b.point1, atol=1e-8 * (1 + D))
            assert np.allclose(a.point2, b.point2, atol=1e-8 * (1 + D))
        # psi = 2 asin((r1 + r2) / D) in closed form; the perturbed pair's psi moves by the perturbation
        # (1e-12 of the radii) times the sensitivity d psi / d r = 2 / (D sqrt(1 - x^2)), large near contact
        x = (r1 + r2) / D
        assert t.psi == pytest.approx(2 * math.asin(x), abs=1e-9 / math.sqrt(1 - x * x))
        assert t.psi == pytest.approx(q.psi, abs=1e-9 + 10 * 1e-12 * (r1 + r2) * 2 / (D * math.sqrt(1 - x * x)))
