"""The special formation NLP (Chapter 5): guarantees, reproduction of Section 5.5, API."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from optformation.errors import SolverError, ValidationError
from optformation.geometry import Circle, Ellipse, EllipseArray
from optformation.params import SpecialNLPParams, SpecialThesisParams
from optformation.problem import generate_problem, load_problem
from optformation.reconfiguration import (
    OBJECTIVES,
    expected_cost,
    special_formation,
)
from optformation.runs.special_formation import reproduce_section_5_5, run_problem
from optformation.separation import pairwise_distances

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
THESIS = PROBLEMS / "thesis"
Q = [0.15, 0.3, 0.35, 0.2]


def _exact_min_distance(agents_a, agents_b, headings, positions):
    """Independent check: smallest pairwise exact distance of the ellipses at ``positions``."""
    D = pairwise_distances(EllipseArray(positions, agents_a, agents_b, headings))
    iu = np.triu_indices(positions.shape[0], 1)
    return float(D[iu].min())


def _brute_force(P, forms, q, objective):
    total = 0.0
    n = P.shape[0]
    for qs, F in zip(q, forms):
        best = np.inf
        for perm in itertools.permutations(range(n)):
            d = np.hypot(*(P - F[list(perm)]).T)
            c = {"sum": d.sum(), "sumsq": (d * d).sum(), "makespan": d.max()}[objective]
            best = min(best, c)
        total += qs * best
    return total


# ---------------------------------------------------------------------------
# expected cost and validation
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("objective", OBJECTIVES)
def test_expected_cost_matches_brute_force(objective):
    rng = np.random.default_rng(42)
    for n in (3, 4, 5):
        forms = [rng.normal(size=(n, 2)) * 4 + rng.normal(size=2) * 6 for _ in range(3)]
        q = rng.dirichlet(np.ones(3))
        P = rng.normal(size=(n, 2)) * 5
        assert expected_cost(P, forms, q, objective) == pytest.approx(_brute_force(P, forms, q, objective), rel=1e-12)


def test_expected_cost_with_given_assignments():
    rng = np.random.default_rng(1)
    forms = [rng.normal(size=(4, 2)) for _ in range(2)]
    P = rng.normal(size=(4, 2))
    perms = [np.array([1, 0, 3, 2]), np.array([3, 2, 1, 0])]
    d = [np.hypot(*(P - F[m]).T) for F, m in zip(forms, perms)]
    assert expected_cost(P, forms, [0.25, 0.75], "sum", perms) == pytest.approx(0.25 * d[0].sum() + 0.75 * d[1].sum())
    assert expected_cost(P, forms, [0.25, 0.75], "makespan", perms) == pytest.approx(0.25 * d[0].max() + 0.75 * d[1].max())
    # the exact assignment is never worse than a given one
    assert expected_cost(P, forms, [0.25, 0.75], "sum") <= expected_cost(P, forms, [0.25, 0.75], "sum", perms) + 1e-12
    with pytest.raises(ValidationError):
        expected_cost(P, forms, [0.25, 0.75], "sum", [np.array([0, 0, 1, 2]), perms[1]])


@pytest.mark.parametrize("q", [[0.5, 0.5 + 2e-9], [0.6, 0.6], [1.2, -0.2], [1.0]])
def test_probabilities_are_validated(q):
    P = np.zeros((2, 2)) + [[0, 0], [5, 0]]
    forms = [np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([[0.0, 4.0], [3.0, 4.0]])]
    with pytest.raises(ValidationError) as exc:
        special_formation(P, forms, q)
    assert exc.value.field == "probabilities"
    with pytest.raises(ValidationError):
        expected_cost(P, forms, q)


def test_probabilities_within_tolerance_are_accepted_and_inputs_validated():
    P = np.array([[0.0, 0.0], [5.0, 0.0]])
    forms = [np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([[0.0, 4.0], [3.0, 4.0]])]
    res = special_formation(P, forms, [0.5, 0.5 + 5e-10], objective="sumsq")
    assert res.shape == "point"
    with pytest.raises(ValidationError):
        special_formation(P, forms, [0.5, 0.5], objective="energy")
    with pytest.raises(ValidationError):
        special_formation(P, forms, [0.5, 0.5], method="heuristic")
    with pytest.raises(ValidationError):
        special_formation(P, [forms[0][:1], forms[1]], [0.5, 0.5])
    with pytest.raises(ValidationError):
        special_formation([Circle((0, 0), 1), (5, 0)], forms, [0.5, 0.5])
    with pytest.raises(ValidationError):
        special_formation(P, forms, [0.5, 0.5], clearance=-1.0)


# ---------------------------------------------------------------------------
# points: the W2 barycenter
# ---------------------------------------------------------------------------

def test_points_sumsq_matches_the_free_support_barycenter():
    ot = pytest.importorskip("ot")
    rng = np.random.default_rng(5)
    for _ in range(12):
        n, k = int(rng.integers(3, 12)), int(rng.integers(2, 5))
        forms = [rng.normal(size=(n, 2)) * 3 + rng.normal(size=2) * 10 for _ in range(k)]
        q = rng.dirichlet(np.ones(k))
        P = rng.normal(size=(n, 2)) * 5
        X = ot.lp.free_support_barycenter(forms, [np.ones(n) / n] * k, P.copy(), weights=q,
                                          numItermax=1000, stopThr=1e-14)
        c_pot = expected_cost(X, forms, q, "sumsq")
        same = special_formation(P, forms, q, objective="sumsq", n_starts=1)
        assert same.expected_cost == pytest.approx(c_pot, rel=1e-6)
        multi = special_formation(P, forms, q, objective="sumsq")
        assert multi.expected_cost <= c_pot * (1 + 1e-12)
        # the barycenter is a fixed point: positions are the q-weighted means of the assigned slots
        bary = sum(qs * F[m] for qs, F, m in zip(q, forms, multi.assignments))
        assert np.allclose(multi.positions, bary, atol=1e-12)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_example_1_never_worse_than_pot_or_the_thesis(k):
    ot = pytest.importorskip("ot")
    pb = load_problem(THESIS / f"ch5-example1-F{k}.toml")
    P = pb.agents.positions
    X = ot.lp.free_support_barycenter(list(pb.formations), [np.ones(5) / 5] * 4, P.copy(),
                                      weights=pb.probabilities, numItermax=1000, stopThr=1e-14)
    res = special_formation(P, pb.formations, pb.probabilities, objective="sumsq")
    assert res.expected_cost <= expected_cost(X, pb.formations, pb.probabilities, "sumsq") * (1 + 1e-12)


# ---------------------------------------------------------------------------
# Section 5.5: never worse than the thesis, always non-overlapping
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def section_5_5():
    # without the thesis's answer as a start, so that "never worse" is not by construction
    return reproduce_section_5_5(PROBLEMS, thesis_start=False)


def test_section_5_5_table_has_every_example_and_objective(section_5_5):
    rows = section_5_5.rows
    assert len(rows) == 36
    assert {(r.example, r.located_in) for r in rows} == {(e, f"F{k}") for e in (1, 2, 3) for k in range(1, 5)}
    assert all(r.printed_cost is not None for r in rows)
    md = section_5_5.markdown
    assert md.count("\n") == 38 and "| ch5-example3-F4 | ellipse | makespan |" in md


def test_section_5_5_nlp_never_worse_and_non_overlapping(section_5_5):
    for r in section_5_5.rows:
        assert r.nlp_cost <= r.thesis_cost + 1e-9, r
        assert r.nlp_cost <= r.printed_cost + 1e-9, r
        if r.shape != "point":
            assert r.nlp_clearance >= 0.2, r


@pytest.mark.parametrize("name", ["ch5-example2-F3", "ch5-example3-F2", "ch5-example3-F4"])
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_examples_independently_verified(name, objective):
    pb = load_problem(THESIS / f"{name}.toml")
    a, b = pb.agents.semi_axes
    res = special_formation(pb.agents, pb.formations, pb.probabilities, objective=objective, seed=3)
    assert _exact_min_distance(a, b, pb.agents.headings, res.positions) >= 0.2
    assert res.expected_cost == pytest.approx(expected_cost(res.positions, pb.formations, pb.probabilities, objective))
    assert res.expected_cost == pytest.approx(res.costs[objective])
    thesis = special_formation(pb.agents, pb.formations, pb.probabilities, objective=objective, method="thesis", seed=3)
    assert res.expected_cost <= thesis.expected_cost + 1e-9
    printed = expected_cost(pb.reference.positions, pb.formations, pb.probabilities, objective)
    assert res.expected_cost <= printed + 1e-9


# ---------------------------------------------------------------------------
# non-overlap guarantee, repair loop, errors
# ---------------------------------------------------------------------------

def test_crowded_ellipses_are_separated():
    pb = generate_problem("special_formation", 20, seed=3, shape="ellipse", overlap=1.0)
    a, b = pb.agents.semi_axes
    res = special_formation(pb.agents, pb.formations, pb.probabilities, objective="sum", n_starts=1,
                            thesis_start=False, clearance=0.3)
    assert _exact_min_distance(a, b, pb.agents.headings, res.positions) >= 0.3
    thesis = special_formation(pb.agents, pb.formations, pb.probabilities, method="thesis", seed=pb.seed)
    assert res.expected_cost < thesis.expected_cost


def test_repair_loop_adds_the_pairs_the_neighbour_filter_missed():
    # three rotated copies of a grid: their barycenter is contracted, so the
    # optimum spreads the agents into pairs that were not close at the start
    g = np.stack(np.meshgrid(np.arange(6), np.arange(5)), -1).reshape(-1, 2) * 2.5
    g = g - g.mean(axis=0)

    def rot(X, a):
        c, s = np.cos(a), np.sin(a)
        return X @ np.array([[c, s], [-s, c]])

    forms = [g, rot(g, np.pi / 2), rot(g, np.pi / 4)]
    agents = [Circle(3 * p, 1.0) for p in g]
    res = special_formation(agents, forms, [1 / 3, 1 / 3, 1 / 3], objective="sumsq", n_starts=1,
                            thesis_start=False, all_pairs_max=0, neighbour_margin=0.0)
    n = g.shape[0]
    D = np.hypot(*(res.positions[:, None] - res.positions[None]).transpose(2, 0, 1)) - 2.0
    iu = np.triu_indices(n, 1)
    assert D[iu].min() >= 0.2
    assert _exact_min_distance(np.ones(n), np.ones(n), np.zeros(n), res.positions) >= 0.2
    repairs = [e for e in res.info["log"] if e[0] == "repair"]
    assert repairs and all(e[1] > 0 and e[3] > e[2] for e in repairs)  # the audit added the violated pairs


def test_no_verified_answer_raises_solver_error_with_status():
    # every agent wants the same spot; one ipopt iteration cannot separate them
    n = 6
    agents = [Circle((3.0 * i, 0.0), 1.0) for i in range(n)]
    forms = [np.column_stack([np.linspace(0, 0.5, n), np.zeros(n)]), np.column_stack([np.zeros(n), np.linspace(0, 0.5, n)])]
    with pytest.raises(SolverError) as exc:
        special_formation(agents, forms, [0.5, 0.5], objective="sumsq", n_starts=1, thesis_start=False,
                          max_iter=1, max_repairs=0)
    assert exc.value.solver == "ipopt" and exc.value.status == "Maximum_Iterations_Exceeded"


def test_free_headings_are_verified_with_the_returned_headings():
    agents = [Ellipse((0.0, 0.0), 3.0, 0.5, 0.0), Ellipse((10.0, 0.0), 3.0, 0.5, 0.0), Ellipse((20.0, 0.0), 3.0, 0.5, 0.0)]
    forms = [np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]), np.array([[0.0, 1.0], [0.5, 1.0], [1.0, 1.0]])]
    fixed = special_formation(agents, forms, [0.5, 0.5], objective="sumsq")
    free = special_formation(agents, forms, [0.5, 0.5], objective="sumsq", free_headings=True)
    assert free.headings.shape == (3,)
    assert _exact_min_distance([3.0] * 3, [0.5] * 3, free.headings, free.positions) >= 0.2
    assert _exact_min_distance([3.0] * 3, [0.5] * 3, np.zeros(3), fixed.positions) >= 0.2
    assert free.expected_cost <= fixed.expected_cost * 1.05


def test_inputs_ellipses_circles_points_and_params():
    pb = load_problem(THESIS / "ch5-example2-F1.toml")
    circles = [Circle(c, r) for c, r in zip(pb.agents.positions, pb.agents.r)]
    res = special_formation(circles, pb.formations, pb.probabilities, objective="sumsq", seed=1)
    assert res.shape == "circle" and res.positions.shape == (5, 2) and len(res.assignments) == 4
    for m in res.assignments:
        assert sorted(m.tolist()) == list(range(5))
    assert res.solve_time > 0 and res.status in ("locally_optimal", "feasible", "start")
    res2 = special_formation(EllipseArray.from_ellipses(circles), pb.formations, pb.probabilities,
                             params=SpecialNLPParams(objective="sumsq"), seed=1)
    assert np.allclose(res.positions, res2.positions)
    th = special_formation(circles, pb.formations, pb.probabilities, params=SpecialThesisParams(), seed=1)
    assert th.method == "thesis" and th.converged and th.min_clearance >= 0.2 - 1e-9


@pytest.mark.parametrize("method", ["nlp", "thesis"])
def test_determinism_with_seeds(method):
    pb = load_problem(THESIS / "ch5-example3-F3.toml")
    kw = dict(objective="sum", method=method, seed=17)
    if method == "nlp":
        kw["n_starts"] = 3
    r1 = special_formation(pb.agents, pb.formations, pb.probabilities, **kw)
    r2 = special_formation(pb.agents, pb.formations, pb.probabilities, **kw)
    assert np.array_equal(r1.positions, r2.positions)
    assert r1.expected_cost == r2.expected_cost


def test_thesis_points_are_eq_5_13_of_its_mappings():
    pb = load_problem(THESIS / "ch5-example1-F2.toml")
    th = special_formation(pb.agents.positions, pb.formations, pb.probabilities, method="thesis", seed=2)
    maps = [np.array(m) for m in th.info["thesis_mappings"]]
    assert np.allclose(th.positions, sum(q * F[m] for q, F, m in zip(pb.probabilities, pb.formations, maps)))
    assert th.expected_cost <= th.info["expected_cost_thesis_mappings"] + 1e-12  # exact reassignment


def test_thesis_non_convergence_is_reported_not_hidden():
    pb = generate_problem("special_formation", 30, seed=2, shape="circle", overlap=1.0)
    th = special_formation(pb.agents, pb.formations, pb.probabilities, method="thesis", thesis_max_iter=1)
    assert th.status == "max_iter" and not th.converged
    assert "did not converge" in th.message and th.info["overlapping_pairs"]


# ---------------------------------------------------------------------------
# runner
# ---------------------------------------------------------------------------

def test_run_problem_writes_result_and_figure(tmp_path):
    pb = load_problem(THESIS / "ch5-example3-F1.toml")
    summary = run_problem(pb, tmp_path, progress=False)
    data = json.loads((tmp_path / "result.json").read_text())
    assert (tmp_path / "special_formation.png").stat().st_size > 1000
    for key in ("positions", "headings", "assignments", "expected_cost", "min_clearance", "status", "solve_time"):
        assert key in data
    assert data["method"] == "thesis" and summary["collided"] == (data["min_clearance"] <= 0)
    assert data["reference"]["costs"]["sum"] == pytest.approx(
        expected_cost(pb.reference.positions, pb.formations, pb.probabilities, "sum"))
    pb2 = load_problem(THESIS / "ch5-example1-F1.toml", method="nlp")
    s2 = run_problem(pb2, tmp_path / "nlp", progress=False)
    assert s2["method"] == "nlp" and not s2["collided"]
    assert s2["reference"]["how"].startswith("eq. (5.13)")
