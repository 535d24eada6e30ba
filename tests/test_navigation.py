"""Goal navigation: optformation.simulate and problem files with [goals]."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import optformation as of
from optformation._reference import reference_distance
from optformation.assignment import assign
from optformation.errors import ProblemFileError, ValidationError
from optformation.geometry import EllipseArray
from optformation.problem import dumps_problem, loads_problem
from optformation.runs.formation import simulate_problem


def _brute_min_clearance(res):
    """Independent check: the reference distance of every pair at every recorded state."""
    n = res.n
    out = math.inf
    for k in range(res.steps + 1):
        E = res.ellipses(k)
        for p in range(n):
            for q in range(p + 1, n):
                out = min(out, reference_distance(E[p], E[q]))
    return out


def test_a_swap_of_two_ellipses_arrives_safely_and_respects_v_max():
    agents = [of.Ellipse((-3.0, 0.0), 0.8, 0.2, 0.3), of.Ellipse((3.0, 0.1), 0.6, 0.3, 1.0)]
    res = of.simulate(agents, [[3.0, 0.0], [-3.0, 0.0]], v_max=1.0, d_safe=0.1, dt=0.1)
    s = res.summary()
    assert s["arrived"] and s["n_arrived"] == 2 and not s["collided"] and not s["deadlocked"]
    assert s["stop_reason"] == "arrived"
    # every agent within arrival_tol of its goal at the end, recomputed
    np.testing.assert_array_less(np.hypot(*(res.positions[-1] - [[3.0, 0.0], [-3.0, 0.0]]).T), 0.1 + 1e-12)
    assert _brute_min_clearance(res) >= 0.1 - 1e-9
    # |u| <= v_max exactly, from the recorded controls and from the trajectory
    assert np.all(np.hypot(res.controls[..., 0], res.controls[..., 1]) <= 1.0)
    step = np.diff(res.positions, axis=0) / 0.1
    assert np.all(np.hypot(step[..., 0], step[..., 1]) <= 1.0 + 1e-12)
    assert res.positions.shape == (res.steps + 1, 2, 2) and res.headings.shape == (res.steps + 1, 2)
    assert s["timing"]["per_step"] > 0


def test_arrival_time_of_a_single_agent_matches_the_recursion():
    # one agent, no neighbour: the saturated law x <- x + dt min(v_max, k (g - x)), computed by hand
    dt, v, k, tol = 0.1, 1.0, 2.0, 0.1
    x, t = 0.0, 0.0
    while 3.0 - x > tol:
        x += dt * min(v, k * (3.0 - x))
        t += dt
    res = of.simulate([of.Circle((0.0, 0.0), 0.5)], [[3.0, 0.0]], v_max=v, dt=dt, gain=k, arrival_tol=tol)
    s = res.summary()
    assert s["arrived"] and s["arrival_time"] == pytest.approx(t, abs=1e-9)
    assert res.positions[-1, 0, 0] == pytest.approx(x, abs=1e-12)


def test_a_blocked_head_on_pair_is_reported_deadlocked():
    # exactly head-on and without the detour, the filter holds the pair at d_safe for ever
    agents = [of.Circle((-2.0, 0.0), 0.5), of.Circle((2.0, 0.0), 0.5)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no collision warning either
        res = of.simulate(agents, [[2.0, 0.0], [-2.0, 0.0]], deadlock_bias=0.0, deadlock_time=3.0, max_time=60.0)
    s = res.summary()
    assert s["deadlocked"] and not s["arrived"] and s["n_arrived"] == 0 and s["arrival_time"] is None
    assert s["stop_reason"].startswith("deadlocked") and "2 agent(s) not arrived" in s["stop_reason"]
    # hand check: the agents never passed each other, and the pair rests at the margin: with equal urgency
    # the reciprocal split of the deficit -gamma h + 2 v_max (both announce v_max towards each other) leaves
    # each agent the row G x >= -v_max + (2 v_max - gamma h) / 2 = -gamma h / 2, which admits the stop only
    # at h = 0, i.e. at d_safe + margin (1e-6), approached geometrically (h_{k+1} >= (1 - gamma dt) h_k)
    assert np.all(res.positions[:, 0, 0] < res.positions[:, 1, 0])
    gamma = 0.5 / 0.1
    d_end = np.hypot(*(res.positions[-1, 1] - res.positions[-1, 0])) - 1.0
    assert d_end == pytest.approx(0.1 + 1e-6, abs=1e-4)
    assert d_end >= 0.1
    # each agent takes half the row, -G u_i = gamma h / 2 along the line of centres, so the speeds are
    # gamma h / 2 (h of the step's start state) and h halves each step (gamma dt = 0.5): the stop in the limit
    h = np.hypot(*(res.positions[:, 1] - res.positions[:, 0]).T) - 1.0 - 0.1 - 1e-6
    speeds = np.hypot(res.controls[-10:, :, 0], res.controls[-10:, :, 1])
    np.testing.assert_allclose(speeds, 0.5 * gamma * np.repeat(h[-11:-1, None], 2, axis=1), rtol=1e-5, atol=1e-15)
    np.testing.assert_allclose(res.controls[-10:, :, 1], 0.0, atol=1e-12)
    assert h[-1] < 1e-8
    # and the run stopped within the window after progress ended, long before max_time
    assert res.t[-1] < 20.0


def test_with_the_detour_the_same_pair_arrives():
    agents = [of.Circle((-2.0, 0.0), 0.5), of.Circle((2.0, 0.0), 0.5)]
    res = of.simulate(agents, [[2.0, 0.0], [-2.0, 0.0]])
    assert res.summary()["arrived"] and not res.collided


def test_fixed_mapping_never_changes_and_exact_is_the_assignment():
    agents = EllipseArray([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0], [3.0, 3.0]], 0.4, 0.4, 0.0)
    goals = np.array([[3.5, 3.5], [-0.5, 3.5], [3.5, -0.5], [-0.5, -0.5]])
    fixed = of.simulate(agents, goals, mapping="fixed")
    assert np.all(fixed.mapping == np.arange(4))
    exact = of.simulate(agents, goals, mapping="exact")
    perm = assign(agents.centers, goals, cost="sumsq").permutation
    assert not np.array_equal(perm, np.arange(4))
    assert np.all(exact.mapping == perm)  # assigned once, never changed
    assert exact.summary()["communication"] == 0
    np.testing.assert_allclose(exact.desired[-1], goals[perm])
    assert exact.summary()["arrived"] and fixed.summary()["arrived"]


@pytest.mark.parametrize("filter_", ["decentralised", "central"])
def test_crossing_groups_of_ellipses_arrive_without_collision(filter_):
    # two 2x2 groups crossing head-on, aspect ratios up to 4:1 (turning allowed)
    rng = np.random.default_rng(1)
    left = np.array([[-5.0, -1.0], [-5.0, 1.0], [-6.5, -1.0], [-6.5, 1.0]])
    right = -left
    centers = np.vstack([left, right])
    b = rng.uniform(0.2, 0.35, 8)
    a = b * rng.uniform(1.0, 4.0, 8)
    agents = EllipseArray(centers, a, b, rng.uniform(-math.pi, math.pi, 8))
    goals = np.vstack([right, left])
    res = of.simulate(agents, goals, filter=filter_, max_time=120.0)
    s = res.summary()
    assert s["arrived"] and not s["collided"]
    assert s["min_clearance"] >= 0.1
    # independent check at a subsample of the states
    for k in range(0, res.steps + 1, 7):
        E = res.ellipses(k)
        d = min(reference_distance(E[p], E[q]) for p in range(8) for q in range(p + 1, 8))
        assert d >= 0.1 - 1e-9


@pytest.mark.parametrize("kw, field", [
    ({"v_max": -1.0}, "v_max"),
    ({"v_max": float("inf")}, "v_max"),
    ({"d_safe": 0.0}, "d_safe"),
    ({"mapping": "random"}, "mapping"),
    ({"filter": "orca"}, "filter"),
    ({"goals": [[1.0, 2.0]]}, "goals"),
    ({"goals": [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]}, "goals"),
    ({"goals": [[0.0, 0.0], [0.85, 0.0]]}, "goals"),  # 0.85 < 0.4 + 0.4 + 0.1: no safe final state
])
def test_bad_arguments_name_the_field(kw, field):
    agents = [of.Circle((-2.0, 0.0), 0.4), of.Circle((2.0, 0.0), 0.4)]
    args = {"goals": [[2.0, 0.0], [-2.0, 0.0]]}
    args.update(kw)
    goals = args.pop("goals")
    with pytest.raises(ValidationError) as exc:
        of.simulate(agents, goals, **args)
    assert exc.value.field == field


def test_goals_that_only_ellipses_facing_minor_axes_can_reach_are_accepted():
    # 0.55 apart >= 0.2 + 0.2 + 0.1 (semi-minor axes): a safe final state exists
    of.simulate([of.Ellipse((-2.0, 0.0), 1.0, 0.2, 0.0), of.Ellipse((2.0, 0.0), 1.0, 0.2, 0.0)],
                [[0.0, 1.0], [0.55, 1.0]], max_time=0.5)


_FILE = """
[problem]
name = "swap-4"
kind = "formation"

[agents]
x = [-4.0, 4.0, 0.0, 0.0]
y = [0.0, 0.0, -4.0, 4.0]
r = [0.5, 0.5, 0.5, 0.5]

[goals]
points = [[4.0, 0.0], [-4.0, 0.0], [0.0, 4.0], [0.0, -4.0]]
mapping = "fixed"
arrival_tol = 0.1

[method]
name = "safety-filter"
filter = "decentralised"
v_max = 1.0
d_safe = 0.1
gamma = 5.0

[stop]
max_time = 60
max_wall_s = 60
"""


def test_a_goal_problem_file_runs_and_round_trips():
    prob = loads_problem(_FILE)
    assert prob.goals is not None and prob.goals.mapping == "fixed"
    again = loads_problem(dumps_problem(prob))
    assert again.goals == prob.goals and np.array_equal(again.formation, prob.formation)
    res = simulate_problem(prob)
    s = res.summary()
    assert s["arrived"] and not s["collided"] and s["n_arrived"] == 4


@pytest.mark.parametrize("old, new, key", [
    ("v_max = 1.0", "v_max = -1.0", "method.v_max"),
    ("v_max = 1.0", 'v_max = "fast"', "method.v_max"),
    ('mapping = "fixed"', 'mapping = "greedy"', "goals.mapping"),
    ("arrival_tol = 0.1", "arrival_tol = 0", "goals.arrival_tol"),
    ("max_wall_s = 60", "max_wall_s = -5", "stop.max_wall_s"),
    ("points = [[4.0, 0.0], [-4.0, 0.0], [0.0, 4.0], [0.0, -4.0]]", "points = [[4.0, 0.0], [-4.0, 0.0]]",
     "goals.points"),
    ("points = [[4.0, 0.0], [-4.0, 0.0], [0.0, 4.0], [0.0, -4.0]]",
     "points = [[4.0, 0.0], [-4.0, 0.0], [0.0, 4.0], [0.0, 3.2]]", "goals.points"),
    ('filter = "decentralised"', 'filter = "orca"', "method.filter"),
])
def test_bad_goal_problem_files_name_the_key(old, new, key):
    assert old in _FILE
    with pytest.raises(ProblemFileError) as exc:
        loads_problem(_FILE.replace(old, new))
    assert exc.value.key == key
    assert "\n" not in str(exc.value)
