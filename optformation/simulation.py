r"""One formation-simulation loop with pluggable parts, records and a collision audit.

The loop
--------
Agents are ellipses :math:`E_i` (centre :math:`p_i`, heading :math:`\phi_i`,
semi-axes :math:`a_i, b_i`) with the single-integrator dynamics of eq. (2.7),

.. math::

    \dot p_i = u_i,\qquad \dot\phi_i = u_{\phi_i},

integrated by the explicit Euler step :math:`p_i \leftarrow p_i + \Delta t\,
u_i`, :math:`\phi_i \leftarrow \phi_i + \Delta t\, u_{\phi_i}` with the
controls held over the step (exact for piecewise-constant controls).  At each
state :math:`k = 0, 1, \dots` (time :math:`t_k = k\Delta t`):

1. the *mapper* (:class:`optformation.assignment.Mapper`, optional) chooses
   the mapping :math:`\pi` (agent ``i`` -> slot ``perm[i]``) with the cost of
   :meth:`Controller.mapping_cost`; without a mapper the mapping stays the
   initial one (the thesis's fixed mapping);
2. the *controller* gives the desired positions :math:`g_i`; the state is
   recorded and the stopping tests applied: the run has *converged* (and
   stops) when :meth:`Controller.converged` says so or the
   :func:`formation_error` is at most ``tol``; it has *stalled* (and stops)
   when, short of that, the stop error :math:`\sum_i |g_i - p_i|` (the
   thesis's :math:`L`, eqs. 2.22/3.21) is at most ``stall_tol``: the agents
   are at their desired positions, a fixed point of the controller (e.g. the
   displacement controllers of Chapters 2-3 with a sensing graph that is not
   connected), or, with ``stall_window``, when the best formation error so
   far has fallen by less than ``stall_ratio`` of itself over the last
   ``stall_window`` of simulated time (no progress: jammed or oscillating);
3. otherwise the controller gives the nominal controls
   :math:`(u, u_\phi)`, the *avoidance step* corrects them and the *rotation
   step* sets the heading rates (see :mod:`optformation.control.base`);
4. the state is integrated and the step audited (below).

Per-step cache
--------------
Every part sees a :class:`~optformation.control.base.StepContext` whose
``cache`` holds, under ``"proximity"``, a :class:`ProximityCache` of the
current state: a k-d tree (:class:`scipy.spatial.cKDTree`) on the centres
with the bounding radii :math:`r_i = \max(a_i, b_i)`, and memoised exact
distances (:func:`optformation.separation.distances`).
``cache["proximity"].query(R)`` returns every pair whose exact distance is at
most :math:`R` with its closest points and separating normal, evaluating the
exact kernel only on the pairs whose bounding discs come within :math:`R`
(:math:`|c_i - c_j| - r_i - r_j \le R`), so that a step costs
:math:`O(N \log N)` for bounded densities instead of :math:`O(N^2)`.  The
cache of state :math:`k+1` is built by the audit of step :math:`k` and
handed on, so distances are never computed twice for the same state.
``cache["ellipses"]`` is the :class:`~optformation.geometry.EllipseArray` of
the state.  An avoidance step that has already evaluated the next state may
leave ``cache["next_state"] = {"u", "u_phi", "pairs"}`` (a
:class:`PairDistances` of the next state); the audit reuses those distances
when the controls finally applied are exactly ``u`` and ``u_phi``.

The audit (always on)
---------------------
*At every state*, the exact distance of each agent to its nearest neighbour
(:meth:`ProximityCache.nearest`; exact, not sampled) is recorded; the
minimum over the agents is the exact minimum pairwise distance.

*Between states*, with the controls held over :math:`[t_k, t_k + \Delta t]`,
every boundary point of :math:`E_i` moves at speed at most
:math:`v_i = |u_i| + r_i |u_{\phi_i}|` (a translation plus a rotation about
the centre), so the distance of a pair is Lipschitz in time with constant
:math:`V_{ij} = v_i + v_j`.  On an interval of length :math:`h` with exact
end-point distances :math:`d_a, d_b`,

.. math::

    \min_{s} d_{ij}(s) \;\ge\; \tfrac12\,(d_a + d_b - V_{ij}\, h),

the meeting point of the two Lipschitz cones.  Only pairs whose swept
bounding discs meet (disc of centre :math:`p_i + \tfrac12\Delta t\,u_i` and
radius :math:`r_i + \tfrac12\Delta t\,|u_i|`) are examined; each interval
whose bound does not exceed the contact tolerance :math:`\tau` is bisected
and the exact distance evaluated at the midpoint, recursively.  A pair is
reported as colliding when a sampled distance is :math:`\le \tau`, or when an
interval of length :math:`h` with :math:`V_{ij} h \le \tau` (the
*resolution*: on it the distance varies by at most :math:`\tau`) or at depth
``audit_depth`` is still not certified.  So a pair not reported stayed
farther than :math:`\tau` apart during the whole step, and a pair reported
came within about :math:`1.5\,\tau` of contact (or overlapped).  The default
:math:`\tau` is :data:`optformation.problem.CONTACT_TOL` (1e-9), the same
tolerance that rejects touching agents in problem files.

A colliding run says so: ``summary()["collided"]`` is True, the collisions
are listed as ``(step, i, j, distance)`` (0-based agents; ``step`` is the
index of the step :math:`k \to k+1` during which the pair came within
:math:`\tau`, end points included), a :class:`CollisionWarning` is issued,
:func:`run_problem` prints a warning line on standard error and
``optformation run`` exits with status 3.

Formation error
---------------
:func:`formation_error`: with the mapping :math:`\pi`,

.. math::

    e = \sum_i \bigl|p_i - f_{\pi(i)} - t\bigr|,\qquad
    t = \begin{cases} \frac1N\sum_i (p_i - f_{\pi(i)}) & \text{displacement formation (eq. 2.11)}\\
    0 & \text{absolute slots,}\end{cases}

i.e. the sum of distances to the mapped slots after the least-squares
translation for displacement-based problems (the thesis's controllers of
Chapters 2-3), and the plain sum of distances to the mapped slots
otherwise.  It is zero exactly when the agents form the formation.

Thesis notes
------------
Thesis note: Algorithm 6 applies :math:`p_i^c \leftarrow p_i^c + u_i^d` once
per iteration (line 23), i.e. an Euler step with :math:`\Delta t = 1` (the
``dt`` of :class:`~optformation.params.Ch2Params`).  It does so inside the
loop over the agents, so that later agents see the earlier agents' new
positions only through the already computed controls (the controls of all
agents are computed before any moves in lines 12-16); the loop here moves all
agents at once after all controls are known (a Jacobi update), which is what
the dynamics (2.7) describe.

Thesis note: the thesis counts "communication times" (Figure 2.22) without
defining them beyond "communication among agents only happens when the
mapping decision is changed"; the records count, at each state, the number
of agents whose slot changed (each broadcasts its identity and new slot).
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._validate import as_array, as_float, as_int, as_permutation, as_points, as_rng
from .control.base import AgentState, AvoidanceStep, Controller, RotationStep, StepContext
from .assignment import MappingContext
from .errors import CollisionError, CollisionWarning, InitialOverlapError, UncertifiedStepWarning, ValidationError
from .geometry import EllipseArray, as_ellipse_array
from .proximity import CONTACT_TOL, ProximityCache, sweep_min_distance
from ._deprecated import moved
from ._json import jsonable as _jsonable

__all__ = [
    "Simulation",
    "SimulationResult",
    "formation_error",
    "load_result",
]



# ---------------------------------------------------------------------------
# formation error
# ---------------------------------------------------------------------------

def formation_error(positions: Any, formation: Any, mapping: Any, *, displacement: bool = False) -> float:
    r"""Distance of the agents to the formation under a mapping.

    .. math::

        e = \sum_i \bigl|p_i - f_{\pi(i)} - t\bigr|,\qquad
        t = \tfrac1N \textstyle\sum_i (p_i - f_{\pi(i)}) \text{ if displacement, else } 0.

    Parameters
    ----------
    positions : array_like, shape (N, 2)
    formation : array_like, shape (M, 2)
    mapping : array_like of int, shape (N,)
        Agent ``i`` -> slot ``mapping[i]`` (0-based).
    displacement : bool
        The formation is defined up to a translation (eq. 2.11): measure the
        residual after the least-squares translation :math:`t`.

    Returns
    -------
    float
        Zero exactly when the agents are at the (translated) slots.
    """
    p = as_points("positions", positions)
    f = as_points("formation", formation)
    perm = as_permutation("mapping", mapping, p.shape[0], m=f.shape[0])
    e = p - f[perm]
    if displacement:
        e = e - e.mean(axis=0)
    return float(np.hypot(e[:, 0], e[:, 1]).sum())


def _formation_errors(positions: np.ndarray, formation: np.ndarray, mapping: np.ndarray, displacement: bool) -> np.ndarray:
    """Vectorised :func:`formation_error` over states ``(T, N, 2)``, mappings ``(T, N)``."""
    e = positions - formation[mapping]
    if displacement:
        e = e - e.mean(axis=1, keepdims=True)
    return np.hypot(e[..., 0], e[..., 1]).sum(axis=1)


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------

_STATE_ARRAYS = ("t", "positions", "headings", "mapping", "desired", "min_distance", "nearest",
                 "formation_error", "stop_error", "communications")
#: a step that moves an agent by more than this many times the extent of the scene is refused (``dt``)
_MAX_STEP_RATIO = 1e12

_STEP_ARRAYS = ("controls", "heading_rates", "nominal_controls", "nominal_heading_rates", "audit_min_distance")


@dataclass
class SimulationResult:
    r"""Records of one run.

    State records have one row per recorded state :math:`k = 0..T-1`
    (:math:`T` = ``steps + 1``); step records one row per step
    :math:`k \to k+1` (``steps`` rows).

    Attributes
    ----------
    t : ndarray (T,)
        Times :math:`t_k = k\Delta t`.
    positions : ndarray (T, N, 2)
    headings : ndarray (T, N)
        Radians, not wrapped.
    mapping : ndarray of int (T, N)
        The mapping chosen at state ``k`` (used for the step from it).
    desired : ndarray (T, N, 2)
        The controller's desired positions :math:`g_i` at state ``k``.
    min_distance : ndarray (T, N)
        Exact distance of each agent to its nearest neighbour (``inf`` for a
        single agent).
    nearest : ndarray of int (T, N)
        That neighbour (``-1`` if none).
    formation_error : ndarray (T,)
        :func:`formation_error` at each state.
    stop_error : ndarray (T,)
        :math:`\sum_i |g_i - p_i|`, the quantity compared with ``tol``.
    communications : ndarray of int (T,)
        Agents whose slot changed when the mapping of state ``k`` was chosen.
    controls, heading_rates : ndarray (S, N, 2), (S, N)
        The controls applied over step ``k`` (after avoidance and rotation).
    nominal_controls, nominal_heading_rates : ndarray (S, N, 2), (S, N)
        The controller's controls before avoidance and rotation.
    audit_min_distance : ndarray (S,)
        Smallest exact distance sampled by the audit during step ``k`` (end
        points and sub-steps of the examined pairs; ``inf`` if none).
    a, b : ndarray (N,)
        Semi-axes.
    formation : ndarray (M, 2)
    collisions : list of (step, i, j, distance)
        Pairs proven to have come within the contact tolerance during step
        ``step`` (an exact sampled distance at most the tolerance).
    uncertified : list of (step, i, j, distance)
        Pairs whose step the audit could neither certify contact-free nor
        prove in contact (the resolution of the step or of floating point
        was reached; ``distance`` is the smallest sampled distance): not
        collisions, counted and reported on their own.
    collision_times : ndarray (K,)
        The time of the closest sample of each collision.
    converged : bool
        The formation was reached (module docstring), or with
        ``arrival_tol`` every agent arrived.
    deadlocked : bool
        Goal navigation stopped for lack of progress (see ``stop_reason``).
    stop_reason : str
        Why the loop stopped, in words: ``"converged"``, ``"arrived"``,
        ``"stalled"``, ``"stalled: no progress, ..."``, ``"max_steps"``,
        ``"max_time"``, ``"deadlocked: ..."`` or ``"wall-clock limit: ..."``.
    arrival_tol : float or None
        The arrival tolerance of goal navigation (``None``: a formation run).
    stalled : bool
        The run stopped short of the formation at a fixed point of the
        controller (:math:`\sum_i |g_i - p_i| \le` ``stall_tol``) or, with
        ``stall_window``, for lack of progress (``stop_reason`` says which).
    dt, tol : float
    displacement : bool
        Whether :attr:`formation_error` is measured up to translation.
    timing : dict
        Seconds: ``total``, ``setup``, ``mapper``, ``controller``,
        ``avoidance``, ``rotation``, ``audit``, ``records``.
    meta : dict
        Names of the parts, seed, contact tolerance, mapper stats, ...
    info : dict of ndarray
        Stacked per-state (controller) or per-step (avoidance, rotation)
        diagnostics, keys ``"<part>.<key>"``.
    """

    t: np.ndarray
    positions: np.ndarray
    headings: np.ndarray
    mapping: np.ndarray
    desired: np.ndarray
    min_distance: np.ndarray
    nearest: np.ndarray
    formation_error: np.ndarray
    stop_error: np.ndarray
    communications: np.ndarray
    controls: np.ndarray
    heading_rates: np.ndarray
    nominal_controls: np.ndarray
    nominal_heading_rates: np.ndarray
    audit_min_distance: np.ndarray
    a: np.ndarray
    b: np.ndarray
    formation: np.ndarray
    collisions: list = field(default_factory=list)
    collision_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    uncertified: list = field(default_factory=list)
    deadlocked: bool = False
    stop_reason: str = ""
    arrival_tol: float | None = None
    converged: bool = False
    stalled: bool = False
    dt: float = 1.0
    tol: float = 1e-3
    displacement: bool = False
    timing: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    # -- derived -------------------------------------------------------------
    @property
    def steps(self) -> int:
        """Number of steps taken (``len(t) - 1``)."""
        return int(self.t.shape[0]) - 1

    @property
    def n(self) -> int:
        return int(self.positions.shape[1])

    @property
    def collided(self) -> bool:
        return len(self.collisions) > 0

    def raise_if_collided(self) -> "SimulationResult":
        """Raise :class:`~optformation.errors.CollisionError` for the first proven collision; return ``self`` if none.

        For callers to whom a collision is an error (a pipeline that must
        stop, a test): ``of.simulate(agents, goals).raise_if_collided()``.
        Uncertified steps (:attr:`uncertified`) are not collisions.

        Examples
        --------
        >>> import optformation as of
        >>> res = of.simulate([of.Circle((0, 0), 1.0), of.Circle((5, 0), 1.0)], [[0, 4], [5, 4]], max_time=1.0)
        >>> res.raise_if_collided() is res
        True
        """
        if self.collisions:
            s, i, j, d = self.collisions[0]
            raise CollisionError(i, j, d, f"during step {s} ({len(self.collisions)} collision(s) in the run)")
        return self

    @property
    def min_clearance(self) -> float:
        """Exact minimum pairwise distance over all recorded states."""
        return float(np.min(self.min_distance)) if self.min_distance.size else math.inf

    @property
    def path_lengths(self) -> np.ndarray:
        """Length of each agent's centre path, ``(N,)``."""
        if self.steps == 0:
            return np.zeros(self.n)
        d = np.diff(self.positions, axis=0)
        return np.hypot(d[..., 0], d[..., 1]).sum(axis=0)

    def ellipses(self, k: int = -1) -> EllipseArray:
        """The agents at recorded state ``k``."""
        return EllipseArray(self.positions[k], self.a, self.b, self.headings[k])

    def targets(self, k: int = -1) -> np.ndarray:
        """Formation slots of the agents at state ``k`` (translated by the least-squares
        translation for displacement formations), ``(N, 2)``."""
        slots = self.formation[self.mapping[k]]
        if self.displacement:
            slots = slots + (self.positions[k] - slots).mean(axis=0)
        return slots

    def summary(self) -> dict:
        """The run in numbers (JSON-ready): see the keys below.

        ``converged``, ``stalled``, ``steps``, ``time`` (final :math:`t`), ``dt``,
        ``n_agents``, ``formation_error`` (final, :func:`formation_error`),
        ``formation_error_kind`` (``"displacement"`` or ``"absolute"``),
        ``stop_error``, ``tol``, ``time_to_formation`` (final time if
        converged, else None), ``min_clearance`` (exact minimum pairwise
        distance over the states), ``min_clearance_step``,
        ``min_clearance_audit`` (including the audit's sub-step samples),
        ``collided``, ``n_collisions``, ``collided_pairs``, ``collisions``
        (the first 100 as ``[step, i, j, distance]``), ``communication``
        (total of :attr:`communications`), ``mapping_changes`` (states whose
        mapping changed), ``path_length`` (total), ``path_length_max``,
        ``timing`` (seconds, with ``per_step``), ``n_uncertified`` and
        ``uncertified`` (the first 100, as the collisions), ``deadlocked``,
        ``stop_reason``, and the ``meta`` entries.  Goal navigation
        (``arrival_tol`` set) adds ``arrived`` (every agent within
        ``arrival_tol`` of its goal at the end), ``n_arrived``,
        ``arrival_time`` (the first time every agent was within
        ``arrival_tol``, else None) and ``arrival_tol``.
        """
        md = self.min_distance.min(axis=1) if self.min_distance.size else np.zeros(0)
        finite = md[np.isfinite(md)]
        min_clear = float(finite.min()) if finite.size else None
        min_step = int(np.argmin(md)) if finite.size else None
        audit = self.audit_min_distance[np.isfinite(self.audit_min_distance)]
        audit_min = min([x for x in (min_clear, float(audit.min()) if audit.size else None) if x is not None], default=None)
        pl = self.path_lengths
        timing = dict(self.timing)
        timing["per_step"] = timing.get("total", 0.0) / max(self.steps, 1)
        out = {
            "converged": bool(self.converged),
            "stalled": bool(self.stalled),
            "steps": self.steps,
            "time": float(self.t[-1]),
            "dt": float(self.dt),
            "n_agents": self.n,
            "formation_error": float(self.formation_error[-1]),
            "formation_error_kind": "displacement" if self.displacement else "absolute",
            "stop_error": float(self.stop_error[-1]),
            "tol": float(self.tol),
            "time_to_formation": float(self.t[-1]) if self.converged else None,
            "min_clearance": min_clear,
            "min_clearance_step": min_step,
            "min_clearance_audit": audit_min,
            "collided": self.collided,
            "n_collisions": len(self.collisions),
            "collided_pairs": len({(int(c[1]), int(c[2])) for c in self.collisions}),
            "collisions": [[int(s), int(i), int(j), float(d)] for s, i, j, d in self.collisions[:100]],
            "communication": int(self.communications.sum()),
            "mapping_changes": int(np.count_nonzero(self.communications)),
            "path_length": float(pl.sum()),
            "path_length_max": float(pl.max()) if pl.size else 0.0,
            "timing": timing,
            "n_uncertified": len(self.uncertified),
            "uncertified": [[int(s), int(i), int(j), float(d)] for s, i, j, d in self.uncertified[:100]],
            "deadlocked": bool(self.deadlocked),
            "stop_reason": self.stop_reason,
        }
        if self.arrival_tol is not None:
            dg = self.desired - self.positions
            gap = np.hypot(dg[..., 0], dg[..., 1])  # (T, N)
            within = gap <= self.arrival_tol
            all_in = np.flatnonzero(within.all(axis=1))
            out["arrival_tol"] = float(self.arrival_tol)
            out["arrived"] = bool(within[-1].all())
            out["n_arrived"] = int(np.count_nonzero(within[-1]))
            out["arrival_time"] = float(self.t[all_in[0]]) if all_in.size else None
        for k, v in self.meta.items():
            out.setdefault(k, v)
        return _jsonable(out)

    # -- persistence ---------------------------------------------------------
    def save(self, out_dir: str | Path, *, extra: dict | None = None, trajectory: bool = True) -> dict[str, Path]:
        """Write ``result.json`` (:meth:`summary` plus ``extra``), then ``trajectory.npz`` (every array),
        each atomically (:mod:`optformation._io`: a temporary file, ``fsync``, a rename), into
        ``out_dir`` (created); return their paths.  ``trajectory=False`` writes ``result.json`` only
        (to update it after the figures)."""
        from ._io import savez, write_text

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in _STATE_ARRAYS + _STEP_ARRAYS}
        arrays.update(a=self.a, b=self.b, formation=self.formation)
        coll = np.array([[s, i, j, d] for s, i, j, d in self.collisions], dtype=float).reshape(-1, 4)
        arrays["collisions"] = coll
        arrays["collision_times"] = np.asarray(self.collision_times, dtype=float)
        arrays["uncertified"] = np.array([[s, i, j, d] for s, i, j, d in self.uncertified], dtype=float).reshape(-1, 4)
        for k, v in self.info.items():
            arrays["info__" + k] = v
        npz = out / "trajectory.npz"
        summary = self.summary()
        summary["_result"] = _jsonable({"dt": self.dt, "tol": self.tol, "displacement": self.displacement,
                                        "converged": self.converged, "stalled": self.stalled,
                                        "deadlocked": self.deadlocked, "stop_reason": self.stop_reason,
                                        "arrival_tol": self.arrival_tol,
                                        "timing": self.timing, "meta": self.meta})
        if extra:
            summary.update(_jsonable(extra))
        js = out / "result.json"
        write_text(js, json.dumps(summary, indent=2, allow_nan=False) + "\n")
        if not trajectory:
            return {"result": js}
        savez(npz, **arrays)
        return {"trajectory": npz, "result": js}


def load_result(out_dir: str | Path) -> SimulationResult:
    """Read a :class:`SimulationResult` written by :meth:`SimulationResult.save`."""
    out = Path(out_dir)
    npz = out / "trajectory.npz"
    js = out / "result.json"
    if not npz.is_file() or not js.is_file():
        raise ValidationError("out_dir", str(out), "must contain trajectory.npz and result.json")
    summary = json.loads(js.read_text(encoding="utf-8"))
    extra = summary.get("_result", {})
    with np.load(npz) as data:
        arrays = {k: data[k] for k in data.files}
    coll = arrays.pop("collisions")
    collisions = [(int(s), int(i), int(j), float(d)) for s, i, j, d in coll]
    unc = arrays.pop("uncertified", np.zeros((0, 4)))
    uncertified = [(int(s), int(i), int(j), float(d)) for s, i, j, d in unc]
    info = {k[len("info__"):]: arrays.pop(k) for k in list(arrays) if k.startswith("info__")}
    return SimulationResult(
        **{k: arrays[k] for k in _STATE_ARRAYS + _STEP_ARRAYS + ("a", "b", "formation")},
        collisions=collisions,
        collision_times=arrays.get("collision_times", np.zeros(0)),
        uncertified=uncertified,
        deadlocked=bool(extra.get("deadlocked", False)),
        stop_reason=str(extra.get("stop_reason", "")),
        arrival_tol=extra.get("arrival_tol"),
        converged=bool(extra.get("converged", summary.get("converged", False))),
        stalled=bool(extra.get("stalled", summary.get("stalled", False))),
        dt=float(extra.get("dt", summary.get("dt", 1.0))),
        tol=float(extra.get("tol", summary.get("tol", 1e-3))),
        displacement=bool(extra.get("displacement", False)),
        timing=dict(extra.get("timing", {})),
        meta=dict(extra.get("meta", {})),
        info=info,
    )


# ---------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------

def _check_controls(part: str, u: Any, u_phi: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    u = as_array(f"{part}: u", u, shape=(n, 2))
    u_phi = as_array(f"{part}: u_phi", u_phi, shape=(n,))
    return np.array(u, dtype=float), np.array(u_phi, dtype=float)


def _stack_info(rows: list[dict], length: int) -> dict[str, np.ndarray]:
    """Stack per-row diagnostics; keys whose values are not numbers/arrays of one shape are dropped."""
    keys: dict[str, None] = {}
    for r in rows:
        for k in r:
            keys.setdefault(k, None)
    out = {}
    for k in keys:
        vals = []
        shape = None
        good = True
        for r in rows:
            v = r.get(k)
            if v is None:
                vals.append(None)
                continue
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                good = False
                break
            if shape is None:
                shape = arr.shape
            elif arr.shape != shape:
                good = False
                break
            vals.append(arr)
        if not good or shape is None:
            continue
        filled = [np.full(shape, np.nan) if v is None else v for v in vals]
        if len(filled) < length:
            filled += [np.full(shape, np.nan)] * (length - len(filled))
        out[k] = np.stack(filled[:length])
    return out


class _StepCache(dict):
    """The per-step cache of :class:`~optformation.control.base.StepContext`: ``"ellipses"`` (the
    :class:`~optformation.geometry.EllipseArray` of the state) is built from ``"proximity"`` on first use."""

    def __missing__(self, key):
        if key == "ellipses" and dict.__contains__(self, "proximity"):
            E = dict.__getitem__(self, "proximity").ellipses
            self[key] = E
            return E
        raise KeyError(key)

    def get(self, key, default=None):
        if key == "ellipses" and not dict.__contains__(self, key) and dict.__contains__(self, "proximity"):
            return self[key]
        return dict.get(self, key, default)

    def __contains__(self, key) -> bool:
        return dict.__contains__(self, key) or (key == "ellipses" and dict.__contains__(self, "proximity"))


class Simulation:
    r"""The formation-simulation loop (see the module docstring).

    Parameters
    ----------
    agents : EllipseArray (or Ellipse sequence)
        Initial agents (centres, semi-axes, headings).
    formation : array_like, shape (N, 2)
        The formation slots :math:`F` (as many as agents).
    controller : Controller
        Nominal controller (e.g. :class:`~optformation.control.proportional.ProportionalController`,
        ``Ch2Controller``).
    mapper : Mapper, optional
        Chooses the mapping each state; ``None`` keeps ``initial_mapping``.
    avoidance : AvoidanceStep, optional
        Corrects the nominal controls (thesis Algorithm 5, eqs. 3.7-3.11, or
        :class:`~optformation.control.safety_filter.SafetyFilter`).
    rotation : RotationStep, optional
        Sets the heading rates.  Must be ``None`` with an avoidance step that
        has to see the final controls (``requires_last = True``, the safety
        filter), since a rotation step after it would void its guarantee.
    dt : float
        Time step (> 0).
    max_steps : int
        Maximum number of steps (>= 1).
    tol : float
        Tolerance (> 0) of the stopping tests: converged when the
        :func:`formation_error` is at most ``tol`` (or the controller says
        so).
    stall_tol : float, optional
        The run has stalled (and stops) when :math:`\sum_i |g_i - p_i| \le`
        ``stall_tol`` short of the formation (default ``1e-3 * tol``: the
        consensus controllers of Chapters 2-3 drive this sum to zero together
        with the formation error, so the fixed-point test must be much
        stricter than the formation tolerance not to stop them early).
    initial_mapping : array_like of int, optional
        0-based permutation (default the identity).
    seed : int or Generator
        Seeds every random choice of the run (mapper and parts).
    progress : bool
        Show a progress bar (:mod:`optformation.progress`).
    max_time : float, optional
        Stop when :math:`t \ge` ``max_time``.
    displacement : bool, optional
        Measure :func:`formation_error` up to translation; default the
        controller's ``displacement`` attribute if it has one, else True for
        the thesis's controllers (``name`` starting ``"thesis"``), else False.
    contact_tol : float
        Contact tolerance :math:`\tau` of the audit (>= 0).
    audit_depth : int
        Maximum bisection depth of the between-steps audit (>= 1).
    meta : dict, optional
        Extra entries for the summary.
    arrival_tol : float, optional
        Goal navigation: the run has *arrived* (converged, and stops) when
        every agent is within ``arrival_tol`` (> 0) of its desired position,
        :math:`\max_i |g_i - p_i| \le` ``arrival_tol`` (instead of the
        formation error test).  ``None`` (default): the formation tests.
    deadlock_time : float, optional
        With ``arrival_tol``: the run is *deadlocked* (and stops) when the
        remaining distance :math:`\sum_i \max(|g_i - p_i| - \text{arrival\_tol},
        0)` has not decreased by at least ``arrival_tol`` over the last
        ``deadlock_time`` (> 0) of simulated time.  ``None``: no test.
    max_wall_s : float, optional
        Stop when the loop has run for this many seconds of wall-clock time
        (> 0); the result says so (``stop_reason``).
    remap_every : int, optional
        Call the mapper at state 0 and then every ``remap_every`` (>= 1)
        states; ``None``: only at state 0 (e.g. an exact assignment of goals
        done once).  Default 1 (every state, as the thesis's mappers do).
    stall_window : float, optional
        The run *stalls for lack of progress* (and stops, ``stalled`` true)
        when the best formation error so far, :math:`B(t) = \min_{s \le t}
        e(s)`, has fallen by less than ``stall_ratio`` of itself over the last
        ``stall_window`` (> 0) of simulated time, :math:`B(t - w) - B(t) <
        \rho\, B(t - w)` (:class:`~optformation.params.StopParams`).  Not
        with ``arrival_tol`` (use ``deadlock_time``).  ``None``: no test.
    stall_ratio : float
        The :math:`\rho` of ``stall_window``, in (0, 1); default 0.01.

    Raises
    ------
    ValidationError
        For a formation with a different number of points than agents, a
        non-positive ``dt``/``tol``, ``max_steps < 1``, a mapping that is not
        a permutation, parts of the wrong type.
    InitialOverlapError
        (a ``ValidationError``) when two agents overlap or touch initially
        (Assumption 3), naming the pair and their distance.
    """

    def __init__(
        self,
        agents: Any,
        formation: Any,
        *,
        controller: Controller,
        mapper: Any = None,
        avoidance: AvoidanceStep | None = None,
        rotation: RotationStep | None = None,
        dt: float,
        max_steps: int,
        tol: float,
        initial_mapping: Any = None,
        seed: Any = 0,
        progress: bool = False,
        max_time: float | None = None,
        stall_tol: float | None = None,
        displacement: bool | None = None,
        contact_tol: float = CONTACT_TOL,
        audit_depth: int = 60,
        meta: dict | None = None,
        arrival_tol: float | None = None,
        deadlock_time: float | None = None,
        max_wall_s: float | None = None,
        remap_every: int | None = 1,
        stall_window: float | None = None,
        stall_ratio: float = 0.01,
    ):
        t0 = time.perf_counter()
        self.agents = as_ellipse_array(agents, "agents")
        n = len(self.agents)
        if n < 1:
            raise ValidationError("agents", agents, "must contain at least one agent")
        self.n = n
        self.formation = np.array(as_points("formation", formation), dtype=float)
        if self.formation.shape[0] != n:
            raise ValidationError(
                "formation", f"<{self.formation.shape[0]} points>",
                f"must have one point per agent ({n} agents), got {self.formation.shape[0]}",
            )
        if not isinstance(controller, Controller):
            raise ValidationError("controller", controller, "must be an optformation.control.Controller")
        if avoidance is not None and not isinstance(avoidance, AvoidanceStep):
            raise ValidationError("avoidance", avoidance, "must be an optformation.control.AvoidanceStep or None")
        if rotation is not None and not isinstance(rotation, RotationStep):
            raise ValidationError("rotation", rotation, "must be an optformation.control.RotationStep or None")
        if avoidance is not None and rotation is not None and getattr(avoidance, "requires_last", False):
            raise ValidationError(
                "rotation", rotation,
                f"must be None with the avoidance step {getattr(avoidance, 'name', avoidance)!r}, which must see the final controls",
            )
        if mapper is not None and not (callable(getattr(mapper, "step", None)) and callable(getattr(mapper, "reset", None))):
            raise ValidationError("mapper", mapper, "must be a Mapper (with reset() and step()) or None")
        self.controller, self.mapper, self.avoidance, self.rotation = controller, mapper, avoidance, rotation
        self.dt = as_float("dt", dt, positive=True)
        self.max_steps = as_int("max_steps", max_steps, low=1)
        self.tol = as_float("tol", tol, positive=True)
        self.stall_tol = 1e-3 * self.tol if stall_tol is None else as_float("stall_tol", stall_tol, positive=True)
        self.max_time = None if max_time is None else as_float("max_time", max_time, positive=True)
        if initial_mapping is None:
            self.initial_mapping = np.arange(n, dtype=np.int64)
        else:
            self.initial_mapping = as_permutation("initial_mapping", initial_mapping, n)
        as_rng(seed)  # validate
        self.seed = seed
        self.progress = bool(progress)
        if displacement is None:
            displacement = getattr(controller, "displacement", None)
            if displacement is None:
                displacement = str(getattr(controller, "name", "")).startswith("thesis")
        self.displacement = bool(displacement)
        self.contact_tol = as_float("contact_tol", contact_tol, nonnegative=True)
        self.audit_depth = as_int("audit_depth", audit_depth, low=1)
        self.meta = dict(meta or {})
        self.arrival_tol = None if arrival_tol is None else as_float("arrival_tol", arrival_tol, positive=True)
        self.deadlock_time = None if deadlock_time is None else as_float("deadlock_time", deadlock_time, positive=True)
        self.max_wall_s = None if max_wall_s is None else as_float("max_wall_s", max_wall_s, positive=True)
        self.remap_every = None if remap_every is None else as_int("remap_every", remap_every, low=1)
        self.stall_window = None if stall_window is None else as_float("stall_window", stall_window, positive=True)
        self.stall_ratio = as_float("stall_ratio", stall_ratio, low=0.0, high=1.0, low_open=True, high_open=True)
        if self.stall_window is not None and self.arrival_tol is not None:
            raise ValidationError("stall_window", stall_window, "is for formation runs; goal navigation has deadlock_time")
        if self.max_time is not None and self.max_time / self.dt > 1e12:
            raise ValidationError("max_time", max_time, f"is more than 1e12 steps of dt = {self.dt:g}")
        # Assumption 3
        self._prox0 = ProximityCache(self.agents)
        d, j = self._prox0.nearest()
        if n >= 2:
            i = int(np.argmin(d))
            if d[i] <= self.contact_tol:
                a_, b_ = sorted((i, int(j[i])))
                raise InitialOverlapError(a_, b_, float(d[i]), self.contact_tol)
        self._setup_time = time.perf_counter() - t0

    @staticmethod
    def _record_nearest(prox: ProximityCache, rec: dict, timing: dict) -> np.ndarray:
        """Record the exact nearest-neighbour distances of the state of ``prox``; return them."""
        t0 = time.perf_counter()
        nd, ni = prox.nearest()
        rec["min_distance"].append(nd)
        rec["nearest"].append(ni)
        timing["audit"] += time.perf_counter() - t0
        return nd

    def _mapping_context(self, positions, cost, previous):
        return MappingContext(positions, self.formation, cost=cost, previous=previous)

    def run(self) -> SimulationResult:
        """Run the loop until convergence, ``max_steps`` or ``max_time``; return the records."""
        t_start = time.perf_counter()
        N, dt = self.n, self.dt
        rng = as_rng(self.seed)
        mapper_rng = rng.spawn(1)[0]
        a = np.array(self.agents.a, dtype=float)
        b = np.array(self.agents.b, dtype=float)
        radii = np.maximum(a, b)
        radii.setflags(write=False)
        all_circles = bool(np.all(a == b))
        F = self.formation
        F.setflags(write=False)
        p = np.array(self.agents.centers, dtype=float)
        phi = np.array(self.agents.headings, dtype=float)
        v = np.zeros((N, 2))
        for arr in (p, phi, v, a, b):
            arr.setflags(write=False)
        perm = self.initial_mapping.copy()
        perm.setflags(write=False)
        prox = self._prox0
        # the scene's extent (for the step-size check): spread of the centres plus the largest radius
        extent = float(np.max(np.abs(p - p.mean(axis=0)))) + float(radii.max()) if N else 1.0
        timing = dict.fromkeys(("mapper", "controller", "avoidance", "rotation", "audit", "records"), 0.0)

        state0 = AgentState(0.0, 0, p, phi, a, b, v)
        self.controller.reset(state0, F, rng)
        if self.avoidance is not None:
            self.avoidance.reset(state0, rng)
        if self.rotation is not None:
            self.rotation.reset(state0, rng)
        if self.mapper is not None:
            self.mapper.reset(initial=np.array(perm), seed=mapper_rng)

        rec: dict[str, list] = {k: [] for k in _STATE_ARRAYS + _STEP_ARRAYS}
        ctrl_info, avo_info, rot_info = [], [], []
        collisions: list[tuple[int, int, int, float]] = []
        uncertified: list[tuple[int, int, int, float]] = []
        coll_times: list[float] = []
        converged = stalled = deadlocked = False
        stop_reason = ""
        remaining: list[float] = []
        best: list[float] = []  # the best formation error so far, per state (stall_window)
        W_stall = None if self.stall_window is None else max(1, int(math.ceil(self.stall_window / dt - 1e-9)))

        from .progress import progress as _progress

        # the number of steps is not known in advance (a run stops when it converges): a spinner, not a bar to max_steps
        bar = _progress(total=None, limit=self.max_steps, enabled=self.progress, desc="simulating", unit="step")
        try:
            for k in range(self.max_steps + 1):
                t = k * dt
                state = AgentState(t, k, p, phi, a, b, v)
                ctx = StepContext(state, F, perm, dt, rng, cache=_StepCache(proximity=prox))
                # 1. mapping
                changed = 0
                remap = k == 0 or (self.remap_every is not None and k % self.remap_every == 0)
                if self.mapper is not None and remap:
                    t0 = time.perf_counter()
                    cost = self.controller.mapping_cost(ctx)
                    mctx = self._mapping_context(p, cost, perm)
                    new = as_permutation(f"{getattr(self.mapper, 'name', 'mapper')}.step()", self.mapper.step(mctx), N)
                    changed = int(np.count_nonzero(new != perm))
                    perm = new
                    perm.setflags(write=False)
                    ctx.mapping = perm
                    timing["mapper"] += time.perf_counter() - t0
                # 2. desired positions, stopping test
                t0 = time.perf_counter()
                g = as_array(f"{self.controller.name}.desired()", self.controller.desired(ctx), shape=(N, 2))
                g = np.array(g, dtype=float)
                done = bool(self.controller.converged(ctx, g))
                timing["controller"] += time.perf_counter() - t0
                t0 = time.perf_counter()
                dg = g - p
                gap = np.hypot(dg[:, 0], dg[:, 1])
                stop_err = float(gap.sum())
                rec["t"].append(t)
                rec["positions"].append(p)
                rec["headings"].append(phi)
                rec["mapping"].append(perm)
                rec["desired"].append(g)
                rec["stop_error"].append(stop_err)
                rec["communications"].append(changed)
                timing["records"] += time.perf_counter() - t0
                fe = float(_formation_errors(p[None], F, perm[None], self.displacement)[0])
                stop = ""
                if self.arrival_tol is not None:
                    if float(gap.max()) <= self.arrival_tol:
                        converged = True
                        stop = "arrived"
                    elif self.deadlock_time is not None:
                        remaining.append(float(np.maximum(gap - self.arrival_tol, 0.0).sum()))
                        W = max(1, int(math.ceil(self.deadlock_time / dt - 1e-9)))
                        if len(remaining) > W and remaining[-1 - W] - remaining[-1] < self.arrival_tol:
                            deadlocked = True
                            stuck = np.flatnonzero(gap > self.arrival_tol)
                            stop = (f"deadlocked: the remaining distance to the goals fell by less than "
                                    f"{self.arrival_tol:g} over the last {W * dt:g} time units, with "
                                    f"{stuck.size} agent(s) not arrived (0-based: "
                                    f"{', '.join(map(str, stuck[:10].tolist()))}{', ...' if stuck.size > 10 else ''})")
                elif done or fe <= self.tol:
                    converged = True
                    stop = "converged"
                if not stop and self.max_wall_s is not None and time.perf_counter() - t_start >= self.max_wall_s:
                    stop = f"wall-clock limit: stopped after {time.perf_counter() - t_start:.3g} s (max_wall_s = {self.max_wall_s:g})"
                if not stop and self.arrival_tol is None and stop_err <= self.stall_tol:
                    stalled = True  # g = p: a fixed point of the controller short of the formation
                    stop = "stalled"
                if W_stall is not None:
                    best.append(min(fe, best[-1]) if best else fe)
                    if not stop and len(best) > W_stall and best[-1 - W_stall] - best[-1] < self.stall_ratio * best[-1 - W_stall]:
                        stalled = True
                        stop = (f"stalled: no progress, the best formation error fell by less than "
                                f"{100 * self.stall_ratio:g} % (from {best[-1 - W_stall]:.4g} to {best[-1]:.4g}) "
                                f"over the last {W_stall * dt:g} time units")
                if not stop and (k == self.max_steps or (self.max_time is not None and t >= self.max_time * (1 - 1e-12))):
                    stop = "max_steps" if k == self.max_steps else "max_time"
                if stop:
                    stop_reason = stop
                    nd = self._record_nearest(prox, rec, timing)
                    ctrl_info.append(dict(self.controller.info() or {}))
                    break
                # 3. controls
                t0 = time.perf_counter()
                u, w = _check_controls(f"{self.controller.name}.control()", *self.controller.control(ctx, g), N)
                # the controller's diagnostics of this state, after it chose its controls
                ctrl_info.append(dict(self.controller.info() or {}))
                timing["controller"] += time.perf_counter() - t0
                u_nom, w_nom = u.copy(), w.copy()
                if self.avoidance is not None:
                    t0 = time.perf_counter()
                    u, w = _check_controls(f"{self.avoidance.name}.apply()", *self.avoidance.apply(ctx, u, w, g), N)
                    avo_info.append(dict(self.avoidance.info() or {}))
                    timing["avoidance"] += time.perf_counter() - t0
                if self.rotation is not None:
                    t0 = time.perf_counter()
                    w = as_array(f"{self.rotation.name}.apply()", self.rotation.apply(ctx, u, w), shape=(N,))
                    w = np.array(w, dtype=float)
                    rot_info.append(dict(self.rotation.info() or {}))
                    timing["rotation"] += time.perf_counter() - t0
                # the state's exact nearest distances, after the parts (which may have filled the cache)
                nd = self._record_nearest(prox, rec, timing)
                rec["controls"].append(u)
                rec["heading_rates"].append(w)
                rec["nominal_controls"].append(u_nom)
                rec["nominal_heading_rates"].append(w_nom)
                # 4. integrate and audit
                t0 = time.perf_counter()
                p1 = p + dt * u
                phi1 = phi + dt * w
                move = float(np.max(np.hypot(u[:, 0], u[:, 1]))) * dt if N else 0.0
                if not (np.all(np.isfinite(p1)) and np.all(np.isfinite(phi1)) and move <= _MAX_STEP_RATIO * extent):
                    raise ValidationError(
                        "dt", dt, f"the step {k} -> {k + 1} moves an agent by {move:.3g}, more than "
                        f"{_MAX_STEP_RATIO:.0e} times the extent of the scene ({extent:.3g}) or beyond the "
                        f"floating-point range: the step is meaningless; use a smaller dt")
                for arr in (p1, phi1, u):
                    arr.setflags(write=False)
                new_prox = ProximityCache.from_arrays(p1, a, b, phi1, radii=radii, all_circles=all_circles)
                handed = ctx.cache.get("next_state")
                if handed is not None and np.array_equal(handed["u"], u) and np.array_equal(handed["u_phi"], w):
                    new_prox.remember(handed["pairs"])
                step_min = math.inf
                if N >= 2:
                    cands = prox.swept_pairs(u, dt, margin=self.contact_tol)
                    if len(cands):
                        d0 = prox.pair_distance(cands)
                        d1 = new_prox.pair_distance(cands)
                        res = sweep_min_distance(p, phi, a, b, u, w, dt, cands, d0, d1,
                                                 tol=self.contact_tol, max_depth=self.audit_depth)
                        step_min = float(res["distance"].min())
                        for q in np.flatnonzero(res["collided"]):
                            collisions.append((k, int(cands[q, 0]), int(cands[q, 1]), float(res["distance"][q])))
                            coll_times.append(t + float(res["s"][q]))
                        for q in np.flatnonzero(res["uncertified"]):
                            uncertified.append((k, int(cands[q, 0]), int(cands[q, 1]), float(res["distance"][q])))
                rec["audit_min_distance"].append(step_min)
                timing["audit"] += time.perf_counter() - t0
                p, phi, v, prox = p1, phi1, u, new_prox
                bar.update(1)
                if k % 10 == 0:
                    bar.set_postfix(error=f"{stop_err:.3g}", clearance=f"{float(np.min(nd)):.3g}" if N > 1 else "-")
        finally:
            bar.close()

        # the final state's nearest distances were recorded in the last iteration
        T = len(rec["t"])
        S = T - 1
        positions = np.array(rec["positions"], dtype=float).reshape(T, N, 2)
        mapping = np.array(rec["mapping"], dtype=np.int64).reshape(T, N)
        result = SimulationResult(
            t=np.array(rec["t"], dtype=float),
            positions=positions,
            headings=np.array(rec["headings"], dtype=float).reshape(T, N),
            mapping=mapping,
            desired=np.array(rec["desired"], dtype=float).reshape(T, N, 2),
            min_distance=np.array(rec["min_distance"], dtype=float).reshape(T, N),
            nearest=np.array(rec["nearest"], dtype=np.int64).reshape(T, N),
            formation_error=_formation_errors(positions, F, mapping, self.displacement),
            stop_error=np.array(rec["stop_error"], dtype=float),
            communications=np.array(rec["communications"], dtype=np.int64),
            controls=np.array(rec["controls"], dtype=float).reshape(S, N, 2),
            heading_rates=np.array(rec["heading_rates"], dtype=float).reshape(S, N),
            nominal_controls=np.array(rec["nominal_controls"], dtype=float).reshape(S, N, 2),
            nominal_heading_rates=np.array(rec["nominal_heading_rates"], dtype=float).reshape(S, N),
            audit_min_distance=np.array(rec["audit_min_distance"], dtype=float).reshape(S),
            a=np.array(a),
            b=np.array(b),
            formation=np.array(F),
            collisions=collisions,
            collision_times=np.array(coll_times, dtype=float),
            uncertified=uncertified,
            deadlocked=deadlocked,
            stop_reason=stop_reason,
            arrival_tol=self.arrival_tol,
            converged=converged,
            stalled=stalled,
            dt=dt,
            tol=self.tol,
            displacement=self.displacement,
        )
        info = {}
        for part, rows, length in (("controller", ctrl_info, T), ("avoidance", avo_info, S), ("rotation", rot_info, S)):
            if rows:
                for key, arr in _stack_info(rows, length).items():
                    info[f"{part}.{key}"] = arr
        result.info = info
        meta = {
            "controller": getattr(self.controller, "name", type(self.controller).__name__),
            "mapper": None if self.mapper is None else getattr(self.mapper, "name", type(self.mapper).__name__),
            "avoidance": None if self.avoidance is None else getattr(self.avoidance, "name", type(self.avoidance).__name__),
            "rotation": None if self.rotation is None else getattr(self.rotation, "name", type(self.rotation).__name__),
            "seed": self.seed if isinstance(self.seed, (int, np.integer)) else None,
            "contact_tol": self.contact_tol,
        }
        stats = getattr(self.mapper, "stats", None)
        if stats is not None:
            meta["mapper_stats"] = stats.as_dict() if hasattr(stats, "as_dict") else dict(vars(stats))
        for part in (self.avoidance,):
            if part is not None and hasattr(part, "summary"):
                meta[f"{part.name}_stats"] = part.summary()
        meta.update(self.meta)
        result.meta = _jsonable(meta)
        timing["setup"] = self._setup_time
        timing["total"] = time.perf_counter() - t_start + self._setup_time
        result.timing = timing
        if result.collided:
            s, i, j, d = collisions[0]
            warnings.warn(
                CollisionWarning(
                    f"COLLISION: {len(collisions)} collision(s); first: agents {i + 1} and {j + 1} "
                    f"(0-based {i}, {j}) during step {s} (distance {d:.3g})"
                ),
                stacklevel=2,
            )
        if result.uncertified:
            s, i, j, d = uncertified[0]
            warnings.warn(
                UncertifiedStepWarning(
                    f"UNCERTIFIED: {len(uncertified)} step(s) of a pair the audit could neither certify contact-free "
                    f"nor prove in contact (not collisions); first: agents {i + 1} and {j + 1} (0-based {i}, {j}) "
                    f"during step {s} (smallest sampled distance {d:.3g})"
                ),
                stacklevel=2,
            )
        return result


__getattr__ = moved(__name__, {
    "build_components": "optformation.runs.formation:build_components",
    "run_problem": "optformation.runs.formation:run_problem",
    "simulate_problem": "optformation.runs.formation:simulate_problem",
    "ComponentUnavailable": "optformation.errors:MissingDependencyError",
    "PairDistances": "optformation.proximity:PairDistances",
})
