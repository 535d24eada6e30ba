"""The examples of Sections 2.4 and 3.5, from their problem files, through the simulation loop.

Each run must reach the formation (Algorithm 6's termination: every agent
within ``stop.tol`` of its slot in the centroid translate of F) with no
collision by the simulation's audit.  The results are re-checked
independently: the final displacement error is recomputed from the recorded
positions, and every recorded state is re-checked for overlap with the
Perram-Wertheim contact function (a different computation from the audit's
distance kernel).

Overrides (see the report of the controllers' engineer):

- Chapter 2 (``dt``): with the files' ``dt = 1`` the nominal step of
  (2.19) is the whole way to the desired position; in Example 1 agent 1
  (0-based 0) has an empty avoidance group at the start and jumps 11.5 units
  into agent 2 (``test_ch2_dt_one_collides_at_once``).  ``dt = 0.1`` is
  used (Table 2.1's 345 rounds for Example 1 are of that order).
- ``distance = "fast"`` (exact kernels) for speed, except the Chapter 3
  example, which runs from its file unchanged (the thesis's searches).
- The loop's own tolerance is a tenth of ``stop.tol``: its "stalled" test
  :math:`\\sum_i |g_i - p_i| \\le` tol fires before the formation is reached
  for these consensus controllers (:math:`\\sum |g - p| = \\sum |(W - I)e|`
  is smaller than the formation error), so that Algorithm 6's termination,
  the controller's ``converged`` with ``tol = stop.tol``, decides.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from optformation.control.displacement import displacement_error, theorem1_bound
from optformation.neighbourhood import avoidance_graph
from optformation.problem import load_problem
from optformation.separation import contact_function, pairwise_distances
from optformation.runs.formation import build_components, run_problem
from optformation.simulation import Simulation

PROBLEMS = Path(__file__).resolve().parents[1] / "problems" / "thesis"
FAST = 'method.distance="fast"'


def simulate(name: str, overrides=(), *, max_steps: int | None = None):
    problem = load_problem(PROBLEMS / f"{name}.toml", overrides=list(overrides))
    comps = build_components(problem)
    sim = Simulation(
        problem.agents.ellipses(),
        problem.formation,
        controller=comps["controller"],
        mapper=comps["mapper"],
        avoidance=comps["avoidance"],
        rotation=comps["rotation"],
        dt=comps["dt"],
        max_steps=max_steps or problem.stop.max_steps,
        tol=problem.stop.tol / 10,
        initial_mapping=problem.mapping.initial_array(problem.n),
        seed=problem.seed,
        displacement=comps["displacement"],
    )
    return problem, sim.run()


def no_overlap_anywhere(result) -> bool:
    """Perram-Wertheim F > 1 for every pair at every recorded state."""
    n = result.n
    i, j = np.triu_indices(n, 1)
    for k in range(result.positions.shape[0]):
        E = result.ellipses(k)
        if not np.all(contact_function(E[i], E[j]).F > 1.0):
            return False
    return True


def check_reached(problem, result):
    assert result.converged and not result.stalled
    assert not result.collided, result.collisions[:3]
    tol = problem.stop.tol
    p, perm = result.positions[-1], result.mapping[-1]
    assert displacement_error(p, problem.formation, perm) <= tol
    e = p - problem.formation[perm]
    assert np.max(np.hypot(*(e[:, None, :] - e[None, :, :]).transpose(2, 0, 1))) <= 2 * tol
    assert no_overlap_anywhere(result)
    assert result.min_clearance > 0


@pytest.mark.slow
def test_ch2_example1_fixed_mapping():
    problem, result = simulate("ch2-example1", ["method.dt=0.1", FAST])
    check_reached(problem, result)
    # the fixed mapping F_opt = {3 1 2 5 4} throughout
    assert np.all(result.mapping == np.array([2, 0, 1, 4, 3]))
    # Algorithm 5 acted (the agents had to avoid each other) and the rotation turned them
    assert np.nansum(result.info["avoidance.n_corrected"]) > 0
    assert np.any(result.headings[-1] != result.headings[0])


@pytest.mark.slow
def test_ch2_example2_random_mapping():
    problem, result = simulate("ch2-example2", ["method.dt=0.1", FAST])
    check_reached(problem, result)
    # the random mapping changed the mapping; the thesis reports at most 10 communications
    assert result.communications.sum() > 0
    assert result.communications.max() <= 10
    # the mapping found is no worse under the thesis's L than the initial one
    ctrl = build_components(problem)["controller"]
    from optformation.control.base import AgentState, StepContext

    st = AgentState(0.0, 0, result.positions[0], result.headings[0], result.a, result.b, np.zeros((problem.n, 2)))
    ctx = StepContext(st, problem.formation, result.mapping[0], 0.1, np.random.default_rng(0), {})
    L = ctrl.mapping_cost(ctx)(np.stack([result.mapping[0], result.mapping[-1]]))
    assert L[1] <= L[0]


@pytest.mark.slow
def test_ch2_example3_ten_agents():
    problem, result = simulate("ch2-example3", ["method.dt=0.1", FAST])
    assert problem.n == 10
    check_reached(problem, result)


@pytest.mark.slow
def test_ch3_example_from_its_file(tmp_path):
    """The Section 3.5 example, the problem file unchanged (the thesis's searches), via run_problem."""
    problem = load_problem(PROBLEMS / "ch3-example.toml")
    assert problem.method.distance == "search"
    summary = run_problem(problem, tmp_path, progress=False)
    assert summary["converged"] and not summary["collided"]
    assert (tmp_path / "trajectory.npz").is_file()
    assert json.loads((tmp_path / "result.json").read_text())["converged"] is True
    for fig in ("trajectories.png", "min_distance.png", "formation_error.png"):
        assert (tmp_path / fig).is_file()
    from optformation.simulation import load_result

    result = load_result(tmp_path)
    assert displacement_error(result.positions[-1], problem.formation, result.mapping[-1]) <= problem.stop.tol
    assert no_overlap_anywhere(result)


@pytest.mark.slow
def test_ch3_example_reports_theorem1_bound():
    problem, result = simulate("ch3-example", [FAST])
    check_reached(problem, result)
    prm = problem.method
    bound = result.info["controller.theorem1_bound"]
    lam = result.info["controller.lam"]
    assert np.all(lam == prm.lam)
    n = problem.n
    # recompute (3.20) over the avoidance ovals' pairs with d_i(k) = |g_i(k-1) - p_i(k)|
    for k in range(1, result.positions.shape[0], 7):
        E = result.ellipses(k)
        G = avoidance_graph(E, prm.R_avo, model="oval")
        d = np.hypot(*(result.desired[k - 1] - result.positions[k]).T)
        pairs = [(i, j) for i, j in G.edges()]
        expected = min((theorem1_bound(n, prm.R_avo, prm.d_stop, prm.epsilon, d[i], d[j]) for i, j in pairs), default=np.inf)
        assert bound[k] == pytest.approx(expected)


def test_ch2_dt_one_collides_at_once():
    """With dt = 1 (Algorithm 6's literal step) Example 1 collides in the first step, whatever
    Algorithm 5 does: agent 0 has no agent within R_avo and its nominal step is longer than its gap
    to agent 3.  This is why the problem files use dt = 0.1 (their Thesis note)."""
    problem = load_problem(PROBLEMS / "ch2-example1.toml", overrides=[FAST, "method.dt=1"])
    assert problem.method.dt == 1.0
    E = problem.agents.ellipses()
    D = pairwise_distances(E)
    assert np.all(np.delete(D[0], 0) > problem.method.R_avo)  # empty avoidance group
    from optformation.errors import CollisionWarning

    with pytest.warns(CollisionWarning):
        _, result = simulate("ch2-example1", [FAST, "method.dt=1"], max_steps=1)
    assert result.collided
    assert {(c[1], c[2]) for c in result.collisions} == {(0, 1)}
    step = np.hypot(*result.controls[0, 0])
    assert step > D[0].max() and result.controls[0, 0] == pytest.approx(result.nominal_controls[0, 0])


# ---------------------------------------------------------------------------
# the vectorised steps give the trajectories of the code before (issue 13)
# ---------------------------------------------------------------------------

def _recorded():
    """The case definitions and the arrays of tests/data/thesis_trajectories_make.py (see its docstring)."""
    import importlib.util

    path = Path(__file__).resolve().parent / "data" / "thesis_trajectories_make.py"
    spec = importlib.util.spec_from_file_location("thesis_trajectories_make", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_REC = _recorded()


@pytest.mark.slow
@pytest.mark.parametrize("name", list(_REC.CASES))
def test_trajectories_as_before_vectorisation(name):
    """Each case re-run with the current code against the arrays recorded from the code before the
    vectorisation (commit d20cbe4; Python loops over agents, networkx graphs each step): the same
    positions, mappings, avoidance decisions (corrected, partner, tangent) and rotations.

    Circles are the one intended difference: the old rotation compared three exact distances that
    differ only by round-off (a rotated circle is the same set) and turned circles at random; now a
    circle keeps its heading.  There the recorded headings differ from the initial ones by whole
    multiples of gamma (the noise turns), and the positions are still the recorded ones."""
    rec = np.load(_REC.DATA)
    result = _REC.run_case(name)
    circles = np.asarray(result.a == result.b)
    for field in ("positions", "mapping"):
        old = rec[f"{name}/{field}"]
        assert getattr(result, field).shape == old.shape, field
        np.testing.assert_allclose(getattr(result, field), old, rtol=0, atol=1e-12, err_msg=field)
    for key in ("avoidance.corrected", "avoidance.partner", "avoidance.tangent"):
        np.testing.assert_array_equal(result.info[key], rec[f"{name}/{key}"], err_msg=key)
    old_h, old_rot = rec[f"{name}/headings"], rec[f"{name}/rotation.rotated"]
    np.testing.assert_allclose(result.headings[:, ~circles], old_h[:, ~circles], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(result.info["rotation.rotated"][:, ~circles], old_rot[:, ~circles])
    if circles.any():
        assert np.all(result.headings[:, circles] == result.headings[0, circles])
        assert np.all(result.info["rotation.rotated"][:, circles] == 0)
        gamma = build_components(_REC.load(*_REC.CASES[name][:2]))["rotation"].params.gamma
        turns = (old_h[:, circles] - old_h[0, circles]) / gamma
        np.testing.assert_allclose(turns, np.round(turns), atol=1e-6)
        np.testing.assert_array_equal(np.round(turns[1:] - turns[:-1]), old_rot[:, circles])
