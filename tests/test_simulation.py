"""The simulation loop (optformation.simulation) tested with the proportional controller."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from optformation.control.base import AvoidanceStep, Controller, RotationStep
from optformation.control.proportional import ProportionalController
from optformation.errors import ValidationError
from optformation.geometry import EllipseArray
from optformation.params import ProportionalParams
from optformation.separation import distances, pairwise_distances
from optformation.errors import CollisionError, CollisionWarning, InitialOverlapError
from optformation.proximity import ProximityCache, sweep_min_distance, swept_pairs
from optformation.simulation import (
    Simulation,
    formation_error,
    load_result,
)


def _spread_agents(n=4, spacing=10.0, seed=0):
    rng = np.random.default_rng(seed)
    centers = np.stack([np.arange(n) * spacing, rng.uniform(-1, 1, n)], axis=1)
    return EllipseArray(centers, rng.uniform(1.0, 2.0, n), rng.uniform(0.4, 0.9, n), rng.uniform(0, np.pi, n))


def _sim(agents, formation, gain=0.5, dt=0.2, **kw):
    kw.setdefault("max_steps", 500)
    kw.setdefault("tol", 1e-6)
    disp = kw.pop("displacement", False)
    return Simulation(agents, formation, controller=ProportionalController(ProportionalParams(gain=gain), displacement=disp),
                      dt=dt, **kw)


# ---------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------

def test_absolute_proportional_decays_geometrically():
    E = _spread_agents(4)
    perm = np.array([1, 0, 3, 2])
    # slot perm[i] of agent i is a short move away (no crossings)
    F = (E.centers + np.array([[0.5, 3.0], [-0.5, 2.0], [0.3, -2.5], [1.0, 2.0]]))[np.argsort(perm)]
    gain, dt, tol = 0.5, 0.2, 1e-6
    res = _sim(E, F, gain, dt, initial_mapping=perm, tol=tol).run()
    q = 1.0 - gain * dt
    e0 = E.centers - F[perm]
    k = np.arange(res.steps + 1)
    expected = F[perm][None] + q ** k[:, None, None] * e0[None]
    np.testing.assert_allclose(res.positions, expected, rtol=0, atol=1e-11)
    # stops at the first k with sum_i |e_i| q^k <= tol
    E0 = np.hypot(*e0.T).sum()
    assert res.converged
    assert res.steps == math.ceil(math.log(tol / E0) / math.log(q))
    np.testing.assert_allclose(res.formation_error, E0 * q ** k, rtol=1e-9, atol=1e-12)
    assert not res.collided
    np.testing.assert_allclose(res.stop_error, res.formation_error, rtol=1e-12)


def test_displacement_form_keeps_centroid_and_decays():
    E = _spread_agents(5, seed=3)
    F = np.array([[0, 0], [10, 0], [20, 0], [30, 0], [40, 0]], dtype=float) + np.array([100.0, -50.0])
    gain, dt = 1.0, 0.3
    res = _sim(E, F, gain, dt, displacement=True, tol=1e-8).run()
    q = 1.0 - gain * dt
    centroid = res.positions.mean(axis=1)
    np.testing.assert_allclose(centroid, centroid[0][None].repeat(len(centroid), 0), atol=1e-10)
    k = np.arange(res.steps + 1)
    np.testing.assert_allclose(res.formation_error, res.formation_error[0] * q ** k, rtol=1e-8, atol=1e-12)
    assert res.converged and res.summary()["formation_error_kind"] == "displacement"
    # the final displacements are those of F
    d = res.positions[-1] - res.positions[-1][0]
    np.testing.assert_allclose(d, F - F[0], atol=1e-7)


class _Hold(Controller):
    """Desired positions = current positions: a fixed point away from the formation."""

    name = "hold"
    displacement = False

    def desired(self, ctx):
        return np.array(ctx.state.positions)

    def control(self, ctx, desired):
        return np.zeros((ctx.state.n, 2)), np.zeros(ctx.state.n)


def test_a_fixed_point_short_of_the_formation_is_stalled_not_converged():
    E = _spread_agents(3)
    res = Simulation(E, E.centers + 5.0, controller=_Hold(), dt=0.1, max_steps=50, tol=1e-3).run()
    assert res.steps == 0 and not res.converged and res.stalled
    s = res.summary()
    assert s["stalled"] is True and s["converged"] is False and s["time_to_formation"] is None
    assert s["formation_error"] == pytest.approx(3 * 5.0 * math.sqrt(2))


def test_formation_error_definition():
    p = np.array([[1.0, 1.0], [3.0, 1.0], [2.0, 4.0]])
    f = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 3.0]])
    assert formation_error(p, f, [0, 1, 2]) == pytest.approx(3 * math.sqrt(2))
    assert formation_error(p, f, [0, 1, 2], displacement=True) == pytest.approx(0.0, abs=1e-12)
    assert formation_error(p, f, [1, 0, 2], displacement=True) > 1.0


# ---------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------

class _Spin(RotationStep):
    name = "spin"

    def __init__(self, rates):
        self.rates = np.asarray(rates, dtype=float)

    def apply(self, ctx, u, u_phi):
        return self.rates.copy()


def test_records_shapes_and_contents():
    E = _spread_agents(4, spacing=6.0, seed=1)
    F = E.centers + np.array([[0.0, 8.0], [1.0, 7.0], [-1.0, 9.0], [0.5, 8.5]])
    rates = np.array([0.1, -0.2, 0.0, 0.3])
    res = Simulation(E, F, controller=ProportionalController(ProportionalParams(gain=0.8)), rotation=_Spin(rates),
                     dt=0.25, max_steps=12, tol=1e-9).run()
    T, N, S = 13, 4, 12
    assert res.steps == S and not res.converged
    assert res.t.shape == (T,) and res.positions.shape == (T, N, 2) and res.headings.shape == (T, N)
    assert res.controls.shape == (S, N, 2) and res.heading_rates.shape == (S, N)
    assert res.desired.shape == (T, N, 2) and res.mapping.shape == (T, N)
    assert res.min_distance.shape == (T, N) and res.formation_error.shape == (T,)
    np.testing.assert_allclose(res.t, 0.25 * np.arange(T))
    # the dynamics (2.7): Euler steps with the recorded controls
    np.testing.assert_allclose(np.diff(res.positions, axis=0), 0.25 * res.controls, atol=1e-12)
    np.testing.assert_allclose(np.diff(res.headings, axis=0), 0.25 * res.heading_rates, atol=1e-12)
    np.testing.assert_allclose(res.heading_rates, np.tile(rates, (S, 1)))
    np.testing.assert_allclose(res.desired, np.tile(F, (T, 1, 1)))
    np.testing.assert_array_equal(res.mapping, np.tile(np.arange(N), (T, 1)))
    np.testing.assert_allclose(res.nominal_controls, res.controls)
    # exact nearest-neighbour distances, against brute force
    for k in range(T):
        D = pairwise_distances(res.ellipses(k))
        np.fill_diagonal(D, np.inf)
        np.testing.assert_allclose(res.min_distance[k], D.min(axis=1), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(res.nearest[k], D.argmin(axis=1))
    s = res.summary()
    assert s["steps"] == S and s["min_clearance"] == pytest.approx(res.min_distance.min())
    assert s["collided"] is False and s["n_collisions"] == 0
    np.testing.assert_allclose(s["path_length"], np.hypot(*np.diff(res.positions, axis=0).T).sum())


class _Switch:
    """A mapper that swaps two slots at given steps (and counts its calls)."""

    name = "switch"

    def __init__(self, at):
        self.at = set(at)

    def reset(self, initial=None, seed=None):
        self.k = 0
        self.perm = np.array(initial)

    def step(self, ctx):
        if self.k in self.at:
            self.perm = self.perm.copy()
            self.perm[[0, 1]] = self.perm[[1, 0]]
        self.k += 1
        return self.perm.copy()


def test_mapping_changes_are_recorded_as_communications():
    E = _spread_agents(3, spacing=8.0)
    F = E.centers + 20.0
    res = Simulation(E, F, controller=ProportionalController(), mapper=_Switch({2, 5}), dt=0.1,
                     max_steps=8, tol=1e-9).run()
    assert res.communications.tolist() == [0, 0, 2, 0, 0, 2, 0, 0, 0]
    assert res.mapping[3].tolist() == [1, 0, 2] and res.mapping[6].tolist() == [0, 1, 2]
    assert res.summary()["communication"] == 4 and res.summary()["mapping_changes"] == 2


def test_save_load_roundtrip(tmp_path):
    E = _spread_agents(3, seed=2)
    res = _sim(E, E.centers + [3.0, 4.0], max_steps=20).run()
    paths = res.save(tmp_path)
    with np.load(paths["trajectory"]) as data:
        assert data["t"].shape == (res.steps + 1,)
        assert data["positions"].shape == (res.steps + 1, 3, 2)
        assert data["headings"].shape == (res.steps + 1, 3)
    summary = json.loads(paths["result"].read_text())
    for key in ("converged", "steps", "formation_error", "min_clearance", "collided", "collisions", "timing"):
        assert key in summary
    back = load_result(tmp_path)
    for name in ("t", "positions", "headings", "mapping", "desired", "controls", "heading_rates", "min_distance",
                 "formation_error", "stop_error", "communications", "a", "b", "formation"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    assert back.converged == res.converged and back.collisions == res.collisions
    assert back.summary()["formation_error"] == summary["formation_error"]


# ---------------------------------------------------------------------------
# determinism
# ---------------------------------------------------------------------------

class _Noisy(Controller):
    """Proportional control plus noise from the run's stream."""

    name = "noisy"

    def desired(self, ctx):
        return ctx.formation[ctx.mapping]

    def control(self, ctx, desired):
        return 0.5 * (desired - ctx.state.positions) + ctx.rng.normal(0, 0.3, (ctx.state.n, 2)), np.zeros(ctx.state.n)


class _RandomMapper(_Switch):
    """Swaps two random slots at every step, from its own seeded stream."""

    def reset(self, initial=None, seed=None):
        self.rng = np.random.default_rng(seed)
        self.perm = np.array(initial)

    def step(self, ctx):
        a, b = self.rng.choice(len(self.perm), 2, replace=False)
        self.perm = self.perm.copy()
        self.perm[[a, b]] = self.perm[[b, a]]
        return self.perm.copy()


@pytest.mark.filterwarnings("ignore::optformation.errors.CollisionWarning")
def test_same_seed_same_run_and_different_seed_differs():
    E = _spread_agents(4, spacing=12.0)
    F = E.centers + np.array([0.0, 15.0])

    def run(seed):
        return Simulation(E, F, controller=_Noisy(), mapper=_RandomMapper(()), dt=0.1, max_steps=25, tol=1e-9,
                          seed=seed).run()

    r1, r2, r3 = run(7), run(7), run(8)
    np.testing.assert_array_equal(r1.positions, r2.positions)
    np.testing.assert_array_equal(r1.mapping, r2.mapping)
    assert not np.array_equal(r1.positions, r3.positions)
    assert not np.array_equal(r1.mapping, r3.mapping)


# ---------------------------------------------------------------------------
# the audit
# ---------------------------------------------------------------------------

def test_audit_catches_a_collision_between_samples():
    # two discs swap places in one step: the end points are 8 apart, but they pass through each other
    E = EllipseArray([[-5.0, 0.0], [5.0, 0.0]], 1.0, 1.0, 0.0)
    F = np.array([[5.0, 0.0], [-5.0, 0.0]])
    sim = Simulation(E, F, controller=ProportionalController(), dt=1.0, max_steps=3, tol=1e-6)
    with pytest.warns(CollisionWarning, match="COLLISION"):
        res = sim.run()
    # the samples themselves miss it
    assert res.steps == 1 and res.converged
    assert np.all(res.min_distance == 8.0)
    # independent check: halfway through, the discs coincide
    mid = distances(E[[0]].moved([[5.0, 0.0]]), E[[1]].moved([[-5.0, 0.0]]))
    assert mid.overlap[0]
    s = res.summary()
    assert s["collided"] is True and s["n_collisions"] == 1
    step, i, j, d = res.collisions[0]
    assert (step, i, j) == (0, 0, 1) and d <= 1e-9
    # where a collision is an error
    with pytest.raises(CollisionError) as info:
        res.raise_if_collided()
    assert info.value.pair == (0, 1) and info.value.distance == d


def test_audit_does_not_report_a_near_miss():
    # the discs pass each other with a clearance of 1e-3 at mid-step
    gap = 1e-3
    E = EllipseArray([[-5.0, 0.0], [5.0, 2.0 + gap]], 1.0, 1.0, 0.0)
    F = np.array([[5.0, 0.0], [-5.0, 2.0 + gap]])
    res = Simulation(E, F, controller=ProportionalController(), dt=1.0, max_steps=3, tol=1e-6).run()
    assert not res.collided
    # independent dense sampling of the step: the true minimum is the gap
    s = np.linspace(0, 1, 2001)
    c0 = np.array([-5.0, 0.0]) + s[:, None] * [10.0, 0.0]
    c1 = np.array([5.0, 2.0 + gap]) - s[:, None] * [10.0, 0.0]
    d = np.hypot(*(c1 - c0).T) - 2.0
    assert d.min() == pytest.approx(gap, rel=1e-6)
    assert res.audit_min_distance[0] == pytest.approx(gap, rel=1e-3)


def test_sweep_bound_agrees_with_dense_sampling():
    rng = np.random.default_rng(5)
    n = 12
    c = rng.uniform(-6, 6, (n, 2))
    a = rng.uniform(0.5, 1.5, n)
    b = rng.uniform(0.2, 0.5, n) * a
    phi = rng.uniform(0, np.pi, n)
    u = rng.normal(0, 4.0, (n, 2))
    w = rng.normal(0, 1.0, n)
    dt = 1.0
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    E0 = EllipseArray(c, a, b, phi)
    E1 = EllipseArray(c + dt * u, a, b, phi + dt * w)
    # keep pairs apart at both ends, so only the sweep can decide
    d0 = distances(E0[pairs[:, 0]], E0[pairs[:, 1]]).distance
    d1 = distances(E1[pairs[:, 0]], E1[pairs[:, 1]]).distance
    keep = (d0 > 0) & (d1 > 0)
    pairs, d0, d1 = pairs[keep], d0[keep], d1[keep]
    res = sweep_min_distance(c, phi, a, b, u, w, dt, pairs, d0, d1, tol=1e-9)
    K = 1001
    s = np.linspace(0, dt, K)
    i, j = pairs[:, 0], pairs[:, 1]
    S = s[:, None, None]
    Ei = EllipseArray((c[i] + S * u[i]).reshape(-1, 2), np.tile(a[i], K), np.tile(b[i], K), (phi[i] + S[..., 0] * w[i]).ravel())
    Ej = EllipseArray((c[j] + S * u[j]).reshape(-1, 2), np.tile(a[j], K), np.tile(b[j], K), (phi[j] + S[..., 0] * w[j]).ravel())
    dense = distances(Ei, Ej).distance.reshape(K, len(pairs))
    truly = dense.min(axis=0) <= 0.0
    assert truly.any() and (~truly).any()  # the scenario exercises both outcomes
    # every pair that really collides is reported ...
    assert np.all(res["collided"][truly])
    # ... and a reported pair comes within contact somewhere: between samples the distance
    # changes by at most V * ds / 2 (V the pair's Lipschitz constant)
    r = np.maximum(a, b)
    speed = np.hypot(*u.T) + r * np.abs(w)
    slack = (speed[i] + speed[j]) * (s[1] - s[0]) / 2
    assert np.all((dense.min(axis=0) <= 1e-3 + slack)[res["collided"]])
    # the sampled minimum is never below the true minimum
    assert np.all(res["distance"] >= dense.min(axis=0) - slack - 1e-12)


# ---------------------------------------------------------------------------
# culling
# ---------------------------------------------------------------------------

def test_culling_finds_the_same_pairs_as_brute_force():
    rng = np.random.default_rng(11)
    n = 80
    E = EllipseArray(rng.uniform(0, 40, (n, 2)), rng.uniform(0.5, 2.5, n), rng.uniform(0.2, 1.0, n),
                     rng.uniform(0, np.pi, n))
    D = pairwise_distances(E)
    np.fill_diagonal(D, np.inf)
    cache = ProximityCache(E)
    for R in (0.5, 2.0, 5.0, 1.0):
        pd = cache.query(R)
        got = set(zip(pd.i.tolist(), pd.j.tolist()))
        iu, ju = np.nonzero(np.triu(D <= R, 1))
        assert got == set(zip(iu.tolist(), ju.tolist()))
        np.testing.assert_allclose(pd.distance, D[pd.i, pd.j], atol=1e-12)
    # far fewer exact evaluations than n (n - 1) / 2
    assert cache.evaluations < 0.5 * n * (n - 1) / 2
    nd, ni = ProximityCache(E).nearest()
    np.testing.assert_allclose(nd, D.min(axis=1), atol=1e-12)
    np.testing.assert_array_equal(ni, D.argmin(axis=1))


def test_nearest_for_isolated_agents():
    # one agent far from a cluster: its nearest neighbour is beyond every cached reach
    centers = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0], [3.0, 3.0], [1.5, 1.5], [200.0, 50.0]])
    E = EllipseArray(centers, 0.6, 0.3, [0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    D = pairwise_distances(E)
    np.fill_diagonal(D, np.inf)
    nd, ni = ProximityCache(E).nearest()
    np.testing.assert_allclose(nd, D.min(axis=1), atol=1e-12)
    np.testing.assert_array_equal(ni, D.argmin(axis=1))


@pytest.mark.parametrize("seed", range(8))
def test_nearest_equals_brute_force_on_mixed_shapes(seed):
    # the k-nearest search evaluates exact distances only where the inscribed and bounding discs
    # allow the pair to be the nearest: long thin ellipses, circles and mixtures, dense and sparse
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 60))
    a = rng.uniform(0.2, 3.0, n)
    ratio = rng.choice([1.0, 0.9, 0.3, 0.05], n)
    b = a * ratio
    flip = rng.random(n) < 0.3  # some with b > a
    a[flip], b[flip] = b[flip], a[flip].copy()
    side = rng.choice([5.0, 20.0, 200.0])
    E = EllipseArray(rng.uniform(0, side, (n, 2)), a, b, rng.uniform(-np.pi, np.pi, n))
    D = pairwise_distances(E)
    np.fill_diagonal(D, np.inf)
    nd, ni = ProximityCache(E).nearest()
    np.testing.assert_allclose(nd, D.min(axis=1), atol=1e-12)
    np.testing.assert_array_equal(ni, D.argmin(axis=1))


def test_nearest_ties_go_to_the_lowest_index():
    # equal circles on an integer lattice: every interior agent has four nearest at the same distance
    g = np.arange(6.0)
    centers = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)[::-1].copy()
    E = EllipseArray(centers, 0.25, 0.25, 0.0)
    D = pairwise_distances(E)
    np.fill_diagonal(D, np.inf)
    nd, ni = ProximityCache(E).nearest()
    np.testing.assert_allclose(nd, D.min(axis=1), atol=1e-12)
    np.testing.assert_array_equal(ni, D.argmin(axis=1))  # argmin: the first, lowest index


def test_swept_pairs_contains_every_pair_that_meets():
    rng = np.random.default_rng(2)
    n = 40
    c = rng.uniform(0, 30, (n, 2))
    a = rng.uniform(0.5, 1.5, n)
    b = 0.5 * a
    phi = rng.uniform(0, np.pi, n)
    u = rng.normal(0, 3.0, (n, 2))
    w = rng.normal(0, 1.0, n)
    got = set(map(tuple, swept_pairs(c, u, np.maximum(a, b), 1.0).tolist()))
    for s in np.linspace(0, 1, 21):
        D = pairwise_distances(EllipseArray(c + s * u, a, b, phi + s * w))
        iu, ju = np.nonzero(np.triu(D <= 0.0, 1))
        assert set(zip(iu.tolist(), ju.tolist())) <= got
    assert len(got) < n * (n - 1) / 2


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------

def test_initial_overlap_is_an_error_naming_the_pair():
    E = EllipseArray([[0.0, 0.0], [10.0, 0.0], [11.5, 0.0]], 1.0, 0.5, 0.0)
    with pytest.raises(InitialOverlapError) as exc:
        _sim(E, np.zeros((3, 2)) + [[0, 5], [5, 5], [10, 5]])
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, ValidationError)
    assert exc.value.pair == (1, 2) and exc.value.distance == 0.0
    assert "agents 1 and 2" in str(exc.value) and "identities 2 and 3" in str(exc.value)


def test_initial_contact_is_an_error():
    E = EllipseArray([[0.0, 0.0], [2.0, 0.0]], 1.0, 1.0, 0.0)  # touching discs
    with pytest.raises(InitialOverlapError) as exc:
        _sim(E, [[0.0, 5.0], [5.0, 5.0]])
    assert exc.value.pair == (0, 1) and exc.value.distance <= 1e-9
    # just apart is fine
    _sim(EllipseArray([[0.0, 0.0], [2.001, 0.0]], 1.0, 1.0, 0.0), [[0.0, 5.0], [5.0, 5.0]])


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"formation": np.zeros((2, 2))}, "formation"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -1.0}, "dt"),
        ({"max_steps": 0}, "max_steps"),
        ({"tol": 0.0}, "tol"),
        ({"initial_mapping": [0, 0, 1]}, "initial_mapping"),
        ({"initial_mapping": [0, 1]}, "initial_mapping"),
        ({"initial_mapping": [0, 1, 3]}, "initial_mapping"),
    ],
)
def test_bad_arguments(kw, field):
    E = _spread_agents(3)
    args = {"formation": E.centers + 5.0, "dt": 0.1, "max_steps": 10, "tol": 1e-3}
    args.update(kw)
    formation = args.pop("formation")
    with pytest.raises(ValidationError) as exc:
        Simulation(E, formation, controller=ProportionalController(), **args)
    assert exc.value.field == field


def test_a_mapper_returning_a_non_permutation_is_an_error():
    class Bad(_Switch):
        def step(self, ctx):
            return np.zeros(len(self.perm), dtype=int)

    E = _spread_agents(3)
    sim = Simulation(E, E.centers + 5, controller=ProportionalController(), mapper=Bad(()), dt=0.1, max_steps=5, tol=1e-3)
    with pytest.raises(ValidationError, match="not a permutation"):
        sim.run()


def test_a_part_returning_the_wrong_shape_is_an_error():
    class Bad(AvoidanceStep):
        name = "bad"

        def apply(self, ctx, u, u_phi, desired):
            return u[:1], u_phi

    E = _spread_agents(3)
    sim = Simulation(E, E.centers + 5, controller=ProportionalController(), avoidance=Bad(), dt=0.1, max_steps=5, tol=1e-3)
    with pytest.raises(ValidationError, match="bad.apply"):
        sim.run()


def test_rotation_after_the_safety_filter_is_refused():
    from optformation.control.safety_filter import SafetyFilter

    E = _spread_agents(3)
    with pytest.raises(ValidationError) as exc:
        Simulation(E, E.centers + 5, controller=ProportionalController(), avoidance=SafetyFilter(),
                   rotation=_Spin(np.zeros(3)), dt=0.1, max_steps=5, tol=1e-3)
    assert exc.value.field == "rotation"


# ---------------------------------------------------------------------------
# the runner
# ---------------------------------------------------------------------------

CROSSING = """
[problem]
name = "crossing"
kind = "formation"
seed = 0

[agents]
x = [-6, 6, 0, 0]
y = [0, 0, -6, 6]
a = [1.5, 1.2, 1.0, 1.4]
b = [0.6, 0.5, 0.7, 0.5]
heading_deg = [0, 30, 60, 90]

[formation]
points = [[6, 0], [-6, 0], [0, 6], [0, -6]]

[method]
name = "safety-filter"
d_safe = 0.2
dt = 0.1

[mapping]
name = "fixed"

[stop]
max_steps = 400
tol = 1e-3
"""


def test_run_problem_writes_outputs(tmp_path):
    from optformation.problem import loads_problem
    from optformation.runs.formation import run_problem

    p = loads_problem(CROSSING)
    summary = run_problem(p, tmp_path, progress=False)
    for name in ("result.json", "trajectory.npz", "trajectories.png", "min_distance.png", "headings.png",
                 "formation_error.png", "controls_x.png", "controls_y.png"):
        assert (tmp_path / name).is_file(), name
    on_disk = json.loads((tmp_path / "result.json").read_text())
    assert on_disk["collided"] is False and summary["collided"] is False
    assert on_disk["min_clearance"] >= 0.2
    assert summary["problem"] == "crossing" and summary["method"] == "safety-filter"


def test_a_collided_run_is_loud_and_exits_3(tmp_path, monkeypatch, capsys):
    import argparse

    from optformation.commands import run as runner
    from optformation.runs import formation

    real = formation.build_components

    def without_avoidance(problem):
        parts = real(problem)
        parts["avoidance"] = None  # the nominal controller alone: the agents cross
        return parts

    monkeypatch.setattr(formation, "build_components", without_avoidance)
    path = tmp_path / "crossing.toml"
    path.write_text(CROSSING)
    args = argparse.Namespace(problem=str(path), out=str(tmp_path / "out"), method=None, overrides=[],
                              animate=False, quiet=True)
    assert runner.run(args) == runner.EXIT_COLLIDED
    err = capsys.readouterr().err
    assert "WARNING: COLLISION" in err
    summary = json.loads((tmp_path / "out" / "result.json").read_text())
    assert summary["collided"] is True and summary["n_collisions"] >= 1


def test_an_uncertified_step_is_not_a_collision():
    # rotating ellipses passing close: with a bisection depth of 1 the audit cannot certify the step,
    # and it has no sample in contact: uncertified, not collided
    from optformation.proximity import sweep_min_distance

    c = np.array([[-1.0, 0.0], [1.0, 1.9]])
    a, b = np.array([1.0, 1.0]), np.array([0.2, 0.2])
    u = np.array([[1.0, 0.0], [-1.0, 0.0]])
    w = np.array([1.0, -1.0])
    E0 = EllipseArray(c, a, b, [0.0, 0.0])
    E1 = EllipseArray(c + u, a, b, [1.0, -1.0])
    d0 = distances(E0[[0]], E0[[1]]).distance
    d1 = distances(E1[[0]], E1[[1]]).distance
    shallow = sweep_min_distance(c, np.zeros(2), a, b, u, w, 1.0, np.array([[0, 1]]), d0, d1, max_depth=1)
    assert not shallow["collided"][0] and shallow["uncertified"][0]
    # independently: dense sampling finds no contact during the step
    s = np.linspace(0.0, 1.0, 401)
    dense = [distances(EllipseArray(c[[0]] + t * u[[0]], a[:1], b[:1], [t]),
                       EllipseArray(c[[1]] + t * u[[1]], a[1:], b[1:], [-t])).distance[0] for t in s]
    assert min(dense) > 1e-3
    deep = sweep_min_distance(c, np.zeros(2), a, b, u, w, 1.0, np.array([[0, 1]]), d0, d1)
    assert not deep["collided"][0] and not deep["uncertified"][0]


def test_a_step_beyond_the_scale_of_the_scene_names_dt():
    E = EllipseArray([[0.0, 0.0], [4.0, 0.0]], 1.0, 1.0, 0.0)
    F = np.array([[10.0, 0.0], [14.0, 0.0]])
    sim = Simulation(E, F, controller=ProportionalController(), dt=1e300, max_steps=3, tol=1e-6)
    with pytest.raises(ValidationError) as exc:
        sim.run()
    assert exc.value.field == "dt"


def test_remap_every_calls_the_mapper_every_k_states():
    from optformation.assignment import ExactMapper

    E = EllipseArray([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]], 0.5, 0.5, 0.0)
    F = np.array([[5.0, 5.0], [0.0, 6.0], [6.0, 0.0]])

    class Counting(ExactMapper):
        calls = 0

        def step(self, ctx):
            Counting.calls += 1
            return super().step(ctx)

    res = Simulation(E, F, controller=ProportionalController(), mapper=Counting(), dt=0.1, max_steps=25, tol=1e-9,
                     remap_every=10).run()
    assert Counting.calls == len(range(0, res.steps + 1, 10))
    Counting.calls = 0
    Simulation(E, F, controller=ProportionalController(), mapper=Counting(), dt=0.1, max_steps=25, tol=1e-9,
               remap_every=None).run()
    assert Counting.calls == 1


def test_the_swept_distance_of_two_circles_is_exact():
    # closed form against dense sampling of |dc + s dw| - r_i - r_j (and a contact found as such)
    rng = np.random.default_rng(11)
    P = 200
    c = rng.uniform(-5, 5, (2 * P, 2))
    r = rng.uniform(0.2, 1.0, 2 * P)
    u = rng.uniform(-20, 20, (2 * P, 2))
    pairs = np.stack([np.arange(P), np.arange(P, 2 * P)], axis=1)
    i, j = pairs[:, 0], pairs[:, 1]
    d0 = np.hypot(*(c[j] - c[i]).T) - r[i] - r[j]
    d1 = np.hypot(*(c[j] + u[j] - c[i] - u[i]).T) - r[i] - r[j]
    keep = (d0 > 1e-3) & (d1 > 1e-3)
    pairs, i, j, d0, d1 = pairs[keep], i[keep], j[keep], d0[keep], d1[keep]
    res = sweep_min_distance(c, np.zeros(2 * P), r, r, u, rng.normal(size=2 * P), 1.0, pairs, d0, d1)
    s = np.linspace(0.0, 1.0, 20001)
    rel = (c[j] - c[i])[:, None, :] + s[None, :, None] * (u[j] - u[i])[:, None, :]
    dense = np.hypot(rel[..., 0], rel[..., 1]).min(axis=1) - r[i] - r[j]
    np.testing.assert_allclose(np.maximum(res["distance"], 0.0), np.maximum(dense, 0.0), atol=2e-3)
    assert np.all(res["distance"] <= np.maximum(dense, 0.0) + 1e-12)  # the exact minimum is below every sample
    np.testing.assert_array_equal(res["collided"], dense <= 0.0)
    assert not res["uncertified"].any()


# ---------------------------------------------------------------------------
# the no-progress stall (stall_window)
# ---------------------------------------------------------------------------

def _first_no_progress_stop(fe, W, rho):
    """The rule recomputed from the recorded errors: the first state k >= W with B(k - W) - B(k) < rho B(k - W)."""
    best = np.minimum.accumulate(np.asarray(fe, dtype=float))
    for k in range(W, len(best)):
        if best[k - W] - best[k] < rho * best[k - W]:
            return k
    return None


@pytest.mark.parametrize("rho, stops", [(0.5, False), (0.7, True)])
def test_stall_window_against_the_closed_form_of_geometric_decay(rho, stops):
    # proportional control: e_k = e_0 q^k, so over a window of W steps the best error falls by the
    # fraction 1 - q^W = 1 - 0.9^10 = 0.651: the rule stops the run at state W exactly when rho > 0.651
    E = _spread_agents(4)
    F = E.centers + np.array([[0.5, 3.0], [-0.5, 2.0], [0.3, -2.5], [1.0, 2.0]])
    gain, dt, W = 0.5, 0.2, 10
    plain = _sim(E, F, gain, dt, tol=1e-6).run()
    res = _sim(E, F, gain, dt, tol=1e-6, stall_window=W * dt, stall_ratio=rho).run()
    assert (1 - (1 - gain * dt) ** W < rho) == stops
    if stops:
        assert res.steps == W and res.stalled and not res.converged
        assert res.stop_reason.startswith("stalled: no progress")
    else:
        assert res.converged and not res.stalled and res.steps == plain.steps
        np.testing.assert_array_equal(res.positions, plain.positions)


class _ToAndFro(Controller):
    """Every agent steps 1 to the right, then back, for ever: the formation error oscillates, never improving."""

    name = "to-and-fro"
    displacement = False

    def desired(self, ctx):
        sign = 1.0 if ctx.state.step % 2 == 0 else -1.0
        return np.array(ctx.state.positions) + sign * np.array([1.0, 0.0])

    def control(self, ctx, desired):
        return (desired - ctx.state.positions) / ctx.dt, np.zeros(ctx.state.n)


def test_an_oscillating_run_stalls_after_the_window_instead_of_running_to_max_steps():
    E = _spread_agents(3)
    F = E.centers + np.array([3.0, 4.0])
    dt, window, rho = 0.1, 2.0, 0.01
    capped = Simulation(E, F, controller=_ToAndFro(), dt=dt, max_steps=300, tol=1e-3).run()
    assert capped.steps == 300 and not capped.stalled and capped.stop_reason == "max_steps"
    res = Simulation(E, F, controller=_ToAndFro(), dt=dt, max_steps=300, tol=1e-3,
                     stall_window=window, stall_ratio=rho).run()
    W = round(window / dt)
    k = _first_no_progress_stop(capped.formation_error, W, rho)
    assert k is not None and res.steps == k
    assert res.stalled and not res.converged and "fell by less than 1 %" in res.stop_reason
    np.testing.assert_array_equal(res.positions, capped.positions[: k + 1])


@pytest.mark.parametrize("kw, field", [({"stall_window": 0.0}, "stall_window"), ({"stall_window": -1.0}, "stall_window"),
                                       ({"stall_ratio": 0.0}, "stall_ratio"), ({"stall_ratio": 1.0}, "stall_ratio"),
                                       ({"stall_window": 1.0, "arrival_tol": 0.1}, "stall_window")])
def test_stall_window_arguments_are_checked(kw, field):
    E = _spread_agents(3)
    with pytest.raises(ValidationError) as err:
        _sim(E, E.centers + 1.0, **kw)
    assert err.value.field == field


def test_the_stop_table_reaches_the_formation_simulation():
    # [stop] stall_window/stall_ratio and max_wall_s of a problem file are the simulation's
    from optformation.problem import generate_problem, problem_from_dict, problem_to_dict
    from optformation.runs.formation import simulate_problem

    pb = generate_problem("formation", 6, seed=3, shape="circle")
    base = problem_to_dict(pb)

    def with_stop(**stop):
        d = dict(base)
        d["stop"] = {**base.get("stop", {}), **stop}
        return problem_from_dict(d)

    plain = simulate_problem(with_stop(max_steps=60))
    res = simulate_problem(with_stop(max_steps=60, stall_window=1.0, stall_ratio=0.999))
    W = round(1.0 / plain.dt)
    assert res.stalled and res.steps == _first_no_progress_stop(plain.formation_error, W, 0.999)
    walled = simulate_problem(with_stop(max_steps=10**6, max_wall_s=1e-6))
    assert walled.stop_reason.startswith("wall-clock limit") and walled.steps < 10
