r"""Goal navigation: every agent to its own goal, safely, from arrays or from a problem file.

:func:`simulate` is the one-call API of a swarm engineer: agents (ellipses
or circles) and one goal per agent in, a
:class:`~optformation.simulation.SimulationResult` out.

The problem
-----------
Agent :math:`i` (centre :math:`p_i`, single integrator, eq. 2.7) goes to the
goal :math:`g_{\pi(i)}` with

- ``mapping="fixed"``: :math:`\pi = \mathrm{id}` (agent ``i`` to goal ``i``);
- ``mapping="exact"``: :math:`\pi` the exact assignment
  (:func:`optformation.assignment.assign`) with the cost
  :math:`\sum_i |p_i - g_{\pi(i)}|^2`, solved *once* at the start: for
  equal discs moving on straight lines in equal time its minimiser has no
  crossing paths (Turpin, Michael and Kumar [1]_), and re-solving it at every
  step would cost more than the rest of the step at swarm sizes.

The nominal control is the saturated proportional law :math:`\hat u_i = k
(g_{\pi(i)} - p_i)`, bounded by the filter to :math:`|u_i| \le v_{max}`
(so an agent heads straight for its goal at full speed until it is within
:math:`v_{max}/k`), and the safety filter
(:class:`~optformation.control.decentralised.DecentralisedFilter` by
default, or the central
:class:`~optformation.control.safety_filter.SafetyFilter`) keeps every pair
at least ``d_safe`` apart, verified with the exact distance at every step
and swept between steps by the loop's audit.

The run stops when every agent is within ``arrival_tol`` of its goal
(*arrived*), when the remaining distance :math:`\sum_i \max(|p_i -
g_{\pi(i)}| - \text{arrival\_tol}, 0)` has fallen by less than
``arrival_tol`` over the last ``deadlock_time`` (*deadlocked*, said in
words in ``summary()["stop_reason"]``), at ``max_time`` or after
``max_wall_s`` seconds of wall-clock time.

A safe final state must exist: two goals closer than the sum of the two
agents' semi-minor axes plus ``d_safe`` cannot both be reached (the agents
could at best face each other with their minor axes), and are refused.

References
----------
.. [1] M. Turpin, N. Michael and V. Kumar, "CAPT: Concurrent assignment and
   planning of trajectories for multiple robots", Int. J. Robotics Research
   33 (2014) 98-112.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from ._validate import as_choice, as_float, as_points
from .errors import CollisionWarning, ValidationError
from .geometry import EllipseArray, as_ellipse_array
from .params import GoalParams, ProportionalParams, SafetyFilterParams
from .proximity import check_goal_separation as check_goals
from .simulation import Simulation, SimulationResult

__all__ = ["simulate", "simulate_goal_problem", "check_goals", "default_max_time", "SkipInstance",
           "navigation_instances", "navigation_metrics", "bench_navigation"]

#: nominal gain k (1/time) of the saturated proportional law
DEFAULT_GAIN = 2.0


def default_max_time(positions: np.ndarray, goals: np.ndarray, v_max: float) -> float:
    r"""The default time limit: :math:`4 D / v_{max} + 20` with :math:`D = \max_i |p_i - g_i|`."""
    d = np.hypot(*(np.asarray(goals) - np.asarray(positions)).T) if len(positions) else np.zeros(1)
    return 4.0 * float(d.max()) / v_max + 20.0


def simulate(
    agents: Any,
    goals: Any,
    *,
    method: str = "safety-filter",
    filter: str = "decentralised",
    mapping: str = "fixed",
    v_max: float = 1.0,
    d_safe: float = 0.1,
    dt: float = 0.1,
    arrival_tol: float = 0.1,
    max_time: float | None = None,
    max_wall_s: float | None = None,
    seed: Any = 0,
    gamma: float | None = None,
    omega_max: float | None = None,
    gain: float = DEFAULT_GAIN,
    deadlock_time: float = 20.0,
    deadlock_bias: float | None = None,
    progress: bool = False,
    meta: dict | None = None,
) -> SimulationResult:
    r"""Send every agent to its goal with an exactly safe filter (module docstring).

    Parameters
    ----------
    agents : sequence of Ellipse / Circle, or EllipseArray
        The agents at the start (pairwise disjoint).
    goals : array_like, shape (N, 2)
        One goal per agent.
    method : {"safety-filter"}
        The avoidance method.
    filter : {"decentralised", "central"}
        One QP per agent (reciprocal split), or one QP over all constrained
        agents.
    mapping : {"fixed", "exact"}
        Agent ``i`` to goal ``i``, or the exact assignment done once at the
        start.
    v_max : float
        Euclidean speed bound (> 0), :math:`|u_i| \le v_{max}` exactly.
    d_safe : float
        Distance (> 0) kept between every pair (exact distance).
    dt : float
        Time step (> 0).
    arrival_tol : float
        Arrival tolerance (> 0).
    max_time : float, optional
        Simulated time limit; default :func:`default_max_time`.
    max_wall_s : float, optional
        Wall-clock limit in seconds.
    seed : int or Generator
        Seeds every random choice (the filters use none; kept for a uniform API).
    gamma : float, optional
        Barrier rate (:math:`\gamma\Delta t \le 1`); default :math:`0.5/\Delta t`.
    omega_max : float, optional
        Turn-rate bound in rad per unit time; default 60 degrees per unit
        time for ellipses, 0 when every agent is a circle (a circle's heading
        moves none of its points).
    gain : float
        Gain :math:`k` of the nominal law.
    deadlock_time : float
        Window of the deadlock test.
    deadlock_bias : float, optional
        Strength of the filters' deadlock detour (0: off); default that of
        :class:`~optformation.params.SafetyFilterParams`.
    progress : bool
        Show a progress bar.
    meta : dict, optional
        Extra summary entries.

    Returns
    -------
    SimulationResult
        ``positions`` (T+1, N, 2), ``headings`` (T+1, N), ``t``;
        ``summary()`` has ``arrived``, ``n_arrived``, ``arrival_time``,
        ``deadlocked``, ``stop_reason``, ``collided``, ``min_clearance``,
        ``timing["per_step"]``, ...

    Raises
    ------
    ValidationError
        Bad agents, goals of the wrong shape, goals with no safe final state,
        a bad ``v_max``, ``d_safe``, ``dt``, ...

    Examples
    --------
    >>> import optformation as of
    >>> agents = [of.Circle((-3, 0), 0.5), of.Circle((3, 0), 0.5)]
    >>> res = of.simulate(agents, [[3, 0], [-3, 0]], v_max=1.0)
    >>> s = res.summary()
    >>> s["arrived"], s["collided"], s["min_clearance"] >= 0.1
    (True, False, True)
    """
    E = as_ellipse_array(agents, "agents")
    n = len(E)
    if n < 1:
        raise ValidationError("agents", agents, "must contain at least one agent")
    method = as_choice("method", method, ("safety-filter",))
    filter = as_choice("filter", filter, ("decentralised", "central"))
    mapping = as_choice("mapping", mapping, ("fixed", "exact"))
    v_max = as_float("v_max", v_max, positive=True)
    d_safe = as_float("d_safe", d_safe, positive=True)
    dt = as_float("dt", dt, positive=True)
    g = np.array(as_points("goals", goals), dtype=float)
    if g.shape != (n, 2):
        raise ValidationError("goals", f"<array of shape {g.shape}>", f"must have shape ({n}, 2): one goal per agent")
    goal_params = GoalParams(mapping=mapping, arrival_tol=arrival_tol, deadlock_time=deadlock_time)
    if gamma is None:
        gamma = 0.5 / dt
    circles = bool(np.all(np.asarray(E.a) == np.asarray(E.b)))
    if omega_max is None:
        omega_max = 0.0 if circles else math.radians(60.0)
    params = SafetyFilterParams(
        nominal="proportional", nominal_params=ProportionalParams(gain=gain), d_safe=d_safe, gamma=gamma,
        u_max=v_max, v_max=v_max, omega_max=omega_max, dt=dt, filter=filter,
        **({} if deadlock_bias is None else {"deadlock_bias": deadlock_bias}))
    return _run(E, g, params, goal_params, max_time=max_time, max_wall_s=max_wall_s, seed=seed, progress=progress,
                meta=meta)


def _run(E: EllipseArray, goals: np.ndarray, params: SafetyFilterParams, goal_params: GoalParams, *,
         max_time: float | None, max_wall_s: float | None, seed: Any, progress: bool, meta: dict | None,
         max_steps: int | None = None) -> SimulationResult:
    from . import registry
    from .assignment import assign
    from .control.proportional import ProportionalController

    n = len(E)
    centers = np.asarray(E.centers, dtype=float)
    perm = np.arange(n)
    if goal_params.mapping == "exact":
        perm = np.asarray(assign(centers, goals, cost="sumsq").permutation, dtype=np.int64)
    # agent i ends at goals[perm[i]]: check the final state with each goal's agent
    owner = np.empty(n, dtype=np.int64)
    owner[perm] = np.arange(n)
    check_goals(goals, np.minimum(np.asarray(E.a), np.asarray(E.b))[owner], params.d_safe, field="goals")
    v_max = params.v_max if params.v_max is not None else math.sqrt(2.0) * params.u_max
    if max_time is None:
        max_time = default_max_time(centers, goals[perm], v_max)
    max_time = as_float("max_time", max_time, positive=True)
    if max_steps is None:
        max_steps = max(1, int(math.ceil(max_time / params.dt - 1e-9)))
    filt = registry.get("filter", params.filter)(params)
    controller = ProportionalController(params.nominal_params)
    info = {"navigation": True, "filter": params.filter, "goal_mapping": goal_params.mapping, "v_max": v_max,
            "d_safe": params.d_safe}
    info.update(meta or {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CollisionWarning)
        sim = Simulation(
            E, goals, controller=controller, mapper=None, avoidance=filt, dt=params.dt, max_steps=max_steps,
            tol=goal_params.arrival_tol, max_time=max_time, initial_mapping=perm, seed=seed, progress=progress,
            displacement=False, meta=info, arrival_tol=goal_params.arrival_tol,
            deadlock_time=goal_params.deadlock_time, max_wall_s=max_wall_s, remap_every=None)
        res = sim.run()
    if res.collided:
        s, i, j, d = res.collisions[0]
        warnings.warn(CollisionWarning(
            f"COLLISION: {len(res.collisions)} collision(s); first: agents {i + 1} and {j + 1} "
            f"(0-based {i}, {j}) during step {s} (distance {d:.3g})"), stacklevel=3)
    return res


def simulate_goal_problem(problem: Any, *, progress: bool = False) -> SimulationResult:
    """Simulate a ``formation`` problem that has a ``[goals]`` table (no files written).

    The goals are ``problem.formation`` (one per agent), the rules
    ``problem.goals`` (:class:`~optformation.params.GoalParams`), the filter
    ``problem.method`` (:class:`~optformation.params.SafetyFilterParams`,
    nominal ``"proportional"``), the limits ``problem.stop`` (``max_steps``,
    ``max_time``, ``max_wall_s``).
    """
    m = problem.method
    if not isinstance(m, SafetyFilterParams):
        raise ValidationError("method.name", getattr(problem, "method_name", None),
                              "must be 'safety-filter' for a problem with [goals]")
    if m.nominal != "proportional":
        raise ValidationError("method.nominal", m.nominal, "must be 'proportional' for a problem with [goals]")
    st = problem.stop
    meta = {"problem": problem.name, "method": problem.method_name, "mapping_name": problem.goals.mapping}
    return _run(problem.agents.ellipses(), np.asarray(problem.formation, dtype=float), m, problem.goals,
                max_time=st.max_time, max_wall_s=getattr(st, "max_wall_s", None), seed=problem.seed,
                progress=progress, meta=meta, max_steps=st.max_steps if st.max_time is None else None)


# ---------------------------------------------------------------------------
# bench support: instances and metrics recomputed from trajectories
# ---------------------------------------------------------------------------

class SkipInstance(Exception):
    """Raised by a navigation contender that does not run an instance (too large, a missing package)."""


def _ring(n: int, spacing: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    R = max(n * spacing / (2.0 * math.pi), 2.0 * r + spacing)
    th = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    p = np.column_stack([R * np.cos(th), R * np.sin(th)])
    return p, -p


def _scatter(rng: np.random.Generator, n: int, side: float, clearance: float) -> np.ndarray:
    """``n`` points in a square of side ``side`` at least ``clearance`` apart (a jittered grid).

    Cells of size :math:`2c` (``c = clearance``) are drawn without replacement
    and each gets one point within :math:`c/2` of its centre, so two points
    are at least :math:`2c - c = c` apart.
    """
    cell = 2.0 * clearance
    m = max(1, int(side // cell))
    if m * m < n:
        raise ValueError(f"a square of side {side:g} holds at most {m * m} points {clearance:g} apart on the grid")
    k = rng.choice(m * m, size=n, replace=False)
    centre = (np.column_stack([k % m, k // m]) + 0.5) * cell - 0.5 * m * cell
    return centre + rng.uniform(-0.5 * clearance, 0.5 * clearance, (n, 2))


def navigation_instances(quick: bool = False, seed: int = 0, *, sizes: tuple[int, ...] | None = None,
                         shapes: tuple[str, ...] = ("circle", "ellipse")) -> list[dict]:
    r"""The instances of the ``navigation`` bench task.

    - *circle swap*: ``N`` agents evenly on a circle (arc spacing 1.5 between
      centres), each sent to the antipodal point;
    - *crossing*: two 4 x 4 groups (spacing 1.6) crossing head-on;
    - *random*: ``N`` starts and ``N`` goals uniformly in a square at a fixed
      density (one agent per 16 square units), at least 1.5 apart.

    Agents are circles of radius 0.5, or ellipses with semi-axes
    :math:`(0.5, 0.5/\alpha)`, :math:`\alpha \in [1, 4]` at random, and random
    headings.  ``v_max = 1``, ``d_safe = 0.1``, ``dt = 0.1``,
    ``arrival_tol = 0.1``.  ``quick``: N up to 32.
    """
    rng = np.random.default_rng(seed)
    if sizes is None:
        sizes = (8, 16, 32) if quick else (8, 16, 32, 64, 128, 256, 1024)
    rand_sizes = (50,) if quick else (50, 1024)
    out = []

    def agents_of(p: np.ndarray, shape: str) -> EllipseArray:
        n = p.shape[0]
        if shape == "circle":
            return EllipseArray(p, 0.5, 0.5, 0.0)
        alpha = rng.uniform(1.0, 4.0, n)
        return EllipseArray(p, 0.5, 0.5 / alpha, rng.uniform(-math.pi, math.pi, n))

    for shape in shapes:
        for n in sizes:
            p, g = _ring(n, 1.5, 0.5)
            out.append({"name": f"circle swap {n} ({shape}s)", "family": "circle swap", "shape": shape, "n": n,
                        "agents": agents_of(p, shape), "goals": g})
        xs, ys = np.meshgrid(np.arange(4) * 1.6, np.arange(4) * 1.6 - 2.4)
        block = np.column_stack([xs.ravel(), ys.ravel()])
        left = block - [10.0, 0.0]
        right = -left
        out.append({"name": f"crossing 4x4 groups ({shape}s)", "family": "crossing", "shape": shape, "n": 32,
                    "agents": agents_of(np.vstack([left, right]), shape), "goals": np.vstack([right, left])})
        for n in rand_sizes:
            side = math.sqrt(16.0 * n)
            p = _scatter(rng, n, side, 1.5)
            g = _scatter(rng, n, side, 1.5)
            out.append({"name": f"random {n} ({shape}s)", "family": "random", "shape": shape, "n": n,
                        "agents": agents_of(p, shape), "goals": g})
    for inst in out:
        inst.update(v_max=1.0, d_safe=0.1, dt=0.1, arrival_tol=0.1,
                    max_time=default_max_time(inst["agents"].centers, inst["goals"], 1.0))
    return out


def navigation_metrics(agents: EllipseArray, goals: np.ndarray, positions: np.ndarray, headings: np.ndarray,
                       dt: float, arrival_tol: float) -> dict:
    r"""Quality of a navigation run, recomputed from its trajectory alone.

    ``arrived`` (every agent within ``arrival_tol`` of its goal at the end),
    ``makespan`` (the first recorded time all were, else NaN), ``path ratio``
    (total path length over the total straight-line distance), ``clearance``
    (the exact minimum pairwise distance over the recorded states,
    :meth:`optformation.proximity.ProximityCache.nearest`), ``swept
    clearance`` (the smallest exact distance sampled between states by
    :func:`optformation.proximity.sweep_min_distance`, with the motion
    linear between states), ``colliding steps`` (steps with an overlap at
    their end or a proven contact during them) and ``uncertified steps``.
    """
    from .proximity import CONTACT_TOL, ProximityCache, swept_pairs, sweep_min_distance

    a, b = np.asarray(agents.a), np.asarray(agents.b)
    T = positions.shape[0]
    g = np.asarray(goals, dtype=float)
    gap = np.hypot(*(positions - g[None]).transpose(2, 0, 1))
    within = np.flatnonzero((gap <= arrival_tol).all(axis=1))
    straight = float(np.hypot(*(g - positions[0]).T).sum())
    path = float(np.hypot(*np.diff(positions, axis=0).transpose(2, 0, 1)).sum()) if T > 1 else 0.0
    clear = math.inf
    swept = math.inf
    colliding = uncert = 0
    radii = np.maximum(a, b)
    prev = None
    for k in range(T):
        prox = ProximityCache(EllipseArray(positions[k], a, b, headings[k]))
        d, _ = prox.nearest()
        clear = min(clear, float(d.min()) if d.size else math.inf)
        if prev is not None:
            u = (positions[k] - positions[k - 1]) / dt
            w = (headings[k] - headings[k - 1]) / dt
            cands = swept_pairs(positions[k - 1], u, radii, dt, margin=CONTACT_TOL)
            bad = bool(d.size and d.min() <= 0.0)
            if len(cands):
                res = sweep_min_distance(positions[k - 1], headings[k - 1], a, b, u, w, dt, cands,
                                         prev.pair_distance(cands), prox.pair_distance(cands))
                swept = min(swept, float(res["distance"].min()))
                bad |= bool(res["collided"].any())
                uncert += int(res["uncertified"].any() and not res["collided"].any())
            colliding += int(bad)
        prev = prox
    return {"arrived": bool(gap[-1].max() <= arrival_tol), "n arrived": int(np.count_nonzero(gap[-1] <= arrival_tol)),
            "makespan": float(within[0] * dt) if within.size else math.nan,
            "path ratio": path / straight if straight > 0 else math.nan,
            "clearance": clear, "swept clearance": min(swept, clear), "colliding steps": colliding,
            "uncertified steps": uncert, "steps": T - 1}


def bench_navigation(contenders, quick: bool = False, progress: bool = True, *, instances: list | None = None,
                     max_wall_s: float | None = None) -> list[dict]:
    r"""Rows of the ``navigation`` bench task: every contender on every instance, measured here.

    A contender's ``solve(instance)`` returns ``(positions (T+1, N, 2),
    headings (T+1, N))``; everything in the row is recomputed from them by
    :func:`navigation_metrics`, and the CPU time of the call
    (:func:`time.process_time`) is divided by the number of steps.  A
    contender that raises :class:`SkipInstance` (or ``ImportError``) gets a
    row with the reason as its status.
    """
    import time as _time

    rows = []
    insts = navigation_instances(quick) if instances is None else instances
    for inst in insts:
        if max_wall_s is not None:
            inst = dict(inst, max_wall_s=max_wall_s)
        for c in contenders:
            row = {"instance": inst["name"], "contender": c.name, "role": c.role, "N": inst["n"]}
            t0 = _time.process_time()
            try:
                positions, headings = c.solve(inst)
            except (SkipInstance, ImportError) as exc:
                row.update(status=f"skipped: {exc}")
                rows.append(row)
                continue
            except Exception as exc:  # a contender's failure is a row, not the end of the bench
                row.update(status=f"error: {type(exc).__name__}: {exc}"[:120])
                rows.append(row)
                continue
            cpu = _time.process_time() - t0
            positions = np.asarray(positions, dtype=float)
            headings = np.asarray(headings, dtype=float)
            m = navigation_metrics(inst["agents"], inst["goals"], positions, headings, inst["dt"],
                                   inst["arrival_tol"])
            row.update(m)
            row["ms per step"] = 1e3 * cpu / max(m["steps"], 1)
            row["status"] = "ok"
            rows.append(row)
    keys = ["instance", "contender", "role", "N", "arrived", "n arrived", "makespan", "path ratio", "clearance",
            "swept clearance", "colliding steps", "uncertified steps", "steps", "ms per step", "status"]
    return [{k: r.get(k, math.nan if k not in ("status", "contender", "instance", "role") else "") for k in keys}
            for r in rows]
