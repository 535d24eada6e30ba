"""Thesis Chapter 4, Section 4.4, Examples 1 and 2, run from their problem files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
FILES = {
    "ex1": ROOT / "problems" / "thesis" / "ch4-example1.toml",
    "ex2": ROOT / "problems" / "thesis" / "ch4-example2.toml",
}

sim = pytest.importorskip("optformation.simulation")
if not all(p.is_file() for p in FILES.values()):  # pragma: no cover - depends on the tree
    pytest.skip("the Chapter 4 problem files are not there", allow_module_level=True)

from optformation.runs.event_triggered import event_summary, run_problem, run_variant  # noqa: E402
from optformation.problem import load_problem  # noqa: E402
from optformation.separation import pairwise_distances  # noqa: E402
from optformation.geometry import EllipseArray  # noqa: E402

_RUNS: dict = {}


def run(name: str, variant: str = "thesis", max_steps: int | None = None):
    key = (name, variant, max_steps)
    if key not in _RUNS:
        _RUNS[key] = run_variant(load_problem(FILES[name]), variant, max_steps=max_steps)
    return _RUNS[key]


def optimal_assignment_bruteforce(P, F):
    """Independent of scipy: exact min-sum assignment by dynamic programming over subsets."""
    n = len(P)
    D = np.linalg.norm(P[:, None, :] - F[None, :, :], axis=-1)
    best = {0: 0.0}
    for i in range(n):
        nxt = {}
        for mask, c in best.items():
            for j in range(n):
                if not mask >> j & 1:
                    m2 = mask | 1 << j
                    v = c + D[i, j]
                    if v < nxt.get(m2, math.inf):
                        nxt[m2] = v
        best = nxt
    return best[(1 << n) - 1]


def states_collision_free(res, every: int = 5) -> float:
    """Independent re-check of the recorded states: exact pairwise distances."""
    worst = math.inf
    for k in range(0, res.positions.shape[0], every):
        E = EllipseArray(res.positions[k], res.a, res.b, res.headings[k])
        D = pairwise_distances(E)
        worst = min(worst, float(D[np.triu_indices(len(E), 1)].min()))
    return worst


@pytest.mark.parametrize("name", ["ex1", "ex2"])
def test_example_converges_without_collisions(name):
    res, ctrl = run(name)
    pr = load_problem(FILES[name])
    assert res.converged
    assert not res.collided and res.collisions == []
    assert res.min_clearance > 0 and np.min(res.audit_min_distance) > 0
    assert states_collision_free(res) > 0
    # converged: the final distance to the mapped slots, recomputed
    F = np.asarray(pr.formation)
    final = np.linalg.norm(res.positions[-1] - F[res.mapping[-1]], axis=1).sum()
    assert final <= pr.stop.tol
    # Algorithm 7's scheme: every agent had events, controls held in between
    counts = ctrl.event_counts()
    assert np.all(counts >= 2)
    U = np.array(ctrl.log.u)
    E = ctrl.log.event_matrix()
    changed = np.any(U[1:] != U[:-1], axis=2)
    assert np.all(E[1:][changed])
    # the controls the loop applied are the held ones
    np.testing.assert_array_equal(res.controls, U[: res.steps])


@pytest.mark.parametrize("name", ["ex1", "ex2"])
def test_fewer_events_than_the_time_triggered_run(name):
    res, ctrl = run(name)
    most = int(ctrl.event_counts().max())
    # the time-triggered run updates every agent at every step; run it for `most` steps:
    tres, tctrl = run(name, "time-triggered", max_steps=most)
    assert np.all(tctrl.event_counts() == most)
    # it has not converged yet, so it needs more steps, i.e. more events per agent, than
    # any agent of the event-triggered run used
    assert not tres.converged
    assert tres.formation_error[-1] > res.formation_error[-1]


def test_distance_to_formation_start_values():
    pr1 = load_problem(FILES["ex1"])
    P = np.asarray(pr1.agents.positions)
    F = np.asarray(pr1.formation)
    identity = np.linalg.norm(P - F, axis=1).sum()
    res1, _ = run("ex1")
    res2, _ = run("ex2")
    assert res1.formation_error[0] == pytest.approx(identity, rel=1e-12)
    # the thesis reads "about 110" off Figure 4.3 (no adaptive mapping)
    assert abs(identity - pr1.reference.distance) < 0.05 * pr1.reference.distance
    # Algorithm 8 (Example 2) starts lower than the identity, as "about 80" < "about 110"
    assert res2.formation_error[0] < identity


def test_exact_assignment_beats_algorithm_8():
    res2, _ = run("ex2")
    rex, cex = run("ex2", "exact-assignment")
    pr = load_problem(FILES["ex2"])
    opt = optimal_assignment_bruteforce(np.asarray(pr.agents.positions), np.asarray(pr.formation))
    assert rex.formation_error[0] == pytest.approx(opt, rel=1e-12)
    assert rex.formation_error[0] < res2.formation_error[0]
    assert rex.formation_error[0] < pr.reference.distance  # below the thesis's "about 80"
    assert rex.converged and not rex.collided and rex.min_clearance > 0


def test_exact_toi_variant_runs_collision_free():
    res, ctrl = run("ex1", "exact-toi")
    assert ctrl.params.collision_time == "toi"
    assert res.converged and not res.collided and res.min_clearance > 0
    thesis, tctrl = run("ex1")
    # Example 1 holds the headings: (4.9)-(4.12) computed exactly is then the time of impact
    # for the pairs of the collision set (4.8), and no pair has parallel controls at an event,
    # so both variants trigger at the same instants
    np.testing.assert_array_equal(ctrl.log.event_matrix(), tctrl.log.event_matrix())
    s, st = event_summary(res, ctrl), event_summary(thesis, tctrl)
    assert s["events_total"] == st["events_total"] and s["steps"] == st["steps"]


def test_theorem2_bound_reported_at_each_event():
    res, ctrl = run("ex1")
    recs = ctrl.log.records
    assert len(recs) == int(ctrl.event_counts().sum())
    for r in recs[:50]:
        if math.isfinite(r["q"]):
            # per agent with unchanged slots, (4.28) reduces to cos(theta) / (q dt)
            assert r["gamma_bound"] == pytest.approx(math.cos(r["theta"]) / (r["q"] * res.dt), rel=1e-9)
    rep = ctrl.gamma_report()
    assert rep["gamma"] == 0.5 and rep["events"] == len(recs)


def test_run_problem_writes_outputs(tmp_path):
    from optformation.params import StopParams

    pr = load_problem(FILES["ex2"])
    pr = pr.replace(stop=StopParams(max_steps=40, tol=pr.stop.tol))
    summary = run_problem(pr, tmp_path, progress=False, baseline=False)
    for f in ("result.json", "trajectory.npz", "events.npz", "trajectories.png", "distance_to_formation.png",
              "controls_x.png", "controls_y.png", "min_distance.png", "headings.png", "events.png"):
        assert (tmp_path / f).is_file(), f
    assert summary["collided"] is False
    assert len(summary["events_per_agent"]) == pr.n
    with np.load(tmp_path / "events.npz") as z:
        assert z["events"].shape == (40, pr.n)
        assert int(z["events"].sum()) == sum(summary["events_per_agent"])
