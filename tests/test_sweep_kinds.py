"""The real task kinds (problem, mapping, special_formation), run in-process through the worker wrapper.

Each kind's row is compared with the library computing the same thing by its
own entry point (``compare_mapping``, ``runs.solve`` on a problem loaded the
usual way, ``reproduce_section_5_5``).  The engine itself (cluster, rows,
resume) is tested in ``test_sweep.py``.
"""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

from optformation.errors import ProblemFileError
from optformation.sweep import expand, loads_sweep
from optformation.sweep._worker import execute

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "problems" / "thesis"


def _run(sweep):
    out = []
    for t in expand(sweep):
        res = execute(t.kind, t.payload, t.seed, sweep.metrics)
        assert res["status"] == "ok", res["error"]
        out.append((t, res["metrics"]))
    return out


def test_mapping_rows_are_compare_mapping_records():
    from optformation.mapping_compare import HEURISTICS, compare_mapping

    sweep = loads_sweep(textwrap.dedent("""\
        [sweep]
        name = "m"
        kind = "mapping"
        seeds = [0, 3]
        [[axes]]
        mapper = ["random", "adaptive", "ch5-random"]
        n = [5, 8]
        eta = [3]
        [[axes]]
        mapper = ["nearest", "exact"]
        n = [5, 8]
        """))
    ref = compare_mapping(ns=[5, 8], etas=[3], seeds=[0, 3], mappers=list(HEURISTICS))
    records = {(r["mapper"], r["n"], r["eta"], r["seed"]): r for r in ref.records}
    rows = _run(sweep)
    assert len(rows) == len(records) == 20
    for t, m in rows:
        eta = t.labels["eta"]
        r = records[(t.labels["mapper"], t.labels["n"], eta, t.seed)]
        assert (m["mapper_cost"], m["exact_cost"], m["gap"]) == (r["cost"], r["exact_cost"], r["gap"])
        assert (m["rounds"], m["rounds_to_best"], m["changes"], m["evaluations"], m["capped"]) == (
            r["rounds"], r["rounds_to_best"], r["changes"], r["evaluations"], r["capped"])
        assert m["optimal"] == (r["gap"] <= 1e-9)


def test_mapping_parameters_a_mapper_does_not_read_do_not_change_the_task():
    base = '[sweep]\nname = "m"\nkind = "mapping"\n[fixed]\nn = 5\nmapper = "nearest"\n'
    a = expand(loads_sweep(base))
    b = expand(loads_sweep(base + "eta = 9\nkappa_ch5 = 3\n"))
    assert [t.hash for t in a] == [t.hash for t in b]
    with pytest.raises(ProblemFileError, match=r"\[axes.eta\[0\]\].*needs eta >= 1"):
        loads_sweep('[sweep]\nname = "m"\nkind = "mapping"\n[fixed]\nn = 5\nmapper = "adaptive"\n[axes]\neta = [0]\n')


def _problem_sweep(tmp_path, body: str) -> Path:
    f = tmp_path / "sweeps" / "p.toml"
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text('[sweep]\nname = "p"\nkind = "problem"\n' + textwrap.dedent(body))
    return f


def test_problem_rows_match_solve_on_the_same_problem(tmp_path):
    from optformation.problem import generate_problem, load_problem
    from optformation.runs import solve
    from optformation.sweep import load_sweep

    shutil.copy(THESIS / "ch2-example1.toml", tmp_path / "ex.toml")
    f = _problem_sweep(tmp_path, """\
        seeds = [4]
        [axes]
        problem = ["../ex.toml", {generate = "formation", n = 4, shape = "circle", label = "circles n=4"}]
        method = ["safety-filter"]
        set = [["stop.max_steps=15"], ["stop.max_steps=15", "method.d_safe=0.3"]]
        """)
    sweep = load_sweep(f)
    rows = _run(sweep)
    assert len(rows) == 4
    det = [m for m in sweep.task_kind.deterministic if m in sweep.metrics]
    for t, m in rows:
        overrides = [o for o in t.payload["set"]]
        if t.labels["problem"] == "../ex.toml":
            pb = load_problem(tmp_path / "ex.toml", method="safety-filter", overrides=overrides + ["problem.seed=4"])
        else:
            from optformation.problem import apply_overrides, problem_from_dict, problem_to_dict

            pb = generate_problem("formation", 4, seed=4, shape="circle", method="safety-filter")
            pb = problem_from_dict(apply_overrides(problem_to_dict(pb), overrides=overrides))
        direct = solve(pb)
        assert m["steps"] == direct["steps"] <= 15
        assert m["problem_name"] == direct["problem"] and m["method_name"] == "safety-filter"
        for k in det:
            src = {"problem_name": "problem", "problem_kind": "kind", "method_name": "method",
                   "solver_status": "status"}.get(k, k)
            assert m[k] == direct.get(src), k
    # the overrides reach the run: d_safe = 0.3 is kept (exact clearance) in the second variant
    second = [m for t, m in rows if "method.d_safe=0.3" in t.payload["set"]]
    assert all(m["min_clearance"] >= 0.3 - 1e-9 for m in second if m["min_clearance"] is not None)


def test_problem_payload_is_the_content_not_the_path(tmp_path):
    from optformation.sweep import load_sweep

    body = '[axes]\nproblem = ["../ex.toml"]\n[fixed]\nset = ["stop.max_steps=5"]\n'
    shutil.copy(THESIS / "ch2-example1.toml", tmp_path / "ex.toml")
    h1 = expand(load_sweep(_problem_sweep(tmp_path, body)))[0]
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.copy(THESIS / "ch2-example1.toml", other / "ex.toml")
    (other / "sweeps").mkdir()
    g = other / "sweeps" / "p.toml"
    g.write_text((tmp_path / "sweeps" / "p.toml").read_text())
    h2 = expand(load_sweep(g))[0]
    assert h1.hash == h2.hash and "text" in h1.payload["problem"]
    (other / "ex.toml").write_text((other / "ex.toml").read_text().replace("zeta = 0.3", "zeta = 0.4"))
    assert expand(load_sweep(g))[0].hash != h1.hash  # the content changed


@pytest.mark.parametrize("body,key,reason", [
    ('[axes]\nproblem = ["../missing.toml"]\n', "axes.problem[0]", "no such problem file"),
    ('[axes]\nproblem = ["../ex.toml"]\nset = [["method.zeta=7"]]\n', "axes.problem[0] + axes.set[0]", "method.zeta"),
    ('[axes]\nproblem = ["../ex.toml"]\nmethod = ["nope"]\n', "axes.problem[0] + axes.method[0]", "--method"),
    ('[axes]\nproblem = [{generate = "formation", n = 0}]\n', "axes.problem[0].n", "must be an integer >= 1"),
    ('[axes]\nproblem = [{generate = "formation", n = 3, shape = "blob"}]\n', "axes.problem[0].shape",
     "must be one of"),
    ('[axes]\nproblem = ["../ex.toml"]\nset = ["method.zeta=0.3"]\n', "axes.set", "must be an array"),
])
def test_bad_problem_task_is_a_one_line_error_naming_the_axis(tmp_path, body, key, reason):
    from optformation.sweep import load_sweep

    shutil.copy(THESIS / "ch2-example1.toml", tmp_path / "ex.toml")
    f = _problem_sweep(tmp_path, body)
    with pytest.raises(ProblemFileError) as info:
        load_sweep(f)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(f)) and f"[{key}" in msg and reason in msg


def test_special_formation_without_perturbation_is_the_section_5_5_row(tmp_path):
    from optformation.runs.special_formation import reproduce_section_5_5

    shutil.copy(THESIS / "ch5-example2-F1.toml", tmp_path / "ch5-example2-F1.toml")
    table = reproduce_section_5_5(tmp_path)
    f = tmp_path / "s.toml"
    f.write_text(textwrap.dedent("""\
        [sweep]
        name = "s"
        kind = "special_formation"
        seeds = [0]
        [axes]
        problem = ["ch5-example2-F1.toml"]
        objective = ["sum", "sumsq", "bottleneck"]
        [fixed]
        sigma = 0.0
        """))
    from optformation.sweep import load_sweep

    rows = _run(load_sweep(f))
    by_obj = {r.objective: r for r in table.rows}
    assert len(rows) == 3
    for t, m in rows:
        r = by_obj[t.labels["objective"]]
        assert m["thesis_cost"] == r.thesis_cost and m["thesis_min_clearance"] == r.thesis_min_clearance
        assert m["nlp_cost"] == r.nlp_cost and m["nlp_min_clearance"] == r.nlp_min_clearance
        assert m["nlp_status"] == r.nlp_status and m["redraws"] == 0
        assert m["improvement"] == pytest.approx((r.thesis_cost - r.nlp_cost) / r.thesis_cost, rel=1e-12)
        assert m["nlp_not_worse"] == (r.nlp_cost <= r.thesis_cost * (1 + 1e-9))
        assert m["collided"] is False and m["nlp_min_clearance"] >= 0.2 - 1e-9


def test_perturbation_moves_formations_and_located_agents():
    from optformation.problem import load_problem
    from optformation.sweep.kind_special import perturbed_problem

    text = (THESIS / "ch5-example3-F2.toml").read_text()
    pb = load_problem(THESIS / "ch5-example3-F2.toml")
    k = next(i for i, f in enumerate(pb.formations) if np.allclose(f, pb.agents.positions))
    a, ra = perturbed_problem(text, 0.5, 7)
    b, rb = perturbed_problem(text, 0.5, 7)
    c, _ = perturbed_problem(text, 0.5, 8)
    assert ra == rb and all(np.array_equal(x, y) for x, y in zip(a.formations, b.formations))
    assert not np.array_equal(a.formations[0], c.formations[0])
    offsets = np.concatenate([np.asarray(x) - np.asarray(y) for x, y in zip(a.formations, pb.formations)])
    assert 0 < np.abs(offsets).max() < 0.5 * 6  # moved, by offsets of the scale sigma
    assert np.array_equal(a.agents.positions, np.asarray(a.formations[k]))  # agents moved with their formation
    assert np.array_equal(a.agents.a, pb.agents.a) and np.array_equal(a.agents.headings, pb.agents.headings)
    assert list(a.probabilities) == list(pb.probabilities)
    same, r0 = perturbed_problem(text, 0.0, 3)
    assert r0 == 0 and same == pb
