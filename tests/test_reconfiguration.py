"""The special formation NLP (Chapter 5): guarantees, reproduction of Section 5.5, API."""

from __future__ import annotations

import itertools
import math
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
            c = {"sum": d.sum(), "sumsq": (d * d).sum(), "bottleneck": d.max()}[objective]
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
        assert expected_cost(P, forms, q, objective=objective) == pytest.approx(_brute_force(P, forms, q, objective),
                                                                   rel=1e-12)


def test_expected_cost_with_given_assignments():
    rng = np.random.default_rng(1)
    forms = [rng.normal(size=(4, 2)) for _ in range(2)]
    P = rng.normal(size=(4, 2))
    perms = [np.array([1, 0, 3, 2]), np.array([3, 2, 1, 0])]
    d = [np.hypot(*(P - F[m]).T) for F, m in zip(forms, perms)]
    q = [0.25, 0.75]
    assert expected_cost(P, forms, q, objective="sum", assignments=perms) == pytest.approx(
        0.25 * d[0].sum() + 0.75 * d[1].sum())
    assert expected_cost(P, forms, q, objective="bottleneck", assignments=perms) == pytest.approx(
        0.25 * d[0].max() + 0.75 * d[1].max())
    # the exact assignment is never worse than a given one
    assert expected_cost(P, forms, q, objective="sum") <= expected_cost(P, forms, q, objective="sum",
                                                                         assignments=perms) + 1e-12
    with pytest.raises(ValidationError):
        expected_cost(P, forms, q, objective="sum", assignments=[np.array([0, 0, 1, 2]), perms[1]])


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
    with pytest.raises(ValidationError) as exc:
        special_formation(P, forms, [0.5, 0.5], d_safe=-1.0)
    assert exc.value.field == "d_safe"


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
        c_pot = expected_cost(X, forms, q, objective="sumsq")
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
    assert res.expected_cost <= expected_cost(X, pb.formations, pb.probabilities, objective="sumsq") * (1 + 1e-12)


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
    assert md.count("\n") == 38 and "| ch5-example3-F4 | ellipse | bottleneck |" in md


def test_section_5_5_nlp_never_worse_and_non_overlapping(section_5_5):
    for r in section_5_5.rows:
        assert r.nlp_cost <= r.thesis_cost + 1e-9, r
        assert r.nlp_cost <= r.printed_cost + 1e-9, r
        if r.shape != "point":
            assert r.nlp_min_clearance >= 0.2, r


@pytest.mark.parametrize("name", ["ch5-example2-F3", "ch5-example3-F2", "ch5-example3-F4"])
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_examples_independently_verified(name, objective):
    pb = load_problem(THESIS / f"{name}.toml")
    a, b = pb.agents.semi_axes
    res = special_formation(pb.agents, pb.formations, pb.probabilities, objective=objective, seed=3)
    assert _exact_min_distance(a, b, pb.agents.headings, res.positions) >= 0.2
    assert res.expected_cost == pytest.approx(expected_cost(res.positions, pb.formations, pb.probabilities,
                                                            objective=objective))
    assert res.expected_cost == pytest.approx(res.costs[objective])
    thesis = special_formation(pb.agents, pb.formations, pb.probabilities, objective=objective, method="thesis", seed=3)
    assert res.expected_cost <= thesis.expected_cost + 1e-9
    printed = expected_cost(pb.reference.positions, pb.formations, pb.probabilities, objective=objective)
    assert res.expected_cost <= printed + 1e-9


# ---------------------------------------------------------------------------
# non-overlap guarantee, repair loop, errors
# ---------------------------------------------------------------------------

def test_crowded_ellipses_are_separated():
    pb = generate_problem("special_formation", 20, seed=3, shape="ellipse", overlap=1.0)
    a, b = pb.agents.semi_axes
    res = special_formation(pb.agents, pb.formations, pb.probabilities, objective="sum", n_starts=1,
                            thesis_start=False, d_safe=0.3)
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
                          ipopt_max_iter=1, max_repairs=0)
    assert exc.value.solver == "ipopt" and exc.value.status == "Maximum_Iterations_Exceeded"
    assert "ipopt_max_iter=1" in str(exc.value)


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
    th = special_formation(pb.agents, pb.formations, pb.probabilities, method="thesis", max_iter=1)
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
        expected_cost(pb.reference.positions, pb.formations, pb.probabilities, objective="sum"))
    pb2 = load_problem(THESIS / "ch5-example1-F1.toml", method="nlp")
    s2 = run_problem(pb2, tmp_path / "nlp", progress=False)
    assert s2["method"] == "nlp" and not s2["collided"]
    assert s2["reference"]["how"].startswith("eq. (5.13)")


# ---------------------------------------------------------------------------
# the API: keyword-only options, params, vocabulary, registry (issue 10)
# ---------------------------------------------------------------------------

def _two_circles():
    """Two unit circles that both want the origin's neighbourhood: d_safe binds."""
    return [Circle((-5.0, 0.0), 1.0), Circle((5.0, 0.0), 1.0)], [np.array([[-0.5, 0.0], [0.5, 0.0]])], [1.0]


FAST = dict(n_starts=1, thesis_start=False)


def test_two_circles_sumsq_closed_form():
    # by symmetry the optimum puts the centres at +-(1 + d/2) on the x axis: cost 2 (0.5 + d/2)^2
    agents, F, q = _two_circles()
    for d in (0.2, 1.0):
        res = special_formation(agents, F, q, objective="sumsq", d_safe=d, **FAST)
        assert res.d_safe == d and res.clearance_met and not res.collided
        assert res.min_clearance >= d
        assert res.expected_cost == pytest.approx(2 * (0.5 + d / 2) ** 2, rel=1e-5)
        assert np.hypot(*(res.positions[0] - res.positions[1])) - 2.0 == pytest.approx(res.min_clearance, abs=1e-12)


def test_params_and_a_keyword_together_is_an_error():
    agents, F, q = _two_circles()
    p = SpecialNLPParams(objective="sumsq", n_starts=1, thesis_start=False)
    base = special_formation(agents, F, q, params=p)
    assert base.objective == "sumsq" and base.method == "nlp"
    for kw in (dict(d_safe=0.3), dict(objective="sum"), dict(n_starts=2), dict(clearance=0.3)):
        with pytest.raises(ValidationError, match="together with params") as exc:
            special_formation(agents, F, q, params=p, **kw)
        assert exc.value.field == next(iter(kw))
    with pytest.raises(ValidationError) as exc:
        special_formation(agents, F, q, method="nlp", params=SpecialThesisParams())
    assert exc.value.field == "params"
    # the method follows params when not given
    th = special_formation(agents, F, q, params=SpecialThesisParams(mu=0.5))
    assert th.method == "thesis"


def test_unknown_options_are_named_with_a_suggestion():
    agents, F, q = _two_circles()
    with pytest.raises(ValidationError, match="did you mean 'n_starts'") as exc:
        special_formation(agents, F, q, n_start=2)
    assert exc.value.field == "n_start"
    with pytest.raises(ValidationError, match="one of method 'thesis'") as exc:
        special_formation(agents, F, q, method="nlp", kappa=3)
    assert exc.value.field == "kappa"
    with pytest.raises(ValidationError, match="one of method 'nlp'") as exc:
        special_formation(agents, F, q, method="thesis", ipopt_max_iter=3)
    assert exc.value.field == "ipopt_max_iter"
    with pytest.raises(ValidationError) as exc:
        special_formation(agents, F, q, method="nlpp")
    assert exc.value.field == "method" and "did you mean 'nlp'" in str(exc.value)
    with pytest.raises(ValidationError, match="deprecated name of 'd_safe'"):
        special_formation(agents, F, q, d_safe=0.2, clearance=0.2)


def test_deprecated_names_warn_and_give_the_same_answer():
    agents, F, q = _two_circles()
    new = special_formation(agents, F, q, objective="bottleneck", d_safe=0.3, ipopt_max_iter=200, **FAST)
    with pytest.warns(DeprecationWarning, match="'clearance' is deprecated"):
        old = special_formation(agents, F, q, objective="bottleneck", clearance=0.3, ipopt_max_iter=200, **FAST)
    assert np.array_equal(old.positions, new.positions) and old.d_safe == 0.3
    with pytest.warns(DeprecationWarning, match="'makespan' is deprecated"):
        old = special_formation(agents, F, q, objective="makespan", d_safe=0.3, ipopt_max_iter=200, **FAST)
    assert old.objective == "bottleneck" and np.array_equal(old.positions, new.positions)
    with pytest.warns(DeprecationWarning, match="'max_iter' is deprecated"):
        old = special_formation(agents, F, q, objective="bottleneck", d_safe=0.3, max_iter=200, **FAST)
    assert np.array_equal(old.positions, new.positions)
    with pytest.warns(DeprecationWarning, match="by keyword"):  # objective, method, clearance, seed by position
        old = special_formation(agents, F, q, "bottleneck", "nlp", 0.3, 0, ipopt_max_iter=200, **FAST)
    assert np.array_equal(old.positions, new.positions)
    # old names on the result read the new fields
    with pytest.warns(DeprecationWarning):
        assert new.overlapping is new.collided is False
    with pytest.warns(DeprecationWarning):
        assert new.clearance == new.d_safe == 0.3
    with pytest.warns(DeprecationWarning):
        assert new.costs["makespan"] == new.costs["bottleneck"] == new.expected_cost
    d = new.to_dict()
    assert "clearance" not in d and "makespan" not in d["costs"]  # only the new words are written
    with pytest.warns(DeprecationWarning):
        assert d["clearance"] == d["d_safe"]
    with pytest.warns(DeprecationWarning):
        assert expected_cost(new.positions, F, q, "makespan") == new.expected_cost
    # the thesis's old keyword
    pb = generate_problem("special_formation", 30, seed=2, shape="circle", overlap=1.0)
    with pytest.warns(DeprecationWarning, match="'thesis_max_iter' is deprecated"):
        t_old = special_formation(pb.agents, pb.formations, pb.probabilities, method="thesis", thesis_max_iter=1)
    t_new = special_formation(pb.agents, pb.formations, pb.probabilities, method="thesis", max_iter=1)
    assert np.array_equal(t_old.positions, t_new.positions)


def test_defaults_come_from_the_parameter_dataclasses():
    import inspect

    from optformation.thesis import anti_overlap, mappers

    agents, F, q = _two_circles()
    nlp, th = SpecialNLPParams(), SpecialThesisParams()
    assert special_formation(agents, F, q, objective="sumsq", **FAST).d_safe == nlp.d_safe
    assert special_formation(agents, F, q, method="thesis").d_safe == th.epsilon
    wanted = {"kappa": th.kappa, "eta": th.eta, "mu": th.mu, "epsilon": th.epsilon, "max_iter": th.max_iter}
    for fn in (anti_overlap.algorithm10, anti_overlap.theorem3, anti_overlap.theorem3_move, anti_overlap.theorem4,
               anti_overlap.theorem4_move, anti_overlap.two_stage_reconfiguration):
        for name, par in inspect.signature(fn).parameters.items():
            if name in wanted:
                assert par.default == wanted[name], (fn.__name__, name)
    ch5 = inspect.signature(mappers.Ch5RandomMapper).parameters
    assert (ch5["eta"].default, ch5["kappa"].default) == (th.eta, th.kappa)


def test_registry_dispatch_with_one_signature(monkeypatch):
    from optformation import registry
    from optformation.reconfiguration import special_formation_nlp
    from optformation.thesis.anti_overlap import special_formation_thesis

    assert registry.get("special_formation", "nlp") is special_formation_nlp
    assert registry.get("special_formation", "thesis") is special_formation_thesis
    calls = []

    def spy(agents, formations, probabilities, *, objective=None, d_safe=None, seed=0, params=None, **options):
        calls.append(dict(objective=objective, d_safe=d_safe, seed=seed, params=params, **options))
        return special_formation_thesis(agents, formations, probabilities, objective=objective, d_safe=d_safe,
                                        seed=seed, params=params, **options)

    monkeypatch.setitem(registry._CACHE, ("special_formation", "thesis", registry.target("special_formation", "thesis")),
                        spy)
    agents, F, q = _two_circles()
    th = special_formation(agents, F, q, method="thesis", objective="sumsq", seed=4, mu=0.4)
    assert calls == [dict(objective="sumsq", d_safe=None, seed=4, params=None, mu=0.4)] and th.method == "thesis"
    # the NLP's thesis start reaches the thesis solver through the registry too, with the same seed
    calls.clear()
    res = special_formation(agents, F, q, objective="sumsq", seed=4, n_starts=1, thesis_start=True)
    assert len(calls) == 1 and calls[0]["seed"] == 4 and "thesis" in res.info["starts"]
    same = special_formation(agents, F, q, method="thesis", objective="sumsq", seed=4)
    assert res.info["thesis_cost"] == same.expected_cost


def test_no_core_module_of_the_special_formation_imports_the_thesis():
    """Core modules reach the thesis's baselines only by name (registry.py), function-level imports included."""
    import ast

    import optformation

    pkg = Path(optformation.__file__).parent
    for rel in ("reconfiguration.py", "runs/special_formation.py", "commands/demo.py"):
        path = pkg / rel
        tree = ast.parse(path.read_text(encoding="utf-8"))
        package = "optformation." + ".".join(Path(rel).with_suffix("").parts[:-1])
        package = package.rstrip(".")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = package.split(".")
                if node.level:
                    base = base[: len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module
                mods = [mod] + [f"{mod}.{a.name}" for a in node.names]
            else:
                continue
            for m in mods:
                assert not (m == "optformation.thesis" or m.startswith("optformation.thesis.")), (rel, node.lineno, m)


def test_doctest_examples_run():
    import doctest

    import optformation.reconfiguration as rec
    from optformation.thesis import anti_overlap, mappers

    for mod in (rec, anti_overlap, mappers):
        failed, tried = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
        assert failed == 0 and (tried > 0 or mod is anti_overlap), mod.__name__


# ---------------------------------------------------------------------------
# bounded solvers, no hang, no false collision (issue 11)
# ---------------------------------------------------------------------------

def _three_ellipses():
    """The reproducer of the hang: three 2x1 ellipses, two formations of three slots."""
    agents = [Ellipse((0.0, 0.0), 2.0, 1.0), Ellipse((6.0, 0.0), 2.0, 1.0), Ellipse((12.0, 0.0), 2.0, 1.0)]
    F = [np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]]), np.array([[0.0, 5.0], [5.0, 5.0], [10.0, 5.0]])]
    return agents, F, [0.4, 0.6]


@pytest.mark.parametrize("gap", [1e300, 1e160, 1e30])
def test_a_gap_beyond_the_scene_is_refused_before_any_solve(gap):
    agents, F, q = _three_ellipses()
    with pytest.raises(ValidationError, match="times the extent of the scene") as exc:
        special_formation(agents, F, q, d_safe=gap)
    assert exc.value.field == "d_safe" and exc.value.value == gap
    with pytest.warns(DeprecationWarning), pytest.raises(ValidationError) as exc:
        special_formation(agents, F, q, clearance=gap)
    assert exc.value.field == "clearance"  # the name the caller wrote
    with pytest.raises(ValidationError) as exc:
        special_formation(agents, F, q, method="thesis", epsilon=gap)
    assert exc.value.field == "epsilon"


def test_the_scene_bound_is_the_documented_one():
    from optformation.params import D_SAFE_SCENE_RATIO
    from optformation.reconfiguration import agent_shapes, check_scene

    agents, F, q = _three_ellipses()
    # independent: bounding box of all points (x 0..12, y 0..5) plus twice the largest semi-axis
    L = math.hypot(12.0, 5.0) + 2 * 2.0
    shapes = agent_shapes(agents)
    assert check_scene(shapes, F, D_SAFE_SCENE_RATIO * L) == pytest.approx(L, rel=1e-15)
    with pytest.raises(ValidationError):
        check_scene(shapes, F, math.nextafter(D_SAFE_SCENE_RATIO * L * (1 + 1e-12), math.inf))
    # point agents have no pair to keep apart
    assert math.isnan(check_scene(agent_shapes(np.array([[0.0, 0.0], [1.0, 0.0]])), F, 1e300))


def test_ipopt_limits_are_options_with_a_clear_status():
    n = 6
    agents = [Circle((3.0 * i, 0.0), 1.0) for i in range(n)]
    forms = [np.column_stack([np.linspace(0, 0.5, n), np.zeros(n)]), np.column_stack([np.zeros(n), np.linspace(0, 0.5, n)])]
    with pytest.raises(SolverError) as exc:
        special_formation(agents, forms, [0.5, 0.5], objective="sumsq", ipopt_max_wall_time=1e-9, max_repairs=0,
                          **FAST)
    assert exc.value.status == "Maximum_WallTime_Exceeded" and "ipopt_max_wall_time" in str(exc.value)
    for key in ("ipopt_max_iter", "max_iter"):
        with pytest.warns(DeprecationWarning) if key == "max_iter" else _no_warning(), \
                pytest.raises(ValidationError, match="<= 2147483647") as exc:
            special_formation(agents, forms, [0.5, 0.5], **{key: 10**12})
        assert exc.value.field == key
    for bad in (dict(ipopt_max_wall_time=0.0), dict(ipopt_max_iter=0), dict(n_starts=10**6), dict(smoothing=2.0)):
        with pytest.raises(ValidationError) as exc:
            special_formation(agents, forms, [0.5, 0.5], **bad)
        assert exc.value.field == next(iter(bad))


class _no_warning:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_tiny_circles_collided_agrees_with_the_exact_distance_and_the_message():
    pb = load_problem(THESIS / "ch5-example2-F1.toml", overrides=["agents.r=1e-300"])
    assert pb.agents.shape == "circle"
    th = special_formation(pb.agents, pb.formations, pb.probabilities, params=pb.method, seed=pb.seed)
    P, r = th.positions, np.asarray(pb.agents.r, dtype=float)
    # independent: centre distances minus the radii (the circles' exact distance)
    exact = min(max(math.hypot(*(P[i] - P[j])) - r[i] - r[j], 0.0) for i, j in itertools.combinations(range(5), 2))
    assert th.min_clearance == pytest.approx(exact, rel=1e-15)
    assert th.collided == (exact <= 0.0) and not th.collided
    assert "no overlap" in th.message and th.clearance_met == (exact >= 0.2 - 1e-9)
    nlp = special_formation(pb.agents, pb.formations, pb.probabilities, objective="sumsq", seed=0, **FAST)
    assert not nlp.collided and nlp.min_clearance >= 0.2


def test_min_clearance_of_circles_is_the_closed_form_and_agrees_with_the_kernel():
    from optformation.reconfiguration import min_clearance

    rng = np.random.default_rng(8)
    for _ in range(20):
        n = int(rng.integers(2, 30))
        P = rng.uniform(-20, 20, size=(n, 2))
        r = rng.uniform(0.1, 2.0, size=n)
        circles = [Circle(p, float(rr)) for p, rr in zip(P, r)]
        D = np.hypot(*(P[:, None] - P[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
        want = max(float(D[np.triu_indices(n, 1)].min()), 0.0)
        assert min_clearance(circles) == pytest.approx(want, rel=1e-12, abs=1e-12)
        kernel = pairwise_distances(EllipseArray(P, r, r, np.zeros(n)))[np.triu_indices(n, 1)].min()
        assert min_clearance(circles) == pytest.approx(kernel, rel=1e-9, abs=1e-9)


def test_command_line_refuses_meaningless_values_in_one_line(tmp_path, capsys):
    from optformation.cli import main

    f = str(THESIS / "ch5-example2-F1.toml")
    cases = [
        (["--set", "method.eta=1e20"], "method.eta"),
        (["--method", "nlp", "--set", "method.ipopt_max_iter=1000000000000"], "method.ipopt_max_iter"),
        (["--method", "nlp", "--set", "method.d_safe=1e300"], "method.d_safe"),
        (["--set", "method.epsilon=1e300"], "method.epsilon"),
    ]
    for k, (args, key) in enumerate(cases):
        assert main(["run", f, "--quiet", "--out", str(tmp_path / f"o{k}")] + args) == 2, args
        err = capsys.readouterr().err
        assert key in err and "Traceback" not in err and len(err.strip().splitlines()) <= 3, err


# ---------------------------------------------------------------------------
# run semantics (issue 14): names that do not collide, an honest thesis summary
# ---------------------------------------------------------------------------

def test_nlp_and_thesis_parameters_share_only_names_of_the_same_meaning():
    import dataclasses

    nlp = {f.name for f in dataclasses.fields(SpecialNLPParams)}
    thesis = {f.name for f in dataclasses.fields(SpecialThesisParams)}
    assert nlp & thesis == {"objective", "d_safe"}
    assert "max_iter" in thesis and "max_iter" not in nlp and "ipopt_max_iter" in nlp
    # a Chapter 5 file switched to the NLP does not hand the thesis's loop cap (1000) to ipopt
    pb = load_problem(THESIS / "ch5-example2-F1.toml", method="nlp")
    assert isinstance(pb.method, SpecialNLPParams) and pb.method.ipopt_max_iter == SpecialNLPParams().ipopt_max_iter


def test_thesis_summary_flags_a_clearance_it_missed(tmp_path):
    pb = load_problem(THESIS / "ch5-example3-F2.toml")
    summary = run_problem(pb, tmp_path, progress=False)
    data = json.loads((tmp_path / "result.json").read_text())
    a, b = pb.agents.semi_axes
    exact = _exact_min_distance(a, b, pb.agents.headings, np.array(data["positions"]))
    assert exact == pytest.approx(data["min_clearance"], rel=1e-9)
    assert data["d_safe"] == 0.2 and data["clearance_met"] is (exact >= 0.2)
    assert not data["clearance_met"] and summary["clearance_met"] is False  # Theorem 4 keeps no gap
    assert any("does not guarantee the clearance" in w and f"{exact:.3g} < 0.2" in w for w in data["warnings"])
    assert data["collided"] is (exact <= 0) is False
    # circles: Theorem 3 keeps epsilon (up to its stopping tolerance); the NLP always keeps d_safe
    c = special_formation(*_load("ch5-example2-F3"), method="thesis")
    assert c.clearance_met and c.min_clearance >= 0.2 - 1e-9 and not c.warnings
    n = special_formation(pb.agents, pb.formations, pb.probabilities, seed=pb.seed)
    assert n.clearance_met and n.min_clearance >= 0.2 and not n.warnings


def _load(name):
    pb = load_problem(THESIS / f"{name}.toml")
    return pb.agents, pb.formations, pb.probabilities


@pytest.mark.parametrize("m", [-40, 40])
def test_the_nlp_answer_scales_with_the_scene(m):
    """Scaling the scene by 2^m scales the answer by 2^m, bit for bit (the NLP is solved in the scene's units)."""
    agents, F, q = _three_ellipses()
    unit = special_formation(agents, F, q, d_safe=0.2, seed=1, **FAST)
    s = math.ldexp(1.0, m)
    scaled = special_formation([Ellipse(e.center * s, e.a * s, e.b * s, e.heading) for e in agents],
                               [f * s for f in F], q, d_safe=0.2 * s, seed=1, **FAST)
    assert np.array_equal(scaled.positions, unit.positions * s)
    assert scaled.expected_cost == unit.expected_cost * s
    assert scaled.min_clearance == pytest.approx(unit.min_clearance * s, rel=1e-9) and scaled.min_clearance >= 0.2 * s


def test_a_tiny_scene_is_solved_as_well_as_an_ordinary_one():
    # 1e-10 is no power of two: the same problem up to rounding, the same answer up to ipopt's tolerance
    agents, F, q = _three_ellipses()
    unit = special_formation(agents, F, q, d_safe=0.2, seed=1, **FAST)
    s = 1e-10
    tiny = special_formation([Ellipse(e.center * s, e.a * s, e.b * s, e.heading) for e in agents],
                             [f * s for f in F], q, d_safe=0.2 * s, seed=1, **FAST)
    assert tiny.min_clearance >= 0.2 * s
    assert tiny.expected_cost / s == pytest.approx(unit.expected_cost, rel=1e-6)


def test_the_thesis_start_follows_d_safe_and_never_fails_the_nlp():
    agents, F, q = _three_ellipses()
    s = math.ldexp(1.0, -40)
    tiny = [Ellipse(e.center * s, e.a * s, e.b * s, e.heading) for e in agents]
    Fs = [f * s for f in F]
    res = special_formation(tiny, Fs, q, d_safe=0.2 * s, n_starts=1, thesis_start=True)
    assert not res.info["starts"]["thesis"].startswith("skipped")
    th = special_formation(tiny, Fs, q, method="thesis", epsilon=0.2 * s)
    assert res.info["thesis_cost"] == th.expected_cost  # the thesis with epsilon = d_safe
    # d_safe = 0: the thesis's default epsilon (0.2) does not fit a scene of size 1e-11: that start is skipped
    res0 = special_formation(tiny, Fs, q, d_safe=0.0, n_starts=1, thesis_start=True)
    assert res0.info["starts"]["thesis"].startswith("skipped") and res0.min_clearance >= 0.0


def test_old_words_in_problem_files_still_load_with_a_warning():
    with pytest.warns(DeprecationWarning, match="'makespan' is deprecated"):
        pb = load_problem(THESIS / "ch5-example2-F1.toml", method="nlp", overrides=['method.objective="makespan"'])
    assert pb.method.objective == "bottleneck"
    with pytest.warns(DeprecationWarning, match="'clearance' is deprecated"):
        pb = load_problem(THESIS / "ch5-example2-F1.toml", method="nlp",
                          overrides=["method.clearance=0.3", "method.max_iter=50"])
    assert (pb.method.d_safe, pb.method.ipopt_max_iter) == (0.3, 50)
    with pytest.warns(DeprecationWarning, match="'makespan' is deprecated"):
        th = load_problem(THESIS / "ch5-example2-F1.toml", overrides=['method.objective="makespan"'])
    assert th.method.objective == "bottleneck" and th.method.max_iter == 1000  # the thesis's cap keeps its name
