"""The QP safety filter (optformation.control.safety_filter)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from optformation.control.base import AgentState, StepContext
from optformation.control.proportional import ProportionalController
from optformation.control.safety_filter import SafetyFilter, barrier_rows
from optformation.errors import SolverError, ValidationError
from optformation.geometry import EllipseArray
from optformation.params import ProportionalParams, SafetyFilterParams
from optformation.separation import distances, pairwise_distances
from optformation.errors import CollisionWarning
from optformation.proximity import ProximityCache
from optformation.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def _run(E, F, *, avoidance=None, gain=1.0, dt=0.1, max_steps=400, **kw):
    sim = Simulation(E, F, controller=ProportionalController(ProportionalParams(gain=gain)), avoidance=avoidance,
                     dt=dt, max_steps=max_steps, tol=1e-3, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CollisionWarning)
        return sim.run()


def _min_pair_distance_per_state(res):
    """Independent check: brute-force exact pairwise distances at every recorded state."""
    n = res.n
    iu = np.triu_indices(n, 1)
    return np.array([pairwise_distances(res.ellipses(k))[iu].min() for k in range(res.steps + 1)])


SWAP = (EllipseArray([[-6.0, 0.0], [6.0, 0.05]], [1.5, 1.2], [0.6, 0.8], [0.2, 1.3]), np.array([[6.0, 0.0], [-6.0, 0.05]]))


def _crossing():
    E = EllipseArray([[-7.0, 0.0], [7.0, 0.0], [0.0, -7.0], [0.0, 7.0]], [1.6, 1.2, 1.0, 1.4], [0.6, 0.5, 0.7, 0.5],
                     np.radians([0, 30, 60, 90]))
    F = np.array([[7.0, 0.0], [-7.0, 0.0], [0.0, 7.0], [0.0, -7.0]])
    return E, F


@pytest.mark.parametrize("scenario", ["swap", "crossing"])
@pytest.mark.parametrize("omega_deg", [0.0, 30.0])
def test_filter_keeps_d_safe_where_the_nominal_collides(scenario, omega_deg):
    E, F = SWAP if scenario == "swap" else _crossing()
    nominal = _run(E, F, max_steps=200)
    assert nominal.collided  # the nominal controller alone collides
    d_safe = 0.3
    prm = SafetyFilterParams(d_safe=d_safe, gamma=2.0, u_max=1.0, omega_max=math.radians(omega_deg), dt=0.1)
    res = _run(E, F, avoidance=SafetyFilter(prm), max_steps=400)
    assert not res.collided
    dmin = _min_pair_distance_per_state(res)
    assert np.all(dmin >= d_safe)
    assert res.summary()["min_clearance"] >= d_safe
    if omega_deg == 0.0:
        np.testing.assert_array_equal(res.heading_rates, 0.0)


def test_filter_equals_nominal_when_no_constraint_is_active():
    # close enough for barrier rows, but moving apart: no row binds
    E = EllipseArray([[0.0, 0.0], [3.5, 0.0], [0.0, 3.5]], 1.0, 0.6, [0.0, 0.4, 1.0])
    F = E.centers * 1.5
    filt = SafetyFilter(SafetyFilterParams(d_safe=0.2, gamma=1.0, u_max=5.0, dt=0.1))
    res = _run(E, F, avoidance=filt, gain=0.5, max_steps=30)
    assert res.info["avoidance.rows"][0] > 0  # rows were built ...
    assert np.all(res.info["avoidance.qp"] == 0)  # ... but the nominal satisfied them
    np.testing.assert_array_equal(res.controls, res.nominal_controls)
    np.testing.assert_array_equal(res.heading_rates, res.nominal_heading_rates)


def test_filter_respects_the_speed_limits():
    E, F = _crossing()
    u_max, omega = 0.7, math.radians(20.0)
    filt = SafetyFilter(SafetyFilterParams(d_safe=0.2, gamma=1.0, u_max=u_max, omega_max=omega, dt=0.1))
    res = _run(E, F, avoidance=filt, gain=5.0, max_steps=300)
    assert np.abs(res.nominal_controls).max() > 5 * u_max  # the nominal asks for much more
    assert np.abs(res.controls).max() <= u_max
    assert np.abs(res.heading_rates).max() <= omega
    assert np.any(res.info["avoidance.qp"] == 1)
    assert not res.collided and res.converged


def _one_step_context(E, dt=0.1):
    n = len(E)
    state = AgentState(0.0, 0, E.centers, E.headings, E.a, E.b, np.zeros((n, 2)))
    return StepContext(state, np.zeros((n, 2)), np.arange(n), dt, np.random.default_rng(0),
                       cache={"proximity": ProximityCache(E)})


def test_backends_agree():
    rng = np.random.default_rng(4)
    E = EllipseArray([[0.0, 0.0], [2.6, 0.4], [1.0, 2.7], [3.6, 3.0], [-2.2, 1.4]], [1.0, 0.9, 1.1, 0.8, 1.0],
                     [0.5, 0.6, 0.4, 0.5, 0.6], rng.uniform(0, np.pi, 5))
    prm = SafetyFilterParams(d_safe=0.3, gamma=5.0, u_max=2.0, omega_max=math.radians(40.0), dt=0.1)
    u = -2.0 * (E.centers - E.centers.mean(axis=0))  # everybody heads for the middle
    w = np.zeros(5)
    outs = []
    for backend in ("cvxpy", "clarabel"):
        filt = SafetyFilter(prm, backend=backend)
        ctx = _one_step_context(E)
        outs.append(filt.apply(ctx, u, w, None))
        assert filt.info()["qp"] == 1 and filt.info()["active"] >= 1
    np.testing.assert_allclose(outs[0][0], outs[1][0], atol=1e-5)
    np.testing.assert_allclose(outs[0][1], outs[1][1], atol=1e-5)
    assert not np.allclose(outs[0][0], np.clip(u, -2, 2))  # the filter did change the controls


def test_barrier_gradient_matches_finite_differences():
    rng = np.random.default_rng(8)
    n = 30
    c1 = rng.uniform(-3, 3, (n, 2))
    c2 = c1 + rng.uniform(3.0, 5.0, (n, 1)) * np.stack([np.cos(t := rng.uniform(0, 2 * np.pi, n)), np.sin(t)], 1)
    a1, b1, a2, b2 = rng.uniform(0.8, 1.5, n), rng.uniform(0.3, 0.7, n), rng.uniform(0.8, 1.5, n), rng.uniform(0.3, 0.7, n)
    p1, p2 = rng.uniform(0, np.pi, n), rng.uniform(0, np.pi, n)
    E1, E2 = EllipseArray(c1, a1, b1, p1), EllipseArray(c2, a2, b2, p2)
    r = distances(E1, E2)
    assert np.all(r.distance > 0)
    centers = np.concatenate([c1, c2])
    i, j = np.arange(n), np.arange(n, 2 * n)
    Gi, Gj = barrier_rows(centers, i, j, r.point1, r.point2, r.normal)
    eps = 1e-6

    def fd(dc1=(0, 0), dp1=0.0, dc2=(0, 0), dp2=0.0):
        plus = distances(EllipseArray(c1 + eps * np.array(dc1), a1, b1, p1 + eps * dp1),
                         EllipseArray(c2 + eps * np.array(dc2), a2, b2, p2 + eps * dp2)).distance
        minus = distances(EllipseArray(c1 - eps * np.array(dc1), a1, b1, p1 - eps * dp1),
                          EllipseArray(c2 - eps * np.array(dc2), a2, b2, p2 - eps * dp2)).distance
        return (plus - minus) / (2 * eps)

    np.testing.assert_allclose(Gi[:, 0], fd(dc1=(1, 0)), atol=1e-6)
    np.testing.assert_allclose(Gi[:, 1], fd(dc1=(0, 1)), atol=1e-6)
    np.testing.assert_allclose(Gi[:, 2], fd(dp1=1.0), atol=1e-6)
    np.testing.assert_allclose(Gj[:, 0], fd(dc2=(1, 0)), atol=1e-6)
    np.testing.assert_allclose(Gj[:, 1], fd(dc2=(0, 1)), atol=1e-6)
    np.testing.assert_allclose(Gj[:, 2], fd(dp2=1.0), atol=1e-6)


def test_infeasible_barrier_falls_back_without_approaching():
    # the pair starts closer than d_safe and the speed limit is too small to restore it in one step
    E = EllipseArray([[0.0, 0.0], [2.05, 0.0]], 1.0, 1.0, 0.0)
    prm = SafetyFilterParams(d_safe=0.5, gamma=10.0, u_max=0.01, omega_max=0.0, dt=0.1)
    u = np.array([[1.0, 0.0], [-1.0, 0.0]])  # head-on
    filt = SafetyFilter(prm)
    ctx = _one_step_context(E)
    uf, wf = filt.apply(ctx, u, np.zeros(2), None)
    assert filt.summary()["fallbacks"] == 1
    d0 = distances(E[[0]], E[[1]]).distance[0]
    d1 = distances(E[[0]].moved(0.1 * uf[:1]), E[[1]].moved(0.1 * uf[1:])).distance[0]
    assert d1 >= d0  # a pair inside d_safe does not come closer
    with pytest.raises(SolverError) as exc:
        SafetyFilter(prm, on_failure="raise").apply(_one_step_context(E), u, np.zeros(2), None)
    assert exc.value.status and "nfeasible" in exc.value.status


def test_gamma_dt_above_one_is_an_error():
    E = EllipseArray([[0.0, 0.0], [5.0, 0.0]], 1.0, 1.0, 0.0)
    filt = SafetyFilter(SafetyFilterParams(gamma=1.0, dt=0.1))
    with pytest.raises(ValidationError) as exc:
        filt.apply(_one_step_context(E, dt=2.0), np.zeros((2, 2)), np.zeros(2), None)
    assert exc.value.field == "gamma"
    with pytest.raises(ValidationError):
        SafetyFilter(SafetyFilterParams(), backend="osqp")


THESIS = sorted((ROOT / "problems" / "thesis").glob("ch[23]-*.toml"))


@pytest.mark.parametrize("path", THESIS, ids=[p.stem for p in THESIS])
def test_thesis_examples_with_the_filter_never_collide(path, tmp_path):
    from optformation.problem import load_problem
    from optformation.runs.formation import run_problem

    p = load_problem(path, method="safety-filter")
    assert p.kind == "formation"
    summary = run_problem(p, tmp_path, progress=False)
    assert summary["collided"] is False and summary["converged"] is True
    from optformation.simulation import load_result

    res = load_result(tmp_path)
    assert np.all(_min_pair_distance_per_state(res) >= p.method.d_safe)


@pytest.mark.parametrize("path", THESIS, ids=[p.stem for p in THESIS])
def test_thesis_examples_with_the_thesis_nominal_and_the_filter_never_collide(path):
    # the thesis's own controller (2.18-2.19 / 3.5-3.6) and mapping, with the filter instead of Algorithm 5
    from optformation.problem import load_problem
    from optformation.runs.formation import build_components

    base = load_problem(path)
    p = load_problem(path, method="safety-filter", overrides=[f'method.nominal="{base.method_name}"', "stop.max_steps=150"])
    parts = build_components(p)
    assert parts["controller"].name == base.method_name and parts["avoidance"].name == "safety-filter"
    sim = Simulation(p.agents.ellipses(), p.formation, controller=parts["controller"], mapper=parts["mapper"],
                     avoidance=parts["avoidance"], dt=parts["dt"], max_steps=p.stop.max_steps, tol=p.stop.tol,
                     initial_mapping=p.mapping.initial_array(p.n), seed=p.seed, displacement=True)
    res = sim.run()
    assert not res.collided
    assert np.all(_min_pair_distance_per_state(res) >= p.method.d_safe)


# -- liveness: deadlocks of the plain filter and how the filter breaks them ------------------------------------

def _swap_speeds(res):
    return np.hypot(res.controls[-1, :, 0], res.controls[-1, :, 1])


HEAD_ON = {
    # exactly symmetric head-on swaps: the plain filter's answer converges to zero velocity at d_safe
    "circles": (EllipseArray([[-5.0, 0.0], [5.0, 0.0]], 1.0, 1.0, 0.0), 0.0),
    "ellipses": (EllipseArray([[-6.0, 0.0], [6.0, 0.0]], 1.5, 0.6, 0.0), 30.0),
}


@pytest.mark.parametrize("name", sorted(HEAD_ON))
def test_head_on_deadlock_is_broken_by_the_detour(name):
    E, omega_deg = HEAD_ON[name]
    F = E.centers[::-1].copy()
    d_safe = 0.3

    def prm(bias):
        return SafetyFilterParams(d_safe=d_safe, gamma=2.0, u_max=1.0, omega_max=math.radians(omega_deg), dt=0.1,
                                  deadlock_bias=bias)

    plain = _run(E, F, avoidance=SafetyFilter(prm(0.0)), max_steps=600)
    assert not plain.collided and not plain.converged
    # deadlock: both agents far from their targets, pressed together at d_safe, not moving
    assert np.all(np.linalg.norm(plain.positions[-1] - F, axis=1) > 5.0)
    assert np.all(_swap_speeds(plain) < 1e-3)
    assert _min_pair_distance_per_state(plain)[-1] < d_safe + 1e-3
    assert plain.meta["safety-filter_stats"]["detours"] == 0

    live = _run(E, F, avoidance=SafetyFilter(prm(1.0)), max_steps=600)
    assert live.converged and not live.collided
    assert np.all(_min_pair_distance_per_state(live) >= d_safe)  # independent exact check at every state
    assert live.meta["safety-filter_stats"]["detours"] > 0
    # right-hand traffic: agent 0 (heading +x) passes below agent 1 (heading -x), which passes above
    assert live.positions[:, 0, 1].min() < -0.5 and live.positions[:, 1, 1].max() > 0.5
    assert np.all(live.positions[:, 0, 1] <= 1e-9) and np.all(live.positions[:, 1, 1] >= -1e-9)
    # no randomness: the same run again gives the same trajectory
    again = _run(E, F, avoidance=SafetyFilter(prm(1.0)), max_steps=600)
    np.testing.assert_array_equal(again.positions, live.positions)


CROSSING = {
    # two agents crossing at right angles, symmetric about the diagonal: the plain filter's answer slides the
    # pair along the diagonal into an equilibrium at d_safe (the dense backend keeps the symmetry exactly)
    "circles": EllipseArray([[-6.0, 0.0], [0.0, -6.0]], 1.0, 1.0, 0.0),
    "ellipses": EllipseArray([[-6.0, 0.0], [0.0, -6.0]], 1.4, 0.7, np.radians([0.0, 90.0])),
}


@pytest.mark.parametrize("name", sorted(CROSSING))
def test_crossing_deadlock_is_broken_by_the_detour(name):
    E = CROSSING[name]
    F = np.array([[6.0, 0.0], [0.0, 6.0]])
    d_safe = 0.2
    prm = dict(d_safe=d_safe, gamma=2.0, u_max=1.0, omega_max=0.0, dt=0.1)
    plain = _run(E, F, avoidance=SafetyFilter(SafetyFilterParams(**prm, deadlock_bias=0.0), backend="cvxpy"),
                 max_steps=800)
    assert not plain.converged and not plain.collided
    assert np.all(np.linalg.norm(plain.positions[-1] - F, axis=1) > 3.0) and np.all(_swap_speeds(plain) < 1e-3)
    live = _run(E, F, avoidance=SafetyFilter(SafetyFilterParams(**prm), backend="cvxpy"), max_steps=800)
    assert live.converged and not live.collided
    assert np.all(_min_pair_distance_per_state(live) >= d_safe)


def test_turning_deadlock_is_broken_by_the_second_order_correction():
    # two long ellipses whose slots are too close for their headings: they must turn to fit; the QP turns
    # them, but at d_safe the turning step loses a second-order term, fails the exact check and (without
    # the correction) is frozen at every step: a deadlock
    E = EllipseArray([[0.0, 6.0], [0.0, -6.0]], 3.0, 1.0, np.radians([70.0, 120.0]))
    F = np.array([[0.0, 2.0], [0.0, -2.0]])
    d_safe = 0.2
    prm = dict(d_safe=d_safe, gamma=1.0, u_max=1.0, omega_max=math.radians(30.0), dt=0.1)
    plain = _run(E, F, avoidance=SafetyFilter(SafetyFilterParams(**prm, deadlock_bias=0.0), max_corrections=0),
                 max_steps=1000)
    assert not plain.converged and not plain.collided
    assert plain.meta["safety-filter_stats"]["frozen"] > 0
    assert np.all(np.abs(plain.heading_rates[-50:]) == 0.0)  # frozen, not turning
    corrected = _run(E, F, avoidance=SafetyFilter(SafetyFilterParams(**prm, deadlock_bias=0.0)), max_steps=1000)
    assert corrected.converged and not corrected.collided
    assert corrected.meta["safety-filter_stats"]["corrections"] > 0
    assert np.all(_min_pair_distance_per_state(corrected) >= d_safe)
    both = _run(E, F, avoidance=SafetyFilter(SafetyFilterParams(**prm)), max_steps=1000)
    assert both.converged and not both.collided
    assert np.all(_min_pair_distance_per_state(both) >= d_safe)


def test_liveness_parameters_are_validated():
    for field, value in (("deadlock_bias", -0.1), ("deadlock_window", 0.0), ("deadlock_bias", float("nan"))):
        with pytest.raises(ValidationError) as exc:
            SafetyFilterParams(**{field: value})
        assert exc.value.field == field
    assert SafetyFilterParams(deadlock_bias=0.0).deadlock_bias == 0.0  # off is allowed
    for field, value in (("max_corrections", -1), ("deadlock_ratio", -0.5)):
        with pytest.raises(ValidationError) as exc:
            SafetyFilter(SafetyFilterParams(), **{field: value})
        assert exc.value.field == field


@pytest.mark.parametrize("u_max, v_max", [(1.0, 0.8), (1.0, 1.2), (5.0, 1.0)])
def test_v_max_is_respected_exactly_by_the_central_filter(u_max, v_max):
    # the disc and the box in every relation: inside, crossing, outside
    E, F = _crossing()
    prm = SafetyFilterParams(d_safe=0.2, gamma=1.0, u_max=u_max, v_max=v_max, omega_max=math.radians(20.0), dt=0.1)
    res = _run(E, F, avoidance=SafetyFilter(prm), gain=5.0, max_steps=300)
    speed = np.hypot(res.controls[..., 0], res.controls[..., 1])
    assert speed.max() <= v_max  # exactly, not to a tolerance
    assert np.abs(res.controls).max() <= u_max
    assert speed.max() > 0.9 * min(v_max, math.sqrt(2) * u_max)  # the bound is reached, not just respected
    assert np.any(res.info["avoidance.qp"] == 1)
    assert not res.collided
    assert np.all(_min_pair_distance_per_state(res) >= 0.2)


def test_central_qp_with_v_max_agrees_with_the_agent_kernel_on_one_agent():
    # one agent against a fixed obstacle row: both solvers answer the same projection
    E = EllipseArray([[0.0, 0.0], [2.3, 0.0]], 1.0, 1.0, 0.0)
    prm = SafetyFilterParams(d_safe=0.1, gamma=5.0, u_max=2.0, v_max=1.0, omega_max=0.0, dt=0.1)
    u = np.array([[3.0, 1.0], [0.0, 0.0]])
    filt = SafetyFilter(prm)
    uc, _ = filt.apply(_one_step_context(E), u, np.zeros(2), None)
    from optformation.control.decentralised import DecentralisedFilter

    ud, _ = DecentralisedFilter(prm, exchange_plans=False).apply(_one_step_context(E), u, np.zeros(2), None)
    # central: agent 0 may use the whole budget (agent 1 stays); with v_max both answers lie on |u| = 1
    assert math.hypot(*uc[0]) == pytest.approx(1.0, abs=1e-6)
    assert math.hypot(*ud[0]) <= 1.0
    # the decentralised agent takes half of the budget gamma (d - d_safe): n.u <= gamma (d - d_safe) / 2
    assert ud[0, 0] <= 0.5 * 5.0 * (0.3 - 0.1) + 1e-9
    assert uc[0, 0] <= 5.0 * (0.3 - 0.1) + 1e-9


@pytest.mark.parametrize("name", ["ch2-example1", "ch2-example2"])
def test_thesis_examples_with_the_decentralised_filter_never_collide(name):
    from optformation.problem import load_problem
    from optformation.runs.formation import simulate_problem

    path = ROOT / "problems" / "thesis" / f"{name}.toml"
    p = load_problem(path, method="safety-filter", overrides=['method.filter="decentralised"'])
    res = simulate_problem(p)
    assert res.meta["avoidance"] == "decentralised-filter"
    assert not res.collided and res.converged
    assert np.all(_min_pair_distance_per_state(res) >= p.method.d_safe)


def test_backends_agree_with_v_max():
    # the second-order cones in the dense (cvxpy) and the direct clarabel assemblies: the same answer
    E = EllipseArray([[0.0, 0.0], [2.6, 0.4], [1.0, 2.7]], 1.0, 1.0, 0.0)
    prm = SafetyFilterParams(d_safe=0.3, gamma=5.0, u_max=2.0, v_max=1.5, omega_max=0.0, dt=0.1)
    u = -2.0 * (E.centers - E.centers.mean(axis=0))
    outs = [SafetyFilter(prm, backend=be).apply(_one_step_context(E), u, np.zeros(3), None)[0]
            for be in ("cvxpy", "clarabel")]
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-5)
    for o in outs:
        assert np.all(np.hypot(o[:, 0], o[:, 1]) <= 1.5)
    assert np.any(np.hypot(outs[1][:, 0], outs[1][:, 1]) > 1.5 - 1e-6)  # the cone binds
