"""Robustness of the exact geometry over the whole floating-point range (issue 11).

Every claim of the kernels is checked against an independent exact reference
(``tests/_mp_reference.py``: the contact function maximised by golden-section
search and the support-function dual maximised over its positive arc, both in
mpmath at 40 digits, sharing no code with optformation):

- a claimed separation must be a true one (the reference contact function
  exceeds 1 and the exact dual at the kernel's normal is positive), with the
  distance within the reported ``resolution``;
- a claimed overlap must be true, and the reported common point must lie in
  both ellipses (exact levels, up to the rounding of the point itself);
- a pair reported as touching must have a reference distance within the
  reported ``resolution``;
- a ValidationError must come only for a pair whose ratio exceeds
  ``RATIO_LIMIT`` and whose reference gap lies inside the band it names.

Scales run from 1e-150 to 1e150 and aspect ratios up to 1e6; the issue's
reproducers are parametrised tests.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import subprocess
import sys

import mpmath as mp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from optformation import _kernels
from optformation._kernels import EPS, RATIO_LIMIT
from optformation.errors import ValidationError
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
from optformation.tangency import tangents, tangents_batch

from _mp_reference import Reference


# ---------------------------------------------------------------------------
# independent constructions and checks
# ---------------------------------------------------------------------------

def _support(a, b, h, n):
    """Support point of the centred ellipse (a, b, h) in direction n, from its parametrisation."""
    c, s = math.cos(h), math.sin(h)
    al, be = n[0] * c + n[1] * s, -n[0] * s + n[1] * c
    t = math.atan2(b * be, a * al)  # boundary parameter with outward normal n
    x, y = a * math.cos(t), b * math.sin(t)
    return np.array([x * c - y * s, x * s + y * c])


def _pair_at_gap(c1, a1, b1, h1, a2, b2, h2, theta, gap):
    """E2 placed at signed ``gap`` from E1 along direction ``theta`` (nominal; the
    reference measures the rounded pair)."""
    n = np.array([math.cos(theta), math.sin(theta)])
    c2 = np.asarray(c1) + _support(a1, b1, h1, n) + gap * n - _support(a2, b2, h2, -n)
    return Ellipse(c1, a1, b1, h1), Ellipse(c2, a2, b2, h2)


def _ratio(e1, e2):
    """The pair's extent (or coordinates) over its thinnest semi-axis, as the Domain defines it."""
    r = np.abs(e2.center - e1.center).max()
    extent = max(r, e1.a, e1.b, e2.a, e2.b)
    coords = max(np.abs(e1.center).max(), np.abs(e2.center).max())
    return max(extent, coords) / min(e1.a, e1.b, e2.a, e2.b)


def _point_in(R, which, e, p):
    """The point's exact level in ellipse ``which`` is at most 1, up to the rounding of the point itself."""
    slack = 8 * EPS * float(np.abs(p).max()) / min(e.a, e.b)
    return R.level(which, p) <= 1 + 2 * slack + 1e-14


def check_claim(e1, e2, distance, overlap, touching, resolution, point1, normal, R=None):
    """Assert that one answer of the kernel is true (see the module docstring)."""
    R = R or Reference(e1, e2)
    assert math.isfinite(distance) or distance == math.inf
    assert not np.any(np.isnan(point1)) and not np.any(np.isnan(normal))
    if touching:
        assert overlap and distance == 0.0
        assert (not R.disjoint) or R.distance <= resolution * (1 + 1e-9), (float(R.distance), resolution)
    elif overlap:
        assert distance == 0.0
        assert not R.disjoint, f"false overlap: reference distance {float(R.distance)!r}"
        assert _point_in(R, 1, e1, point1) and _point_in(R, 2, e2, point1)
    else:
        assert R.disjoint, f"false separation: reference F = {float(R.F)!r}"
        assert abs(distance - float(R.distance)) <= resolution, (distance, float(R.distance), resolution)
        assert R.dual_at(normal) > 0  # the kernel's separating line is one
    return R


def check_fast(e1, e2):
    """min_distance(fast) is a true answer, or a ValidationError for a pair beyond double precision."""
    try:
        r = min_distance(e1, e2)
    except ValidationError as err:
        check_rejection(e1, e2, err)
        return None
    check_claim(e1, e2, r.distance, r.overlap, r.info["touching"], r.info["resolution"], r.point1, r.info["normal"])
    return r


def check_rejection(e1, e2, err, R=None):
    """A rejection names the ratio, and the pair is beyond RATIO_LIMIT with its gap inside the band."""
    text = str(err)
    assert "beyond double precision" in text and "times its thinnest semi-axis" in text
    assert _ratio(e1, e2) > RATIO_LIMIT * (1 - 1e-12)
    band = float(re.search(r"round-off ([0-9.e+-]+|inf)", text).group(1))
    R = R or Reference(e1, e2)
    if R.disjoint:
        assert float(R.distance) <= band * 4, (float(R.distance), band)


# ---------------------------------------------------------------------------
# the reproducers
# ---------------------------------------------------------------------------

REPRODUCERS = {
    "needle-tip-at-gap-1": (Ellipse((0, 0), 1.0, 1e4, 0.82177), Ellipse((-7324.62068162496, 6810.281500812716), 0.5, 0.5)),
    "needle-1e12-far": (Ellipse((0, 0), 1e6, 1e-6, 0.3), Ellipse((0, 5), 1, 1)),
    "circles-1e-27": (Ellipse((0, 0), 1e-27, 1e-27), Ellipse((3e-27, 0), 1e-27, 1e-27)),
    "circles-1e39": (Circle((0, 0), 1e39), Circle((3e39, 0), 1e39)),
    "unit-circles-at-1e154": (Circle((-1e154, 0), 1.0), Circle((1e154, 0), 1.0)),
    "needle-1e10-math-domain": (Ellipse((0, 0), 1e5, 1e-5, 0.3), Ellipse((50000, 20000), 1, 1)),
}


@pytest.mark.parametrize("name", list(REPRODUCERS))
def test_reproducers_are_answered_exactly(name):
    e1, e2 = REPRODUCERS[name]
    R = Reference(e1, e2)
    assert R.disjoint  # every reproducer is a disjoint pair
    r = min_distance(e1, e2)
    check_claim(e1, e2, r.distance, r.overlap, r.info["touching"], r.info["resolution"], r.point1, r.info["normal"], R)
    assert not r.overlap and r.distance > 0
    # the resolution is a few units of round-off of the pair's extent
    extent = float(np.abs(e2.center - e1.center).sum()) + max(e1.a, e1.b) + max(e2.a, e2.b)
    assert r.info["resolution"] <= 64 * EPS * extent
    # the batch path (vectorised: longer than the scalar cut-off) agrees
    b = distances(EllipseArray.from_ellipses([e1] * 40), EllipseArray.from_ellipses([e2] * 40))
    assert not b.overlap.any() and not np.isnan(b.distance).any()
    for k in (0, 39):
        check_claim(e1, e2, b.distance[k], b.overlap[k], b.touching[k], b.resolution[k], b.point1[k], b.normal[k], R)
    # the contact function and relation say disjoint too
    c = contact_function(e1, e2)
    assert c.F > 1 and not c.overlap
    assert mp.almosteq(mp.mpf(c.F), R.F, rel_eps=1e-12) or c.F == math.inf
    assert relation(e1, e2) == "disjoint"
    # the tangents exist (a disjoint pair)
    t = tangents(e1, e2)
    assert 0 < t.psi < math.pi
    # the convex program's certified bracket contains the exact distance
    q = min_distance(e1, e2, method="qp")
    assert not q.overlap
    assert q.info["lower"] <= float(R.distance) * (1 + 1e-12) and float(R.distance) <= q.info["upper"] * (1 + 1e-12)


#: thin ellipses touching to within round-off (from the benchmark's hard set, seeds 7 and 8), on
#: which the kernel found no certificate and raised SolverError: nearly parallel needles side by
#: side, and nearly collinear needles tip to tip (their contact function is off by 1e-13 relative,
#: so its distance bound and contact point are too)
UNCERTIFIED = {
    "needles-side-by-side": (
        Ellipse((4.242438999741695e+143, 3.1696929933023007e+143), 6.023294647042158e+138, 4.2738996732421637e+142,
                0.8965911388414511),
        Ellipse((2.784377916569516e+143, 4.337026474939544e+143), 5.139705029215309e+138, 1.4403922568661056e+143,
                0.895416842379043)),
    "needles-tip-to-tip": (
        Ellipse((2.7583329092265463e+109, -3.1336298769364765e+109), 2.054988046079817e+109, 7.0758413694559355e+103,
                -1.25001724926995),
        Ellipse((-1.007315346059952e+109, 8.205186966667304e+109), 9.892768009215667e+109, 2.173945095203129e+105,
                -1.2501824355265991)),
}


@pytest.mark.parametrize("name", list(UNCERTIFIED))
def test_touching_thin_ellipses_are_answered(name):
    """Every path answers these pairs (touching: the distance is proven within the band) and the
    answer is true against the exact reference."""
    e1, e2 = UNCERTIFIED[name]
    assert _ratio(e1, e2) < RATIO_LIMIT  # inside the domain: an answer is owed
    R = Reference(e1, e2)
    r = min_distance(e1, e2)
    check_claim(e1, e2, r.distance, r.overlap, r.info["touching"], r.info["resolution"], r.point1, r.info["normal"], R)
    A, B = EllipseArray.from_ellipses([e1] * 60), EllipseArray.from_ellipses([e2] * 60)
    with vectorised_path():
        v = distances(A, B)
    for b in (distances(A, B), v):
        check_claim(e1, e2, b.distance[0], b.overlap[0], b.touching[0], b.resolution[0], b.point1[0], b.normal[0], R)
    # and the band is a few units of round-off of the extent
    extent = float(np.abs(e2.center - e1.center).sum()) + max(e1.a, e1.b) + max(e2.a, e2.b)
    assert r.info["resolution"] <= 64 * EPS * extent


def test_reproducer_values_in_closed_form():
    # circles: d = |c2 - c1| - r1 - r2 exactly (the doubles are exact)
    assert min_distance(*REPRODUCERS["circles-1e-27"]).distance == pytest.approx(1e-27, rel=4 * EPS)
    assert min_distance(*REPRODUCERS["circles-1e39"]).distance == pytest.approx(1e39, rel=4 * EPS)
    assert min_distance(*REPRODUCERS["unit-circles-at-1e154"]).distance == pytest.approx(2e154, rel=4 * EPS)


@pytest.mark.parametrize(
    "aspect, gap_in_minor, cell",
    [(1e4, 1.0, "aspect 1e4, gap = minor axis"), (1e4, 0.1, "aspect 1e4, gap = 0.1 minor"),
     (3000.0, 1e-3, "aspect 3000, gap = 1e-3 minor")],
)
def test_no_false_overlaps_on_elongated_ellipses(aspect, gap_in_minor, cell):
    """The issue's cells (false overlaps at aspect 1e4 and 3000): 200 pairs each through
    the batch path; every pair is separated, with its nominal gap within the
    construction's rounding; a sample is checked against the exact reference."""
    rng = np.random.default_rng(int(aspect) + int(1 / gap_in_minor))
    pairs = []
    for _ in range(200):
        b1 = 10 ** rng.uniform(-1, 1)
        e1_shape = (b1 * aspect, b1) if rng.random() < 0.5 else (b1, b1 * aspect)
        r2 = 0.5 * 10 ** rng.uniform(-1, 1)
        pairs.append(_pair_at_gap(rng.uniform(-10, 10, 2), *e1_shape, rng.uniform(-3, 3), r2, r2, 0.0,
                                  rng.uniform(-3, 3), gap_in_minor * b1))
    A = EllipseArray.from_ellipses([p[0] for p in pairs])
    B = EllipseArray.from_ellipses([p[1] for p in pairs])
    b = distances(A, B)
    assert not b.overlap.any(), cell
    for k, (e1, e2) in enumerate(pairs):
        gap = gap_in_minor * min(e1.a, e1.b)
        # the construction rounds the centre by a few ulps of the extent
        assert abs(b.distance[k] - gap) <= 64 * EPS * (np.abs(e2.center).max() + max(e1.a, e1.b) + 1)
    for k in range(0, 200, 40):
        e1, e2 = pairs[k]
        check_claim(e1, e2, b.distance[k], b.overlap[k], b.touching[k], b.resolution[k], b.point1[k], b.normal[k])


def test_beyond_double_precision_is_a_clear_validation_error():
    # unit circles touching at coordinates 1e16: the ulp of the coordinates is 2
    e1, e2 = Circle((1e16, 0), 1.0), Circle((1e16 + 2, 0), 1.0)
    for call in (lambda: min_distance(e1, e2), lambda: distances([e1] * 30, [e2] * 30), lambda: relation(e1, e2),
                 lambda: contact_function(e1, e2), lambda: min_distance(e1, e2, method="qp"),
                 lambda: pairwise_distances([e1, e2]), lambda: distance_matrix([e1], [e2]), lambda: tangents(e1, e2),
                 lambda: tangents_batch([e1] * 30, [e2] * 30)):
        with pytest.raises(ValidationError) as info:
            call()
        assert "beyond double precision" in str(info.value) and "1e+16 times" in str(info.value)
        assert "\n" not in str(info.value)
    # a needle of aspect 1e600 touching a circle: its thickness is below any round-off
    with pytest.raises(ValidationError, match="thinnest semi-axis"):
        min_distance(Ellipse((0, 0), 1e300, 1e-300), Circle((0, 1), 1.0))
    # the same needle far from the circle is answered: the gap is far above round-off
    r = min_distance(Ellipse((0, 0), 1e300, 1e-300), Circle((0, 5e299), 1.0))
    assert not r.overlap and r.distance == pytest.approx(5e299, rel=1e-12)
    # the batch path names the pair
    E = [Circle((0, 0), 1.0)] * 31 + [e1]
    F = [Circle((5, 0), 1.0)] * 31 + [e2]
    with pytest.raises(ValidationError, match="pair 31"):
        distances(E, F)


def test_touching_within_round_off_is_contact_below_the_ratio_limit():
    # exactly touching circles (representable): contact, with a resolution
    r = min_distance(Circle((0, 0), 1.0), Circle((3.0, 0.0), 2.0))
    assert r.overlap and r.distance == 0.0 and r.info["touching"]
    assert 0 < r.info["resolution"] <= 64 * EPS * 6
    # just apart by far more than round-off: separated, exact
    r = min_distance(Circle((0, 0), 1.0), Circle((3.0 + 2**-30, 0.0), 2.0))
    assert not r.overlap and r.distance == pytest.approx(2**-30, rel=1e-6)
    # at coordinates 1e10 a micro-gap is still resolved: the pair's own round-off is what counts
    e1, e2 = Circle((1e10, 0), 1.0), Circle((1e10 + 2 + 2 * 2**-19, 0), 1.0)
    assert (e2.center[0] - e1.center[0]) - 2 == 2 * 2**-19  # the gap is representable
    r = min_distance(e1, e2)
    assert not r.overlap and r.distance == pytest.approx(2 * 2**-19, rel=1e-9)


def test_extreme_inputs_give_no_nan_and_no_traceback():
    cases = [
        (Circle((0, 0), 1e-300), Circle((1e-300, 0), 1e300)),  # sizes 1e600 apart: nested
        (Circle((1.7e308, 0), 1.0), Circle((-1.7e308, 0), 1.0)),  # the distance overflows
        (Circle((0, 0), 5e-324), Circle((1e-323, 0), 5e-324)),  # subnormal sizes
        (Circle((0, 0), 1e-200), Circle((0.5, 0), 1.0)),  # a point-sized circle inside a unit one
        (Circle((0, 0), 1.0), Circle((0, 3.0e-241), 1.0)),  # nearly concentric
    ]
    for e1, e2 in cases:
        for call in (lambda: min_distance(e1, e2), lambda: distances([e1] * 30, [e2] * 30)[0],
                     lambda: min_distance(e1, e2, method="qp")):
            try:
                r = call()
            except ValidationError as err:
                check_rejection(e1, e2, err)
                continue
            assert not math.isnan(r.distance) and not np.isnan(r.point1).any()
    assert min_distance(*cases[1][::-1]).distance == math.inf
    assert contact_function(*cases[1]).F == math.inf
    assert min_distance(*cases[0]).overlap and relation(*cases[0]) == "inside"
    assert min_distance(*cases[3]).overlap and relation(*cases[3]) == "inside"


# ---------------------------------------------------------------------------
# hypothesis: scales 1e-150 .. 1e150, aspect ratios up to 1e6
# ---------------------------------------------------------------------------

@st.composite
def shapes(draw, max_aspect=1e6):
    size = 10 ** draw(st.floats(-1.0, 1.0))
    aspect = 10 ** draw(st.floats(0.0, math.log10(max_aspect)))
    a, b = (size, size / aspect) if draw(st.booleans()) else (size / aspect, size)
    return a, b, draw(st.floats(-math.pi, math.pi))


@st.composite
def scaled_pairs(draw):
    """A pair at scale 10^u, u in [-150, 150]: random (may overlap); placed at a signed
    gap of t x (thinnest semi-axis), t log-uniform in [1e-9, 1]; or touching to within
    a few units of round-off of its extent -- and sometimes moved far from the origin
    (up to 1e17 times its size), so that its coordinates' round-off matters."""
    scale = 10 ** draw(st.floats(-150.0, 150.0))
    (a1, b1, h1), (a2, b2, h2) = draw(shapes()), draw(shapes())
    c1 = np.array([draw(st.floats(-3, 3)), draw(st.floats(-3, 3))])
    kind = draw(st.sampled_from(["random", "gap", "overlap", "touch"]))
    if kind == "random":
        c2 = c1 + np.array([draw(st.floats(-3, 3)), draw(st.floats(-3, 3))])
        e1, e2 = Ellipse(c1, a1, b1, h1), Ellipse(c2, a2, b2, h2)
    else:
        if kind == "touch":
            gap = draw(st.floats(-8.0, 8.0)) * EPS * (max(a1, b1) + max(a2, b2) + 6)
        else:
            gap = 10 ** draw(st.floats(-9.0, 0.0)) * (1 if kind == "gap" else -1) * min(a1, b1, a2, b2)
        e1, e2 = _pair_at_gap(c1, a1, b1, h1, a2, b2, h2, draw(st.floats(-math.pi, math.pi)), gap)
    if draw(st.integers(0, 3)) == 0:
        far = 10 ** draw(st.floats(0.0, 17.0)) * np.array([1.0, draw(st.floats(-1, 1))])
        e1, e2 = e1.moved(far), e2.moved(far)
    return tuple(Ellipse(e.center * scale, e.a * scale, e.b * scale, e.heading) for e in (e1, e2))


@settings(max_examples=60, deadline=None)
@given(scaled_pairs())
def test_fast_kernel_against_the_exact_reference(pair):
    e1, e2 = pair
    check_fast(e1, e2)


@settings(max_examples=25, deadline=None)
@given(st.lists(scaled_pairs(), min_size=4, max_size=4), st.integers(0, 3))
def test_batch_signs_and_no_nan(pairs, pick):
    """The vectorised path (batches above the scalar cut-off) never gives NaN, agrees
    with the scalar path on every sign, and its answer for one pair is true."""
    reps = 10  # 40 pairs: the vectorised path
    A = EllipseArray.from_ellipses([p[0] for p in pairs] * reps)
    B = EllipseArray.from_ellipses([p[1] for p in pairs] * reps)
    try:
        b = distances(A, B)
    except ValidationError as err:
        k = int(re.search(r"pair (\d+)", str(err)).group(1)) % 4
        check_rejection(*pairs[k], err)
        return
    for arr in (b.distance, b.point1, b.point2, b.normal, b.resolution):
        assert not np.isnan(arr).any()
    for k, (e1, e2) in enumerate(pairs):
        r = min_distance(e1, e2)
        assert bool(b.overlap[k]) == bool(b.overlap[k + 4 * (reps - 1)])
        if r.overlap != bool(b.overlap[k]):
            # only at the edge of the round-off band: the path that says overlap says touching
            assert (r.info["touching"] if r.overlap else b.touching[k])
        assert abs(r.distance - b.distance[k]) <= r.info["resolution"] + b.resolution[k]
    e1, e2 = pairs[pick]
    check_claim(e1, e2, b.distance[pick], b.overlap[pick], b.touching[pick], b.resolution[pick], b.point1[pick],
                b.normal[pick])


@settings(max_examples=40, deadline=None)
@given(scaled_pairs(), st.integers(-60, 60))
def test_exact_scaling_by_powers_of_two(pair, k):
    """Lengths multiplied by 2^k (exact in floating point) scale every answer by 2^k exactly:
    the kernel normalises each pair by a power of two."""
    e1, e2 = pair
    s = 2.0**k
    f1, f2 = (Ellipse(e.center * s, e.a * s, e.b * s, e.heading) for e in (e1, e2))
    try:
        r = min_distance(e1, e2)
    except ValidationError:
        with pytest.raises(ValidationError):
            min_distance(f1, f2)
        return
    q = min_distance(f1, f2)
    assert q.overlap == r.overlap and q.info["touching"] == r.info["touching"]
    assert q.distance == r.distance * s
    assert np.array_equal(q.point1, r.point1 * s) and np.array_equal(q.info["normal"], r.info["normal"])


@settings(max_examples=15, deadline=None)
@given(scaled_pairs())
def test_contact_function_sign_against_the_reference(pair):
    e1, e2 = pair
    try:
        c = contact_function(e1, e2)
    except ValidationError as err:
        check_rejection(e1, e2, err)
        return
    R = Reference(e1, e2)
    if abs(R.F - 1) > 64 * EPS * (1 + _ratio(e1, e2) * 1e-3):
        assert (c.F > 1) == bool(R.disjoint)
    if R.F < 1e300:
        assert mp.almosteq(mp.mpf(c.F), R.F, rel_eps=1e-10, abs_eps=1e-300)


@settings(max_examples=12, deadline=None)
@given(scaled_pairs())
def test_qp_bracket_contains_the_exact_distance(pair):
    e1, e2 = pair
    try:
        q = DistanceQP().solve(e1, e2)
    except ValidationError as err:
        check_rejection(e1, e2, err)
        return
    R = Reference(e1, e2)
    d = float(R.distance)
    if not q.overlap:
        assert R.disjoint
        assert q.info["lower"] <= d * (1 + 1e-12) + 1e-300 and d <= q.info["upper"] * (1 + 1e-12) + 1e-300
    else:
        # a common point up to the solver's tolerance: the exact distance is below it
        assert d <= q.info["upper"] * (1 + 1e-12) + 1e-300


# ---------------------------------------------------------------------------
# the three paths of the kernel: compiled scalar, vectorised, interpreted
# ---------------------------------------------------------------------------

@contextlib.contextmanager
def vectorised_path():
    """Batches longer than the interpreted scalar cut-off take the vectorised path even with numba."""
    keep = _kernels.COMPILED_BELOW
    _kernels.COMPILED_BELOW = 0
    try:
        yield
    finally:
        _kernels.COMPILED_BELOW = keep


def assert_paths_agree(b, c):
    """Two answers for the same pairs: the same signs (up to touching), distances within the resolutions."""
    for arr in (b.distance, b.point1, b.point2, b.normal, b.resolution):
        assert not np.isnan(arr).any()
    differ = b.overlap != c.overlap
    # only at the edge of the round-off band: the path that says overlap says touching
    assert np.all(~differ | np.where(b.overlap, b.touching, c.touching))
    assert np.all(np.abs(b.distance - c.distance) <= b.resolution + c.resolution)


@settings(max_examples=25, deadline=None)
@given(st.lists(scaled_pairs(), min_size=4, max_size=4), st.integers(0, 3))
def test_vectorised_path_against_the_compiled_one_and_the_reference(pairs, pick):
    """The vectorised path (forced, 52 pairs) agrees with the default path of the same batch (the
    compiled scalar kernel when numba is there) on every sign, and its answer for one pair is true."""
    reps = 13  # 52 pairs: above the interpreted scalar cut-off
    assert 4 * reps > _kernels.SCALAR_BELOW
    A = EllipseArray.from_ellipses([p[0] for p in pairs] * reps)
    B = EllipseArray.from_ellipses([p[1] for p in pairs] * reps)
    try:
        with vectorised_path():
            b = distances(A, B)
    except ValidationError as err:
        k = int(re.search(r"pair (\d+)", str(err)).group(1)) % 4
        check_rejection(*pairs[k], err)
        with pytest.raises(ValidationError):
            distances(A, B)
        return
    c = distances(A, B)
    assert_paths_agree(b, c)
    e1, e2 = pairs[pick]
    check_claim(e1, e2, b.distance[pick], b.overlap[pick], b.touching[pick], b.resolution[pick], b.point1[pick],
                b.normal[pick])


def _path_test_pairs():
    """Ordinary pairs (aspect <= 30, gaps 1e-3..10 x size, some overlapping) and hard ones
    (aspect to 1e5, gaps of 1e-9 x the thinnest semi-axis, touching within round-off, scales
    1e-100..1e100), built with the test's own construction."""
    rng = np.random.default_rng(11)
    pairs = []
    for k in range(90):
        hard = k >= 60
        shape = []
        for _ in range(2):
            size = 10 ** rng.uniform(-1, 0.5)
            aspect = 10 ** rng.uniform(0, 5 if hard else math.log10(30))
            shape += [size, size / aspect] if rng.random() < 0.5 else [size / aspect, size]
            shape.append(rng.uniform(-3, 3))
        (a1, b1, h1, a2, b2, h2) = shape
        if hard:
            gap = [1e-9 * min(a1, b1, a2, b2), 4 * EPS * (max(a1, b1) + max(a2, b2) + 6),
                   -1e-6 * min(a1, b1, a2, b2)][k % 3]
        else:
            gap = (-0.5 * min(a1, b1, a2, b2) ** 2 / max(a1, b1, a2, b2) if k % 5 == 0
                   else 10 ** rng.uniform(-3, 1) * max(a1, b1, a2, b2))
        e1, e2 = _pair_at_gap(rng.uniform(-6, 6, 2), a1, b1, h1, a2, b2, h2, rng.uniform(-math.pi, math.pi), gap)
        scale = 10 ** rng.uniform(-100, 100) if hard else 1.0
        pairs.append(tuple(Ellipse(e.center * scale, e.a * scale, e.b * scale, e.heading) for e in (e1, e2)))
    return pairs + list(REPRODUCERS.values())


_CHILD = r"""
import json, sys
sys.modules["numba"] = None  # as if numba were not installed
import numpy as np
from optformation import _kernels
from optformation.geometry import EllipseArray
from optformation.separation import distances, min_distance
data = np.load(sys.argv[1])
A = EllipseArray(data["c1"], data["a1"], data["b1"], data["h1"])
B = EllipseArray(data["c2"], data["a2"], data["b2"], data["h2"])
b = distances(A, B)  # vectorised, with the interpreted scalar fallback
singles = [min_distance(A[k], B[k]) for k in range(len(A))]  # the interpreted scalar kernel
np.savez(sys.argv[2], distance=b.distance, point1=b.point1, point2=b.point2, overlap=b.overlap, normal=b.normal,
         touching=b.touching, resolution=b.resolution,
         s_distance=[r.distance for r in singles], s_point1=[r.point1 for r in singles],
         s_overlap=[r.overlap for r in singles], s_normal=[r.info["normal"] for r in singles],
         s_touching=[r.info["touching"] for r in singles], s_resolution=[r.info["resolution"] for r in singles])
print(json.dumps({"have_numba": _kernels.HAVE_NUMBA, "n": len(A)}))
"""


def test_interpreted_path_without_numba(tmp_path):
    """Without numba (blocked in a subprocess) the kernel runs interpreted -- the vectorised path
    and the scalar kernel -- and every answer agrees with this process's (compiled) answers;
    a sample of the interpreted answers is checked against the exact reference."""
    pairs = _path_test_pairs()
    A = EllipseArray.from_ellipses([p[0] for p in pairs])
    B = EllipseArray.from_ellipses([p[1] for p in pairs])
    np.savez(tmp_path / "pairs.npz", c1=A.centers, a1=A.a, b1=A.b, h1=A.headings,
             c2=B.centers, a2=B.a, b2=B.b, h2=B.headings)
    env = dict(os.environ)
    root = os.path.dirname(os.path.dirname(os.path.abspath(_kernels.__file__)))  # the tree under test
    env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path / "pairs.npz"), str(tmp_path / "out.npz")],
                         capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info == {"have_numba": False, "n": len(pairs)}
    r = np.load(tmp_path / "out.npz")

    class Answers:
        def __init__(self, prefix):
            for f in ("distance", "point1", "overlap", "normal", "touching", "resolution"):
                setattr(self, f, np.asarray(r[prefix + f]))
            self.point2 = self.point1 if prefix else np.asarray(r["point2"])

    vector, scalar = Answers(""), Answers("s_")
    compiled = distances(A, B)
    assert_paths_agree(vector, scalar)
    assert_paths_agree(vector, compiled)
    assert_paths_agree(scalar, compiled)
    # the ordinary pairs are far from the round-off band: the same signs on every path
    ordinary = np.arange(60)
    for x in (vector, scalar):
        assert np.array_equal(x.overlap[ordinary], compiled.overlap[ordinary])
        assert not x.touching[ordinary].any()
    for k in (0, 5, 17, 61, 62, 64, 75, 89, len(pairs) - 1):
        e1, e2 = pairs[k]
        for x in (vector, scalar):
            check_claim(e1, e2, float(x.distance[k]), bool(x.overlap[k]), bool(x.touching[k]),
                        float(x.resolution[k]), x.point1[k], x.normal[k])


def test_compiled_path_takes_any_array_layout():
    """Read-only, writable, strided and Fortran-ordered inputs give the same answers (one compiled signature)."""
    pairs = _path_test_pairs()[:20]
    A = EllipseArray.from_ellipses([p[0] for p in pairs])
    B = EllipseArray.from_ellipses([p[1] for p in pairs])
    ref = _kernels.distance_kernel(A.centers, A.factors, B.centers, B.factors, details=True)
    wide = np.zeros((20, 5))
    wide[:, 1:3] = A.centers
    variants = [
        (np.array(A.centers), tuple(np.array(x) for x in A.factors)),  # writable copies
        (np.asfortranarray(A.centers), A.factors),
        (wide[:, 1:3], tuple(np.repeat(x, 2)[::2] for x in A.factors)),  # strided views
        (A.centers.tolist(), tuple(x.tolist() for x in A.factors)),
    ]
    for c1, f1 in variants:
        got = _kernels.distance_kernel(c1, f1, B.centers, B.factors, details=True)
        for x, y in zip(got, ref):
            assert np.array_equal(x, y)


# ---------------------------------------------------------------------------
# Ellipse validation (item 7)
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("center", [("1", "2"), (True, 0.0), (0.0, False), (float("nan"), 0.0), (0.0, float("inf")),
                                    (1 + 2j, 0.0), np.array(["1", "2"]), np.array([True, False]), [[0.0], [1.0]], (0.0,)])
def test_ellipse_center_must_be_two_real_numbers(center):
    with pytest.raises(ValidationError) as info:
        Ellipse(center, 1.0, 1.0)
    assert info.value.field == "center"
    # as a, b and heading already do
    for field, call in (("a", lambda: Ellipse((0, 0), "1", 1.0)), ("b", lambda: Ellipse((0, 0), 1.0, True)),
                        ("heading", lambda: Ellipse((0, 0), 1.0, 1.0, "0"))):
        with pytest.raises(ValidationError) as info:
            call()
        assert info.value.field == field


def test_ellipse_array_fields_must_be_real_numbers():
    ok = EllipseArray(np.zeros((2, 2)), 1.0, 1.0)
    assert len(ok) == 2
    cases = [
        ("centers", lambda: EllipseArray([["1", "2"], [0, 0]], 1.0, 1.0)),
        ("centers", lambda: EllipseArray([[True, 0.0], [0, 0]], 1.0, 1.0)),
        ("centers", lambda: EllipseArray(np.array([[True, False]]), 1.0, 1.0)),
        ("centers", lambda: EllipseArray([[float("nan"), 0.0]], 1.0, 1.0)),
        ("a", lambda: EllipseArray(np.zeros((2, 2)), ["1", "1"], 1.0)),
        ("b", lambda: EllipseArray(np.zeros((2, 2)), 1.0, True)),
        ("headings", lambda: EllipseArray(np.zeros((2, 2)), 1.0, 1.0, [0.0, "0"])),
        ("headings", lambda: EllipseArray(np.zeros((2, 2)), 1.0, 1.0, np.array([False, True]))),
    ]
    for field, call in cases:
        with pytest.raises(ValidationError) as info:
            call()
        assert info.value.field == field, (field, info.value)
