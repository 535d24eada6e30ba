"""Tests of optformation.geometry: Ellipse, Circle, EllipseArray and the support functions."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from optformation.errors import ValidationError
from optformation.geometry import (
    Circle,
    Ellipse,
    EllipseArray,
    as_ellipse_array,
    boundary_points,
    contains,
    support,
    support_points,
)

from _ellipse_strategies import boundary_samples, ellipses


def _rot(phi):
    return np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------

@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(center=(0.0,), a=1, b=1), "center"),
        (dict(center=(0.0, 0.0, 0.0), a=1, b=1), "center"),
        (dict(center=(math.nan, 0.0), a=1, b=1), "center"),
        (dict(center=(0.0, math.inf), a=1, b=1), "center"),
        (dict(center="ab", a=1, b=1), "center"),
        (dict(center=(0, 0), a=0.0, b=1), "a"),
        (dict(center=(0, 0), a=-1.0, b=1), "a"),
        (dict(center=(0, 0), a=math.nan, b=1), "a"),
        (dict(center=(0, 0), a=math.inf, b=1), "a"),
        (dict(center=(0, 0), a="1", b=1), "a"),
        (dict(center=(0, 0), a=True, b=1), "a"),
        (dict(center=(0, 0), a=1, b=0.0), "b"),
        (dict(center=(0, 0), a=1, b=-2.0), "b"),
        (dict(center=(0, 0), a=1, b=math.nan), "b"),
        (dict(center=(0, 0), a=1, b=None), "b"),
        (dict(center=(0, 0), a=1, b=1, heading=math.inf), "heading"),
        (dict(center=(0, 0), a=1, b=1, heading=math.nan), "heading"),
        (dict(center=(0, 0), a=1, b=1, heading="north"), "heading"),
    ],
)
def test_ellipse_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError) as info:
        Ellipse(**kwargs)
    assert isinstance(info.value, ValidationError)
    assert info.value.field == field
    assert str(info.value).startswith(field + "=")


@pytest.mark.parametrize("r", [0.0, -1.0, math.nan, math.inf, "1"])
def test_circle_validation(r):
    with pytest.raises(ValidationError) as info:
        Circle((0, 0), r)
    assert info.value.field == "r"


@pytest.mark.parametrize(
    "args, field",
    [
        ((np.zeros((3, 3)), 1.0, 1.0), "centers"),
        ((np.zeros((2, 2, 2)), 1.0, 1.0), "centers"),
        ((np.array([[0.0, math.nan]]), 1.0, 1.0), "centers"),
        ((np.zeros((3, 2)), np.ones(2), 1.0), "a"),
        ((np.zeros((3, 2)), np.array([1.0, 0.0, 1.0]), 1.0), "a"),
        ((np.zeros((3, 2)), 1.0, -1.0), "b"),
        ((np.zeros((3, 2)), 1.0, np.array([1.0, math.inf, 1.0])), "b"),
        ((np.zeros((3, 2)), 1.0, 1.0, np.array([0.0, math.nan, 0.0])), "headings"),
        ((np.zeros((3, 2)), 1.0, 1.0, np.zeros(4)), "headings"),
    ],
)
def test_ellipse_array_validation_names_the_field(args, field):
    with pytest.raises(ValidationError) as info:
        EllipseArray(*args)
    assert info.value.field == field


def test_as_ellipse_array_rejects_non_ellipses():
    with pytest.raises(ValidationError):
        as_ellipse_array([Ellipse((0, 0), 1, 1), (0, 0)])
    with pytest.raises(ValidationError):
        as_ellipse_array(3.0)
    with pytest.raises(ValidationError) as info:
        EllipseArray.from_ellipses([Ellipse((0, 0), 1, 1), "x"])
    assert info.value.field == "ellipses[1]"


def test_level_rejects_bad_points():
    with pytest.raises(ValidationError):
        Ellipse((0, 0), 1, 1).level(np.zeros((3, 3)))


def test_derived_validation():
    e = Ellipse((0, 0), 2, 1)
    with pytest.raises(ValidationError) as info:
        e.moved((1.0,))
    assert info.value.field == "displacement"
    with pytest.raises(ValidationError) as info:
        e.rotated(math.nan)
    assert info.value.field == "angle"
    with pytest.raises(ValidationError) as info:
        e.scaled(0.0)
    assert info.value.field == "factor"
    with pytest.raises(ValidationError) as info:
        e.replace(a=-1)
    assert info.value.field == "a"


# ---------------------------------------------------------------------------
# immutability, equality, pickling
# ---------------------------------------------------------------------------

def test_ellipse_is_immutable():
    e = Ellipse((1.0, 2.0), 3.0, 1.0, 0.5)
    with pytest.raises(AttributeError):
        e.a = 2.0
    with pytest.raises(AttributeError):
        e.center = (0, 0)
    with pytest.raises(ValueError):
        e.center[0] = 5.0
    with pytest.raises(AttributeError):
        del e.b
    # the input array is copied: mutating it does not move the ellipse
    c = np.array([1.0, 2.0])
    f = Ellipse(c, 1.0, 1.0)
    c[0] = 9.0
    assert f.center[0] == 1.0


def test_ellipse_array_is_immutable():
    c = np.zeros((2, 2))
    E = EllipseArray(c, [1.0, 2.0], 1.0, 0.0)
    with pytest.raises(AttributeError):
        E.foo = 1
    for arr in (E.centers, E.a, E.b, E.headings):
        with pytest.raises(ValueError):
            arr[0] = 3.0
    c[0, 0] = 7.0
    assert E.centers[0, 0] == 0.0


def test_equality_hash_and_pickle():
    e = Ellipse((1.0, -2.0), 3.0, 0.5, 0.25)
    f = Ellipse([1.0, -2.0], 3, 0.5, 0.25)
    assert e == f and hash(e) == hash(f)
    assert e != e.moved((1e-9, 0.0))
    g = pickle.loads(pickle.dumps(e))
    assert g == e and g.center.flags.writeable is False
    E = EllipseArray.from_ellipses([e, e.rotated(1.0), Circle((3, 3), 2.0)])
    F = pickle.loads(pickle.dumps(E))
    assert F == E
    assert F[1] == e.rotated(1.0)
    assert len(F[1:]) == 2 and F[1:][1] == Circle((3, 3), 2.0)


def test_ellipse_array_container_protocol():
    items = [Ellipse((k, -k), 1.0 + k, 0.5, 0.1 * k) for k in range(4)]
    E = EllipseArray.from_ellipses(items)
    assert len(E) == 4
    assert list(E) == items
    assert E[np.array([0, 2])] == EllipseArray.from_ellipses([items[0], items[2]])
    assert len(EllipseArray.from_ellipses([])) == 0
    assert np.allclose(E.bounding_radii, [max(e.a, e.b) for e in items])
    assert np.allclose(E.areas, [math.pi * e.a * e.b for e in items])
    assert as_ellipse_array(items) == E and as_ellipse_array(E) is E
    assert len(as_ellipse_array(items[0])) == 1


def test_circle():
    c = Circle((1, 2), 3.0)
    assert c.a == c.b == 3.0 and c.heading == 0.0 and c.is_circle
    assert not Ellipse((0, 0), 2, 1).is_circle


# ---------------------------------------------------------------------------
# shape matrix, boundary points (2.2), support function
# ---------------------------------------------------------------------------

@settings(max_examples=60)
@given(ellipses())
def test_shape_matrix_and_boundary_points(e):
    Q = e.shape_matrix
    # Q = R diag(a^2, b^2) R^T: eigen-decomposition by hand
    R = _rot(e.heading)
    assert np.allclose(Q @ R[:, 0], e.a**2 * R[:, 0], rtol=1e-12, atol=1e-12 * e.a**2)
    assert np.allclose(Q @ R[:, 1], e.b**2 * R[:, 1], rtol=1e-12, atol=1e-12 * max(e.a, e.b) ** 2)
    assert np.allclose(e.inverse_shape_matrix @ Q, np.eye(2), atol=1e-9)
    P = boundary_samples(e, 64)  # eq. (2.2), written out in the test helper
    assert np.allclose(e.boundary_points(np.linspace(0, 2 * np.pi, 64, endpoint=False)), P, atol=1e-12 * (1 + np.abs(P).max()))
    d = P - e.center
    lev = np.einsum("ij,jk,ik->i", d, np.linalg.inv(Q), d)
    assert np.allclose(lev, 1.0, atol=1e-9)
    assert np.allclose(e.level(P), 1.0, atol=1e-9)
    H = np.c_[P, np.ones(len(P))]
    conic = np.einsum("ij,jk,ik->i", H, e.conic_matrix, H)
    assert np.all(np.abs(conic) <= 1e-8 * (1 + np.abs(e.center).max() / min(e.a, e.b)) ** 2)


@settings(max_examples=60)
@given(ellipses(), st.floats(-math.pi, math.pi))
def test_support_function_against_brute_force(e, ang):
    n = np.array([math.cos(ang), math.sin(ang)])
    P = boundary_samples(e, 20000)
    brute = (P @ n).max()
    h = float(e.support(n))
    span = max(e.a, e.b)
    # the sampled maximum is below the true one by at most span * (step)^2 / 2
    assert brute <= h + 1e-12 * (span + np.abs(e.center).max())
    assert brute >= h - span * (2 * math.pi / 20000) ** 2
    s = e.support_point(n)
    assert abs(float(e.level(s)) - 1.0) <= 1e-9
    assert abs(float(n @ s) - h) <= 1e-9 * (span + np.abs(e.center).max())
    # the outward normal at the support point is n
    g = e.inverse_shape_matrix @ (s - e.center)
    assert np.allclose(g / np.linalg.norm(g), n, atol=1e-7)
    # the normal of eq. (2.2) at the parameter of that normal
    th = float(e.parameter_of_normal(n))
    assert np.allclose(e.boundary_points(th), s, atol=1e-9 * (span + np.abs(e.center).max()))
    assert np.allclose(e.normals(th), n, atol=1e-9)
    # support is positively homogeneous
    assert math.isclose(float(e.support(3.0 * n)), 3.0 * h, rel_tol=1e-12, abs_tol=1e-12)


def test_vectorised_functions_match_scalar():
    rng = np.random.default_rng(4)
    items = [Ellipse(rng.uniform(-5, 5, 2), *rng.uniform(0.1, 3, 2), rng.uniform(-3, 3)) for _ in range(7)]
    E = EllipseArray.from_ellipses(items)
    n = rng.normal(size=(7, 2))
    assert np.allclose(support(E, n), [e.support(v) for e, v in zip(items, n)], rtol=1e-13)
    assert np.allclose(support_points(E, n), [e.support_point(v) for e, v in zip(items, n)], rtol=1e-13)
    th = rng.uniform(0, 6, (7, 5))
    bp = boundary_points(E, th)
    assert bp.shape == (7, 5, 2)
    assert np.allclose(bp, [e.boundary_points(t) for e, t in zip(items, th)])
    pts = rng.uniform(-5, 5, (7, 2))
    assert np.array_equal(contains(E, pts), [bool(e.contains(p)) for e, p in zip(items, pts)])
    assert np.array_equal(E.shape_matrices, [e.shape_matrix for e in items])


# ---------------------------------------------------------------------------
# the thesis's matrix (2.1)
# ---------------------------------------------------------------------------

def _printed_matrix(x0, y0, a, b, phi):
    """Eq. (2.1) exactly as printed in the thesis, typed in from the text."""
    A1 = x0 * math.cos(phi) + y0 * math.sin(phi)
    A2 = -x0 * math.sin(phi) + y0 * math.cos(phi)
    c, s = math.cos(phi), math.sin(phi)
    return np.array(
        [
            [c**2 / a**2 + s**2 / b**2, math.sin(2 * phi) / a**2, 2 * A1 * c / a**2],
            [-math.sin(2 * phi) / b**2, s**2 / a**2 + c**2 / b**2, 2 * A1 * s / a**2],
            [-2 * A2 * s / b**2, 2 * A2 * c / b**2, A1**2 / a**2 + A2**2 / b**2 - 1],
        ]
    )


def _form(M, P):
    H = np.c_[P, np.ones(len(P))]
    return np.einsum("ij,jk,ik->i", H, M, H)


@settings(max_examples=40)
@given(ellipses(max_aspect=10, box=5))
def test_thesis_matrix_printed_and_corrected(e):
    x0, y0 = e.center
    printed = e.thesis_coefficient_matrix(as_printed=True)
    assert np.allclose(printed, _printed_matrix(x0, y0, e.a, e.b, e.heading), rtol=1e-12, atol=1e-12)
    corrected = e.thesis_coefficient_matrix()
    P = boundary_samples(e, 50)
    scale = (1 + np.abs(e.center).max() / min(e.a, e.b)) ** 2
    # the corrected form vanishes on the boundary, is negative inside and positive outside
    assert np.all(np.abs(_form(corrected, P)) <= 1e-9 * scale)
    assert _form(corrected, e.center[None, :])[0] == pytest.approx(-1.0, abs=1e-9 * scale)
    far = e.center + 3 * max(e.a, e.b) * np.array([1.0, 0.0])
    assert _form(corrected, far[None, :])[0] > 0
    # the same quadratic form as the symmetric conic matrix
    rng = np.random.default_rng(0)
    X = rng.uniform(-10, 10, (20, 2))
    assert np.allclose(_form(corrected, X), _form(e.conic_matrix, X), rtol=1e-9, atol=1e-9 * scale)
    # the printed form vanishes on the ellipse of the same shape centred at -c
    mirror = Ellipse(-e.center, e.a, e.b, e.heading)
    assert np.all(np.abs(_form(printed, boundary_samples(mirror, 50))) <= 1e-9 * scale)
    # ... and not on the actual boundary unless the centre is the origin
    if np.hypot(x0, y0) > 0.1 * min(e.a, e.b):
        assert np.abs(_form(printed, P)).max() > 1e-3


def test_thesis_matrix_centred_at_origin_is_the_same():
    e = Ellipse((0.0, 0.0), 2.0, 0.5, 0.7)
    assert np.array_equal(e.thesis_coefficient_matrix(), e.thesis_coefficient_matrix(as_printed=True))


# ---------------------------------------------------------------------------
# contains, moved, rotated, scaled
# ---------------------------------------------------------------------------

@settings(max_examples=40)
@given(ellipses())
def test_contains_inside_and_outside(e):
    P = boundary_samples(e, 200)
    inner = e.center + 0.99 * (P - e.center)
    outer = e.center + 1.01 * (P - e.center)
    assert np.all(e.contains(inner))
    assert not np.any(e.contains(outer))
    assert bool(e.contains(e.center))
    E = EllipseArray.from_ellipses([e])
    assert np.array_equal(E.contains(inner[:, None, :])[:, 0], np.ones(200, bool))


@settings(max_examples=40)
@given(ellipses(), st.floats(-4, 4), st.floats(-10, 10), st.floats(-10, 10))
def test_moved_rotated_scaled(e, ang, dx, dy):
    th = np.linspace(0, 2 * np.pi, 17)
    P = e.boundary_points(th)
    m = e.moved((dx, dy))
    assert np.allclose(m.boundary_points(th), P + [dx, dy], atol=1e-9)
    r = e.rotated(ang)
    assert np.allclose(r.center, e.center)
    assert np.allclose(r.boundary_points(th), (P - e.center) @ _rot(ang).T + e.center, atol=1e-9)
    s = e.scaled(2.5)
    assert np.allclose(s.boundary_points(th), e.center + 2.5 * (P - e.center), atol=1e-9)
    assert e.replace(heading=ang).heading == ang and e.replace(heading=ang).a == e.a
    # a half-turn leaves the set unchanged (same shape matrix)
    assert np.allclose(e.rotated(math.pi).shape_matrix, e.shape_matrix, atol=1e-12 * max(e.a, e.b) ** 2)
    E = EllipseArray.from_ellipses([e, e])
    assert np.allclose(E.moved((dx, dy)).centers, [m.center, m.center])
    assert np.allclose(E.rotated(ang).headings, [r.heading, r.heading])
    assert np.allclose(E.with_centers(np.zeros((2, 2))).centers, 0.0)
    assert np.allclose(E.with_headings([0.0, 1.0]).headings, [0.0, 1.0])


def test_ellipse_array_float_arrays_validated_like_any_input():
    """float64 arrays (the constructor's quick path) give what the same values as lists give, and
    every invalid value is refused naming the same field."""
    rng = np.random.default_rng(3)
    c, a, b, h = rng.uniform(-5, 5, (6, 2)), rng.uniform(0.1, 2, 6), rng.uniform(0.1, 2, 6), rng.uniform(-3, 3, 6)
    E = EllipseArray(c, a, b, h)
    L = EllipseArray(c.tolist(), a.tolist(), b.tolist(), h.tolist())
    assert E == L
    for arr in (E.centers, E.a, E.b, E.headings):
        assert not arr.flags.writeable
    c[0, 0] = 99.0  # a copy: the caller's array stays writable and separate
    assert c.flags.writeable and E.centers[0, 0] != 99.0
    assert EllipseArray(c, 1, 2.0) == EllipseArray(c.tolist(), [1.0] * 6, [2.0] * 6, [0.0] * 6)
    bad = []
    for field, k in (("centers", 0), ("a", 1), ("b", 2), ("headings", 3)):
        for value in (np.nan, np.inf, -np.inf) + ((0.0, -1.0) if field in ("a", "b") else ()):
            args = [x.copy() for x in (c, a, b, h)]
            args[k].flat[3] = value
            bad.append((field, args))
    bad.append(("a", [c, a[:5], b, h]))
    bad.append(("headings", [c, a, b, h[:, None]]))
    for field, args in bad:
        errors = []
        for form in (args, [x.tolist() if isinstance(x, np.ndarray) else x for x in args]):
            with pytest.raises(ValidationError) as info:
                EllipseArray(*form)
            errors.append(info.value.field)
        assert errors == [field, field], (field, args)
    # no ellipses: the scalars are still checked
    with pytest.raises(ValidationError) as info:
        EllipseArray(np.zeros((0, 2)), float("nan"), 1.0)
    assert info.value.field == "a"
    assert len(EllipseArray(np.zeros((0, 2)), 1.0, 1.0)) == 0
