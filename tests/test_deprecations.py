"""Every public name of the previous release still works, with a DeprecationWarning (issue 10)."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

#: old module, old name -> new module, new name
MOVED = [
    ("optformation.simulation", "build_components", "optformation.runs.formation", "build_components"),
    ("optformation.simulation", "run_problem", "optformation.runs.formation", "run_problem"),
    ("optformation.simulation", "simulate_problem", "optformation.runs.formation", "simulate_problem"),
    ("optformation.simulation", "ComponentUnavailable", "optformation.errors", "MissingDependencyError"),
    ("optformation.control.event_triggered", "collision_times", "optformation.kinematics", "collision_times"),
    ("optformation.control.event_triggered", "time_of_impact", "optformation.kinematics", "time_of_impact"),
    ("optformation.control.event_triggered", "collision_set", "optformation.kinematics", "collision_set"),
    ("optformation.control.event_triggered", "run_variant", "optformation.runs.event_triggered", "run_variant"),
    ("optformation.control.event_triggered", "compare_variants", "optformation.runs.event_triggered", "compare_variants"),
    ("optformation.control.event_triggered", "VARIANTS", "optformation.runs.event_triggered", "VARIANTS"),
    ("optformation.reconfiguration", "reproduce_section_5_5", "optformation.runs.special_formation", "reproduce_section_5_5"),
    ("optformation.reconfiguration", "run_problem", "optformation.runs.special_formation", "run_problem"),
    ("optformation.mapping_compare", "run", "optformation.commands.compare_mapping", "run"),
    ("optformation.runner", "run", "optformation.commands.run", "run"),
    ("optformation.runner", "collided", "optformation.commands.run", "collided"),
    ("optformation.bench", "run_bench", "optformation.commands.bench", "run_bench"),
    ("optformation.bench", "discover_solvers", "optformation.commands.bench", "discover_solvers"),
    ("optformation.demo", "separation_demo", "optformation.commands.demo", "separation_demo"),
    ("optformation.assignment", "_pair", "optformation._validate", "as_agents_and_slots"),
]


@pytest.mark.parametrize("old_mod, old, new_mod, new", MOVED, ids=[f"{m}.{n}" for m, n, _, _ in MOVED])
def test_moved_names_resolve_with_a_warning(old_mod, old, new_mod, new):
    module = importlib.import_module(old_mod)
    with pytest.warns(DeprecationWarning, match=f"{old_mod}.{old} moved to {new_mod}"):
        obj = getattr(module, old)
    assert obj is getattr(importlib.import_module(new_mod), new)


def test_unknown_names_still_raise_attribute_error():
    import optformation.simulation as sim

    with pytest.raises(AttributeError):
        sim.no_such_name  # noqa: B018


def test_positional_options_warn_and_give_the_same_answer():
    from optformation.assignment import ExactMapper, assign, distance_cost
    from optformation.mapping_compare import random_instance

    rng = np.random.default_rng(3)
    P, F = rng.uniform(0, 10, (2, 6, 2))
    new = assign(P, F, cost="bottleneck")
    with pytest.warns(DeprecationWarning, match="pass cost by keyword"):
        old = assign(P, F, "bottleneck")
    assert old.permutation.tolist() == new.permutation.tolist() and old.cost == new.cost
    perms = np.array([np.arange(6), np.arange(6)[::-1]])
    with pytest.warns(DeprecationWarning):
        c_old = distance_cost(P, F, "sumsq")(perms)
    assert np.array_equal(c_old, distance_cost(P, F, cost="sumsq")(perms))
    with pytest.warns(DeprecationWarning):
        m = ExactMapper("sumsq")
    assert m.cost == "sumsq"
    with pytest.warns(DeprecationWarning, match="pass seed by keyword"):
        a = random_instance(5, 2)
    b = random_instance(5, seed=2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    import optformation as of

    e1, e2 = of.Ellipse((0, 0), 2, 1, 0.3), of.Ellipse((5, 1), 1, 0.5, 1.0)
    with pytest.warns(DeprecationWarning, match="pass method by keyword"):
        d_old = of.min_distance(e1, e2, "qp")
    assert d_old.distance == of.min_distance(e1, e2, method="qp").distance
    from optformation.problem import generate_problem

    with pytest.warns(DeprecationWarning, match="pass seed by keyword"):
        old_pb = generate_problem("formation", 6, 4, shape="ellipse")
    new_pb = generate_problem("formation", 6, seed=4, shape="ellipse")
    assert old_pb == new_pb and old_pb != generate_problem("formation", 6, seed=5, shape="ellipse")


def test_too_many_positional_arguments_still_fail():
    from optformation.assignment import assign

    with pytest.raises(TypeError):
        assign([[0, 0]], [[1, 1]], "sum", False, 100, 1e-10, "extra")
