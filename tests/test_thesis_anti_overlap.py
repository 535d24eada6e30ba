"""The thesis's Chapter 5 baselines do what the text says (Algorithm 10, Theorems 3 and 4)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from optformation.errors import ValidationError
from optformation.geometry import Circle, Ellipse, EllipseArray
from optformation.problem import load_problem
from optformation.separation import pairwise_distances, relation
from optformation.thesis.anti_overlap import (
    algorithm10,
    circle_overlaps,
    ellipse_intersections,
    ellipse_pair_overlap,
    special_positions,
    theorem3,
    theorem3_move,
    theorem4,
    theorem4_move,
    two_stage_reconfiguration,
)
from optformation.thesis.mappers import Ch5RandomMapper

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems" / "thesis"
MU, EPS = 0.3, 0.2


def _random_ellipse(rng, spread=3.0):
    a = rng.uniform(0.5, 3.0)
    return Ellipse(rng.uniform(-spread, spread, 2), a, a * rng.uniform(0.2, 1.0), rng.uniform(0, 2 * np.pi))


# ---------------------------------------------------------------------------
# (5.40): intersection points
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("d", [0.3, 1.0, 1.7])
def test_intersections_of_two_unit_circles_closed_form(d):
    pts = ellipse_intersections(Circle((0, 0), 1.0), Circle((d, 0), 1.0))
    y = math.sqrt(1 - d * d / 4)
    expected = np.array([[d / 2, y], [d / 2, -y]])
    assert pts.shape == (2, 2)
    assert np.allclose(np.sort(pts, axis=0), np.sort(expected, axis=0), atol=1e-10)


def test_intersections_lie_on_both_boundaries_and_match_sign_changes():
    rng = np.random.default_rng(7)
    theta = np.linspace(0, 2 * np.pi, 20001)
    checked = 0
    for _ in range(60):
        e1, e2 = _random_ellipse(rng), _random_ellipse(rng)
        pts = ellipse_intersections(e1, e2)
        for p in pts:
            assert abs(e1.level(p) - 1) < 1e-8 and abs(e2.level(p) - 1) < 1e-8
        # independent count: sign changes of E2's level along E1's boundary
        lev = e2.level(e1.boundary_points(theta)) - 1.0
        changes = int(np.count_nonzero(np.sign(lev[1:]) != np.sign(lev[:-1])))
        if np.min(np.abs(lev)) > 1e-6:  # no tangency: crossings are sign changes
            assert pts.shape[0] == changes
            checked += 1
    assert checked > 40


def test_intersections_tangent_and_nested():
    pts = ellipse_intersections(Ellipse((0, 0), 2, 1, 0), Ellipse((3, 0), 1, 1, 0))
    assert pts.shape == (1, 2) and np.allclose(pts[0], [2, 0], atol=1e-6)
    assert ellipse_intersections(Ellipse((0, 0), 2, 1, 0), Ellipse((0, 0), 1, 0.5, 0)).shape == (0, 2)
    # crossing ellipses: four points
    assert ellipse_intersections(Ellipse((0, 0), 3, 1, 0), Ellipse((0, 0), 3, 1, np.pi / 2)).shape == (4, 2)


# ---------------------------------------------------------------------------
# (5.46)-(5.53): overlap distance of one pair
# ---------------------------------------------------------------------------

def _tangent_intercept(e: Ellipse, n: np.ndarray, m: float) -> float:
    """Intercept b of the tangent line y = m x + b of ``e`` with outward normal ``n``."""
    s = e.support_point(n)
    return float(s[1] - m * s[0])


def test_chord_distance_is_the_distance_between_the_two_closest_tangent_lines():
    rng = np.random.default_rng(3)
    done = 0
    while done < 25:
        e1, e2 = _random_ellipse(rng, 1.5), _random_ellipse(rng, 1.5)
        info = ellipse_pair_overlap(e1, e2)
        if info.kind != "chord":
            continue
        p1, p2 = info.points
        if abs(p1[0] - p2[0]) < 1e-6:
            continue
        m = (p1[1] - p2[1]) / (p1[0] - p2[0])  # (5.52)
        # the chord normal (5.53), oriented from E_j to E_l
        n = np.array([-m, 1.0]) / math.hypot(m, 1.0)
        if n @ (e2.center - e1.center) < 0:
            n = -n
        b1 = _tangent_intercept(e1, n, m)   # E_j's tangent on E_l's side
        b2 = _tangent_intercept(e2, -n, m)  # E_l's tangent on E_j's side
        assert info.distance == pytest.approx(abs(b1 - b2) / math.sqrt(m * m + 1), rel=1e-9, abs=1e-9)
        assert abs(abs(info.normal[0]) - abs(math.cos(math.atan(-1 / m)))) < 1e-9
        done += 1


def test_containing_case_uses_the_largest_semi_axis_and_the_centre_direction():
    outer, inner = Ellipse((0, 0), 5, 3, 0.2), Ellipse((1.0, 0.5), 2, 1, 1.0)
    assert relation(outer, inner) == "contains"
    info = ellipse_pair_overlap(outer, inner)
    assert info.kind == "contains"
    assert info.distance == 5.0  # (5.49)
    assert np.allclose(info.normal, np.array([1.0, 0.5]) / math.hypot(1.0, 0.5))  # (5.50)
    assert ellipse_pair_overlap(Ellipse((0, 0), 1, 1), Ellipse((5, 0), 1, 1)).kind == "disjoint"


# ---------------------------------------------------------------------------
# Theorem 3
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("pl, axis", [((1.5, 0.3), "x"), ((-1.6, 0.4), "x"), ((0.3, 1.5), "y"), ((-0.2, -1.7), "y")])
def test_theorem3_one_side_move(pl, axis):
    P = np.array([[0.0, 0.0], pl, [20.0, 20.0]])
    r = np.array([1.0, 1.0, 1.0])
    m = theorem3_move(P, r, 0, mu=MU, epsilon=EPS)
    dl = P[1] - P[0]
    dc = np.hypot(*dl)
    dt = 2.0 + EPS - dc
    cos, sin = dl / dc
    assert m.case == f"one-side-{axis}" and m.overlap_set == (1,) and m.partner == 1
    expected = np.zeros((3, 2))
    expected[0] = (-MU * dt * cos, 0.0) if axis == "x" else (0.0, -MU * dt * sin)
    assert np.allclose(m.displacement, expected, atol=1e-14)
    # the move is away from the overlapping agent
    assert (P[0] + m.displacement[0] - P[1]) @ dl < (P[0] - P[1]) @ dl


def test_theorem3_one_side_takes_the_maximal_projected_overlap():
    # both agents on the right; agent 2's projected overlap onto x is larger
    P = np.array([[0.0, 0.0], [1.9, 0.2], [1.2, -0.1], [30, 30]])
    r = np.ones(4)
    m = theorem3_move(P, r, 0, mu=MU, epsilon=EPS)
    dl = P[1:3] - P[0]
    dc = np.hypot(*dl.T)
    px = (2.0 + EPS - dc) * dl[:, 0] / dc
    assert m.case == "one-side-x" and m.partner == 1 + int(np.argmax(px))
    assert m.displacement[0, 0] == pytest.approx(-MU * px.max())


def test_theorem3_surrounding_moves_the_others_radially():
    P = np.array([[0.0, 0.0], [1.5, 1.0], [-1.2, -1.4], [-1.5, 0.9]])
    r = np.array([1.0, 1.0, 0.8, 0.9])
    m = theorem3_move(P, r, 0, mu=MU, epsilon=EPS)
    assert m.case == "surrounding" and set(m.overlap_set) == {1, 2, 3}
    assert np.all(m.displacement[0] == 0)
    Q = P + m.displacement
    for l in (1, 2, 3):
        # (5.37): moved along p_l - p_j by d^f - d^c, so d^c becomes d^f
        assert np.hypot(*(Q[l] - Q[0])) == pytest.approx(r[0] + r[l] + EPS, rel=1e-12)
        u = (P[l] - P[0]) / np.hypot(*(P[l] - P[0]))
        v = m.displacement[l] / np.hypot(*m.displacement[l])
        assert np.allclose(u, v)


def test_theorem3_no_overlap_no_move_and_validation():
    P = np.array([[0.0, 0.0], [5.0, 0.0]])
    m = theorem3_move(P, [1.0, 1.0], 0, mu=MU, epsilon=EPS)
    assert m.case == "none" and np.all(m.displacement == 0)
    with pytest.raises(ValidationError):
        theorem3_move(P, [1.0, 1.0], 0, mu=1.5, epsilon=EPS)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_theorem3_loop_on_example_2_reaches_the_reference_distances(k):
    pb = load_problem(PROBLEMS / f"ch5-example2-F{k}.toml")
    st1 = algorithm10(pb.agents.positions, pb.formations, pb.probabilities, seed=0)
    res = theorem3(st1.positions, pb.agents.r, mu=MU, epsilon=EPS, max_iter=1000)
    assert res.converged and res.status == "converged" and not res.overlapping_pairs
    D = np.hypot(*(res.positions[:, None] - res.positions[None]).transpose(2, 0, 1))
    ref = pb.agents.r[:, None] + pb.agents.r[None] + EPS
    iu = np.triu_indices(5, 1)
    assert np.all(D[iu] >= ref[iu] - 1e-9)
    assert res.history[-1] == 0


def _crowded(n=30, seed=1, r=1.0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2, 2, (n, 2)), np.full(n, r)


def test_theorem3_non_convergence_is_reported():
    P, r = _crowded()
    res = theorem3(P, r, mu=MU, epsilon=EPS, max_iter=2)
    assert not res.converged and res.status == "max_iter" and res.iterations == 2
    assert "did not converge" in res.message
    assert list(res.overlapping_pairs) == circle_overlaps(res.positions, r, EPS, 1e-9)
    assert len(res.overlapping_pairs) > 0


# ---------------------------------------------------------------------------
# Theorem 4
# ---------------------------------------------------------------------------

def test_theorem4_one_side_move_length_and_direction():
    E = EllipseArray(np.array([[0.0, 0.0], [2.5, 0.4], [40.0, 0.0]]), [2.0, 1.5, 1.0], [1.0, 0.7, 1.0], [0.1, 0.5, 0.0])
    m = theorem4_move(E, 0, mu=MU, epsilon=EPS)
    info = ellipse_pair_overlap(E[0], E[1])
    assert m.case in ("one-side-x", "one-side-y") and m.overlap_set == (1,)
    if m.case == "one-side-x":
        length = MU * info.distance * abs(info.normal[0]) + EPS   # (5.45), (5.55)
        expected = np.array([-length, 0.0])                       # all on the right: e = [-1, 0]
    else:
        length = MU * info.distance * abs(info.normal[1]) + EPS   # (5.54), (5.55)
        expected = np.array([0.0, -length])
    assert np.allclose(m.displacement[0], expected, atol=1e-12)
    assert np.all(m.displacement[1:] == 0)


def test_theorem4_left_side_moves_right():
    E = EllipseArray(np.array([[0.0, 0.0], [-2.4, 0.3]]), [2.0, 1.5], [1.0, 0.7], [0.0, 0.3])
    m = theorem4_move(E, 0, mu=MU, epsilon=EPS)
    assert m.case == "one-side-x" and m.displacement[0, 0] > EPS - 1e-12 and m.displacement[0, 1] == 0


def test_theorem4_surrounding_moves_the_others_by_d_plus_epsilon():
    E = EllipseArray(np.array([[0.0, 0.0], [1.8, 1.0], [-1.8, -1.0]]), [2.0, 1.5, 1.5], [1.2, 0.8, 0.8], [0.0, 0.4, -0.3])
    m = theorem4_move(E, 0, mu=MU, epsilon=EPS)
    assert m.case == "surrounding" and m.overlap_set == (1, 2)
    assert np.all(m.displacement[0] == 0)
    for l in (1, 2):
        info = ellipse_pair_overlap(E[0], E[l])
        assert np.allclose(m.displacement[l], (info.distance + EPS) * info.normal)   # (5.61)
        assert m.displacement[l] @ (E.centers[l] - E.centers[0]) > 0


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_theorem4_loop_on_example_3_ends_without_overlap(k):
    pb = load_problem(PROBLEMS / f"ch5-example3-F{k}.toml")
    a, b = pb.agents.semi_axes
    st1 = algorithm10(pb.agents.positions, pb.formations, pb.probabilities, seed=0)
    res = theorem4(st1.positions, a, b, pb.agents.headings, mu=MU, epsilon=EPS, max_iter=1000)
    D = pairwise_distances(EllipseArray(res.positions, a, b, pb.agents.headings))
    iu = np.triu_indices(5, 1)
    assert res.converged == bool(np.all(D[iu] > 0))
    assert res.converged


def test_theorem4_non_convergence_is_reported():
    P, _ = _crowded(25, seed=4)
    n = P.shape[0]
    res = theorem4(P, np.full(n, 1.5), np.full(n, 0.6), np.linspace(0, 3, n), mu=MU, epsilon=EPS, max_iter=1)
    assert not res.converged and res.status == "max_iter"
    assert "did not converge" in res.message and res.overlapping_pairs
    E = EllipseArray(res.positions, np.full(n, 1.5), np.full(n, 0.6), np.linspace(0, 3, n))
    D = pairwise_distances(E)
    for i, j in res.overlapping_pairs:
        assert D[i, j] == 0.0


# ---------------------------------------------------------------------------
# Algorithm 10
# ---------------------------------------------------------------------------

def test_algorithm10_is_eq_5_13_of_the_random_mappings_and_deterministic():
    pb = load_problem(PROBLEMS / "ch5-example1-F1.toml")
    P = pb.agents.positions
    r1 = algorithm10(P, pb.formations, pb.probabilities, kappa=10, eta=5, seed=11)
    r2 = algorithm10(P, pb.formations, pb.probabilities, kappa=10, eta=5, seed=11)
    assert np.array_equal(r1.positions, r2.positions)
    assert all(np.array_equal(a, b) for a, b in zip(r1.mappings, r2.mappings))
    expected = sum(q * F[m] for q, F, m in zip(pb.probabilities, pb.formations, r1.mappings))
    assert np.allclose(r1.positions, expected, atol=1e-14)
    for F, m, c in zip(pb.formations, r1.mappings, r1.costs):
        assert sorted(m.tolist()) == list(range(5))
        assert c == pytest.approx(np.hypot(*(F[m] - P).T).sum())
    # the random mapping of Section 5.2 with the same stream gives the same mappings
    rng = np.random.default_rng(11)
    for F, m in zip(pb.formations, r1.mappings):
        res = Ch5RandomMapper(eta=5, kappa=10).solve(P, F, patience=1000, max_rounds=1000, initial=np.arange(5), seed=rng)
        assert np.array_equal(res.permutation, m)


def test_special_positions_uses_the_printed_mappings():
    pb = load_problem(PROBLEMS / "ch5-example1-F1.toml")
    X = special_positions(pb.formations, pb.probabilities, pb.reference.mappings)
    manual = np.zeros((5, 2))
    for q, F, m in zip(pb.probabilities, pb.formations, pb.reference.mappings):
        for j in range(5):
            manual[j] += q * F[m[j]]
    assert np.allclose(X, manual)


def test_two_stage_is_deterministic_in_the_seed_and_validates():
    pb = load_problem(PROBLEMS / "ch5-example3-F2.toml")
    a, b = pb.agents.semi_axes
    kw = dict(shape="ellipse", a=a, b=b, headings=pb.agents.headings, seed=5)
    r1 = two_stage_reconfiguration(pb.agents.positions, pb.formations, pb.probabilities, **kw)
    r2 = two_stage_reconfiguration(pb.agents.positions, pb.formations, pb.probabilities, **kw)
    assert np.array_equal(r1.positions, r2.positions) and r1.theorem == "theorem4"
    with pytest.raises(ValidationError):
        two_stage_reconfiguration(pb.agents.positions, pb.formations, [0.5, 0.5, 0.1, 0.1], shape="point")
    with pytest.raises(ValidationError):
        two_stage_reconfiguration(pb.agents.positions, pb.formations, pb.probabilities, shape="square")


# ---------------------------------------------------------------------------
# the registered special-formation solver (issues 10, 11, 14)
# ---------------------------------------------------------------------------

def test_special_formation_thesis_is_the_two_stage_heuristic_evaluated_exactly():
    from optformation.params import SpecialThesisParams
    from optformation.reconfiguration import expected_cost, special_formation
    from optformation.thesis.anti_overlap import special_formation_thesis

    pb = load_problem(PROBLEMS / "ch5-example3-F4.toml")
    res = special_formation_thesis(pb.agents, pb.formations, pb.probabilities, seed=3)
    same = special_formation(pb.agents, pb.formations, pb.probabilities, method="thesis", seed=3)
    assert np.array_equal(res.positions, same.positions) and res.expected_cost == same.expected_cost
    # the chain it wraps, with the seed's first child stream
    a, b = pb.agents.semi_axes
    ts = two_stage_reconfiguration(pb.agents.positions, pb.formations, pb.probabilities, shape="ellipse", a=a, b=b,
                                   headings=pb.agents.headings, seed=np.random.default_rng(3).spawn(2)[0])
    assert np.array_equal(ts.positions, res.positions)
    assert res.expected_cost == pytest.approx(expected_cost(res.positions, pb.formations, pb.probabilities,
                                                            objective="sum"), rel=1e-15)
    D = pairwise_distances(EllipseArray(res.positions, a, b, pb.agents.headings))
    mc = float(D[np.triu_indices(5, 1)].min())
    assert res.min_clearance == pytest.approx(mc, rel=1e-12)
    assert res.d_safe == SpecialThesisParams().epsilon and res.clearance_met == (mc >= res.d_safe)
    assert bool(res.warnings) == (not res.clearance_met)
    # d_safe only changes the verdict, never the answer
    loose = special_formation_thesis(pb.agents, pb.formations, pb.probabilities, seed=3, d_safe=0.0)
    assert np.array_equal(loose.positions, res.positions) and loose.clearance_met and not loose.warnings


def test_theorem4_parameters_are_validated_at_the_boundary():
    with pytest.raises(ValidationError) as exc:
        algorithm10(np.zeros((3, 2)) + [[0, 0], [1, 0], [2, 0]], [np.array([[0.0, 0], [1, 0], [2, 0]])], [1.0],
                    eta=1e20)
    assert exc.value.field == "eta"
    with pytest.raises(ValidationError) as exc:
        theorem3(np.array([[0.0, 0.0], [1.0, 0.0]]), [1.0, 1.0], max_iter=10**8)
    assert exc.value.field == "max_iter" and "10000000" in str(exc.value)
